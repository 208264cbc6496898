#!/usr/bin/env python3
"""Static checks of docker/: every k8s manifest parses and has the fields it needs (and they agree
with each other: selectors, ports, claim names, probes, grace periods), compose.yaml and nginx.conf
hold the settings docs/deploy.md promises. --self-test breaks copies on purpose and expects failures.
Needs PyYAML (Debian python3-yaml); prints one line per problem, exit 1 if any."""
import copy
import os
import re
import sys

import yaml

PRESTOP_MAX_S = 30


class Checker:
    def __init__(self):
        self.problems = []

    def fail(self, where, msg):
        self.problems.append(f"{where}: {msg}")

    def need(self, obj, path, where):
        """Returns obj[path...] or records a problem naming the missing field."""
        cur = obj
        for key in path.split("."):
            if isinstance(cur, dict) and key in cur:
                cur = cur[key]
            elif isinstance(cur, list) and key.isdigit() and int(key) < len(cur):
                cur = cur[int(key)]
            else:
                self.fail(where, f"missing {path}")
                return None
        return cur


def seconds(value):
    """'45s', '2m', 45 -> seconds (compose and nginx durations)."""
    if isinstance(value, (int, float)):
        return float(value)
    m = re.fullmatch(r"(\d+(?:\.\d+)?)(ms|s|m|h)?", str(value).strip())
    if not m:
        raise ValueError(f"not a duration: {value!r}")
    n = float(m.group(1))
    return n * {"ms": 0.001, "s": 1, "m": 60, "h": 3600, None: 1}[m.group(2)]


def nginx_directives(text):
    """(location or '', directive, args) for every directive of nginx.conf (comments removed)."""
    out, stack = [], []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.match(r"location\s+(?:=\s*)?(\S+)\s*\{", line)
        if line.endswith("{"):
            stack.append(m.group(1) if m else line[:-1].strip())
            continue
        if line == "}":
            stack.pop()
            continue
        for stmt in filter(None, (s.strip() for s in line.split(";"))):
            parts = stmt.split()
            loc = next((s for s in reversed(stack) if s.startswith("/")), "")
            out.append((loc, parts[0], parts[1:]))
    return out


def nginx_servers(text):
    """The directives of each server block of nginx.conf, as (location or '', directive, args)."""
    servers, stack = [], []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line.endswith("{"):
            m = re.match(r"location\s+(?:=\s*)?(\S+)\s*\{", line)
            head = m.group(1) if m else line[:-1].strip()
            if head == "server":
                servers.append([])
            stack.append(head)
            continue
        if line == "}":
            stack.pop()
            continue
        if "server" not in stack:
            continue
        for stmt in filter(None, (x.strip() for x in line.split(";"))):
            parts = stmt.split()
            loc = next((x for x in reversed(stack) if x.startswith("/")), "")
            servers[-1].append((loc, parts[0], parts[1:]))
    return servers


def check_ingress_tls(c, w, ing):
    """TLS ends at the controller: spec.tls names a Secret and covers every host of the rules."""
    tls = (ing.get("spec") or {}).get("tls") or []
    if not tls:
        c.fail(w, "no spec.tls: the Ingress would serve the API (and its keys) over plain HTTP")
        return None
    covered = set()
    secrets = set()
    for t in tls:
        if not t.get("secretName"):
            c.fail(w, "spec.tls entry without a secretName")
        else:
            secrets.add(t["secretName"])
        covered |= set(t.get("hosts") or [])
    for rule in (ing.get("spec") or {}).get("rules") or []:
        if rule.get("host") not in covered:
            c.fail(w, f"host {rule.get('host')} is not in spec.tls hosts {sorted(covered)}")
    ann = (ing.get("metadata") or {}).get("annotations") or {}
    if str(ann.get("nginx.ingress.kubernetes.io/ssl-redirect", "true")).lower() != "true":
        c.fail(w, "ssl-redirect is off: plain HTTP would be proxied")
    return secrets


