#!/usr/bin/env python3
"""Turns the shipped docker/compose.yaml and docker/k8s/*.yaml into what tests/deploy/fleet.sh runs
with podman on one CI machine (podman-compose 1.0.3, podman 4.3 kube play), changing only what a
single host without a registry, a bridge network or a cluster forces, and printing every change, so
the log says how the run differs from the shipped files (docs/deploy.md, "Compose and kube play in
CI"). Needs PyYAML (Debian python3-yaml).

  podman_play.py compose DOCKER_DIR OUT_DIR --ports P1,P2,P3 --redis-port R --images S,R,L
      writes OUT_DIR/compose.yaml; api-keys.json, nginx.conf and tls/ in OUT_DIR are the caller's
  podman_play.py kube DOCKER_DIR OUT_FILE --ports P1,P2,P3 --redis-port R --images S,R --keys-dir D
      writes the objects podman can play (PVCs, Pods) as one YAML stream
"""
import argparse
import copy
import os
import sys

import yaml

# What every rendering shares: host networking (each replica on its own loopback port, since they
# share one network namespace), images built on this machine, one worker per replica (CI cost).
LOOPBACK = "127.0.0.1"


class Log:
    def __init__(self, what):
        self.what = what
        self.lines = []

    def __call__(self, where, msg):
        self.lines.append(f"  {where}: {msg}")

    def print(self):
        print(f"podman_play.py {self.what}: {len(self.lines)} changes to the shipped files")
        print("\n".join(self.lines))


def redis_url(url, port, where, log):
    """redis://HOST:PORT/DB -> redis://127.0.0.1:port/DB."""
    if not url.startswith("redis://"):
        raise SystemExit(f"{where}: CLSHADE_QUEUE is not a redis:// URL: {url}")
    rest = url[len("redis://"):]
    db = rest.split("/", 1)[1] if "/" in rest else "0"
    new = f"redis://{LOOPBACK}:{port}/{db}"
    log(where, f"CLSHADE_QUEUE {url} -> {new}")
    return new


# ---- compose

def compose(args):
    log = Log("compose")
    ports = [int(p) for p in args.ports.split(",")]
    img_server, img_redis, img_lb = args.images.split(",")
    with open(os.path.join(args.docker_dir, "compose.yaml"), encoding="utf-8") as f:
        doc = yaml.safe_load(f)
    services = doc["services"]
    for name in ("server", "redis", "lb"):
        if name not in services:
            raise SystemExit(f"compose.yaml: no service '{name}'")
    if "networks" in doc:
        del doc["networks"]
        log("networks", "removed (every service on the host's network: no bridge, no firewall rules)")

    def host_net(name, svc):
        svc["network_mode"] = "host"
        for key in ("expose", "ports", "networks"):
            if key in svc:
                log(name, f"{key} {svc.pop(key)} removed (host network)")

    # server: N services instead of deploy.replicas, one loopback port each.
    base = services.pop("server")
    replicas = int(base.get("deploy", {}).get("replicas", 1))
    if replicas != len(ports):
        raise SystemExit(f"compose.yaml runs {replicas} server replicas; --ports names {len(ports)}")
    base.pop("build", None)
    log("server", f"build: removed, image {base.get('image')} -> {img_server} (the container stage's image)")
    base["image"] = img_server
    base["deploy"].pop("replicas")
    env = base["environment"]
    env["CLSHADE_QUEUE"] = redis_url(env["CLSHADE_QUEUE"], args.redis_port, "server", log)
    log("server", f"CLSHADE_TRUSTED_PROXIES {env['CLSHADE_TRUSTED_PROXIES']} -> {LOOPBACK}/32 (lb on loopback)")
    env["CLSHADE_TRUSTED_PROXIES"] = f"{LOOPBACK}/32"
    env["CLSHADE_WORKERS"] = "1"
    log("server", "CLSHADE_WORKERS=1 added (the entrypoint would start 2 per replica on this 2-core machine)")
    log("server", f"deploy.replicas {replicas} -> services " + ", ".join(f"server-{i + 1}" for i in range(replicas))
        + " (host network: one port each; CLSHADE_REPLICA_NAME set, as HOST:PID is the same in all)")
    for i, port in enumerate(ports):
        name = f"server-{i + 1}"
        svc = copy.deepcopy(base)
        host_net(name, svc)
        svc["environment"]["CLSHADE_LISTEN"] = f"{LOOPBACK}:{port}"
        svc["environment"]["CLSHADE_REPLICA_NAME"] = name
        test = svc["healthcheck"]["test"]
        svc["healthcheck"]["test"] = [t.replace("127.0.0.1:8080", f"127.0.0.1:{port}") for t in test]
        services[name] = svc
    log("server-N", "CLSHADE_LISTEN 0.0.0.0:8080 -> 127.0.0.1:PORT, health check URL on PORT")

    redis = services["redis"]
    host_net("redis", redis)
    log("redis", f"image {redis['image']} -> {img_redis} (docker/services.Dockerfile, Debian's redis-server)")
    redis["image"] = img_redis
    redis["command"] = list(redis["command"]) + ["--port", str(args.redis_port), "--bind", LOOPBACK]
    log("redis", f"command + --port {args.redis_port} --bind {LOOPBACK}")
    redis["healthcheck"]["test"] = [t for t in redis["healthcheck"]["test"] if t != "ping"] + [
        "-p", str(args.redis_port), "ping"]

    lb = services["lb"]
    host_net("lb", lb)
    log("lb", f"image {lb['image']} -> {img_lb} (docker/services.Dockerfile, Debian's nginx-light)")
    lb["image"] = img_lb
    deps = lb.get("depends_on", {})
    if "server" in deps:
        cond = deps.pop("server")
        for i in range(len(ports)):
            deps[f"server-{i + 1}"] = copy.deepcopy(cond)
        log("lb", "depends_on server -> server-1..N")
    log("lb", "./nginx.conf is docker/nginx.conf rendered by nginx_conf.py (listens, upstreams on loopback)")
    lb["healthcheck"]["test"] = [t.replace("127.0.0.1:8080", f"127.0.0.1:{args.lb_port}")
                                 for t in lb["healthcheck"]["test"]]
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "compose.yaml"), "w", encoding="utf-8") as f:
        yaml.safe_dump(doc, f, sort_keys=False)
    log.print()
    return 0


