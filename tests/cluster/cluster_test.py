#!/usr/bin/env python3
"""Jobs spread over replicas through Redis (issue 15), on loopback: one redis-server (AOF, appendfsync
always), three clshade-server replicas with --queue sharing one --store, and a fourth, API-only
replica (--queue-consume=0). Checks, in order:
  1. a 96-frame job submitted to A is rendered by all three (each one's clshade_frames_rendered_total
     grows, the job's per-replica counts sum to 96), polled through B, fetched through C; its result is
     byte-identical to a single-replica render of the same scene (no --queue, its own store); a
     relight job (9 rigs) likewise;
  2. Redis down at submit: 503 + Retry-After, nothing new in the store, /readyz 503 naming the queue,
     a synchronous render still 200; Redis back: /readyz 200;
  3. Redis killed (-9) mid-job and restarted on the same AOF data: the job finishes, every frame;
  4. kill -9 of a replica in the middle of its task: the job finishes with every frame, its task is
     taken over after the lease (tasks_reclaimed >= 1); prints the time from the kill to the pickup;
     a job whose frames crash their worker fails with worker_crashed after 3 attempts;
  5. cancel through the API-only replica: cancelled everywhere, rendering stops within 2 s;
  6. a bounded soak: 20 small jobs from 4 clients while replica b is restarted twice (kill -9, SIGTERM);
  7. a Redis with a password (from --queue-password-file; a wrong one: /readyz 503 with the reason);
  8. a task whose runner dies every time it holds it fails its job (task_abandoned), never loops;
  9. tenants over Redis (issue 12): two replicas with one key file: another tenant's job answers as
     a missing one on each replica (GET, result, frame, DELETE), a scene naming its mesh as an
     unknown id, a tenant's queued_jobs quota holds across replicas, DELETE of a finished job
     removes it everywhere (Redis and the shared store), the start-up sweep of lingering store
     references under --queue, the queue's counts exported as Prometheus counters.
Usage: cluster_test.py SERVER_EXE [--keep] [--only tenants]   (env CLSHADE_REDIS_SERVER, CLSHADE_CLUSTER_BACKEND,
CLSHADE_CLUSTER_FSYNC=always|everysec: Redis's --appendfsync)
Exit 0 on success; 77 (CTest's skip code) when redis-server is missing, with the reason."""
import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

SERVER = sys.argv[1] if len(sys.argv) > 1 else "build/ci/server/clshade-server"
KEEP = "--keep" in sys.argv
ONLY = sys.argv[sys.argv.index("--only") + 1] if "--only" in sys.argv else None  # while developing a step
BACKEND = os.environ.get("CLSHADE_CLUSTER_BACKEND", "reference")
REDIS = os.environ.get("CLSHADE_REDIS_SERVER") or shutil.which("redis-server") or "/usr/bin/redis-server"
LEASE_S = 2.0
FSYNC = os.environ.get("CLSHADE_CLUSTER_FSYNC", "always")  # Redis --appendfsync (always: as shipped)
T0 = time.monotonic()


def log(msg):
    print(f"[cluster {time.monotonic() - T0:6.1f}s] {msg}", flush=True)


class Failure(Exception):
    pass


