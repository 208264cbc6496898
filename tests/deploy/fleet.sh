#!/usr/bin/env bash
# The shipped fleet, run for real: docker/compose.yaml through Debian's podman-compose (3 server
# replicas, Redis, nginx with TLS) and docker/k8s through `podman kube play` (the Deployment's 3
# replicas as Pods, the Redis StatefulSet as a Pod with its claim, the store claim), each rendering a
# small job across its replicas (tests/deploy/fleet_job.py). Runs after the container stage and
# reuses its image (localhost/clshade:ci-prebuilt) and podman storage; redis and nginx images come
# from docker/services.Dockerfile (Debian packages; there is no registry). What the files need and one
# host without a bridge network cannot give is rewritten by podman_play.py, which prints each change;
# what podman does not emulate is listed in docs/deploy.md ("Compose and kube play in CI").
# Usage: tests/deploy/fleet.sh BUILD_DIR   (root)   CLSHADE_FLEET_PARTS="compose kube" (default)
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
source "$HERE/lib.sh"
[ "$(id -u)" = 0 ] || die "fleet.sh runs as root (rootful podman, as the container stage)"
for tool in podman podman-compose catatonit runc curl openssl flock; do
  command -v $tool >/dev/null || die "$tool missing (scripts/install-deps.sh installs it)"
done
PARTS=${CLSHADE_FLEET_PARTS:-"compose kube"}
WORK=$(mktemp -d /tmp/clshade-deploy-fleet.XXXXXX)
podman_setup "$WORK"
ok=0
PROJECT=clshadeci$$
on_exit() {
  local rc=$? c
  if [ "$ok" != 1 ]; then
    for c in $(pm ps -a --format '{{.Names}}' 2>/dev/null); do
      echo "---- $c: $(pm inspect --format '{{.State.Status}} exit {{.State.ExitCode}}' "$c" 2>/dev/null) (log tail)"
      pm logs "$c" 2>&1 | tail -n 12 | cut -c1-300 || true
    done
    [ -f "$WORK/compose-up.log" ] && { echo "---- podman-compose up (tail)"; tail -n 15 "$WORK/compose-up.log"; }
  fi
  podman_cleanup
  rm -rf "$WORK"
  return $rc
}
trap on_exit EXIT
trap 'exit 1' INT TERM
podman_check

IMAGE=localhost/clshade:ci-prebuilt
pm image exists "$IMAGE" || die "$IMAGE missing: the container stage builds it (CLSHADE_DEPLOY_STAGES=\"container fleet\")"
pm image exists localhost/debian:bookworm-slim || die "no base image: the container stage imports it"
# The image must hold this build's server (the container stage copies it stripped of debug info).
BUILD=$(cd "${1:?usage: fleet.sh BUILD_DIR}" && pwd)
cp "$BUILD/server/clshade-server" "$WORK/server.bin"
strip --strip-debug "$WORK/server.bin" 2>/dev/null || true
want=$(sha256sum "$WORK/server.bin" | cut -d' ' -f1)
have=$(pm run --rm --network none --entrypoint sha256sum "$IMAGE" /usr/local/bin/clshade-server 2>/dev/null | cut -d' ' -f1)
[ "$have" = "$want" ] || die "$IMAGE holds another build's clshade-server: run the container stage first"
# The two images compose.yaml and redis.yaml take from a registry, built from Debian packages (their
# layers are cached in the same storage, so a second run takes a second or two).
for target in redis lb; do
  t0=$(date +%s)
  tag=localhost/clshade-ci/$target:bookworm
  timeout 300 "${PM[@]}" build --pull=never --network host --format docker -f "$ROOT/docker/services.Dockerfile" \
    --target "$target" -t "$tag" "$ROOT/docker" > "$WORK/build-$target.log" 2>&1 \
    || { tail -n 30 "$WORK/build-$target.log"; die "podman build --target $target (docker/services.Dockerfile) failed"; }
  log "image $tag (docker/services.Dockerfile) in $(( $(date +%s) - t0 ))s"
done

# One admin key (its hash in api-keys.json, as docker/compose.yaml's header makes it) and a throwaway CA.
KEY=$(openssl rand -hex 32)
echo "$KEY" > "$WORK/api-key.txt"
mkdir -p "$WORK/keys"
printf '[{"tenant": "ci", "key": "sha256:%s", "role": "admin"}]\n' "$(printf %s "$KEY" | sha256sum | cut -d' ' -f1)" \
  > "$WORK/keys/api-keys.json"
chmod 0644 "$WORK/keys/api-keys.json"
make_tls "$WORK/tls"

