#!/usr/bin/env python3
"""Bounded load test of a running clshade-server on loopback (standard library only).

Many concurrent clients send a mix of renders, uploads and reads for a fixed time and count;
prints throughput and p50/p99 latency, fails on any 5xx other than 503, and checks that the
server's RSS returns to a plateau (it does not keep growing with the request count).

With --anon-port (a second server, the same flags but no key file) the time is cut into slices that
alternate between the two servers, so both see the same machine load; p50/p99 are printed for each
and for the cheap authenticated route alone (GET /v1/info), which is where the key check's cost would
show. Figures only: a timing is no pass/fail criterion on a shared machine.
"""
import argparse
import os
import http.client
import json
import math
import random
import sys
import threading
import time


def scene(rng, width=32, height=24):
    # A small inline mesh: an octahedron, so every request parses, renders and encodes.
    pos = [1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1]
    idx = [0, 2, 4, 2, 1, 4, 1, 3, 4, 3, 0, 4, 2, 0, 5, 1, 2, 5, 3, 1, 5, 0, 3, 5]
    a = rng.uniform(0, 2 * math.pi)
    return {
        "width": width, "height": height,
        "camera": {"eye": [3 * math.sin(a), 1.5, 3 * math.cos(a)], "target": [0, 0, 0],
                   "projection": "perspective", "fovy": 45, "near": 0.1, "far": 20},
        "lights": [{"type": "point", "position": [2, 3, 2]}],
        "objects": [{"mesh": {"positions": pos, "indices": idx}}],
    }


