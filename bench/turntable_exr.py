#!/usr/bin/env python3
"""Issue 9's whole-process figure: a `clshade render` process against llvmpipe rendering and writing
the same EXR, on bench scene turntable20k (32 cameras, 512x512, a 20k-triangle blob + ground, 4 mixed
lights, float RGBA + Z, ZIP), in one run, alternating the programs so load changes hit all alike.

usage: bench/turntable_exr.py BUILD_DIR [--reps N] [--scene NAME]

Per program: median wall and CPU time (user + system of the child) over N runs, and CPU / wall;
for the clshade processes also the batch's own (their report: from the backend ready to the file
written, i.e. without process start, PoCL's start and the program builds).
  clshade              `clshade render` (pipelined: frame i encodes while frame i+1 renders)
  clshade --no-pipeline  the same process, every frame rendered before any is encoded
  llvmpipe + OpenEXR   llvmpipe_bench --batch-exr: context, meshes, shader compile, each camera drawn and
                       read back once, the multi-part EXR written by OpenEXR's own writer on every core
  llvmpipe + clshade encoder  the same with clshade's libdeflate encoder (what llvmpipe would get from us)
The clshade processes find PoCL's kernel cache (POCL_CACHE_DIR) and clshade's program-binary cache
(its default per-user folder, or CLSHADE_CL_BINARY_CACHE) warm: one unmeasured run first.
"""
import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time


def run(cmd, env):
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    p = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    wall = time.monotonic() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        sys.exit(f"failed ({p.returncode}): {' '.join(cmd)}\n{p.stdout}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, p.stdout


def cpu_model():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("build")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--scene", default="turntable20k")
    a = ap.parse_args()
    clshade = os.path.join(a.build, "client", "clshade")
    llvmpipe = os.path.join(a.build, "bench", "llvmpipe_bench")
    env = dict(os.environ)
    env.setdefault("POCL_CACHE_DIR", os.path.expanduser("~/.cache/pocl"))
    d = tempfile.mkdtemp(prefix="turntable_exr_")
    _, _, out = run([llvmpipe, "--scene", a.scene, "--export-scene", d], env)
    mesh_args = []
    for f in sorted(x for x in os.listdir(d) if x.endswith(".obj")):  # obj0.obj, obj1.obj, ...
        mesh_args += ["--mesh", f"{f[:-4]}={os.path.join(d, f)}"]
    scene = os.path.join(d, "scene.json")
    progs = {
        "clshade render": [clshade, "render", scene, *mesh_args, "-o", os.path.join(d, "clshade.exr")],
        "clshade render --no-pipeline": [clshade, "render", scene, *mesh_args, "--no-pipeline", "-o",
                                         os.path.join(d, "clshade_old.exr")],
        "llvmpipe + OpenEXR writer": [llvmpipe, "--scene", a.scene, "--batch-exr", os.path.join(d, "llvmpipe.exr")],
        "llvmpipe + clshade encoder": [llvmpipe, "--scene", a.scene, "--batch-exr",
                                       os.path.join(d, "llvmpipe_cl.exr"), "--clshade-encoder"],
    }
    run(progs["clshade render"], env)  # PoCL's cache warm, files in the page cache
    walls = {k: [] for k in progs}
    batch = {k: [] for k in progs}  # (wall ms, CPU ms) of the batch, from a clshade report
    cpus = {k: [] for k in progs}
    last = {}
    for _ in range(a.reps):
        for k, cmd in progs.items():
            w, c, out = run(cmd, env)
            walls[k].append(w)
            cpus[k].append(c)
            last[k] = out
            m = re.search(r"batch \(render to written file\) ([0-9.]+) ms wall, ([0-9.]+) ms CPU", out)
            if m:
                batch[k].append((float(m.group(1)), float(m.group(2))))
    same = open(os.path.join(d, "clshade.exr"), "rb").read() == open(os.path.join(d, "clshade_old.exr"), "rb").read()
    print(f"turntable_exr: scene {a.scene}, {a.reps} runs each, CPU {cpu_model()}, {os.cpu_count()} CPUs, "
          f"load average at the end {os.getloadavg()[0]:.1f}")
    base = statistics.median(walls["llvmpipe + OpenEXR writer"])
    print(f"{'program':32} {'wall s (median)':>16} {'CPU s':>8} {'CPU/wall':>9} {'wall / llvmpipe+OpenEXR':>24}")
    for k in progs:
        w, c = statistics.median(walls[k]), statistics.median(cpus[k])
        print(f"{k:32} {w:16.2f} {c:8.2f} {c / w:9.2f} {w / base:24.2f}")
    for k, b in batch.items():
        if b:
            bw, bc = statistics.median(x[0] for x in b), statistics.median(x[1] for x in b)
            print(f"{k}: the batch alone (render to written file) {bw / 1e3:.2f} s wall, {bc / 1e3:.2f} s CPU, "
                  f"CPU/wall {statistics.median(x[1] / x[0] for x in b):.2f}")
    print("pipelined and --no-pipeline files: " + ("byte-identical" if same else "DIFFER"))
    for k in ("clshade render", "llvmpipe + OpenEXR writer"):
        print(f"last {k} report:\n  " + "\n  ".join(l for l in last[k].splitlines() if not l.startswith("clshade: frame")))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