def check_k8s(c, docs, ctx):
    by_kind = {}
    for where, d in docs:
        if not isinstance(d, dict):
            c.fail(where, "not a mapping")
            continue
        for f in ("apiVersion", "kind", "metadata.name"):
            c.need(d, f, where)
        by_kind.setdefault(d.get("kind"), []).append((where, d))
    for kind in ("Deployment", "Service", "HorizontalPodAutoscaler", "PodDisruptionBudget", "Ingress",
                 "PersistentVolumeClaim"):
        if kind not in by_kind:
            c.fail("docker/k8s", f"no {kind}")
    if "Deployment" not in by_kind:
        return
    where, dep = by_kind["Deployment"][0]
    name = dep["metadata"]["name"]
    sel = c.need(dep, "spec.selector.matchLabels", where) or {}
    labels = c.need(dep, "spec.template.metadata.labels", where) or {}
    if not sel or any(labels.get(k) != v for k, v in sel.items()):
        c.fail(where, "spec.selector.matchLabels does not match the pod template's labels")
    pod = c.need(dep, "spec.template.spec", where) or {}
    containers = pod.get("containers") or []
    if not containers:
        c.fail(where, "no containers")
        return
    ct = containers[0]
    for f in ("image", "ports", "resources.requests.cpu", "resources.requests.memory",
              "resources.limits.cpu", "resources.limits.memory"):
        c.need(ct, f, where + " container")
    port_names = {p.get("name"): p.get("containerPort") for p in ct.get("ports") or []}
    for probe, path in (("readinessProbe", "/readyz"), ("livenessProbe", "/healthz")):
        got = c.need(ct, f"{probe}.httpGet.path", where)
        if got is not None and got != path:
            c.fail(where, f"{probe} must GET {path} (got {got})")
        port = (ct.get(probe) or {}).get("httpGet", {}).get("port")
        if port is not None and port not in port_names and port not in port_names.values():
            c.fail(where, f"{probe} port {port} is not a container port")
    env = {e.get("name"): e.get("value") for e in ct.get("env") or []}
    grace = float(env.get("CLSHADE_GRACE_S", ctx["server_grace_s"]))
    cmd = c.need(ct, "lifecycle.preStop.exec.command", where) or []
    prestop = 0.0
    if cmd and cmd[0] == "sleep" and len(cmd) == 2:
        prestop = float(cmd[1])
        if not 0 < prestop <= PRESTOP_MAX_S:
            c.fail(where, f"preStop sleep {prestop} outside (0, {PRESTOP_MAX_S}]")
    elif cmd:
        c.fail(where, "preStop must be ['sleep', N]")
    tgps = c.need(pod, "terminationGracePeriodSeconds", where)
    if tgps is not None and not tgps > prestop + grace:
        c.fail(where, f"terminationGracePeriodSeconds {tgps} must exceed preStop {prestop} + grace {grace}")
    claims = {v.get("persistentVolumeClaim", {}).get("claimName") for v in pod.get("volumes") or []}
    claims.discard(None)
    pvc_names = {d["metadata"]["name"] for _, d in by_kind.get("PersistentVolumeClaim", [])}
    for cl in claims - pvc_names:
        c.fail(where, f"claim {cl} has no PersistentVolumeClaim")
    if not claims:
        c.fail(where, "the shared store is not a PersistentVolumeClaim")
    mounts = {m.get("mountPath") for m in ct.get("volumeMounts") or []}
    if ctx["store_path"] not in mounts:
        c.fail(where, f"nothing mounted at the store {ctx['store_path']}")
    check_access(c, env, where)
    keys = env.get("CLSHADE_API_KEYS")
    if keys:
        secrets = {v.get("name") for v in pod.get("volumes") or [] if "secret" in v}
        mounted = {m.get("mountPath") for m in ct.get("volumeMounts") or [] if m.get("name") in secrets}
        if not any(keys.startswith(m.rstrip("/") + "/") for m in mounted):
            c.fail(where, f"CLSHADE_API_KEYS {keys} is not inside a mounted Secret volume")

    for w, pvc in by_kind.get("PersistentVolumeClaim", []):
        if "ReadWriteMany" not in (c.need(pvc, "spec.accessModes", w) or []):
            c.fail(w, "the shared store needs accessModes [ReadWriteMany]")
        c.need(pvc, "spec.resources.requests.storage", w)

    # The jobs' Redis (redis.yaml): a StatefulSet with AOF on a claim template, a headless Service
    # selecting it, and the Deployment's CLSHADE_QUEUE naming that Service.
    redis_labels, redis_ports = check_redis_k8s(c, by_kind, env, where)

    services = {}
    for w, svc in by_kind.get("Service", []):
        ssel = c.need(svc, "spec.selector", w) or {}
        targets, pods = port_names, "the Deployment's pods"
        if redis_labels and ssel and all(redis_labels.get(k) == v for k, v in ssel.items()):
            targets, pods = redis_ports, "the Redis pods"
        elif not ssel or any(labels.get(k) != v for k, v in ssel.items()):
            c.fail(w, "spec.selector does not select the Deployment's pods")
        ports = c.need(svc, "spec.ports", w) or []
        for p in ports:
            tp = p.get("targetPort")
            if tp not in targets and tp not in targets.values():
                c.fail(w, f"targetPort {tp} is not a container port of {pods}")
        services[svc["metadata"]["name"]] = {p.get("name") for p in ports} | {p.get("port") for p in ports}

    for w, hpa in by_kind.get("HorizontalPodAutoscaler", []):
        if not hpa.get("apiVersion", "").startswith("autoscaling/v2"):
            c.fail(w, "use autoscaling/v2")
        if c.need(hpa, "spec.scaleTargetRef.name", w) not in (None, name):
            c.fail(w, f"scaleTargetRef is not the Deployment {name}")
        lo, hi = c.need(hpa, "spec.minReplicas", w), c.need(hpa, "spec.maxReplicas", w)
        if isinstance(lo, int) and isinstance(hi, int) and not 1 <= lo <= hi:
            c.fail(w, f"minReplicas {lo} / maxReplicas {hi}")
        c.need(hpa, "spec.metrics", w)

    for w, pdb in by_kind.get("PodDisruptionBudget", []):
        psel = c.need(pdb, "spec.selector.matchLabels", w) or {}
        if not psel or any(labels.get(k) != v for k, v in psel.items()):
            c.fail(w, "selector does not select the Deployment's pods")
        if ("minAvailable" in pdb.get("spec", {})) == ("maxUnavailable" in pdb.get("spec", {})):
            c.fail(w, "needs exactly one of minAvailable / maxUnavailable")

    render_retry = False
    tls_secrets = set()
    for w, s in by_kind.get("Secret", []):
        if set((s.get("data") or {}) | (s.get("stringData") or {})) & {"tls.key", "api-keys.json"}:
            c.fail(w, "key material in the repository: create the Secret with kubectl instead")
    if by_kind.get("Ingress") and not env.get("CLSHADE_TRUSTED_PROXIES"):
        c.fail(where, "behind an Ingress without CLSHADE_TRUSTED_PROXIES: every client would be the "
                      "controller's address (one failed-attempt throttle for all)")
    for w, ing in by_kind.get("Ingress", []):
        tls_secrets |= check_ingress_tls(c, w, ing) or set()
        ann = (ing.get("metadata") or {}).get("annotations") or {}
        body = ann.get("nginx.ingress.kubernetes.io/proxy-body-size")
        if body != ctx["nginx_body_size"]:
            c.fail(w, f"proxy-body-size {body} differs from nginx.conf's {ctx['nginx_body_size']}")
        rt = ann.get("nginx.ingress.kubernetes.io/proxy-read-timeout")
        if rt is None or seconds(rt) != ctx["nginx_read_timeout"]:
            c.fail(w, f"proxy-read-timeout {rt} differs from nginx.conf's {ctx['nginx_read_timeout']}")
        paths = []
        for rule in c.need(ing, "spec.rules", w) or []:
            for p in (rule.get("http") or {}).get("paths") or []:
                paths.append(p.get("path"))
                svc = c.need(p, "backend.service.name", w)
                port = (p.get("backend", {}).get("service", {}).get("port") or {})
                pv = port.get("name", port.get("number"))
                if svc not in services:
                    c.fail(w, f"backend service {svc} does not exist")
                elif pv not in services[svc]:
                    c.fail(w, f"backend port {pv} is not a port of {svc}")
        nxt = ann.get("nginx.ingress.kubernetes.io/proxy-next-upstream", "")
        if "non_idempotent" in nxt:
            if paths != ["/v1/render"]:
                c.fail(w, f"non_idempotent retries on {paths}: only /v1/render is a pure function")
            else:
                render_retry = True
    if by_kind.get("Ingress") and not render_retry:
        c.fail("docker/k8s/ingress.yaml", "no Ingress retries POST /v1/render (non_idempotent)")
    if len(tls_secrets) > 1:
        c.fail("docker/k8s/ingress.yaml", f"the Ingress objects name different TLS Secrets {sorted(tls_secrets)}")


