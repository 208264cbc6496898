#!/usr/bin/env python3
"""Prints the Debian bookworm sources apt uses on this machine as one-line "deb URI SUITE main"
entries (bookworm first, then -updates and -security), read from /etc/apt/sources.list and
/etc/apt/sources.list.d/*.list and *.sources (deb822). The first URI is debootstrap's mirror."""
import glob
import sys

SUITES = ("bookworm", "bookworm-updates", "bookworm-security")


def one_line(path):
    for line in open(path, encoding="utf-8", errors="replace"):
        parts = line.split("#", 1)[0].split()
        if len(parts) < 3 or parts[0] != "deb":
            continue
        i = 1
        if parts[1].startswith("["):
            while i < len(parts) and not parts[i].endswith("]"):
                i += 1
            i += 1
        if i + 1 < len(parts):
            yield parts[i], parts[i + 1]


def deb822(path):
    text = open(path, encoding="utf-8", errors="replace").read()
    for para in text.split("\n\n"):
        fields, key = {}, None
        for line in para.splitlines():
            if line.startswith("#") or not line.strip():
                continue
            if line[0].isspace() and key:
                fields[key] += " " + line.strip()
                continue
            key, _, value = line.partition(":")
            key = key.strip().lower()
            fields[key] = value.strip()
        if "deb" not in fields.get("types", "").split() or fields.get("enabled", "yes") == "no":
            continue
        for uri in fields.get("uris", "").split():
            for suite in fields.get("suites", "").split():
                yield uri, suite


def main():
    found = []
    files = ["/etc/apt/sources.list"] + sorted(glob.glob("/etc/apt/sources.list.d/*.list"))
    for f in files:
        try:
            found += list(one_line(f))
        except OSError:
            pass
    for f in sorted(glob.glob("/etc/apt/sources.list.d/*.sources")):
        try:
            found += list(deb822(f))
        except OSError:
            pass
    out = []
    for suite in SUITES:
        for uri, s in found:
            if s == suite and (uri, s) not in out:
                out.append((uri, s))
                break
    if not out or out[0][1] != "bookworm":
        print("apt_sources.py: apt has no Debian bookworm source on this machine", file=sys.stderr)
        return 1
    for uri, s in out:
        print(f"deb {uri.rstrip('/')} {s} main")
    return 0


if __name__ == "__main__":
    sys.exit(main())