# ---- compose: podman-compose up -d, the job through nginx (HTTPS), polled and fetched directly.
run_compose() {
  local dir=$WORK/compose t0 s1 s2 s3 sp rp lbp tlsp c
  mkdir -p "$dir/tls"
  read -r s1 s2 s3 rp lbp tlsp <<< "$(free_ports 6)"
  sp=$s1,$s2,$s3
  /usr/bin/python3 "$HERE/podman_play.py" compose "$ROOT/docker" "$dir" --ports "$sp" --redis-port "$rp" \
    --lb-port "$lbp" --images "$IMAGE,localhost/clshade-ci/redis:bookworm,localhost/clshade-ci/lb:bookworm"
  local up=()
  for p in ${sp//,/ }; do up+=(--upstream "127.0.0.1:$p"); done
  /usr/bin/python3 "$HERE/nginx_conf.py" "$ROOT/docker/nginx.conf" --listen "127.0.0.1:$lbp" \
    --listen-tls "127.0.0.1:$tlsp" --tls-cert /etc/nginx/tls/tls.crt --tls-key /etc/nginx/tls/tls.key \
    "${up[@]}" --prefix /tmp -o "$dir/nginx.conf"
  cp "$WORK/tls/tls.crt" "$WORK/tls/tls.key" "$dir/tls/"
  cp "$WORK/keys/api-keys.json" "$dir/api-keys.json"
  CLSHADE_PODMAN_GLOBAL=$(printf '%s\n' "${PM[@]:1}")
  export CLSHADE_PODMAN_GLOBAL
  local compose=(podman-compose --podman-path "$HERE/compose_podman.sh" -p "$PROJECT" -f "$dir/compose.yaml")
  t0=$(date +%s%N)
  timeout 180 "${compose[@]}" up -d --no-build > "$WORK/compose-up.log" 2>&1 9>&- \
    || die "podman-compose up failed (rc $?)"
  log "podman-compose up -d: $(pm ps --format '{{.Names}}' | wc -l) containers in $(( ($(date +%s%N) - t0) / 1000000 )) ms"
  local reps=() i=1
  for p in ${sp//,/ }; do reps+=(--replica "server-$i=http://127.0.0.1:$p"); i=$((i + 1)); done
  set -- ${sp//,/ }
  local job=(/usr/bin/python3 "$HERE/fleet_job.py" "${reps[@]}" --key-file "$WORK/api-key.txt" --cacert "$WORK/tls/ca.crt")
  "${job[@]}" --submit "https://127.0.0.1:$tlsp" --poll "http://127.0.0.1:$2" --fetch "http://127.0.0.1:$3" \
    --also-fetch "https://127.0.0.1:$tlsp" --job-file "$WORK/job.id" || die "compose: the job across the replicas failed"
  # Redis restarted: its AOF on the named volume keeps the job; a second job goes through nginx too.
  t0=$(date +%s%N)
  timeout 60 "${PM[@]}" restart -t 10 "${PROJECT}_redis_1" > /dev/null 9>&- || die "compose: podman restart of redis failed"
  "${job[@]}" --recheck "$WORK/job.id" --submit "https://127.0.0.1:$tlsp" --poll "http://127.0.0.1:$3" \
    --fetch "http://127.0.0.1:$1" || die "compose: after a Redis restart"
  log "compose: Redis restarted on its volume: the first job still done on every replica, a second one done ($(( ($(date +%s%N) - t0) / 1000000 )) ms)"
  # The compose file's health checks, run by hand (podman schedules them through systemd, absent here).
  for c in $(pm ps --format '{{.Names}}'); do
    timeout 30 "${PM[@]}" healthcheck run "$c" > "$WORK/health.log" 2>&1 \
      || die "compose: the health check of $c fails: $(pm inspect --format '{{.Config.Healthcheck.Test}}' "$c"): $(cat "$WORK/health.log")"
  done
  log "compose: the health checks of all $(pm ps --format '{{.Names}}' | wc -l) containers pass"
  t0=$(date +%s%N)
  timeout 120 "${compose[@]}" down -v > "$WORK/compose-down.log" 2>&1 || { tail "$WORK/compose-down.log"; die "podman-compose down failed"; }
  [ -z "$(pm ps -a --format '{{.Names}}')" ] || die "podman-compose down left containers: $(pm ps -a --format '{{.Names}}')"
  log "podman-compose down -v in $(( ($(date +%s%N) - t0) / 1000000 )) ms"
}

# The Redis StatefulSet's pod restarted, as Kubernetes replaces a deleted pod on the same claim.
# Pods of `podman kube play` have the exit policy "stop" (podman 4.2+): when the pod's last container
# exits, the cleanup podman runs for it stops the infra container as well. Restarting the Redis
# container alone races that cleanup (CI: Redis back, then stopped again 0.1 s later with its infra;
# a `podman pod restart` left the infra "exited" beside a Redis listed as "stopping"). So the whole
# pod is stopped, podman's cleanup is let finish, the pod is started, and both containers must then
# stay running for 2 s; a pod the late cleanup stopped again is started again (at most 3 times).
restart_redis_pod() {
  local pod=$1 ctr=$2 try state infra i
  timeout 60 "${PM[@]}" pod stop -t 10 "$pod" > /dev/null 9>&- || die "kube: podman pod stop $pod failed"
  for try in 1 2 3; do
    sleep 1
    timeout 60 "${PM[@]}" pod start "$pod" > /dev/null 9>&- || die "kube: podman pod start $pod failed"
    for i in 1 2 3 4 5 6 7 8; do
      sleep 0.25
      state=$(pm inspect --format '{{.State.Status}}' "$ctr" 2>/dev/null || echo missing)
      infra=$(pm pod inspect --format '{{.State}}' "$pod" 2>/dev/null || echo missing)
      [ "$state" = running ] && [ "$infra" = Running ] || break
    done
    if [ "$state" = running ] && [ "$infra" = Running ]; then
      log "kube: pod $pod restarted (start $try: $ctr running for 2 s, exit policy $(pm pod inspect --format '{{.ExitPolicy}}' "$pod" 2>/dev/null))"
      return 0
    fi
    log "kube: after start $try of $pod: $ctr $state, pod $infra; starting it again"
  done
  die "kube: $pod would not stay running after 3 starts ($ctr $state, pod $infra)"
}

# ---- kube: podman kube play, the job submitted to one pod, polled and fetched through the others.
run_kube() {
  local file=$WORK/kube.yaml t0 s1 s2 s3 sp rp c n=0
  read -r s1 s2 s3 rp <<< "$(free_ports 4)"
  sp=$s1,$s2,$s3
  /usr/bin/python3 "$HERE/podman_play.py" kube "$ROOT/docker" "$file" --ports "$sp" --redis-port "$rp" \
    --images "$IMAGE,localhost/clshade-ci/redis:bookworm" --keys-dir "$WORK/keys"
  t0=$(date +%s%N)
  # podman logs an error for each liveness probe it cannot schedule (no systemd); they are run below.
  timeout 180 "${PM[@]}" kube play "$file" > "$WORK/kube-play.log" 2>&1 9>&- \
    || { grep -v '^\s' "$WORK/kube-play.log" | tail -n 20; die "podman kube play failed"; }
  log "podman kube play: $(pm pod ps --format '{{.Name}}' | wc -l) pods in $(( ($(date +%s%N) - t0) / 1000000 )) ms"
  local reps=() i=0
  for p in ${sp//,/ }; do reps+=(--replica "clshade-server-$i=http://127.0.0.1:$p"); i=$((i + 1)); done
  set -- ${sp//,/ }
  local job=(/usr/bin/python3 "$HERE/fleet_job.py" "${reps[@]}" --key-file "$WORK/api-key.txt")
  "${job[@]}" --submit "http://127.0.0.1:$1" --poll "http://127.0.0.1:$2" --fetch "http://127.0.0.1:$3" \
    --job-file "$WORK/job.id" || die "kube: the job across the pods failed"
  # Liveness probes become podman health checks; run each once by hand, before the Redis restart:
  # what they check is the probes themselves; the recheck job below proves Redis is back after it.
  for c in $(pm ps --format '{{.Names}}' --filter label=app.kubernetes.io/name=clshade); do
    if [ "$(pm inspect --format '{{if .Config.Healthcheck}}yes{{end}}' "$c")" = yes ]; then
      timeout 30 "${PM[@]}" healthcheck run "$c" > "$WORK/health.log" 2>&1 \
        || die "kube: the liveness probe of $c fails: $(pm inspect --format '{{.Config.Healthcheck.Test}}' "$c"): $(cat "$WORK/health.log")"
      n=$((n + 1))
    fi
  done
  [ "$n" = 4 ] || die "kube: $n containers with a liveness probe, want 4 (3 servers, redis)"
  log "kube: the liveness probes of $n containers pass"
  # The StatefulSet's point: Redis restarted keeps every job (AOF on its claim; the root file system
  # is read-only, so nothing else can keep it). The replicas reconnect; a second job runs as well.
  t0=$(date +%s%N)
  restart_redis_pod clshade-redis-0 clshade-redis-0-redis
  "${job[@]}" --recheck "$WORK/job.id" --submit "http://127.0.0.1:$2" --poll "http://127.0.0.1:$3" \
    --fetch "http://127.0.0.1:$1" || die "kube: after a Redis restart"
  log "kube: Redis restarted on its claim: the first job still done on every pod, a second one done ($(( ($(date +%s%N) - t0) / 1000000 )) ms)"
  t0=$(date +%s%N)
  timeout 120 "${PM[@]}" kube down "$file" > "$WORK/kube-down.log" 2>&1 || { tail "$WORK/kube-down.log"; die "podman kube down failed"; }
  log "podman kube down in $(( ($(date +%s%N) - t0) / 1000000 )) ms"
}

for part in $PARTS; do
  case $part in
    compose) run_compose ;;
    kube) run_kube ;;
    *) die "unknown part '$part' (compose, kube)" ;;
  esac
done
ok=1
log "fleet checks passed ($PARTS)"