def redis_args_durable(args, where, c):
    """AOF on with fsync on every write: a restarted Redis keeps every job and acknowledged frame."""
    a = [str(x) for x in args or []]
    def value(flag):
        return a[a.index(flag) + 1] if flag in a and a.index(flag) + 1 < len(a) else None
    if value("--appendonly") != "yes":
        c.fail(where, "Redis must run with --appendonly yes")
    if value("--appendfsync") != "always":
        c.fail(where, "Redis must run with --appendfsync always")
    if value("--maxmemory-policy") not in (None, "noeviction"):
        c.fail(where, "Redis must not evict keys (--maxmemory-policy noeviction)")


def check_redis_k8s(c, by_kind, server_env, dep_where):
    sets = by_kind.get("StatefulSet", [])
    if not sets:
        c.fail("docker/k8s", "no StatefulSet for the jobs' Redis")
        return {}, {}
    w, ss = sets[0]
    labels = c.need(ss, "spec.template.metadata.labels", w) or {}
    sel = c.need(ss, "spec.selector.matchLabels", w) or {}
    if not sel or any(labels.get(k) != v for k, v in sel.items()):
        c.fail(w, "spec.selector.matchLabels does not match the pod template's labels")
    cts = (c.need(ss, "spec.template.spec", w) or {}).get("containers") or []
    if not cts:
        c.fail(w, "no containers")
        return labels, {}
    ct = cts[0]
    redis_args_durable(ct.get("args") or ct.get("command"), w, c)
    ports = {p.get("name"): p.get("containerPort") for p in ct.get("ports") or []}
    templates = {t.get("metadata", {}).get("name") for t in (ss.get("spec") or {}).get("volumeClaimTemplates") or []}
    mounts = {m.get("name"): m.get("mountPath") for m in ct.get("volumeMounts") or []}
    if not templates:
        c.fail(w, "Redis needs a volumeClaimTemplate (its AOF on a PersistentVolumeClaim)")
    data_dir = None
    a = [str(x) for x in ct.get("args") or []]
    if "--dir" in a and a.index("--dir") + 1 < len(a):
        data_dir = a[a.index("--dir") + 1]
    if data_dir and data_dir not in {mounts.get(t) for t in templates}:
        c.fail(w, f"Redis --dir {data_dir} is not on the claim template's volume")
    queue = server_env.get("CLSHADE_QUEUE") or ""
    svc_name = ss.get("spec", {}).get("serviceName")
    if not queue.startswith("redis://"):
        c.fail(dep_where, "CLSHADE_QUEUE does not point the replicas at Redis")
    else:
        host = queue[len("redis://"):].split("/")[0].rsplit(":", 1)[0]
        names = {d["metadata"]["name"] for _, d in by_kind.get("Service", [])}
        if svc_name not in names:
            c.fail(w, f"serviceName {svc_name} is not a Service")
        elif not (host == svc_name or host.endswith("." + svc_name) or host.startswith(svc_name + ".")):
            c.fail(dep_where, f"CLSHADE_QUEUE host {host} is not the Redis Service {svc_name}")
    return labels, ports


