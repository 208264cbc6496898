#!/usr/bin/env python3
"""Renders docker/nginx.conf for a loopback test: rewrites only the lines marked "# @key" (listens,
upstream servers, certificate and key, pid, logs, temp paths) and fails if a marker is missing, so
the test runs the same configuration the compose file does."""
import argparse
import re
import sys


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("template")
    ap.add_argument("--listen", required=True, help="HOST:PORT of the plain-HTTP listener")
    ap.add_argument("--listen-tls", required=True, help="HOST:PORT of the TLS listener")
    ap.add_argument("--tls-cert", required=True, help="PEM certificate chain of the TLS listener")
    ap.add_argument("--tls-key", required=True, help="PEM private key of the TLS listener")
    ap.add_argument("--upstream", action="append", required=True, help="HOST:PORT of a replica")
    ap.add_argument("--prefix", required=True, help="folder for pid, logs and temp files")
    ap.add_argument("-o", "--output", required=True)
    args = ap.parse_args()

    seen = set()
    out = []
    marker = re.compile(r"^(\s*)(\S+)\s.*#\s*@(\w+)(?:\s+(\w+))?\s*$")
    with open(args.template, encoding="utf-8") as f:
        for line in f:
            m = marker.match(line)
            if not m:
                out.append(line)
                continue
            indent, directive, key, sub = m.groups()
            seen.add(key)
            p = args.prefix
            if key == "pid":
                out.append(f"{indent}pid {p}/nginx.pid;\n")
            elif key == "error_log":
                out.append(f"{indent}error_log {p}/error.log notice;\n")
            elif key == "access_log":
                out.append(f"{indent}access_log {p}/access.log clshade;\n")
            elif key == "temp":
                out.append(f"{indent}{directive} {p}/temp-{sub};\n")
            elif key == "listen":
                out.append(f"{indent}listen {args.listen};\n")
            elif key == "listen_tls":
                out.append(f"{indent}listen {args.listen_tls} ssl;\n")
            elif key == "tls_cert":
                out.append(f"{indent}ssl_certificate {args.tls_cert};\n")
            elif key == "tls_key":
                out.append(f"{indent}ssl_certificate_key {args.tls_key};\n")
            elif key == "upstream":
                # Same parameters as the template's line, one line per replica.
                params = line.split("#")[0].split(None, 2)[2].rstrip().rstrip(";")
                for u in args.upstream:
                    out.append(f"{indent}server {u} {params};\n")
            else:
                print(f"nginx_conf.py: unknown marker @{key} in {args.template}", file=sys.stderr)
                return 1
    missing = {"pid", "error_log", "access_log", "temp", "listen", "listen_tls", "tls_cert", "tls_key",
               "upstream"} - seen
    if missing:
        print(f"nginx_conf.py: {args.template} lacks markers {sorted(missing)}", file=sys.stderr)
        return 1
    with open(args.output, "w", encoding="utf-8") as f:
        f.writelines(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
