#!/usr/bin/env python3
"""Figures of jobs over Redis (issue 15): frames/s of one 96-frame job with 1, 2 and 3 replicas
(--queue, one redis-server, one shared store, all on this machine), and Redis commands per frame
(INFO commandstats over the job, by command). Uses the process helpers of tests/cluster/cluster_test.py.
Usage: bench/cluster_bench.py SERVER_EXE [--frames 96] [--side 128] [--repeats 3] [--backend auto]
'disk' in --replicas: the same job on one replica without --queue (the on-disk queue), for the
overhead of the queue. Redis commands are counted by Redis itself, the commands run inside the Lua
scripts included (3 round trips per frame: XREADGROUP and two EVALSHA). Prints one line per run, then the medians; say which CPU (printed) and how loaded the machine was."""
import argparse
import os
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "cluster"))
import cluster_test as ct  # noqa: E402


def cpu_model():
    for line in open("/proc/cpuinfo"):
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "?"


def commandstats(redis):
    out = {}
    for line in redis.command("INFO", "commandstats").decode(errors="replace").splitlines():
        if line.startswith("cmdstat_"):
            name, rest = line[len("cmdstat_"):].split(":", 1)
            out[name] = int(rest.split("calls=")[1].split(",")[0])
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("server")
    ap.add_argument("--frames", type=int, default=96)
    ap.add_argument("--side", type=int, default=128)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--replicas", default="disk,1,2,3", help="replica counts; 'disk': one replica without --queue")
    ap.add_argument("--task-frames", type=int, default=1)
    ap.add_argument("--fsync", default="always", help="Redis --appendfsync: always (as shipped) | everysec")
    args = ap.parse_args()
    ct.SERVER = args.server
    ct.BACKEND = args.backend
    print(f"cluster_bench: CPU {cpu_model()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}; "
          f"{args.frames} frames of {args.side}x{args.side}, backend {args.backend}, 1 worker per replica, "
          f"{args.task_frames} frame(s) per task, Redis appendfsync {args.fsync}")
    body = ct.scene(args.frames, args.side)
    results = {}
    for spec in args.replicas.split(","):
        disk = spec == "disk"
        n = 1 if disk else int(spec)
        work = tempfile.mkdtemp(prefix="clshade-cluster-bench.")
        redis = ct.Redis(work, extra=["--appendfsync", args.fsync])
        reps = []
        try:
            redis.start()
            q = [] if disk else ["--queue", redis.url, "--queue-task-frames", str(args.task_frames)]
            reps = [ct.Replica(f"r{i}", work, os.path.join(work, "store"), q + ([] if disk else ["--replica-name", f"r{i}"]))
                    for i in range(n)]
            for r in reps:
                r.start()
            ct.wait_job(reps[0], ct.submit(reps[0], ct.scene(2 * n, args.side)), 120)  # warm every worker
            runs = []
            for k in range(args.repeats):
                redis.command("CONFIG", "RESETSTAT")
                t = time.monotonic()
                j = ct.wait_job(reps[-1], ct.submit(reps[0], body), 600)
                dt = time.monotonic() - t
                stats = commandstats(redis)
                assert j["state"] == "done", j
                total = sum(stats.values())
                probes = stats.get("ping", 0)  # each probe: PING XLEN XPENDING SCARD (one a second per replica)
                per = {k2: v for k2, v in sorted(stats.items(), key=lambda kv: -kv[1])}
                runs.append((dt, total, probes))
                if disk:
                    print(f"  1 replica without --queue (on-disk queue), run {k + 1}: {dt:.2f} s, "
                          f"{args.frames / dt:.2f} frames/s")
                    continue
                print(f"  {n} replica(s), run {k + 1}: {dt:.2f} s, {args.frames / dt:.2f} frames/s; Redis commands "
                      f"{total} ({total / args.frames:.1f}/frame; {(total - 4 * probes) / args.frames:.1f}/frame "
                      f"without the health probes); {per}; split {dict((x, y['frames']) for x, y in j['replicas'].items())}")
            med = statistics.median(r[0] for r in runs)
            results[spec] = (med, statistics.median((r[1] - 4 * r[2]) / args.frames for r in runs))
        finally:
            for r in reps:
                r.kill9()
            redis.kill9()
    base = results.get("1", (None,))[0]
    for spec, (med, ops) in results.items():
        if spec == "disk":
            print(f"cluster_bench: 1 replica, on-disk queue: median {med:.2f} s = {args.frames / med:.2f} frames/s")
            continue
        ratio = f", {base / med:.2f}x of 1 replica" if base else ""
        print(f"cluster_bench: {spec} replica(s): median {med:.2f} s = {args.frames / med:.2f} frames/s{ratio}; "
              f"{ops:.1f} Redis commands per frame (health probes excluded)")


if __name__ == "__main__":
    main()