def check_redis_compose(c, services, srv, compose, where):
    redis = services.get("redis")
    if not redis:
        c.fail(where, "needs a service 'redis' (the jobs' queue)")
        return
    cmd = redis.get("command") or []
    redis_args_durable(cmd, where + " redis", c)
    vols = [str(v) for v in redis.get("volumes") or []]
    if not any(v.split(":")[0] in (compose.get("volumes") or {}) for v in vols):
        c.fail(where, "redis must keep its AOF on a named volume")
    queue = str((srv.get("environment") or {}).get("CLSHADE_QUEUE", ""))
    if not queue.startswith("redis://redis:"):
        c.fail(where, f"server CLSHADE_QUEUE must point at the redis service (got '{queue}')")


def check_kustomization(c, k8s_dir, files):
    path = os.path.join(k8s_dir, "kustomization.yaml")
    if not os.path.exists(path):
        return
    with open(path, encoding="utf-8") as f:
        k = yaml.safe_load(f) or {}
    listed = set(k.get("resources") or [])
    for fname in files:
        if fname != "kustomization.yaml" and fname not in listed:
            c.fail(path, f"resources does not list {fname}")
    for fname in listed - set(files):
        c.fail(path, f"lists {fname}, which does not exist")


def check_compose(c, compose, ctx, where="docker/compose.yaml"):
    services = c.need(compose, "services", where) or {}
    srv = services.get("server")
    lb = services.get("lb")
    if not srv or not lb:
        c.fail(where, "needs services 'server' and 'lb'")
        return
    if (c.need(srv, "deploy.replicas", where) or 0) < 2:
        c.fail(where, "server needs deploy.replicas >= 2")
    vols = [str(v) for v in srv.get("volumes") or []]
    named = [v.split(":")[0] for v in vols if v.endswith(":" + ctx["store_path"])]
    if not named or named[0] not in (compose.get("volumes") or {}):
        c.fail(where, f"server must mount a named volume at {ctx['store_path']}")
    env = srv.get("environment") or {}
    grace = float(env.get("CLSHADE_GRACE_S", ctx["server_grace_s"]))
    check_access(c, env, where)
    keys = env.get("CLSHADE_API_KEYS")
    if keys and keys.startswith("/run/secrets/"):
        name = keys[len("/run/secrets/"):]
        if name not in (srv.get("secrets") or []) or name not in (compose.get("secrets") or {}):
            c.fail(where, f"CLSHADE_API_KEYS {keys}: secret {name} is not declared and given to the server")
    sgp = srv.get("stop_grace_period")
    if sgp is None or seconds(sgp) <= grace:
        c.fail(where, f"server stop_grace_period {sgp} must exceed the server's grace {grace} s")
    dockerfile = (srv.get("build") or {}).get("dockerfile")
    root = os.path.normpath(os.path.join(ctx["docker_dir"], (srv.get("build") or {}).get("context", ".")))
    if not dockerfile or not os.path.exists(os.path.join(root, dockerfile)):
        c.fail(where, f"build.dockerfile {dockerfile} not found from the build context")
    check_redis_compose(c, services, srv, compose, where)
    if not any(str(v).startswith("./nginx.conf:") for v in lb.get("volumes") or []):
        c.fail(where, "lb must mount ./nginx.conf")
    if not any(str(v).split(":")[1:2] == ["/etc/nginx/tls"] for v in lb.get("volumes") or []):
        c.fail(where, "lb must mount the certificate folder at /etc/nginx/tls (nginx.conf's ssl_certificate)")
    if not any(str(p).endswith(":8443") for p in lb.get("ports") or []):
        c.fail(where, "lb does not publish the TLS port 8443")
    if not env.get("CLSHADE_TRUSTED_PROXIES"):
        c.fail(where, "server behind lb without CLSHADE_TRUSTED_PROXIES: every client would be lb's address")
    for p in lb.get("ports") or []:
        if not str(p).startswith("127.0.0.1:"):
            c.fail(where, f"lb publishes {p} beyond loopback (bind to 127.0.0.1 or change on purpose)")


