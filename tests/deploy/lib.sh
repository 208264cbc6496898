# Helpers shared by tests/deploy/*.sh (sourced): logging, timed waits, free ports, process cleanup.
# Every wait has a deadline; every process started through start_bg is killed by cleanup_bg.

DEPLOY_T0=${DEPLOY_T0:-$(date +%s)}
log() { echo "[deploy +$(( $(date +%s) - DEPLOY_T0 ))s] $*"; }
die() { echo "[deploy] FAIL: $*" >&2; exit 1; }

# A TCP port free on 127.0.0.1 now (the kernel picks it; taken by the caller right after).
free_port() {
  /usr/bin/python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

# free_ports N: N distinct TCP ports free on 127.0.0.1 now, space-separated (all held while picked).
free_ports() {
  /usr/bin/python3 -c 'import socket, sys
socks = [socket.socket() for _ in range(int(sys.argv[1]))]
for s in socks: s.bind(("127.0.0.1", 0))
print(" ".join(str(s.getsockname()[1]) for s in socks))' "$1"
}

# wait_http URL SECONDS [STATUS]: polls until URL answers STATUS (default 200) or the time is up.
# An https:// URL is verified against $CACERT when that is set.
wait_http() {
  local url=$1 secs=$2 want=${3:-200} end code
  end=$(( $(date +%s) + secs ))
  while [ "$(date +%s)" -lt "$end" ]; do
    code=$(curl -s -o /dev/null -w '%{http_code}' --max-time 2 ${CACERT:+--cacert "$CACERT"} "$url" || true)
    [ "$code" = "$want" ] && return 0
    sleep 0.3
  done
  echo "[deploy] $url did not answer $want within ${secs}s (last: ${code:-none})" >&2
  return 1
}

# wait_file PATH SECONDS: until PATH exists and is not empty.
wait_file() {
  local end=$(( $(date +%s) + $2 ))
  while [ "$(date +%s)" -lt "$end" ]; do
    [ -s "$1" ] && return 0
    sleep 0.2
  done
  return 1
}

# start_bg LOG CMD...: runs CMD in its own session (so its children can be killed with it) with
# output to LOG; sets BG_PID. The pid doubles as the process-group id.
BG_PIDS=()
start_bg() {
  local logfile=$1; shift
  setsid "$@" >"$logfile" 2>&1 < /dev/null &
  BG_PID=$!
  BG_PIDS+=("$BG_PID")
}

# Kills every process group started by start_bg: TERM, a moment, then KILL.
cleanup_bg() {
  local pid
  for pid in "${BG_PIDS[@]}"; do kill -TERM -- "-$pid" 2>/dev/null || true; done
  for _ in 1 2 3 4 5 6 7 8 9 10; do
    local alive=0
    for pid in "${BG_PIDS[@]}"; do kill -0 -- "-$pid" 2>/dev/null && alive=1; done
    [ "$alive" = 0 ] && break
    sleep 0.3
  done
  for pid in "${BG_PIDS[@]}"; do kill -KILL -- "-$pid" 2>/dev/null || true; done
  BG_PIDS=()
}

# check_exr FILE WIDTH HEIGHT: exrheader reads it and its data window is WIDTH x HEIGHT.
check_exr() {
  local f=$1 w=$2 h=$3 hdr
  hdr=$(exrheader "$f" 2>&1) || { echo "$hdr" | tail -n 5 >&2; die "$f: exrheader cannot read it"; }
  echo "$hdr" | grep -q "dataWindow.*(0 0) - ($(( w - 1 )) $(( h - 1 )))" \
    || die "$f: data window is not ${w}x${h}: $(echo "$hdr" | grep dataWindow)"
  echo "$hdr" | grep -q '^channels' || die "$f: no channels attribute"
}

# wait_exit PID SECONDS: waits for a child of this shell to exit; returns its exit status, or 124
# (leaving it running) when it is still alive after SECONDS.
wait_exit() {
  local pid=$1 end=$(( $(date +%s) + $2 )) state
  while :; do
    state=$(sed 's/.*) //' "/proc/$pid/stat" 2>/dev/null | cut -d' ' -f1)
    [ -z "$state" ] || [ "$state" = Z ] && break
    [ "$(date +%s)" -ge "$end" ] && return 124
    sleep 0.1
  done
  local rc=0
  wait "$pid" || rc=$?
  return $rc
}

# make_tls DIR: a throwaway CA (DIR/ca.crt) and a certificate it signed for localhost and 127.0.0.1
# (DIR/tls.crt, DIR/tls.key), made with the openssl CLI; P-256 keys, valid for two days.
make_tls() {
  local d=$1
  mkdir -p "$d"
  openssl req -x509 -new -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 2 \
    -keyout "$d/ca.key" -out "$d/ca.crt" -subj "/CN=clshade throwaway test CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>"$d/openssl.log" \
    || { cat "$d/openssl.log" >&2; die "openssl could not make the test CA"; }
  openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -keyout "$d/tls.key" \
    -out "$d/tls.csr" -subj "/CN=localhost" 2>>"$d/openssl.log" || die "openssl could not make the CSR"
  printf '%s\n' "subjectAltName=DNS:localhost,IP:127.0.0.1" "basicConstraints=critical,CA:FALSE" \
    "keyUsage=critical,digitalSignature" "extendedKeyUsage=serverAuth" > "$d/ext.cnf"
  openssl x509 -req -in "$d/tls.csr" -CA "$d/ca.crt" -CAkey "$d/ca.key" -set_serial "0x$(openssl rand -hex 8)" \
    -days 2 -extfile "$d/ext.cnf" -out "$d/tls.crt" 2>>"$d/openssl.log" || die "openssl could not sign the certificate"
}

# ---- rootful podman as the container and fleet stages run it (container.sh, fleet.sh).
DEPLOY_DOCKER_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")/../../docker" && pwd)