# ---- kube

NOT_PLAYED = {
    "Service": "no Service in podman: no cluster DNS, no ClusterIP balancing; the test addresses each pod",
    "HorizontalPodAutoscaler": "no autoscaler in podman",
    "PodDisruptionBudget": "no evictions in podman",
    "Ingress": "no ingress controller in podman",
}


def kube(args):
    log = Log("kube")
    ports = [int(p) for p in args.ports.split(",")]
    img_server, img_redis = args.images.split(",")
    with open(os.path.join(args.docker_dir, "k8s", "kustomization.yaml"), encoding="utf-8") as f:
        resources = yaml.safe_load(f)["resources"]
    docs = []
    for res in resources:
        with open(os.path.join(args.docker_dir, "k8s", res), encoding="utf-8") as f:
            docs += [(res, d) for d in yaml.safe_load_all(f) if d]
    out = []
    for res, d in docs:
        kind, name = d["kind"], d["metadata"]["name"]
        where = f"{res} {kind} {name}"
        if kind == "PersistentVolumeClaim":
            out.append(d)  # a named volume; access modes, size and storage class are not emulated
        elif kind == "StatefulSet":
            out += statefulset(d, args, img_redis, where, log)
        elif kind == "Deployment":
            out += deployment(d, args, ports, img_server, where, log)
        elif kind in NOT_PLAYED:
            log(where, "not played: " + NOT_PLAYED[kind] + " (check_manifests.py checks it)")
        else:
            raise SystemExit(f"{where}: kind {kind} is neither played nor listed as checked elsewhere")
    log("every Pod", "containers' ports lists removed (podman 4.3 makes port mappings of them and refuses "
        "those on the host's network); probes naming a port get the number, and host 127.0.0.1 (the "
        "pod's IP in Kubernetes; podman 4.3 leaves an empty host in the probe's command)")
    with open(args.out, "w", encoding="utf-8") as f:
        yaml.safe_dump_all(out, f, sort_keys=False)
    log.print()
    return 0


def pod_of(template, name):
    """A Pod from a workload's pod template, on the host's network."""
    spec = copy.deepcopy(template["spec"])
    spec["hostNetwork"] = True
    spec["restartPolicy"] = "Always"
    meta = copy.deepcopy(template.get("metadata", {}))
    meta["name"] = name
    return {"apiVersion": "v1", "kind": "Pod", "metadata": meta, "spec": spec}


def set_port(container, port):
    """The container listens on PORT: its ports list goes (podman 4.3 makes each a port mapping, which
    it refuses on the host's network); probes naming a port get the number, and a host."""
    names = {p.get("name"): p["containerPort"] for p in container.pop("ports", [])}
    for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
        for how in ("httpGet", "tcpSocket"):
            target = container.get(probe, {}).get(how)
            if target and (target.get("port") in names or target.get("port") in names.values()):
                target["port"] = port
            if target and "host" not in target:
                target["host"] = LOOPBACK  # podman 4.3 runs `nc -z HOST PORT` / `curl -f http://HOST:PORT`


