#!/usr/bin/env python3
"""Warm POST /v1/render of issue 9's frame, measured as a client sees it.

Starts BUILD/server/clshade-server on a free loopback port (one worker, its own store), uploads an
armadillo-class mesh (`clshade gen blob --segments 465 --rings 373`: 345960 triangles) and a ground
plane, then renders a 1920x1080 RGBA + Z scene (4 lights, zip) --reps times per pixel type and
Accept, after --warm unmeasured calls. Prints, per case, the median wall time of the whole request
(the client's, and curl's time_total for the same body: upload, queue, render, encode, response)
and the median of each Server-Timing phase, the encode's share of the wall time, and what of the
client's wall no phase names (per request: wall minus the phases' sum; `transfer` is the worker
call beyond the worker's own time). Asserts nothing.

Usage: bench/warm_render.py BUILD [--reps 25] [--warm 2]

25 repetitions (about 2 s a case) by default: on a shared VM a burst of a few hundred milliseconds
slows every phase of a handful of requests together, which moves a median of 7 by up to a third
(session 10, main 2752cb3: medians of 7 requests 64-97 ms in four runs, of 25 requests 63.7-64.3 ms
in three).
"""
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request


def request(url, data=None, headers=None, method=None):
    req = urllib.request.Request(url, data=data, headers=headers or {}, method=method)
    t0 = time.perf_counter()
    try:
        with urllib.request.urlopen(req, timeout=300) as r:
            body = r.read()
            wall = (time.perf_counter() - t0) * 1e3
            return r.status, dict(r.headers), body, wall
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read(), (time.perf_counter() - t0) * 1e3


def server_timing(header):
    out = {}
    for part in header.split(","):
        m = re.match(r"\s*([^;]+);dur=([0-9.]+)", part)
        if m:
            out[m.group(1)] = float(m.group(2))
    return out


def main():
    args = sys.argv[1:]
    if not args or args[0].startswith("-"):
        print(__doc__)
        return 2
    build = args[0]
    reps = int(args[args.index("--reps") + 1]) if "--reps" in args else 25
    warm = int(args[args.index("--warm") + 1]) if "--warm" in args else 2
    cli = os.path.join(build, "client", "clshade")
    tmp = tempfile.mkdtemp(prefix="warm_render.")
    subprocess.run([cli, "gen", "blob", "--segments", "465", "--rings", "373", "-o", f"{tmp}/arm.ply"], check=True,
                   stdout=subprocess.DEVNULL)
    subprocess.run([cli, "gen", "plane", "--size", "10", "-o", f"{tmp}/ground.ply"], check=True,
                   stdout=subprocess.DEVNULL)
    # Port 0: the server binds a free port itself and names it in --port-file (no race for a port).
    server = subprocess.Popen([os.path.join(build, "server", "clshade-server"), "--listen", "127.0.0.1:0",
                               "--port-file", f"{tmp}/port", "--store", f"{tmp}/store", "--workers", "1"],
                              stdout=open(f"{tmp}/server.log", "w"), stderr=subprocess.STDOUT)
    try:
        for _ in range(600):
            if os.path.exists(f"{tmp}/port") and open(f"{tmp}/port").read().strip():
                break
            time.sleep(0.1)
        base = f"http://127.0.0.1:{open(f'{tmp}/port').read().strip()}"
        for _ in range(600):
            try:
                if request(base + "/readyz")[0] == 200:
                    break
            except Exception:
                time.sleep(0.2)
        ids = {}
        for name in ("arm", "ground"):
            with open(f"{tmp}/{name}.ply", "rb") as f:
                status, _, out, _ = request(base + "/v1/meshes?format=ply", f.read())
                if status not in (200, 201):
                    raise RuntimeError(f"mesh upload: {status} {out[:300]!r}")
                ids[name] = json.loads(out)["id"]
        info = json.loads(request(base + "/v1/info")[2])
        print(f"server: backend {info.get('backend')}, device {info.get('device')}; "
              f"load average {open('/proc/loadavg').read().split()[:3]}")
        cpu = [l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")]
        print(f"CPU: {cpu[0] if cpu else '?'}, {os.cpu_count()} hardware threads; median of {reps} after {warm} warm")
        for pixel_type in ("half", "float"):
            for accept in ("image/x-exr", "image/png"):
                scene = {
                    "width": 1920, "height": 1080,
                    "camera": {"eye": [0, 0.6, 3.6], "target": [0, 0, 0], "up": [0, 1, 0],
                               "projection": "perspective", "fovy": 40, "near": 0.1, "far": 100},
                    "lights": [
                        {"type": "point", "position": [3, 4, 4], "attenuation": [1, 0, 0.01]},
                        {"type": "spot", "position": [-2, 5, 2], "direction": [0.8, -4.65, -2], "exponent": 10,
                         "cutoff": 25},
                        {"type": "directional", "direction": [-0.3, -1, -0.5], "intensity": 0.5},
                        {"type": "point", "position": [-3, 2, -3], "intensity": 0.4},
                    ],
                    "objects": [{"mesh": ids["arm"]}, {"mesh": ids["ground"], "translation": [0, -1.25, 0]}],
                    "outputs": {"channels": ["rgba", "z"], "pixel_type": pixel_type, "compression": "zip"},
                }
                body = json.dumps(scene).encode()
                walls, phases, size, sums = [], {}, 0, []
                for i in range(warm + reps):
                    status, headers, out, wall = request(base + "/v1/render", body, {"Accept": accept})
                    if status != 200:
                        raise RuntimeError(f"render: {status} {out[:200]!r}")
                    if i < warm:
                        continue
                    walls.append(wall)
                    size = len(out)
                    timing = server_timing(headers.get("Server-Timing", ""))
                    sums.append(sum(timing.values()))
                    for k, v in timing.items():
                        phases.setdefault(k, []).append(v)
                curl = []
                with open(f"{tmp}/scene.json", "wb") as f:
                    f.write(body)
                for _ in range(reps):  # the same request through curl, as a user runs it
                    r = subprocess.run(["curl", "-s", "-o", "/dev/null", "-w", "%{time_total}", "-H", f"Accept: {accept}",
                                        "--data-binary", f"@{tmp}/scene.json", base + "/v1/render"],
                                       capture_output=True, text=True)
                    if r.returncode == 0:
                        curl.append(float(r.stdout) * 1e3)
                med = statistics.median(walls)
                # One frame: no phase overlaps another, so what the phases leave of the wall is time
                # no phase names (HTTP in and out, the client).
                outside = statistics.median(w - t for w, t in zip(walls, sums))
                listed = ", ".join(f"{k} {statistics.median(v):.1f}" for k, v in phases.items())
                enc = statistics.median(phases["encode"]) if "encode" in phases else float("nan")
                curl_med = statistics.median(curl) if curl else float("nan")
                print(f"{pixel_type:5s} {accept:12s} wall {med:7.1f} ms (curl {curl_med:7.1f})  encode {enc:6.1f} ms "
                      f"({100 * enc / med:4.1f} %)  {size / 1024:8.0f} KiB  not in a phase {outside:5.1f} ms | "
                      f"Server-Timing: {listed}")
    finally:
        server.terminate()
        server.wait(timeout=30)
    return 0


if __name__ == "__main__":
    sys.exit(main())
