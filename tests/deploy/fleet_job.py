#!/usr/bin/env python3
"""One small job across the replicas of a deployment that tests/deploy/fleet.sh started (compose or
kube play): every replica ready, the job submitted through one URL, polled through another, its
result fetched through a third (and through --also-fetch, byte for byte the same), every replica's
clshade_frames_rendered_total grown, the job's per-replica counts naming exactly those replicas,
and the result a multi-part EXR with one part per frame, each WIDTHxHEIGHT; with --recheck, first an
earlier job is still done on every replica (after a Redis restart). Standard library only.
Exit 0 when every check passed; otherwise the first failure on stderr and exit 1."""
import argparse
import json
import os
import ssl
import struct
import sys
import time
import urllib.error
import urllib.request

# The cluster test's scene (a box on a slab, one camera per frame around it), as bench/cluster_bench.py uses it.
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "cluster"))
from cluster_test import scene  # noqa: E402


class Failure(Exception):
    pass


def check(cond, msg):
    if not cond:
        raise Failure(msg)


class Client:
    def __init__(self, key, cacert):
        self.headers = {"Authorization": f"Bearer {key}"}
        self.ctx = ssl.create_default_context(cafile=cacert) if cacert else None

    def call(self, method, url, body=None, timeout=30):
        headers = dict(self.headers)
        if body is not None:
            headers["Content-Type"] = "application/json"
        req = urllib.request.Request(url, data=body, headers=headers, method=method)
        try:
            with urllib.request.urlopen(req, timeout=timeout, context=self.ctx if url.startswith("https") else None) as r:
                return r.status, {k.lower(): v for k, v in r.headers.items()}, r.read()
        except urllib.error.HTTPError as e:
            return e.code, {k.lower(): v for k, v in e.headers.items()}, e.read()

    def json(self, url):
        status, _, body = self.call("GET", url)
        return status, (json.loads(body) if status == 200 else body)


def wait_ready(client, url, seconds):
    end = time.monotonic() + seconds
    last = None
    while time.monotonic() < end:
        try:
            last = client.call("GET", url + "/readyz", timeout=2)[0]
            if last == 200:
                return
        except OSError as e:
            last = str(e)
        time.sleep(0.2)
    raise Failure(f"{url}/readyz not 200 within {seconds} s (last: {last})")


def frames_rendered(client, url):
    status, _, body = client.call("GET", url + "/metrics")
    check(status == 200, f"{url}/metrics: {status}")
    total = 0.0
    for line in body.decode().splitlines():
        if line.startswith("clshade_frames_rendered_total"):
            total += float(line.rsplit(None, 1)[1])
    return total