def statefulset(d, args, image, where, log):
    name, n = d["metadata"]["name"], int(d["spec"].get("replicas", 1))
    if n != 1:
        raise SystemExit(f"{where}: {n} replicas; the CI rendering plays one")
    pod = pod_of(d["spec"]["template"], f"{name}-0")
    out = []
    for tpl in d["spec"].get("volumeClaimTemplates", []):
        claim = f"{tpl['metadata']['name']}-{name}-0"
        out.append({"apiVersion": "v1", "kind": "PersistentVolumeClaim",
                    "metadata": {"name": claim, "labels": pod["metadata"].get("labels", {})},
                    "spec": copy.deepcopy(tpl["spec"])})
        pod["spec"].setdefault("volumes", []).append(
            {"name": tpl["metadata"]["name"], "persistentVolumeClaim": {"claimName": claim}})
        log(where, f"volumeClaimTemplates {tpl['metadata']['name']} -> PersistentVolumeClaim {claim} (a named volume)")
    log(where, f"-> Pod {name}-0 with hostNetwork (podman plays no StatefulSet)")
    for c in pod["spec"]["containers"]:
        c["image"] = image
        c["args"] = list(c.get("args", [])) + ["--port", str(args.redis_port), "--bind", LOOPBACK]
        set_port(c, args.redis_port)
        probe = c.get("readinessProbe", {}).get("exec")
        if probe and probe.get("command") == ["redis-cli", "ping"]:
            probe["command"] = ["redis-cli", "-p", str(args.redis_port), "ping"]
    log(where, f"image -> {image}; args + --port {args.redis_port} --bind {LOOPBACK}; probes on that port")
    out.append(pod)
    return out


def deployment(d, args, ports, image, where, log):
    name, n = d["metadata"]["name"], int(d["spec"].get("replicas", 1))
    if n != len(ports):
        raise SystemExit(f"{where}: {n} replicas; --ports names {len(ports)}")
    env0 = {e["name"]: e for e in d["spec"]["template"]["spec"]["containers"][0].get("env", [])}
    queue = redis_url(env0["CLSHADE_QUEUE"]["value"], args.redis_port, where, log)
    out = []
    for i, port in enumerate(ports):
        pod = pod_of(d["spec"]["template"], f"{name}-{i}")
        for c in pod["spec"]["containers"]:
            c["image"] = image
            set_port(c, port)
            env = {e["name"]: e for e in c.get("env", [])}
            env["CLSHADE_LISTEN"]["value"] = f"{LOOPBACK}:{port}"
            env["CLSHADE_QUEUE"]["value"] = queue
            env["CLSHADE_TRUSTED_PROXIES"]["value"] = f"{LOOPBACK}/32"
            c["env"].append({"name": "CLSHADE_WORKERS", "value": "1"})
        for v in pod["spec"].get("volumes", []):
            if "secret" in v:
                secret = v.pop("secret")["secretName"]
                v["hostPath"] = {"path": args.keys_dir, "type": "Directory"}
                if i == 0:
                    log(where, f"volume {v['name']}: Secret {secret} -> hostPath {args.keys_dir} (podman 4.3's "
                        "kube play crashes on secret volumes)")
        out.append(pod)
    log(where, f"replicas {n} -> Pods " + ", ".join(f"{name}-{i}" for i in range(n)) + " with hostNetwork, "
        "CLSHADE_LISTEN 127.0.0.1:PORT and the probes on PORT each, CLSHADE_TRUSTED_PROXIES 127.0.0.1/32, "
        f"CLSHADE_WORKERS=1, image -> {image}")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    for what in ("compose", "kube"):
        p = sub.add_parser(what)
        p.add_argument("docker_dir")
        p.add_argument("out")
        p.add_argument("--ports", required=True, help="one loopback port per server replica")
        p.add_argument("--redis-port", type=int, required=True)
        p.add_argument("--images", required=True)
        if what == "compose":
            p.add_argument("--lb-port", type=int, required=True, help="nginx's plain-HTTP port (health check)")
        else:
            p.add_argument("--keys-dir", required=True, help="folder holding api-keys.json")
    args = ap.parse_args()
    return compose(args) if args.what == "compose" else kube(args)


if __name__ == "__main__":
    sys.exit(main())