def check_access(c, env, where):
    """A listener beyond loopback needs a key file (the server refuses to start otherwise)."""
    listen = str(env.get("CLSHADE_LISTEN", "127.0.0.1:8080"))
    host = listen.rsplit(":", 1)[0].strip("[]")
    loopback = host in ("localhost", "::1") or host.startswith("127.")
    anonymous = str(env.get("CLSHADE_ALLOW_ANONYMOUS", "0")).lower() in ("1", "true", "on")
    if not loopback and not env.get("CLSHADE_API_KEYS") and not anonymous:
        c.fail(where, f"listens on {listen} without CLSHADE_API_KEYS: the server would refuse to start")


def check_nginx(c, text, where="docker/nginx.conf"):
    d = nginx_directives(text)
    glob = {name: args for loc, name, args in d if not loc}
    for need in ("client_max_body_size", "client_header_timeout", "client_body_timeout",
                 "proxy_request_buffering", "proxy_read_timeout", "proxy_next_upstream"):
        if need not in glob:
            c.fail(where, f"no {need} at http level")
    if "non_idempotent" in glob.get("proxy_next_upstream", []):
        c.fail(where, "non_idempotent retries must be limited to location = /v1/render")
    if glob.get("proxy_request_buffering") != ["on"]:
        c.fail(where, "proxy_request_buffering must be on (slow clients stay in nginx)")
    render = [args for loc, name, args in d if loc == "/v1/render" and name == "proxy_next_upstream"]
    if not render or "non_idempotent" not in render[0]:
        c.fail(where, "location = /v1/render must retry with non_idempotent")
    others = [loc for loc, name, args in d if loc not in ("", "/v1/render") and name == "proxy_next_upstream"
              and "non_idempotent" in args]
    if others:
        c.fail(where, f"non_idempotent retries in {others}")
    if not any(name == "upstream" or name == "server" for loc, name, args in d):
        c.fail(where, "no upstream servers")
    headers = {args[0].lower(): args[1:] for loc, name, args in d if not loc and name == "proxy_set_header" and args}
    if headers.get("x-forwarded-proto") != ["$scheme"]:
        c.fail(where, "proxy_set_header X-Forwarded-Proto $scheme missing at http level")
    if headers.get("x-forwarded-for") != ["$proxy_add_x_forwarded_for"]:
        c.fail(where, "proxy_set_header X-Forwarded-For $proxy_add_x_forwarded_for missing at http level")
    tls_servers = 0
    for i, srv in enumerate(nginx_servers(text)):
        listens = [args for loc, name, args in srv if name == "listen"]
        names = {name: args for loc, name, args in srv if not loc}
        if any("ssl" in a for a in listens):
            tls_servers += 1
            for need in ("ssl_certificate", "ssl_certificate_key", "ssl_protocols"):
                if need not in names:
                    c.fail(where, f"TLS server block {i} has no {need}")
            old = set(names.get("ssl_protocols", [])) - {"TLSv1.2", "TLSv1.3"}
            if old:
                c.fail(where, f"TLS server block {i} allows {sorted(old)} (TLSv1.2 and TLSv1.3 only)")
            if not any(name == "proxy_pass" for loc, name, args in srv):
                c.fail(where, f"TLS server block {i} proxies nothing")
        elif any(name == "proxy_pass" for loc, name, args in srv):
            c.fail(where, f"plain-HTTP server block {i} proxies to the replicas (keys would travel in clear)")
    if not tls_servers:
        c.fail(where, "no TLS server block (listen ... ssl)")