def check(cond, msg):
    if not cond:
        raise Failure(msg)


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def http(method, url, body=None, headers=None, timeout=30):
    """(status, headers dict (lower-case), body bytes); never raises on HTTP errors."""
    data = body.encode() if isinstance(body, str) else body
    req = urllib.request.Request(url, data=data, method=method, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, {k.lower(): v for k, v in r.headers.items()}, r.read()
    except urllib.error.HTTPError as e:
        return e.code, {k.lower(): v for k, v in e.headers.items()}, e.read()
    except (urllib.error.URLError, ConnectionError, socket.timeout) as e:
        return 0, {}, str(e).encode()


def get_json(url, headers=None):
    status, _, body = http("GET", url, headers=headers)
    try:
        return status, json.loads(body)
    except ValueError:
        return status, None


class Redis:
    def __init__(self, work, name="redis", extra=()):
        self.dir = os.path.join(work, name)
        os.makedirs(self.dir)
        self.port = free_port()
        self.proc = None
        self.extra = list(extra)
        self.password = self.extra[self.extra.index("--requirepass") + 1] if "--requirepass" in self.extra else None

    def start(self):
        self.proc = subprocess.Popen(
            [REDIS, "--port", str(self.port), "--bind", "127.0.0.1", "--dir", self.dir, "--appendonly", "yes",
             "--appendfsync", FSYNC, "--save", "", "--logfile", os.path.join(self.dir, "redis.log")] + self.extra,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for _ in range(200):
            if self.ping():
                return
            time.sleep(0.05)
        raise Failure("redis-server did not answer PING (see redis/redis.log)")

    def ping(self):
        try:
            with socket.create_connection(("127.0.0.1", self.port), timeout=1) as s:
                if self.password:
                    s.sendall(b"AUTH %s\r\n" % self.password.encode())
                    if not s.recv(16).startswith(b"+OK"):
                        return False
                s.sendall(b"PING\r\n")
                return s.recv(16).startswith(b"+PONG")
        except OSError:
            return False

    def command(self, *args):
        """One command in RESP; returns the reply's raw bytes, read to its end (tests search them)."""
        msg = b"*%d\r\n" % len(args) + b"".join(b"$%d\r\n%s\r\n" % (len(a), a) for a in (x.encode() for x in args))
        with socket.create_connection(("127.0.0.1", self.port), timeout=5) as s:
            s.sendall(msg)
            f = s.makefile("rb")
            out = []

            def reply():  # one RESP2 value: + - : are one line, $ a bulk string, * an array
                line = f.readline()
                out.append(line)
                if line[:1] == b"$" and int(line[1:]) >= 0:
                    out.append(f.read(int(line[1:]) + 2))
                elif line[:1] == b"*":
                    for _ in range(max(0, int(line[1:]))):
                        reply()
            reply()
            return b"".join(out)

    def kill9(self):
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    url = property(lambda self: f"redis://127.0.0.1:{self.port}")


class Replica:
    def __init__(self, name, work, store, extra, key=None):
        self.name, self.work, self.store, self.extra = name, work, store, extra
        self.proc = None
        self.port = 0
        self.auth = {"Authorization": "Bearer " + key} if key else {}  # for /metrics (any role)

    def start(self, wait=True):
        port_file = os.path.join(self.work, self.name + ".port")
        if os.path.exists(port_file):
            os.remove(port_file)
        self.log = open(os.path.join(self.work, self.name + ".log"), "ab")
        self.proc = subprocess.Popen(
            [SERVER, "--listen", "127.0.0.1:0", "--port-file", port_file, "--store", self.store, "--workers", "1",
             "--backend", BACKEND, "--test-hooks", "1", "--log-requests=0", "--grace-s", "2"] + self.extra,
            stdout=self.log, stderr=self.log, start_new_session=True)
        for _ in range(1200):
            if os.path.exists(port_file) and open(port_file).read().strip():
                self.port = int(open(port_file).read())
                break
            check(self.proc.poll() is None, f"replica {self.name} exited at start-up (see {self.name}.log)")
            time.sleep(0.05)
        if wait:
            self.wait_ready()

    def wait_ready(self, seconds=120):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if http("GET", self.base + "/readyz", timeout=5)[0] == 200:
                return
            time.sleep(0.1)
        raise Failure(f"replica {self.name} not ready within {seconds} s")

    base = property(lambda self: f"http://127.0.0.1:{self.port}")

    def metric(self, name):
        status, _, body = http("GET", self.base + "/metrics", headers=self.auth)
        check(status == 200, f"{self.name}: /metrics answered {status}")
        for line in body.decode().splitlines():
            if line.startswith(name + " ") or line.startswith(name + "{"):
                return float(line.rsplit(" ", 1)[1])
        return 0.0

    def kill9(self):
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)  # the server and its workers
            self.proc.wait()

    def stop(self):
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.kill9()


# ---- scenes: small frames, so the test is about the queue and not about rendering

def box(sx, sy, sz):
    p = [[x * sx, y * sy, z * sz] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    idx = []
    for a, b, c, d in quads:
        idx += [a, b, c, a, c, d]
    return {"positions": [v for q in p for v in q], "indices": idx}


def scene(frames, side=24):
    import math
    cams = []
    for i in range(frames):
        a = 2 * math.pi * i / frames
        cams.append({"eye": [4 * math.sin(a), 2, 4 * math.cos(a)], "target": [0, 0.2, 0],
                     "projection": "perspective", "fovy": 45, "near": 0.1, "far": 50})
    return json.dumps({
        "width": side, "height": side, "ambient": [0.1, 0.1, 0.1], "background": [0.05, 0.05, 0.05, 1],
        "shading": "phong", "cameras": cams,
        "lights": [{"type": "point", "position": [2, 4, 3], "intensity": 1.2, "attenuation": [1, 0, 0.01]}],
        "materials": {"gold": {"kd": [0.8, 0.6, 0.2], "ks": [0.9, 0.8, 0.5], "shininess": 64},
                      "blue": {"kd": [0.15, 0.3, 0.8]}},
        "objects": [{"mesh": box(0.8, 0.8, 0.8), "material": "gold", "translation": [-0.5, 0.4, 0]},
                    {"mesh": box(1.5, 0.1, 1.5), "material": "blue", "translation": [0.3, 0, 0.2]}],
        "outputs": {"channels": ["rgba", "z"], "pixel_type": "float"}})


def submit(replica, body, hook=None, auth=None):
    """POST /v1/jobs as a well-behaved client: a 503 "busy" (the scene check waits for a worker, and
    with one worker per replica the job frames hold it) is retried after Retry-After (capped)."""
    headers = {"Content-Type": "application/json", **(auth or {})}
    if hook:
        headers["X-Clshade-Test-Hook"] = hook
    for _ in range(40):
        status, h, reply = http("POST", replica.base + "/v1/jobs", body, headers)
        if status == 503 and b'"busy"' in reply and "retry-after" in h:
            time.sleep(min(float(h["retry-after"]), 0.5))
            continue
        break
    check(status == 202, f"POST /v1/jobs to {replica.name}: {status} {reply[:300]!r}")
    return json.loads(reply)["id"]


def wait_job(replica, job, seconds, until=("done", "failed", "cancelled"), auth=None):
    end = time.monotonic() + seconds
    last = None
    while time.monotonic() < end:
        status, j = get_json(f"{replica.base}/v1/jobs/{job}", auth)
        if status == 200:
            last = j
            if j["state"] in until:
                return j
        time.sleep(0.1)
    raise Failure(f"job {job} through {replica.name}: not {until} within {seconds} s (last: {last})")


def store_jobs(store):
    d = os.path.join(store, "jobs")
    return sorted(os.listdir(d)) if os.path.isdir(d) else []


def tenants_over_redis(work, redis, replicas):
    """9. Access control (issue 12) with --queue: tenancy rules hold on every replica, since a job's
    tenant is in its Redis hash and its files in the shared store."""
    keys = {name: f"{name}-" + os.urandom(16).hex() for name in ("alpha", "beta", "ops")}
    key_file = os.path.join(work, "keys.json")
    with open(key_file, "w") as f:
        json.dump({"keys": [{"tenant": n, "key": "sha256:" + hashlib.sha256(k.encode()).hexdigest(),
                             "role": "admin" if n == "ops" else "user"} for n, k in keys.items()],
                   "tenants": {"beta": {"queued_jobs": 1}}}, f)
    alpha, beta, ops = ({"Authorization": "Bearer " + keys[n]} for n in ("alpha", "beta", "ops"))
    store = os.path.join(work, "store-t")
    # One frame per task (the default is 4), so alpha's 3-frame job is 3 tasks for the counter below.
    flags = ["--queue", redis.url, "--queue-prefix", "ten", "--queue-lease-s", str(LEASE_S), "--api-keys", key_file,
             "--queue-task-frames", "1"]
    t1 = Replica("t1", work, store, flags + ["--replica-name", "t1"], keys["ops"])
    t2 = Replica("t2", work, store, flags + ["--replica-name", "t2"], keys["ops"])
    replicas += [t1, t2]
    t1.start()
    t2.start()
    obj = "".join(f"v {x} {y} {z}\n" for x in (-0.4, 0.4) for y in (0, 0.8) for z in (-0.4, 0.4))
    obj += "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n"
    status, _, reply = http("POST", t1.base + "/v1/meshes?format=obj", obj,
                               {**alpha, "Content-Type": "application/octet-stream"})
    check(status == 201, f"alpha's mesh upload: {status} {reply[:200]!r}")
    mesh = json.loads(reply)["id"]
    body = json.loads(scene(3, 16))
    body["objects"][0]["mesh"] = mesh
    job = submit(t1, json.dumps(body), auth=alpha)
    check(wait_job(t2, job, 60, auth=alpha)["state"] == "done", "alpha's job through t2")
    # The queue's counts are Prometheus counters (each replica's since it started).
    _, _, text = http("GET", t2.base + "/metrics", headers=ops)
    for name in ("tasks_done", "tasks_reclaimed", "frames_reused", "redis_errors", "reconnects"):
        check(f"# TYPE clshade_queue_{name}_total counter".encode() in text, f"clshade_queue_{name}_total: no counter")
    check(t1.metric("clshade_queue_tasks_done_total") + t2.metric("clshade_queue_tasks_done_total") >= 3,
          "clshade_queue_tasks_done_total did not count alpha's tasks")
    missing = "job-" + "c" * 32
    for r in (t1, t2):
        for tail in ("", "/result", "/frames/0"):
            other = http("GET", f"{r.base}/v1/jobs/{job}{tail}", headers=beta)
            none = http("GET", f"{r.base}/v1/jobs/{missing}{tail}", headers=beta)
            check(other[0] == 404 and (other[0], other[2]) == (none[0], none[2]),
                  f"beta's GET of alpha's job{tail} on {r.name}: {other[0]} {other[2][:120]!r}, missing: {none[0]}")
        other, none = http("DELETE", f"{r.base}/v1/jobs/{job}", headers=beta), http(
            "DELETE", f"{r.base}/v1/jobs/{missing}", headers=beta)
        check(other[0] == 404 and other[2] == none[2], f"beta's DELETE of alpha's job on {r.name}: {other[0]}")
        listed = {who: [j["id"] for j in get_json(f"{r.base}/v1/jobs", h)[1]["jobs"]]
                  for who, h in (("alpha", alpha), ("beta", beta), ("ops", ops))}
        check(listed == {"alpha": [job], "beta": [], "ops": [job]}, f"GET /v1/jobs on {r.name}: {listed}")
        check(http("GET", f"{r.base}/v1/jobs/{job}/frames/2", headers=ops)[0] == 200, f"admin's GET on {r.name}")
    # A scene naming alpha's mesh, from beta: the answer for an unknown id.
    unknown = json.loads(json.dumps(body))
    unknown["objects"][0]["mesh"] = "sha256:" + "a" * 64
    for r in (t1, t2):
        other = http("POST", r.base + "/v1/jobs", json.dumps(body), {**beta, "Content-Type": "application/json"})
        none = http("POST", r.base + "/v1/jobs", json.dumps(unknown), {**beta, "Content-Type": "application/json"})
        check(other[0] == none[0] == 400, f"beta's job naming alpha's mesh on {r.name}: {other[0]} {other[2][:200]!r}")
        check(other[2].replace(mesh.encode(), b"sha256:" + b"a" * 64) == none[2], f"{other[2]!r} vs {none[2]!r}")
    # beta's queued_jobs = 1 holds for the cluster: a second job through the other replica is refused.
    slow = submit(t1, scene(2, 16), hook="slow:3000", auth=beta)
    status, h, reply = http("POST", t2.base + "/v1/jobs", scene(1, 16), {**beta, "Content-Type": "application/json"})
    check(status == 429 and "retry-after" in h and b"queued_jobs" in reply, f"beta's second job on t2: {status} {reply[:200]!r}")
    status, _, reply = http("DELETE", f"{t2.base}/v1/jobs/{slow}", headers=beta)
    check(status == 200 and json.loads(reply)["state"] == "cancelled", f"cancel through t2: {status} {reply[:200]!r}")
    wait_job(t1, slow, 20, auth=beta)
    # The start-up sweep under --queue: references a replica died before releasing (a job that
    # ended; a submission that never became a job, 20 minutes old) are dropped when t1 starts, and
    # the blob only they held goes; a young folder without a job (a submission in progress) stays.
    refs = os.path.join(store, "refs", "jobs")
    hexid = mesh[len("sha256:"):]
    old, young = "job-" + "1" * 32, "job-" + "2" * 32
    for holder, held in ((job, hexid), (old, hexid), (young, "f" * 64)):
        os.makedirs(os.path.join(refs, holder, "meshes"), exist_ok=True)
        open(os.path.join(refs, holder, "meshes", held), "w").close()
    past = time.time() - 1200
    os.utime(os.path.join(refs, old), (past, past))
    status, _, _ = http("DELETE", f"{t2.base}/v1/meshes/{mesh}", headers=alpha)
    blob = os.path.join(store, "meshes", hexid + ".mesh")
    check(status == 204 and os.path.exists(blob), f"alpha's DELETE of its mesh: {status}; blob kept: {os.path.exists(blob)}")
    t1.stop()
    t1.start()
    left = sorted(os.listdir(refs))
    check(left == [young] and not os.path.exists(blob), f"after t1's start-up sweep: refs {left}, blob {os.path.exists(blob)}")
    # Redis down while t1 starts: the sweep waits for it, and t1's first runner does it once Redis is back.
    os.makedirs(os.path.join(refs, job, "meshes"))
    open(os.path.join(refs, job, "meshes", "e" * 64), "w").close()
    t1.stop()
    redis.kill9()
    t1.start(wait=False)
    end = time.monotonic() + 20
    while time.monotonic() < end and b"not reachable at start-up" not in open(os.path.join(work, "t1.log"), "rb").read():
        time.sleep(0.05)
    check(os.path.isdir(os.path.join(refs, job)), "t1 swept without Redis")
    redis.start()
    t1.wait_ready(20)
    end = time.monotonic() + 10
    while time.monotonic() < end and os.path.isdir(os.path.join(refs, job)):
        time.sleep(0.05)
    check(sorted(os.listdir(refs)) == [young], f"no sweep once Redis came back: refs {sorted(os.listdir(refs))}")
    # DELETE of a finished job: gone on every replica, in Redis and in the shared store.
    check(http("DELETE", f"{t2.base}/v1/jobs/{job}", headers=alpha)[0] == 204, "alpha's DELETE of its finished job")
    for r in (t1, t2):
        gone, none = http("GET", f"{r.base}/v1/jobs/{job}", headers=alpha), http(
            "GET", f"{r.base}/v1/jobs/{missing}", headers=alpha)
        check(gone[0] == 404 and gone[2] == none[2], f"the removed job on {r.name}: {gone[0]}")
    check(not os.path.exists(os.path.join(store, "jobs", job)), "the removed job's folder is still in the store")
    check(redis.command("EXISTS", f"clshade:ten:job:{job}") == b":0\r\n", "the removed job's hash is still in Redis")
    check(redis.command("ZSCORE", "clshade:ten:jobs", job) == b"$-1\r\n", "the removed job is still listed in Redis")
    log("tenants over Redis: another tenant's job 404 on both replicas (GET, result, frame, DELETE), its mesh "
        "an unknown id, queued_jobs quota across replicas, start-up sweep of lingering references (also when "
        "Redis comes up after the replica), DELETE of "
        "a finished job removes it from Redis and the store; queue counts are counters")


def main():
    if not os.access(REDIS, os.X_OK):
        print(f"SKIP: redis-server not found at {REDIS} (Debian redis-server; scripts/install-deps.sh)")
        return 77
    check(os.access(SERVER, os.X_OK), f"{SERVER} is not built")
    work = tempfile.mkdtemp(prefix="clshade-cluster.")
    store = os.path.join(work, "store")
    redis = Redis(work)
    replicas = []
    ok = False
    failure = "an unexpected exception (traceback above)"
    try:
        redis.start()
        log(f"redis-server {redis.url} (AOF, appendfsync {FSYNC}); store {store}; backend {BACKEND}")
        q = ["--queue", redis.url, "--queue-prefix", "test", "--queue-lease-s", str(LEASE_S)]
        a = Replica("a", work, store, q + ["--replica-name", "a"])
        b = Replica("b", work, store, q + ["--replica-name", "b"])
        c = Replica("c", work, store, q + ["--replica-name", "c"])
        d = Replica("d", work, store, q + ["--replica-name", "d", "--queue-consume=0"])
        single = Replica("single", work, os.path.join(work, "single-store"), [])
        if ONLY == "tenants":
            tenants_over_redis(work, redis, replicas)
            ok = True
            log("the tenants step passed (--only tenants)")
            return 0
        replicas = [a, b, c, d, single]
        for r in replicas:
            r.start()
        log("replicas " + ", ".join(f"{r.name} :{r.port}" for r in replicas) + " ready")

        # 1. one job over three replicas, equal to a single-replica render
        body = scene(96)
        before = {r.name: r.metric("clshade_frames_rendered_total") for r in (a, b, c)}
        redis.command("CONFIG", "RESETSTAT")
        t = time.monotonic()
        job = submit(a, body)
        j = wait_job(b, job, 240)
        elapsed = time.monotonic() - t
        check(j["state"] == "done", f"96-frame job: {j}")
        check(j["frames_done"] == 96, f"96-frame job: frames_done {j['frames_done']}")
        stats = redis.command("INFO", "stats").decode(errors="replace")
        cmds = int(next(l.split(":")[1] for l in stats.splitlines() if l.startswith("total_commands_processed")))
        grown = {r.name: r.metric("clshade_frames_rendered_total") - before[r.name] for r in (a, b, c)}
        per = {k: v["frames"] for k, v in j["replicas"].items()}
        log(f"96 frames in {elapsed:.2f} s over 3 replicas ({96 / elapsed:.1f} frames/s); per replica {per}; "
            f"rendered_total grew {grown}; Redis commands {cmds} ({cmds / 96:.1f} per frame, incl. probes and polls)")
        for r in (a, b, c):
            check(grown[r.name] >= 1, f"replica {r.name} rendered none of the 96 frames ({grown})")
        check(sum(per.values()) == 96 and set(per) <= {"a", "b", "c"}, f"per-replica counts {per}")
        status, _, cluster_result = http("GET", f"{c.base}/v1/jobs/{job}/result", timeout=60)
        check(status == 200, f"result through c: {status}")
        status, _, frame7 = http("GET", f"{c.base}/v1/jobs/{job}/frames/7")
        check(status == 200, f"frame 7 through c: {status}")
        info = get_json(f"{a.base}/v1/info")[1]["jobs_queue"]
        check(info["kind"] == "redis" and info["replica"] == "a" and info["up"], f"/v1/info jobs_queue: {info}")
        check(get_json(f"{single.base}/v1/info")[1]["jobs_queue"] == {"kind": "disk"}, "single: jobs_queue")
        listed = get_json(f"{d.base}/v1/jobs")[1]
        check(any(x["id"] == job for x in listed["jobs"]), "GET /v1/jobs through d does not list the job")

        t = time.monotonic()
        sjob = submit(single, body)
        sj = wait_job(single, sjob, 240)
        log(f"single replica (on-disk queue): 96 frames in {time.monotonic() - t:.2f} s")
        check(sj["state"] == "done", f"single-replica job: {sj}")
        single_result = http("GET", f"{single.base}/v1/jobs/{sjob}/result", timeout=60)[2]
        single_frame7 = http("GET", f"{single.base}/v1/jobs/{sjob}/frames/7")[2]
        check(frame7 == single_frame7, "frame 7 differs from the single-replica render")
        check(cluster_result == single_result,
              f"the 96-part result differs from the single-replica render ({len(cluster_result)} vs "
              f"{len(single_result)} bytes)")
        log(f"result: {len(cluster_result)} bytes, identical to the single-replica render")

        # 1b. a relight job (a /v1/shade body, frames = rigs) over the replicas == the same job on one
        gscene = json.loads(scene(1, 32))
        gscene["camera"] = gscene.pop("cameras")[0]
        gscene["outputs"] = {"channels": ["rgba", "p", "n", "id"], "pixel_type": "float"}
        status, _, gexr = http("POST", a.base + "/v1/render", json.dumps(gscene).encode(),
                               {"Content-Type": "application/json"})
        check(status == 200, f"G-buffer render: {status}")
        for r in (a, single):
            status, _, reply = http("POST", r.base + "/v1/gbuffers", gexr, {"Content-Type": "image/x-exr"})
            check(status in (200, 201), f"G-buffer upload to {r.name}: {status} {reply[:200]!r}")
        gid = json.loads(reply)["id"]
        rigs = [{"name": f"r{i}", "lights": [{"type": "point", "position": [2 - i * 0.5, 4, 3], "intensity": 1.0}]}
                for i in range(9)]
        relight = json.dumps({"gbuffer": gid, "camera": gscene["camera"], "materials": gscene["materials"],
                              "object_materials": ["gold", "blue"], "rigs": rigs,
                              "outputs": {"channels": ["rgba"], "pixel_type": "float"}})
        rjob = submit(a, relight)
        rj = wait_job(b, rjob, 120)
        check(rj["state"] == "done" and rj["frames_done"] == 9 and rj["kind"] == "relight", f"relight job: {rj}")
        srjob = submit(single, relight)
        check(wait_job(single, srjob, 120)["state"] == "done", "single-replica relight job")
        relit = http("GET", f"{c.base}/v1/jobs/{rjob}/result", timeout=60)[2]
        check(relit == http("GET", f"{single.base}/v1/jobs/{srjob}/result", timeout=60)[2],
              "the 9-rig relight result differs from the single-replica one")
        log(f"relight job: 9 rigs over {sorted(rj['replicas'])}, result identical to the single replica's")

        # 2. Redis down at submit
        redis.kill9()
        before_dirs = store_jobs(store)
        status, h, reply = http("POST", a.base + "/v1/jobs", scene(4), {"Content-Type": "application/json"})
        check(status == 503 and "retry-after" in h, f"submit with Redis down: {status} {h} {reply[:200]!r}")
        check(json.loads(reply)["error"] == "queue_unavailable", f"submit with Redis down: {reply[:200]!r}")
        check(store_jobs(store) == before_dirs, "a refused submission left a job folder in the store")
        time.sleep(1.5)  # the health probe runs once a second
        status, h, reply = http("GET", a.base + "/readyz")
        check(status == 503 and b"queue" in reply, f"/readyz with Redis down: {status} {reply[:200]!r}")
        status, _, reply = http("GET", f"{b.base}/v1/jobs/{job}")
        check(status == 503, f"GET job with Redis down: {status}")
        one = json.loads(scene(1))
        one["camera"] = one.pop("cameras")[0]
        status, _, img = http("POST", a.base + "/v1/render", json.dumps(one), {"Content-Type": "application/json"})
        check(status == 200 and len(img) > 0, f"synchronous render with Redis down: {status}")
        redis.start()
        for r in (a, b, c, d):
            r.wait_ready(10)
        log("Redis down: submit 503 + Retry-After (store untouched), /readyz 503 naming the queue, "
            "sync render 200; back up: every replica ready again")

        # 3. Redis killed mid-job, restarted on the same data
        job2 = submit(b, scene(48), hook="slow:150")
        end = time.monotonic() + 60
        while time.monotonic() < end and get_json(f"{a.base}/v1/jobs/{job2}")[1]["frames_done"] < 10:
            time.sleep(0.05)
        done_at_kill = get_json(f"{a.base}/v1/jobs/{job2}")[1]["frames_done"]
        redis.kill9()
        check(10 <= done_at_kill < 48, f"Redis not killed mid-job ({done_at_kill} of 48 frames done)")
        time.sleep(1.0)
        redis.start()
        j2 = wait_job(c, job2, 120)
        check(j2["state"] == "done" and j2["frames_done"] == 48, f"job across a Redis restart: {j2}")
        status, _, res2 = http("GET", f"{a.base}/v1/jobs/{job2}/result", timeout=60)
        check(status == 200, f"result after the Redis restart: {status}")
        for n in range(48):
            check(os.path.exists(os.path.join(store, "jobs", job2, "frames", "%06d.exr" % n)), f"frame {n} lost")
        log(f"Redis kill -9 (at {done_at_kill} of 48 frames) + restart on its AOF: done, 48 of 48 frames "
            f"({j2['replicas']})")

        # 4. kill -9 of a replica in the middle of its task
        job3 = submit(a, scene(16), hook="slow:700")
        end = time.monotonic() + 60
        holding = False
        while time.monotonic() < end and not holding:
            if c.metric("clshade_jobs_running") >= 1:
                time.sleep(0.2)  # into its frame (700 ms)
                # The group's own record: c's runner holds an unacknowledged task right now.
                holding = b"c/0" in redis.command("XPENDING", "clshade:test:tasks", "runners")
            else:
                time.sleep(0.05)
        check(holding, "replica c never held a task of job 3")
        c.kill9()
        killed = time.monotonic()
        pickup = None
        while time.monotonic() < killed + 60:
            j3 = get_json(f"{a.base}/v1/jobs/{job3}")[1]
            if pickup is None and j3.get("tasks_reclaimed", 0) >= 1:
                pickup = time.monotonic() - killed
            if j3["state"] in ("done", "failed", "cancelled"):
                break
            time.sleep(0.05)
        check(j3["state"] == "done" and j3["frames_done"] == 16, f"job after kill -9 of c: {j3}")
        check(pickup is not None, f"no task was taken over after c died: {j3}")
        log(f"kill -9 of c mid-task: its task taken over {pickup:.2f} s after the kill (lease {LEASE_S} s); "
            f"job done, 16 of 16 ({j3['replicas']}, tasks_reclaimed {j3['tasks_reclaimed']})")

        # 4b. a task failing the same way --queue-max-attempts (3) times fails its job, never loops
        t = time.monotonic()
        job5 = submit(a, scene(2), hook="crash")
        j5 = wait_job(d, job5, 60)
        check(j5["state"] == "failed" and (j5["error"] or {}).get("error") == "worker_crashed",
              f"a job whose frames crash every worker: {j5}")
        log(f"frames crashing their worker: job failed with worker_crashed after 3 attempts "
            f"({time.monotonic() - t:.1f} s)")

        # 5. cancel through the replica that renders nothing (d)
        job4 = submit(a, scene(40), hook="slow:400")
        end = time.monotonic() + 60
        while time.monotonic() < end and get_json(f"{d.base}/v1/jobs/{job4}")[1]["frames_done"] < 2:
            time.sleep(0.05)
        status, _, reply = http("DELETE", f"{d.base}/v1/jobs/{job4}")
        check(status == 200 and json.loads(reply)["state"] == "cancelled", f"DELETE through d: {status} {reply[:200]!r}")
        cancelled_at = time.monotonic()
        stopped = None
        while time.monotonic() < cancelled_at + 5:
            if a.metric("clshade_jobs_running") == 0 and b.metric("clshade_jobs_running") == 0:
                stopped = time.monotonic() - cancelled_at
                break
            time.sleep(0.05)
        check(stopped is not None and stopped <= 2.0, f"runners still busy after the cancel ({stopped})")
        done_then = get_json(f"{a.base}/v1/jobs/{job4}")[1]["frames_done"]
        time.sleep(1.0)
        for r in (a, b, d):
            j4 = get_json(f"{r.base}/v1/jobs/{job4}")[1]
            check(j4["state"] == "cancelled", f"job 4 through {r.name}: {j4['state']}")
            check(j4["frames_done"] == done_then, f"job 4 kept rendering after the cancel: {j4['frames_done']}")
        check("d" not in j4["replicas"], f"d rendered frames: {j4['replicas']}")
        log(f"cancel through d (renders nothing): cancelled on a, b, d; runners idle {stopped:.2f} s after; "
            f"{done_then} of 40 frames had been rendered")
        # 6. bounded soak: 20 small jobs from 4 clients over a, b, c while b is restarted twice
        import random
        import threading
        c.start()
        results, errors = {}, []

        def client(k):
            rnd = random.Random(k)
            try:
                for i in range(5):
                    via = rnd.choice([a, c, d])
                    frames = 3 + (k + i) % 4
                    job = submit(via, scene(frames, 16), hook="slow:50")
                    j = wait_job(rnd.choice([a, c, d]), job, 180)
                    status, _, res = http("GET", f"{via.base}/v1/jobs/{job}/result", timeout=60)
                    results[job] = (j["state"], j["frames_done"], frames, status, len(res))
            except Exception as e:  # noqa: BLE001 - reported below
                errors.append(f"client {k}: {e}")

        threads = [threading.Thread(target=client, args=(k,)) for k in range(4)]
        t = time.monotonic()
        for th in threads:
            th.start()
        time.sleep(1.0)
        b.kill9()  # restart 1: kill -9
        b.start()
        time.sleep(1.0)
        b.stop()  # restart 2: SIGTERM (gives its task back at once)
        b.start()
        for th in threads:
            th.join()
        check(not errors, f"soak: {errors}")
        bad = {k: v for k, v in results.items() if not (v[0] == "done" and v[1] == v[2] and v[3] == 200 and v[4] > 0)}
        check(len(results) == 20 and not bad, f"soak: {len(results)} jobs, incomplete: {bad}")
        log(f"soak: 20 jobs from 4 clients, b restarted twice (kill -9, SIGTERM): all done and complete in "
            f"{time.monotonic() - t:.1f} s")
        # 7. a Redis with a password: read from --queue-password-file, never on the command line;
        # a wrong one keeps the replica unready with Redis's own reason
        secret = "pw-" + os.urandom(6).hex()
        locked = Redis(work, "redis-locked", ["--requirepass", secret])
        locked.start()
        pw_file = os.path.join(work, "redis.pw")
        with open(pw_file, "w") as f:
            f.write(secret + "\n")
        e = Replica("e", work, os.path.join(work, "store-e"),
                    ["--queue", locked.url, "--queue-password-file", pw_file, "--replica-name", "e"])
        replicas.append(e)
        e.start()
        cmdline = open(f"/proc/{e.proc.pid}/cmdline", "rb").read()
        check(secret.encode() not in cmdline, "the password is on the command line")
        jobe = submit(e, scene(3))
        check(wait_job(e, jobe, 60)["state"] == "done", "job through a password-protected Redis")
        wrong = Replica("f", work, os.path.join(work, "store-f"), ["--queue", locked.url, "--replica-name", "f"])
        replicas.append(wrong)
        os.environ["CLSHADE_QUEUE_PASSWORD"] = "not-" + secret
        try:
            wrong.start(wait=False)
        finally:
            del os.environ["CLSHADE_QUEUE_PASSWORD"]
        end = time.monotonic() + 3
        while time.monotonic() < end:
            check(http("GET", wrong.base + "/readyz")[0] != 200, "replica f became ready with a wrong password")
            time.sleep(0.1)
        status, _, reply = http("GET", wrong.base + "/readyz")
        check(status == 503 and (b"WRONGPASS" in reply or b"invalid" in reply), f"wrong password: {status} {reply[:200]!r}")
        locked.kill9()
        log("password from --queue-password-file (not in /proc/PID/cmdline): job done; a wrong one: "
            f"/readyz 503 ({json.loads(reply)['message'][:80]})")
        # 8. a task whose runner dies every time fails its job (2 x --queue-max-attempts deliveries),
        # never loops: replica g (own prefix, max attempts 1) is killed twice holding the task and
        # resumes its own pending task on each restart
        g = Replica("g", work, os.path.join(work, "store-g"),
                    ["--queue", redis.url, "--queue-prefix", "cap", "--queue-max-attempts", "1",
                     "--queue-lease-s", "30", "--replica-name", "g"])
        replicas.append(g)
        g.start()
        jobg = submit(g, scene(1), hook="slow:20000")
        for kill in range(2):
            end = time.monotonic() + 30
            while time.monotonic() < end and g.metric("clshade_jobs_running") < 1:
                time.sleep(0.05)
            check(b"g/0" in redis.command("XPENDING", "clshade:cap:tasks", "runners"), "g holds no task")
            g.kill9()
            g.start()
        jg = wait_job(g, jobg, 20)
        check(jg["state"] == "failed" and (jg["error"] or {}).get("error") == "task_abandoned",
              f"a task whose runner died twice with --queue-max-attempts 1: {jg}")
        log(f"a task whose runner died every time: job failed with task_abandoned after 3 deliveries "
            f"({jg['error']['message'][:70]}...)")
        tenants_over_redis(work, redis, replicas)
        ok = True
        log("all cluster checks passed")
        return 0
    except Failure as e:
        failure = str(e)
        print(f"FAILED: {failure}", flush=True)
        return 1
    finally:
        for r in replicas:
            r.kill9()
        redis.kill9()
        if not ok:
            for r in replicas:
                p = os.path.join(work, r.name + ".log")
                if os.path.exists(p):
                    print(f"---- tail of {r.name}.log")
                    print("".join(open(p, errors="replace").readlines()[-20:]))
            print(f"FAILED (repeated after the logs): {failure}", flush=True)
        if KEEP:
            print(f"kept {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
