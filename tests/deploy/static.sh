#!/usr/bin/env bash
# Static deployment checks (no containers, no servers): the k8s manifests, compose.yaml and
# nginx.conf (tests/deploy/check_manifests.py, with its self-test), compose's own schema check where
# docker-compose is installed, nginx -t on the loopback rendering of docker/nginx.conf, and the
# entrypoint's sizing from fake cgroup v1 / v2 trees.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
source "$HERE/lib.sh"
WORK=$(mktemp -d /tmp/clshade-deploy-static.XXXXXX)
trap 'rm -rf "$WORK"' EXIT

log "manifests: docker/k8s/*.yaml, docker/compose.yaml, docker/nginx.conf"
/usr/bin/python3 "$HERE/check_manifests.py" "$ROOT/docker" --self-test

if command -v docker-compose >/dev/null; then
  log "docker-compose config (the compose file schema)"
  docker-compose -f "$ROOT/docker/compose.yaml" config -q || die "docker/compose.yaml fails docker-compose config"
else
  log "docker-compose not installed: compose schema check skipped (scripts/install-deps.sh installs it)"
fi

log "nginx -t on docker/nginx.conf rendered for loopback (with a throwaway certificate)"
mkdir -p "$WORK/nginx"
make_tls "$WORK/tls"
/usr/bin/python3 "$HERE/nginx_conf.py" "$ROOT/docker/nginx.conf" --listen 127.0.0.1:1 --listen-tls 127.0.0.1:4 \
  --tls-cert "$WORK/tls/tls.crt" --tls-key "$WORK/tls/tls.key" --upstream 127.0.0.1:2 --upstream 127.0.0.1:3 --prefix "$WORK/nginx" -o "$WORK/nginx/nginx.conf"
nginx -t -q -p "$WORK/nginx" -c "$WORK/nginx/nginx.conf" -e "$WORK/nginx/error.log" \
  || { cat "$WORK/nginx/error.log" >&2; die "nginx rejects the rendered docker/nginx.conf"; }

log "entrypoint sizing from cgroup limits (fake v1 and v2 trees)"
# expect NAME ROOT-SETUP... EXPECTED-LINES: runs the entrypoint in print mode on a fake tree.
cg=$WORK/cgroup
entry() { CLSHADE_CGROUP_ROOT=$1 CLSHADE_ENTRYPOINT_PRINT=1 sh "$ROOT/docker/entrypoint.sh" | tr '\n' ' '; }
expect() {
  local name=$1 got=$2 want=$3
  [[ "$got" == *"$want"* ]] || die "entrypoint, $name: expected '$want', got '$got'"
  echo "  $name: $got"
}
cpus_online=$(nproc)
mkdir -p "$cg/v2a" "$cg/v2b" "$cg/v1/cpu,cpuacct" "$cg/v1/memory" "$cg/none"
touch "$cg/v2a/cgroup.controllers" "$cg/v2b/cgroup.controllers"
echo "100000 100000" > "$cg/v2a/cpu.max"; echo $(( 1024 * 1048576 )) > "$cg/v2a/memory.max"
echo "max 100000" > "$cg/v2b/cpu.max"; echo max > "$cg/v2b/memory.max"
echo 50000 > "$cg/v1/cpu,cpuacct/cpu.cfs_quota_us"; echo 100000 > "$cg/v1/cpu,cpuacct/cpu.cfs_period_us"
echo $(( 600 * 1048576 )) > "$cg/v1/memory/memory.limit_in_bytes"
expect "v2, 1 CPU, 1 GiB" "$(entry "$cg/v2a")" "cpus=1 mem_mib=1024 CLSHADE_WORKERS=1 POCL_MAX_PTHREAD_COUNT=1 POCL_MEMORY_LIMIT=1"
expect "v2, no limits" "$(entry "$cg/v2b")" "cpus=$cpus_online "
expect "v1, 0.5 CPU, 600 MiB" "$(entry "$cg/v1")" "cpus=1 mem_mib=600 CLSHADE_WORKERS=1 POCL_MAX_PTHREAD_COUNT=1"
expect "no cgroup files" "$(entry "$cg/none")" "cpus=$cpus_online "
got=$(CLSHADE_WORKERS=3 POCL_MEMORY_LIMIT=2 entry "$cg/v2a")
expect "v2, variables set by the user win" "$got" "CLSHADE_WORKERS=3 POCL_MAX_PTHREAD_COUNT=1 POCL_MEMORY_LIMIT=2"
if [ "$cpus_online" -ge 2 ]; then
  echo "200000 100000" > "$cg/v2a/cpu.max"; echo $(( 4096 * 1048576 )) > "$cg/v2a/memory.max"
  expect "v2, 2 CPUs, 4 GiB" "$(entry "$cg/v2a")" "cpus=2 mem_mib=4096 CLSHADE_WORKERS=2 POCL_MAX_PTHREAD_COUNT=1 POCL_MEMORY_LIMIT=1"
  echo $(( 768 * 1048576 )) > "$cg/v2a/memory.max"
  expect "v2, 2 CPUs, 768 MiB: memory caps workers" "$(entry "$cg/v2a")" "CLSHADE_WORKERS=1 POCL_MAX_PTHREAD_COUNT=2"
fi
log "static checks passed"