def load_all(docker_dir):
    k8s_dir = os.path.join(docker_dir, "k8s")
    files = sorted(f for f in os.listdir(k8s_dir) if f.endswith((".yaml", ".yml")))
    docs = []
    for fname in files:
        if fname == "kustomization.yaml":
            continue
        with open(os.path.join(k8s_dir, fname), encoding="utf-8") as f:
            for i, d in enumerate(yaml.safe_load_all(f)):
                if d is not None:
                    docs.append((f"docker/k8s/{fname}#{i}", d))
    with open(os.path.join(docker_dir, "compose.yaml"), encoding="utf-8") as f:
        compose = yaml.safe_load(f)
    with open(os.path.join(docker_dir, "nginx.conf"), encoding="utf-8") as f:
        nginx = f.read()
    return k8s_dir, files, docs, compose, nginx


def context_of(docker_dir, nginx):
    d = nginx_directives(nginx)
    glob = {name: args for loc, name, args in d if not loc}
    return {
        "docker_dir": docker_dir,
        "store_path": "/var/lib/clshade/store",
        "server_grace_s": 30.0,
        "nginx_body_size": (glob.get("client_max_body_size") or ["?"])[0],
        "nginx_read_timeout": seconds((glob.get("proxy_read_timeout") or ["0"])[0]),
    }


