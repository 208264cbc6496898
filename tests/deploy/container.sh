#!/usr/bin/env bash
# Builds docker/Dockerfile with podman and runs the image: port published on 127.0.0.1, /readyz, the
# sample scene rendered by the CLI against it, the EXR checked, the kernel cache pre-filled, the
# sizing taken from the container's cgroup limits, SIGTERM -> exit 0 within the grace period.
# No Docker engine or registry is needed: the base image is debootstrapped from apt's own mirror and
# imported as localhost/debian:bookworm-slim (so `FROM debian:bookworm-slim` resolves to it).
# Usage: tests/deploy/container.sh BUILD_DIR   (root; BUILD_DIR holds the built binaries)
#   CLSHADE_DEPLOY_FULL=1    also build the default multi-stage target (build + unit tests inside)
#   CLSHADE_DEPLOY_FRESH=1   drop the cached base tarball and podman storage first
#   CLSHADE_DEPLOY_CACHE=DIR cache folder (default /var/cache/clshade/deploy, else ~/.cache/...)
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
source "$HERE/lib.sh"
BUILD=$(cd "${1:?usage: container.sh BUILD_DIR}" && pwd)
[ "$(id -u)" = 0 ] || die "container.sh runs as root (debootstrap, rootful podman)"
for tool in podman runc debootstrap curl exrheader flock; do
  command -v $tool >/dev/null || die "$tool missing (scripts/install-deps.sh installs it)"
done
for bin in server/clshade-server client/clshade; do [ -x "$BUILD/$bin" ] || die "$BUILD/$bin not built"; done

WORK=$(mktemp -d /tmp/clshade-deploy-ctr.XXXXXX)
podman_setup "$WORK" "${CLSHADE_DEPLOY_FRESH:-0}"

CTR=clshade-deploy-$$
ok=0
on_exit() {
  local rc=$?
  if [ "$ok" != 1 ] && pm container exists "$CTR" 2>/dev/null; then
    echo "---- container log (tail)"; pm logs "$CTR" 2>&1 | tail -n 30 || true
  fi
  podman_cleanup
  cleanup_bg
  rm -rf "$WORK"
  return $rc
}
trap on_exit EXIT
trap 'exit 1' INT TERM

log "podman $(podman --version | awk '{print $3}') with runc, storage $PROOT, ulimits $PODMAN_ULIMITS"
podman_check

# ---- base image: debootstrap --variant=minbase bookworm, cached for a week per mirror.
/usr/bin/python3 "$HERE/apt_sources.py" > "$WORK/sources.list"
mirror=$(awk 'NR == 1 { print $2 }' "$WORK/sources.list")
key=$(sha256sum "$WORK/sources.list" | cut -c1-12)
base_tar=$CACHE/base/debian-bookworm-minbase-$key.tar
max_age=${CLSHADE_DEPLOY_BASE_MAX_AGE_DAYS:-7}
if [ -f "$base_tar" ] && [ -n "$(find "$base_tar" -mtime "-$max_age")" ]; then
  log "base image: cached $base_tar"
else
  t0=$(date +%s)
  log "base image: debootstrap --variant=minbase bookworm from $mirror (log: debootstrap.log)"
  rootfs=$WORK/rootfs
  timeout 600 debootstrap --variant=minbase bookworm "$rootfs" "$mirror" > "$WORK/debootstrap.log" 2>&1 \
    || { tail -n 20 "$WORK/debootstrap.log"; die "debootstrap failed"; }
  cp "$WORK/sources.list" "$rootfs/etc/apt/sources.list"
  # As Debian's own slim images: no documentation, no package lists, no downloaded packages.
  cat > "$rootfs/etc/dpkg/dpkg.cfg.d/slim" <<'EOF'