# podman_setup WORK [FRESH]: the cache folder CACHE (/var/cache/clshade/deploy, else ~/.cache/...;
# CLSHADE_DEPLOY_CACHE overrides) with its lock held on fd 9 until the script exits (one run at a
# time: the storage is shared by consecutive runs), podman's storage in it (PROOT: images and layer
# cache, kept; PRUN, PTMP: runtime state at stable paths, emptied now and by podman_cleanup, like /run
# after a reboot), docker/containers.conf filled in as WORK/containers.conf. Sets PM for pm.
# FRESH=1 drops the storage and the cached base tarball first.
podman_setup() {
  local work=$1 fresh=${2:-0} nofile nproc_limit pid_max
  CACHE=${CLSHADE_DEPLOY_CACHE:-}
  if [ -z "$CACHE" ]; then
    CACHE=/var/cache/clshade/deploy
    mkdir -p "$CACHE" 2>/dev/null && [ -w "$CACHE" ] || CACHE=${XDG_CACHE_HOME:-$HOME/.cache}/clshade/deploy
  fi
  mkdir -p "$CACHE/base"
  exec 9>"$CACHE/lock"
  flock -w 300 9 || die "another run holds $CACHE/lock"
  # Rootful podman's blob-info cache has a fixed place; podman_cleanup removes it if this run made it.
  [ -e /var/lib/containers ] && made_var_lib_containers=0 || made_var_lib_containers=1
  PROOT=$CACHE/podman/root
  PRUN=$CACHE/podman/run
  PTMP=$CACHE/podman/tmp
  if [ "$fresh" = 1 ]; then rm -rf "$CACHE/podman" "$CACHE/base"; mkdir -p "$CACHE/base"; fi
  rm -rf "$PRUN" "$PTMP"
  mkdir -p "$PROOT" "$PRUN" "$PTMP" "$work/net" "$work/vartmp"
  # Ulimits at the host's hard limits (nproc at most kernel.pid_max).
  nofile=$(ulimit -Hn)
  nproc_limit=$(ulimit -Hu)
  pid_max=$(cat /proc/sys/kernel/pid_max)
  [ "$nofile" = unlimited ] && nofile=1048576
  if [ "$nproc_limit" = unlimited ] || [ "$nproc_limit" -gt "$pid_max" ]; then nproc_limit=$pid_max; fi
  sed -e "s|@NOFILE@|$nofile|g" -e "s|@NPROC@|$nproc_limit|g" -e "s|@NETWORK_DIR@|$work/net|g" \
    "$DEPLOY_DOCKER_DIR/containers.conf" > "$work/containers.conf"
  export CONTAINERS_CONF=$work/containers.conf TMPDIR=$work/vartmp
  PM=(podman --root "$PROOT" --runroot "$PRUN" --tmpdir "$PTMP" --storage-driver overlay)
  PODMAN_ULIMITS="nofile=$nofile nproc=$nproc_limit"
}
# fd 9 (the lock) closed: a container's conmon outlives the command and must not hold the lock.
pm() { "${PM[@]}" "$@" 9>&-; }

# podman_check: left-overs of an interrupted run removed; podman answers and uses runc (a storage
# it cannot open is started afresh once).
podman_check() {
  local info=$TMPDIR/podman-info
  pm pod rm -f -a -t 0 >/dev/null 2>&1 || true
  pm rm -f -a -v -t 0 >/dev/null 2>&1 || true
  if ! pm info --format '{{.Host.OCIRuntime.Name}}' > "$info" 2>&1; then
    cat "$info" >&2
    log "podman storage unusable; starting it afresh"
    rm -rf "$CACHE/podman"; mkdir -p "$PROOT" "$PRUN" "$PTMP"
    pm info --format '{{.Host.OCIRuntime.Name}}' > "$info" || die "podman info fails"
  fi
  [ "$(cat "$info")" = runc ] || die "podman does not use runc (containers.conf not read?)"
}

# podman_cleanup: every pod, container, volume and secret of this storage removed (images kept,
# dangling ones pruned), runtime state emptied, the cgroups podman made removed.
podman_cleanup() {
  pm pod rm -f -a -t 0 >/dev/null 2>&1 || true
  pm rm -f -a -v -t 0 >/dev/null 2>&1 || true
  pm volume rm -f -a >/dev/null 2>&1 || true
  pm secret rm --all >/dev/null 2>&1 || true
  pm image prune -f >/dev/null 2>&1 || true
  rm -rf "$PRUN" "$PTMP"
  [ "${made_var_lib_containers:-0}" = 1 ] && rm -rf /var/lib/containers
  # Empty cgroups podman made for its containers (cgroupfs manager); rmdir leaves busy ones alone.
  local d
  for d in /sys/fs/cgroup/*/libpod_parent /sys/fs/cgroup/libpod_parent; do
    [ -d "$d" ] && find "$d" -depth -type d -exec rmdir {} \; 2>/dev/null || true
  done
  return 0
}