def exr_parts(data):
    """The header attributes of each part of an OpenEXR file: [{name: (type, bytes)}]."""
    check(data[:4] == b"\x76\x2f\x31\x01", "the result is not an OpenEXR file")
    multipart = bool(struct.unpack_from("<I", data, 4)[0] & 0x1000)
    pos, parts = 8, []
    while True:
        attrs = {}
        while data[pos] != 0:
            name_end = data.index(b"\0", pos)
            type_end = data.index(b"\0", name_end + 1)
            size = struct.unpack_from("<i", data, type_end + 1)[0]
            attrs[data[pos:name_end].decode()] = (data[name_end + 1:type_end].decode(),
                                                  data[type_end + 5:type_end + 5 + size])
            pos = type_end + 5 + size
        pos += 1
        parts.append(attrs)
        if not multipart or data[pos] == 0:
            return parts


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--replica", action="append", required=True, metavar="NAME=URL",
                    help="each replica: its --replica-name and its own address (for /readyz and /metrics)")
    ap.add_argument("--submit", required=True, help="base URL the job is submitted through")
    ap.add_argument("--poll", required=True)
    ap.add_argument("--fetch", required=True)
    ap.add_argument("--also-fetch", help="a second base URL the result must come from byte for byte")
    ap.add_argument("--key-file", required=True)
    ap.add_argument("--cacert", help="CA of https:// URLs")
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--side", type=int, default=32)
    ap.add_argument("--ready-s", type=float, default=120)
    ap.add_argument("--job-file", help="write the job's id here")
    ap.add_argument("--recheck", metavar="JOB_FILE",
                    help="first: the job named in JOB_FILE is still done, with every frame, on every replica "
                         "(after Redis was restarted on its volume); the new job need not reach every replica")
    args = ap.parse_args()
    replicas = dict(r.split("=", 1) for r in args.replica)
    client = Client(open(args.key_file, encoding="utf-8").read().strip(), args.cacert)
    try:
        t0 = time.monotonic()
        for url in list(replicas.values()) + [args.submit]:
            wait_ready(client, url, args.ready_s)
        print(f"fleet_job: {len(replicas)} replicas and {args.submit} ready after {time.monotonic() - t0:.1f} s")
        if args.recheck:
            old = open(args.recheck, encoding="utf-8").read().strip()
            for n, u in replicas.items():  # 503 while a replica has not yet reconnected to Redis
                end = time.monotonic() + 30
                while True:
                    status, j = client.json(f"{u}/v1/jobs/{old}")
                    if status != 503 or time.monotonic() > end:
                        break
                    time.sleep(0.2)
                check(status == 200 and j["state"] == "done" and j["frames_done"] == args.frames,
                      f"after the Redis restart, job {old} through {n}: {status} {j!r:.300}")
            print(f"fleet_job: job {old} still done with {args.frames} frames on every replica")
        before = {n: frames_rendered(client, u) for n, u in replicas.items()}
        t0 = time.monotonic()
        for _ in range(60):  # a 503 "busy" (the scene check waits for a worker) is retried
            status, headers, reply = client.call("POST", args.submit + "/v1/jobs",
                                                  scene(args.frames, args.side).encode())
            if status == 503 and b'"busy"' in reply and "retry-after" in headers:
                time.sleep(min(float(headers["retry-after"]), 0.5))
                continue
            break
        check(status == 202, f"POST {args.submit}/v1/jobs: {status} {reply[:300]!r}")
        job = json.loads(reply)["id"]
        if args.job_file:
            with open(args.job_file, "w", encoding="utf-8") as f:
                f.write(job + "\n")
        end, j = time.monotonic() + 180, None
        while time.monotonic() < end:
            status, j = client.json(f"{args.poll}/v1/jobs/{job}")
            check(status == 200, f"GET {args.poll}/v1/jobs/{job}: {status} {j!r:.300}")
            if j["state"] in ("done", "failed", "cancelled"):
                break
            time.sleep(0.1)
        elapsed = time.monotonic() - t0
        check(j["state"] == "done", f"job {job} polled through {args.poll}: {j}")
        check(j["frames_done"] == args.frames, f"job {job}: frames_done {j['frames_done']}, want {args.frames}")
        per = {k: v["frames"] for k, v in j.get("replicas", {}).items()}
        grown = {n: frames_rendered(client, u) - before[n] for n, u in replicas.items()}
        print(f"fleet_job: job {job}, {args.frames} frames of {args.side}x{args.side} in {elapsed:.2f} s; "
              f"per replica (the job's counts) {per}; clshade_frames_rendered_total grew {grown}")
        check(sum(per.values()) == args.frames, f"per-replica counts {per} do not sum to {args.frames}")
        if args.recheck:
            # Right after a Redis restart a runner may still be in its reconnect backoff (up to a few
            # seconds) while /readyz has not yet seen the outage: the job need not reach every replica.
            check(set(per) <= set(replicas), f"the job ran on {sorted(per)}, not only on {sorted(replicas)}")
        else:
            check(set(per) == set(replicas), f"the job ran on {sorted(per)}, want every one of {sorted(replicas)}")
            for n in replicas:
                check(grown[n] >= 1, f"replica {n} rendered none of the frames ({grown})")
        check(all(grown[n] >= per.get(n, 0) for n in replicas), f"counts {per} above the metrics' growth {grown}")
        status, _, result = client.call("GET", f"{args.fetch}/v1/jobs/{job}/result", timeout=60)
        check(status == 200, f"GET {args.fetch}/v1/jobs/{job}/result: {status} {result[:300]!r}")
        parts = exr_parts(result)
        check(len(parts) == args.frames, f"the result has {len(parts)} parts, want {args.frames}")
        for i, p in enumerate(parts):
            check("dataWindow" in p and struct.unpack("<4i", p["dataWindow"][1]) == (0, 0, args.side - 1, args.side - 1),
                  f"part {i}: dataWindow {p.get('dataWindow')}")
        if args.also_fetch:
            status, _, again = client.call("GET", f"{args.also_fetch}/v1/jobs/{job}/result", timeout=60)
            check(status == 200 and again == result, f"the result through {args.also_fetch} differs ({status})")
        print(f"fleet_job: result through {args.fetch}: {len(parts)} parts of {args.side}x{args.side}, "
              f"{len(result)} bytes" + (f", the same through {args.also_fetch}" if args.also_fetch else ""))
    except (Failure, OSError, ValueError, KeyError) as e:
        print(f"fleet_job: FAIL: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