def rss_kib(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def percentile(sorted_values, p):
    if not sorted_values:
        return float("nan")
    k = min(len(sorted_values) - 1, max(0, int(round(p / 100.0 * (len(sorted_values) - 1)))))
    return sorted_values[k]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--pid", type=int, default=0, help="server pid, for the RSS check")
    ap.add_argument("--clients", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=20)
    ap.add_argument("--max-requests", type=int, default=20000)
    ap.add_argument("--anon-port", type=int, default=0, help="a server without keys, for the comparison")
    ap.add_argument("--slices", type=int, default=6, help="alternating slices with --anon-port")
    args = ap.parse_args()
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        sys.exit("load_test: loopback only")

    lock = threading.Lock()
    latencies, statuses, bad = [], {}, []
    # target -> {"all": [...], "info": [...]}: latencies per server, for the comparison
    by_target = {"keys": {"all": [], "info": []}, "anonymous": {"all": [], "info": []}}
    sent = {"keys": 0, "anonymous": 0}  # --max-requests bounds each server's share
    rss_samples = []

    api_key = os.environ.get("CLSHADE_API_KEY", "")

    def client(n, port, key, deadline, target):
        rng = random.Random(n * 1000 + int(deadline))
        conn = http.client.HTTPConnection(args.host, port, timeout=60)
        while time.monotonic() < deadline:
            with lock:
                if sent[target] >= args.max_requests:
                    return
                sent[target] += 1
            kind = rng.random()
            if kind < 0.6:
                method, path, body, ctype = "POST", "/v1/render", json.dumps(scene(rng)), "application/json"
            elif kind < 0.7:
                method, path, body, ctype = "POST", "/v1/render", "{\"width\": 1", "application/json"
            elif kind < 0.8:
                obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 %d\nf 1 2 3\nf 1 3 4\n" % rng.randint(1, 50)
                method, path, body, ctype = "POST", "/v1/meshes?format=obj", obj, "application/octet-stream"
            elif kind < 0.9:
                method, path, body, ctype = "GET", "/v1/info", None, None
            else:
                method, path, body, ctype = "GET", "/readyz", None, None
            headers = {"Content-Type": ctype} if ctype else {}
            if key:
                headers["Authorization"] = "Bearer " + key
            t0 = time.monotonic()
            try:
                conn.request(method, path, body=body, headers=headers)
                resp = conn.getresponse()
                resp.read()
                status = resp.status
                if resp.getheader("Connection", "").lower() == "close":
                    conn.close()
                    conn = http.client.HTTPConnection(args.host, port, timeout=60)
            except (OSError, http.client.HTTPException) as e:
                status = "error"
                conn.close()
                conn = http.client.HTTPConnection(args.host, port, timeout=60)
            dt = time.monotonic() - t0
            with lock:
                by_target[target]["all"].append(dt)
                if path == "/v1/info":
                    by_target[target]["info"].append(dt)
                if target != "keys":
                    if status == "error" or (isinstance(status, int) and status >= 500 and status != 503):
                        bad.append(("anonymous server", method, path, status))
                    continue
                latencies.append(dt)
                statuses[status] = statuses.get(status, 0) + 1
                if status == "error" or (isinstance(status, int) and status >= 500 and status != 503):
                    bad.append((method, path, status))
        conn.close()

    # One slice: every client against one server until the slice's deadline.
    def run_slice(port, key, seconds, target, on_half=None):
        deadline = time.monotonic() + seconds
        threads = [threading.Thread(target=client, args=(i, port, key, deadline, target)) for i in range(args.clients)]
        t0 = time.monotonic()
        for t in threads:
            t.start()
        half_done = on_half is None
        while any(t.is_alive() for t in threads):
            time.sleep(0.25)
            if not half_done and time.monotonic() > t0 + seconds / 2:
                on_half()
                half_done = True
        for t in threads:
            t.join()
        return time.monotonic() - t0

    if args.pid:
        rss_samples.append(("start", rss_kib(args.pid)))
    half = (lambda: rss_samples.append(("half-time", rss_kib(args.pid)))) if args.pid else None
    elapsed = 0.0
    if not args.anon_port:
        elapsed = run_slice(args.port, api_key, args.seconds, "keys", half)
    else:
        slices = max(2, args.slices)
        for k in range(slices):
            keyed = k % 2 == 0
            took = run_slice(args.port if keyed else args.anon_port, api_key if keyed else "",
                             args.seconds / slices, "keys" if keyed else "anonymous",
                             half if k == slices // 2 - (slices // 2) % 2 else None)
            if keyed:
                elapsed += took
    if args.pid:
        rss_samples.append(("end", rss_kib(args.pid)))
        time.sleep(2)
        rss_samples.append(("after 2 s idle", rss_kib(args.pid)))

    lat = sorted(latencies)
    total = len(lat)
    print(f"load_test: {total} requests from {args.clients} clients in {elapsed:.1f} s: "
          f"{total / elapsed:.1f} req/s, p50 {percentile(lat, 50) * 1000:.1f} ms, "
          f"p99 {percentile(lat, 99) * 1000:.1f} ms")
    print("load_test: statuses " + ", ".join(f"{k}: {v}" for k, v in sorted(statuses.items(), key=str)))
    if args.anon_port:
        for target in ("keys", "anonymous"):
            for what, label in (("all", "the mix"), ("info", "GET /v1/info")):
                v = sorted(by_target[target][what])
                print(f"load_test: {target:9s} {label:12s}: {len(v)} requests, p50 {percentile(v, 50) * 1000:.2f} ms, "
                      f"p99 {percentile(v, 99) * 1000:.2f} ms")
    for name, kib in rss_samples:
        print(f"load_test: server RSS {name}: {kib} KiB")
    ok = True
    if bad:
        print(f"load_test: FAIL: {len(bad)} answers were 5xx other than 503 or errors, e.g. {bad[:5]}")
        ok = False
    if args.pid and all(k is not None for _, k in rss_samples) and len(rss_samples) >= 3:
        mid = rss_samples[1][1]
        end = rss_samples[-1][1]
        # Plateau: the second half of the run may not grow the RSS by more than 50% (+16 MiB slack).
        if end > mid * 1.5 + 16384:
            print(f"load_test: FAIL: RSS kept growing ({mid} -> {end} KiB)")
            ok = False
    if total == 0:
        print("load_test: FAIL: no request completed")
        ok = False
    print("load_test: " + ("1 passed, 0 failed" if ok else "0 passed, 1 failed"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
