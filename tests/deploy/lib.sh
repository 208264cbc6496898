# Helpers shared by tests/deploy/*.sh (sourced): logging, timed waits, free ports, process cleanup.
# Every wait has a deadline; every process started through start_bg is killed by cleanup_bg.

DEPLOY_T0=${DEPLOY_T0:-$(date +%s)}
log() { echo "[deploy +$(( $(date +%s) - DEPLOY_T0 ))s] $*"; }
die() { echo "[deploy] FAIL: $*" >&2; exit 1; }

# A TCP port free on 127.0.0.1 now (the kernel picks it; taken by the caller right after).
free_port() {
  /usr/bin/python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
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