def run_checks(docker_dir, k8s_dir, files, docs, compose, nginx):
    c = Checker()
    ctx = context_of(docker_dir, nginx)
    check_k8s(c, docs, ctx)
    check_kustomization(c, k8s_dir, files)
    check_compose(c, compose, ctx)
    check_nginx(c, nginx)
    return c.problems


def self_test(docker_dir):
    """Each mutation of a good set must be caught; returns the number of mutations missed."""
    k8s_dir, files, docs, compose, nginx = load_all(docker_dir)

    def find(kind):
        return next(d for _, d in docs if d.get("kind") == kind)

    def find_in(ds, kind):
        return next(d for _, d in ds if d.get("kind") == kind)

    def ct(ds):
        return next(d for _, d in ds if d.get("kind") == "Deployment")["spec"]["template"]["spec"]["containers"][0]

    mutations = {
        "readiness probe removed": lambda ds, cp, ng: ct(ds).pop("readinessProbe"),
        "liveness on /readyz": lambda ds, cp, ng: ct(ds)["livenessProbe"]["httpGet"].update(path="/readyz"),
        "grace too short": lambda ds, cp, ng: next(d for _, d in ds if d.get("kind") == "Deployment")
        ["spec"]["template"]["spec"].update(terminationGracePeriodSeconds=10),
        "selector mismatch": lambda ds, cp, ng: next(d for _, d in ds if d.get("kind") == "Service")
        ["spec"]["selector"].update({"app.kubernetes.io/name": "other"}),
        "pvc ReadWriteOnce": lambda ds, cp, ng: next(d for _, d in ds if d.get("kind") == "PersistentVolumeClaim")
        ["spec"].update(accessModes=["ReadWriteOnce"]),
        "no limits": lambda ds, cp, ng: ct(ds)["resources"].pop("limits"),
        "one replica in compose": lambda ds, cp, ng: cp["services"]["server"]["deploy"].update(replicas=1),
        "compose grace": lambda ds, cp, ng: cp["services"]["server"].update(stop_grace_period="20s"),
        "k8s without keys": lambda ds, cp, ng: ct(ds).update(
            env=[e for e in ct(ds)["env"] if e["name"] != "CLSHADE_API_KEYS"]),
        "k8s keys not in a secret": lambda ds, cp, ng: ct(ds).update(
            volumeMounts=[m for m in ct(ds)["volumeMounts"] if m["name"] != "api-keys"]),
        "compose without keys": lambda ds, cp, ng: cp["services"]["server"]["environment"].pop("CLSHADE_API_KEYS"),
        "compose secret not given": lambda ds, cp, ng: cp["services"]["server"].pop("secrets"),
        "redis without AOF": lambda ds, cp, ng: find_in(ds, "StatefulSet")["spec"]["template"]["spec"]
        ["containers"][0].update(args=["--appendonly", "no"]),
        "redis without a claim": lambda ds, cp, ng: find_in(ds, "StatefulSet")["spec"].pop("volumeClaimTemplates"),
        "replicas not on redis": lambda ds, cp, ng: ct(ds).update(
            env=[e for e in ct(ds)["env"] if e["name"] != "CLSHADE_QUEUE"]),
        "compose redis without AOF": lambda ds, cp, ng: cp["services"]["redis"].update(command=["redis-server"]),
        "compose replicas not on redis": lambda ds, cp, ng: cp["services"]["server"]["environment"].pop(
            "CLSHADE_QUEUE"),
        "ingress without tls": lambda ds, cp, ng: find_in(ds, "Ingress")["spec"].pop("tls"),
        "ingress tls without secret": lambda ds, cp, ng: find_in(ds, "Ingress")["spec"]["tls"][0].pop("secretName"),
        "ingress host not in tls": lambda ds, cp, ng: find_in(ds, "Ingress")["spec"]["rules"][0].update(
            host="other.example.com"),
        "ingress ssl-redirect off": lambda ds, cp, ng: find_in(ds, "Ingress")["metadata"]["annotations"].update(
            {"nginx.ingress.kubernetes.io/ssl-redirect": "false"}),
        "tls key in a Secret": lambda ds, cp, ng: ds.append(("docker/k8s/x.yaml#0", {
            "apiVersion": "v1", "kind": "Secret", "metadata": {"name": "clshade-tls"},
            "type": "kubernetes.io/tls", "data": {"tls.crt": "eA==", "tls.key": "eA=="}})),
        "k8s without trusted proxies": lambda ds, cp, ng: ct(ds).update(
            env=[e for e in ct(ds)["env"] if e["name"] != "CLSHADE_TRUSTED_PROXIES"]),
        "compose without trusted proxies": lambda ds, cp, ng: cp["services"]["server"]["environment"].pop(
            "CLSHADE_TRUSTED_PROXIES"),
        "compose lb without certificate": lambda ds, cp, ng: cp["services"]["lb"].update(
            volumes=[v for v in cp["services"]["lb"]["volumes"] if "/etc/nginx/tls" not in str(v)]),
    }
    nginx_mutations = {
        "global non_idempotent": lambda t: t.replace("proxy_next_upstream error timeout http_502 http_503;",
                                                     "proxy_next_upstream error timeout non_idempotent;"),
        "render without retry": lambda t: t.replace(" non_idempotent;", ";"),
        "plain HTTP proxied": lambda t: t.replace("      return 403 '{\"error\": \"https_required\"",
                                                  "      proxy_pass http://clshade;\n      return 403 '{\"error\": \"https_required\""),
        "no TLS listener": lambda t: t.replace(" ssl;", ";"),
        "TLSv1 allowed": lambda t: t.replace("ssl_protocols TLSv1.2", "ssl_protocols TLSv1 TLSv1.2"),
        "no X-Forwarded-Proto": lambda t: t.replace("proxy_set_header X-Forwarded-Proto $scheme;", ""),
    }
    missed = 0
    for name, mutate in mutations.items():
        ds, cp = copy.deepcopy(docs), copy.deepcopy(compose)
        mutate(ds, cp, nginx)
        if not run_checks(docker_dir, k8s_dir, files, ds, cp, nginx):
            print(f"check_manifests self-test: mutation '{name}' was not caught")
            missed += 1
    for name, mutate in nginx_mutations.items():
        ng = mutate(nginx)
        if ng == nginx:
            print(f"check_manifests self-test: mutation '{name}' did not apply (template changed?)")
            missed += 1
        elif not run_checks(docker_dir, k8s_dir, files, docs, compose, ng):
            print(f"check_manifests self-test: mutation '{name}' was not caught")
            missed += 1
    total = len(mutations) + len(nginx_mutations)
    print(f"check_manifests self-test: {total - missed} of {total} broken copies rejected")
    return missed


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    docker_dir = os.path.abspath(args[0] if args else os.path.join(os.path.dirname(__file__), "../../docker"))
    k8s_dir, files, docs, compose, nginx = load_all(docker_dir)
    problems = run_checks(docker_dir, k8s_dir, files, docs, compose, nginx)
    for p in problems:
        print(f"check_manifests: {p}")
    kinds = sorted({d.get("kind") for _, d in docs})
    print(f"check_manifests: {len(docs)} k8s objects ({', '.join(kinds)}), compose.yaml, nginx.conf: "
          f"{len(problems)} problems")
    missed = self_test(docker_dir) if "--self-test" in sys.argv else 0
    return 1 if problems or missed else 0


if __name__ == "__main__":
    sys.exit(main())