path-exclude /usr/share/doc/*
path-include /usr/share/doc/*/copyright
path-exclude /usr/share/man/*
path-exclude /usr/share/info/*
path-exclude /usr/share/locale/*
path-include /usr/share/locale/locale.alias
EOF
  printf 'APT::Keep-Downloaded-Packages "false";\nAcquire::Languages "none";\n' > "$rootfs/etc/apt/apt.conf.d/slim"
  rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/var/cache/apt/*.bin "$rootfs"/var/cache/apt/archives/*.deb \
    "$rootfs"/usr/share/doc/*/[!c]* "$rootfs"/usr/share/man/* "$rootfs"/usr/share/info/* "$rootfs"/var/log/*.log
  rm -f "$CACHE"/base/debian-bookworm-minbase-*.tar
  tar -C "$rootfs" --numeric-owner -cf "$base_tar.tmp" . && mv "$base_tar.tmp" "$base_tar"
  rm -rf "$rootfs"
  log "base image: $(du -h "$base_tar" | cut -f1) tarball in $(( $(date +%s) - t0 ))s"
fi
base_id=$key-$(stat -c %Y "$base_tar")
have=$(pm image inspect --format '{{index .Labels "org.clshade.base"}}' localhost/debian:bookworm-slim 2>/dev/null || true)
if [ "$have" != "$base_id" ]; then
  pm import --change 'CMD ["/bin/bash"]' --change "LABEL org.clshade.base=$base_id" "$base_tar" \
    localhost/debian:bookworm-slim > /dev/null
  log "base image: imported as localhost/debian:bookworm-slim"
fi

# ---- image builds. The context holds only what the target needs (never build folders).
build_image() {  # build_image TARGET TAG CONTEXT
  local t0 rc=0
  t0=$(date +%s)
  log "podman build --target $1 -t $2 (log: build-$1.log)"
  local limit=480  # the prebuilt target: apt and a kernel warm-up; the full one compiles the project
  [ "$1" = runtime ] && limit=2400
  timeout "${CLSHADE_DEPLOY_BUILD_TIMEOUT:-$limit}" "${PM[@]}" build --pull=never --network host --format docker --build-arg "JOBS=$(nproc)" \
    -f "$3/docker/Dockerfile" --target "$1" -t "$2" "$3" > "$WORK/build-$1.log" 2>&1 || rc=$?
  grep -E '^\[[0-9]+/[0-9]+\] STEP|^--> Using cache' "$WORK/build-$1.log" | sed 's/^/  /' | cut -c1-150
  if [ "$rc" != 0 ]; then
    tail -n 40 "$WORK/build-$1.log"
    die "podman build --target $1 failed (rc $rc)"
  fi
  grep -E 'tests passed|tests failed' "$WORK/build-$1.log" | sed 's/^/  ctest in the build stage: /' || true
  BUILD_SECONDS=$(( $(date +%s) - t0 ))
  log "built $2 in ${BUILD_SECONDS}s ($(pm image inspect --format '{{.Size}}' "$2" | awk '{printf "%.0f MB", $1/1e6}'))"
}

ctx=$WORK/context-prebuilt
mkdir -p "$ctx/prebuilt"
cp -r "$ROOT/docker" "$ctx/docker"
cp "$BUILD/server/clshade-server" "$BUILD/client/clshade" "$ctx/prebuilt/"
strip --strip-debug "$ctx/prebuilt/clshade-server" "$ctx/prebuilt/clshade" 2>/dev/null || true
build_image runtime-prebuilt localhost/clshade:ci-prebuilt "$ctx"
IMAGE=localhost/clshade:ci-prebuilt
if [ "${CLSHADE_DEPLOY_FULL:-0}" = 1 ]; then
  ctx=$WORK/context-full
  mkdir -p "$ctx"
  if git -C "$ROOT" rev-parse --is-inside-work-tree >/dev/null 2>&1; then
    (cd "$ROOT" && git ls-files -z --cached --others --exclude-standard | xargs -0 -r cp --parents -t "$ctx" 2>/dev/null || true)
  else
    tar -C "$ROOT" --exclude='./build*' --exclude=./out --exclude=./.git -cf - . | tar -C "$ctx" -xf -
  fi
  build_image runtime localhost/clshade:ci "$ctx"
  log "full multi-stage build (deps, Release build, ctest -L unit, runtime): ${BUILD_SECONDS}s"
  IMAGE=localhost/clshade:ci
fi

# ---- the image's contract.
user=$(pm image inspect --format '{{.User}}' "$IMAGE")
stopsig=$(pm image inspect --format '{{.Config.StopSignal}}' "$IMAGE")
health=$(pm image inspect --format '{{json .HealthCheck}}' "$IMAGE")
entry=$(pm image inspect --format '{{json .Config.Entrypoint}}' "$IMAGE")
[ "$user" = clshade ] || die "image user is '$user', want the non-root clshade"
[ "$stopsig" = SIGTERM ] || die "image STOPSIGNAL is '$stopsig'"
[[ "$health" == *"/healthz"* ]] || die "image has no HEALTHCHECK on /healthz: $health"
[ "$entry" = '["/usr/local/bin/clshade-entrypoint"]' ] || die "entrypoint is not exec form: $entry"
log "image: user $user, STOPSIGNAL $stopsig, HEALTHCHECK on /healthz, entrypoint $entry"

# ---- run it: 1 CPU and 1.5 GiB for the container (the host has $(nproc) CPUs), read-only root file
# system with in-memory /tmp and kernel cache, as docker/compose.yaml and docker/k8s run it.
# Secure by default: the image listens on 0.0.0.0, so without a key file it must refuse to start.
log "podman run $IMAGE without CLSHADE_API_KEYS: must refuse to start"
if refusal=$(timeout 120 "${PM[@]}" run --rm --network none "$IMAGE" 2>&1); then
  die "the image started without API keys on 0.0.0.0"
fi
[[ "$refusal" == *"not a loopback address"*"--api-keys"* ]] || die "no clear refusal without keys: $refusal"
# The run below publishes the port on 127.0.0.1 only and says so: CLSHADE_ALLOW_ANONYMOUS=1 (access
# control itself is tested in tests/server/http_test.cpp, HttpAccess.*).
port=$(free_port)
log "podman run -p 127.0.0.1:$port:8080 --cpus 1 --memory 1536m --read-only -e CLSHADE_ALLOW_ANONYMOUS=1 $IMAGE"
pm run -d --name "$CTR" --network slirp4netns:port_handler=slirp4netns -p "127.0.0.1:$port:8080" \
  -e CLSHADE_ALLOW_ANONYMOUS=1 --cpus 1 --memory 1536m --read-only --tmpfs /tmp:rw,mode=1777 \
  --tmpfs /var/cache/clshade:rw,exec,mode=1777,size=512m \
  --health-interval disable "$IMAGE" > /dev/null 2> "$WORK/run.err" \
  || { cat "$WORK/run.err"; die "podman run failed"; }
# (podman complains on stderr that it cannot reach systemd to schedule health checks: there is no
# systemd here, and the check is run by hand below.)
URL=http://127.0.0.1:$port
t0=$(date +%s)
wait_http "$URL/readyz" 180 || die "the container did not become ready"
log "ready after $(( $(date +%s) - t0 ))s"
sizing=$(pm logs "$CTR" 2>&1 | grep -m1 '^clshade-entrypoint:' || true)
echo "  $sizing"
[[ "$sizing" == *"limit 1000 millicores"* && "$sizing" == *"CLSHADE_WORKERS=1 "* ]] \
  || die "entrypoint did not size from the container's cgroup (want 1 CPU, 1 worker): '$sizing'"
[[ "$sizing" == *"memory 1536 MiB"* ]] || die "entrypoint did not read the memory limit: '$sizing'"
timeout 30 "${PM[@]}" healthcheck run "$CTR" > /dev/null || die "the image's HEALTHCHECK fails on a ready server"

log "CLI: clshade --server $URL render scenes/sample.json"
mkdir -p "$WORK/meshes"
CLI=$BUILD/client/clshade
"$CLI" gen torus -o "$WORK/meshes/torus.ply" >/dev/null
"$CLI" gen sphere --radius 0.6 -o "$WORK/meshes/sphere.ply" >/dev/null
"$CLI" gen plane --size 12 -o "$WORK/meshes/ground.ply" >/dev/null
t0=$(date +%s%N)
timeout 180 "$CLI" --server "$URL" render "$ROOT/scenes/sample.json" -o "$WORK/sample.exr" \
  --mesh torus="$WORK/meshes/torus.ply" --mesh sphere="$WORK/meshes/sphere.ply" \
  --mesh ground="$WORK/meshes/ground.ply" || die "remote render against the container failed"
check_exr "$WORK/sample.exr" 640 480
log "sample.exr (640x480) rendered in the container in $(( ($(date +%s%N) - t0) / 1000000 )) ms"

# What one replica costs per frame: the container's cgroup CPU time and peak memory around 3 renders.
cg_read() {
  timeout 30 "${PM[@]}" exec "$CTR" sh -c '
    if [ -f /sys/fs/cgroup/cgroup.controllers ]; then
      cpu=$(awk "/^usage_usec/ { print \$2 * 1000 }" /sys/fs/cgroup/cpu.stat)
      mem=$(cat /sys/fs/cgroup/memory.peak 2>/dev/null || cat /sys/fs/cgroup/memory.current)
    else
      cpu=$(cat /sys/fs/cgroup/cpuacct/cpuacct.usage 2>/dev/null || cat /sys/fs/cgroup/cpu,cpuacct/cpuacct.usage)
      mem=$(cat /sys/fs/cgroup/memory/memory.max_usage_in_bytes)
    fi
    echo "$cpu $mem"'
}
read -r cpu0 _ < <(cg_read)
t0=$(date +%s%N)
for i in 1 2 3; do
  timeout 180 "$CLI" --server "$URL" render "$ROOT/scenes/sample.json" -o "$WORK/cost.exr" \
    --mesh torus="$WORK/meshes/torus.ply" --mesh sphere="$WORK/meshes/sphere.ply" \
    --mesh ground="$WORK/meshes/ground.ply" > "$WORK/cost.log" 2>&1 \
    || { cat "$WORK/cost.log"; die "render $i against the container failed"; }
done
wall_ms=$(( ($(date +%s%N) - t0) / 3000000 ))
read -r cpu1 mem_peak < <(cg_read)
COST_LINE="sample scene 640x480 on 1 CPU: $(( (cpu1 - cpu0) / 3000000 )) CPU-ms and ${wall_ms} ms wall per frame (CLI round trip incl. upload), container peak memory $(( mem_peak / 1048576 )) MiB"
log "cost: $COST_LINE"

backend=$(curl -s --max-time 5 "$URL/v1/info" | /usr/bin/python3 -c 'import json,sys
try: print(json.load(sys.stdin).get("backend", "?"))
except Exception: print("?")')
# PoCL's cache holds one folder per built program (kcache/XX/HASH): after start-up and a render the
# running cache has no program the image's seed cache lacks, so nothing was compiled at run time.
list_kcache() { timeout 30 "${PM[@]}" exec "$CTR" sh -c "cd '$1' 2>/dev/null && find . -mindepth 3 -maxdepth 3 -type d | sort"; }
seed=$(list_kcache /opt/clshade/pocl-cache)
live=$(list_kcache /var/cache/clshade/pocl)
[ -n "$seed" ] || die "the image's PoCL cache (/opt/clshade/pocl-cache) is empty: kernels not warmed at build"
new=$(comm -13 <(echo "$seed") <(echo "$live"))
if [ "$backend" = opencl ]; then
  [ -z "$new" ] || die "kernels compiled at run time despite the baked cache: $(echo "$new" | tr '\n' ' ')"
  log "backend opencl: $(echo "$seed" | wc -l) cached programs baked into the image, none compiled at run time"
  # clshade's program-binary cache (on by default in the image): a file written at run time is a
  # program that was built from source because its seeded binary did not match.
  list_bins() { timeout 30 "${PM[@]}" exec "$CTR" sh -c "ls '$1' 2>/dev/null | sort"; }
  seed_bins=$(list_bins /opt/clshade/cl-binaries)
  [ -n "$seed_bins" ] || die "the image's program-binary cache (/opt/clshade/cl-binaries) is empty"
  new_bins=$(comm -13 <(echo "$seed_bins") <(echo "$(list_bins /var/cache/clshade/cl-binaries)"))
  [ -z "$new_bins" ] || die "programs built from source despite the baked binary cache: $(echo "$new_bins" | tr '\n' ' ')"
  log "backend opencl: $(echo "$seed_bins" | wc -l) program binaries baked into the image, none rebuilt at run time"
else
  log "note: backend '$backend' (not opencl): kernel-cache check skipped"
fi

log "SIGTERM with a render in flight: podman stop (grace 30 s)"
# The sample scene at 2560x1920 (16 times the pixels): several seconds of work in flight.
/usr/bin/python3 - "$ROOT/scenes/sample.json" "$WORK/meshes" "$URL" > "$WORK/inflight.json" <<'EOF'
import json, sys, urllib.request
scene, meshes, url = json.load(open(sys.argv[1])), sys.argv[2], sys.argv[3]
scene["width"], scene["height"] = 2560, 1920
for o in scene["objects"]:
    name = o["mesh"].split(":", 1)[1]
    req = urllib.request.Request(url + "/v1/meshes?format=ply", data=open(f"{meshes}/{name}.ply", "rb").read(),
                                 headers={"Content-Type": "application/octet-stream"}, method="POST")
    o["mesh"] = json.load(urllib.request.urlopen(req, timeout=30))["id"]
print(json.dumps(scene))
EOF
curl -s -o "$WORK/inflight.exr" -w '%{http_code}' --max-time 60 -X POST -H 'Content-Type: application/json' \
  --data-binary "@$WORK/inflight.json" "$URL/v1/render" > "$WORK/inflight.code" &
inflight=$!
sleep 0.5  # the request is in: sending it takes milliseconds, rendering it seconds
kill -0 "$inflight" 2>/dev/null || die "the large render finished before SIGTERM: nothing was in flight"
t0=$(date +%s%N)
pm stop -t 40 "$CTR" > /dev/null 2> "$WORK/stop.err" || { cat "$WORK/stop.err"; die "podman stop failed"; }
stop_ms=$(( ($(date +%s%N) - t0) / 1000000 ))
wait "$inflight" || true
exit_code=$(pm inspect --format '{{.State.ExitCode}}' "$CTR")
[ "$exit_code" = 0 ] || die "server exited with $exit_code after SIGTERM (137: killed after the stop timeout)"
[ "$stop_ms" -lt 30000 ] || die "stop took ${stop_ms} ms, beyond the 30 s grace period"
inflight_code=$(cat "$WORK/inflight.code")
[ "$inflight_code" = 200 ] || die "the render in flight at SIGTERM got HTTP $inflight_code, want 200"
check_exr "$WORK/inflight.exr" 2560 1920
pm logs "$CTR" 2>&1 | tail -n 3 | sed 's/^/  /' | cut -c1-200
log "SIGTERM: exit code 0 after ${stop_ms} ms; the render in flight completed (200)"
ok=1
log "container checks passed"
