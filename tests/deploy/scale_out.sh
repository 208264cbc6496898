#!/usr/bin/env bash
# Scale-out on loopback, without containers: two clshade-server processes sharing one --store behind
# nginx (Debian's, configured from docker/nginx.conf, TLS with a throwaway CA made here). Checks: the CLI
# renders the sample scene through nginx over HTTPS; a job submitted to one replica is read and fetched through the other; a batch of renders
# through nginx all succeed although one replica is killed (-9) in the middle of it.
# Usage: tests/deploy/scale_out.sh BUILD_DIR   (BUILD_DIR holds server/clshade-server, client/clshade)
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
source "$HERE/lib.sh"
BUILD=$(cd "${1:?usage: scale_out.sh BUILD_DIR}" && pwd)
SERVER=$BUILD/server/clshade-server
CLI=$BUILD/client/clshade
BACKEND=${CLSHADE_DEPLOY_BACKEND:-auto}
BATCH=${CLSHADE_DEPLOY_BATCH:-16}
[ -x "$SERVER" ] || die "$SERVER not built"
[ -x "$CLI" ] || die "$CLI not built"
for tool in nginx curl exrheader setsid; do command -v $tool >/dev/null || die "$tool missing (scripts/install-deps.sh)"; done

WORK=$(mktemp -d /tmp/clshade-deploy-scale.XXXXXX)
chmod 755 "$WORK"  # nginx workers (user nobody) write their temp files below it
ok=0
on_exit() {
  cleanup_bg
  if [ "$ok" != 1 ]; then
    for f in "$WORK"/a.log "$WORK"/b.log "$WORK"/nginx/error.log; do
      [ -f "$f" ] && { echo "---- tail of $(basename "$f")"; tail -n 25 "$f"; }
    done
  fi
  rm -rf "$WORK"
}
trap on_exit EXIT
trap 'exit 1' INT TERM

store=$WORK/store
# start_server NAME: a replica on a free loopback port (port 0 + --port-file); sets <NAME>_PID/_PORT.
# Its queue (8) holds the whole batch's concurrency (4), so one replica absorbs the load of a dead peer.
start_server() {
  local name=$1
  start_bg "$WORK/$name.log" "$SERVER" --listen 127.0.0.1:0 --port-file "$WORK/$name.port" --store "$store" \
    --workers 1 --max-queue 8 --backend "$BACKEND" --grace-s 10 --test-hooks 1
  printf -v "${name}_PID" %s "$BG_PID"
  wait_file "$WORK/$name.port" 60 || die "replica $name wrote no port file (see its log)"
  printf -v "${name}_PORT" %s "$(cat "$WORK/$name.port")"
}
log "two replicas: $SERVER --store $store (backend $BACKEND)"
start_server a
start_server b
wait_http "http://127.0.0.1:$a_PORT/readyz" 180 || die "replica a not ready"
wait_http "http://127.0.0.1:$b_PORT/readyz" 180 || die "replica b not ready"
log "replica a on 127.0.0.1:$a_PORT (pid $a_PID), replica b on 127.0.0.1:$b_PORT (pid $b_PID)"

nginx_plain_port=$(free_port)
nginx_port=$(free_port)
mkdir -p "$WORK/nginx"
make_tls "$WORK/tls"
export CACERT=$WORK/tls/ca.crt  # wait_http and every curl to nginx verify against it
/usr/bin/python3 "$HERE/nginx_conf.py" "$ROOT/docker/nginx.conf" --listen "127.0.0.1:$nginx_plain_port" \
  --listen-tls "127.0.0.1:$nginx_port" --tls-cert "$WORK/tls/tls.crt" --tls-key "$WORK/tls/tls.key" \
  --upstream "127.0.0.1:$a_PORT" --upstream "127.0.0.1:$b_PORT" --prefix "$WORK/nginx" -o "$WORK/nginx/nginx.conf"
start_bg "$WORK/nginx/stdout.log" nginx -p "$WORK/nginx" -c "$WORK/nginx/nginx.conf" -e "$WORK/nginx/error.log" \
  -g 'daemon off;'
LB=https://127.0.0.1:$nginx_port
wait_http "$LB/nginx-healthz" 20 || die "nginx did not start"
wait_http "$LB/readyz" 20 || die "nginx does not reach the replicas"
log "nginx (docker/nginx.conf) on $LB"

# A client that half-closes after a complete request (shutdown(SHUT_WR), as nc -N does) is answered
# by nginx (proxy_ignore_client_abort); the server alone cannot (docs/api.md, "Half-closed clients").
# Over TLS: the request is encrypted through memory BIOs, then the TCP side is half-closed (a FIN
# without close_notify) and the answer is still read and decrypted.
half_closed=$(/usr/bin/python3 - "$nginx_port" "$CACERT" <<'EOF'
import socket, ssl, sys
ctx = ssl.create_default_context(cafile=sys.argv[2])
sock = socket.create_connection(("127.0.0.1", int(sys.argv[1])), timeout=20)
inc, out = ssl.MemoryBIO(), ssl.MemoryBIO()
tls = ctx.wrap_bio(inc, out, server_hostname="127.0.0.1")
def pump():
    if out.pending:
        sock.sendall(out.read())
def feed():
    b = sock.recv(65536)
    if b:
        inc.write(b)
    else:
        inc.write_eof()
    return bool(b)
while True:
    try:
        tls.do_handshake()
        break
    except ssl.SSLWantReadError:
        pump()
        feed()
pump()
tls.write(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
pump()
sock.shutdown(socket.SHUT_WR)
data = b""
while True:
    try:
        chunk = tls.read(65536)
        if not chunk:
            break
        data += chunk
    except ssl.SSLWantReadError:
        if not feed():
            break
    except (ssl.SSLEOFError, ssl.SSLZeroReturnError):
        break
print(data.split(b"\r\n", 1)[0].decode("latin-1"))
EOF
)
[ "$half_closed" = "HTTP/1.1 200 OK" ] || die "a half-closed client got '$half_closed' through nginx, not 200"
log "a half-closed client (SHUT_WR after the request) is answered through nginx: $half_closed"

log "CLI: clshade --server $LB --cacert ca.crt render scenes/sample.json"
mkdir -p "$WORK/meshes"
"$CLI" gen torus -o "$WORK/meshes/torus.ply" >/dev/null
"$CLI" gen sphere --radius 0.6 -o "$WORK/meshes/sphere.ply" >/dev/null
"$CLI" gen plane --size 12 -o "$WORK/meshes/ground.ply" >/dev/null
timeout 180 "$CLI" --server "$LB" --cacert "$CACERT" render "$ROOT/scenes/sample.json" -o "$WORK/sample.exr" \
  --mesh torus="$WORK/meshes/torus.ply" --mesh sphere="$WORK/meshes/sphere.ply" \
  --mesh ground="$WORK/meshes/ground.ply" || die "remote render through nginx failed"
check_exr "$WORK/sample.exr" 640 480

# Meshes uploaded once through nginx; a small scene by id for the job and the batch.
upload() {
  curl -sS --fail-with-body --max-time 30 --cacert "$CACERT" -X POST -H 'Content-Type: application/octet-stream' \
    --data-binary "@$1" "$LB/v1/meshes?format=ply" | /usr/bin/python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])'
}
torus_id=$(upload "$WORK/meshes/torus.ply")
sphere_id=$(upload "$WORK/meshes/sphere.ply")
ground_id=$(upload "$WORK/meshes/ground.ply")
[ "$(upload "$WORK/meshes/torus.ply")" = "$torus_id" ] || die "the same mesh bytes gave another id"
for port in "$a_PORT" "$b_PORT"; do
  code=$(curl -s -o /dev/null -w '%{http_code}' --max-time 10 "http://127.0.0.1:$port/v1/meshes/$torus_id")
  [ "$code" = 200 ] || die "mesh $torus_id not readable through replica on port $port (HTTP $code)"
done
/usr/bin/python3 - "$ROOT/scenes/sample.json" "$WORK/small.json" "$WORK/job.json" \
  "$torus_id" "$sphere_id" "$ground_id" <<'EOF'
import json, sys
src, small, job, torus, sphere, ground = sys.argv[1:]
s = json.load(open(src))
ids = {"part:torus": torus, "part:sphere": sphere, "part:ground": ground}
for o in s["objects"]:
    o["mesh"] = ids[o["mesh"]]
s["width"], s["height"] = 160, 120
json.dump(s, open(small, "w"))
cam = s.pop("camera")
s["cameras"] = [dict(cam, eye=[x, cam["eye"][1], cam["eye"][2]]) for x in (-1.0, 0.0, 1.0)]
json.dump(s, open(job, "w"))
EOF

log "job submitted to replica a, read and fetched through replica b"
hdrs=$WORK/job.headers
curl -sS --fail-with-body --max-time 30 -D "$hdrs" -o "$WORK/job.reply" -X POST -H 'Content-Type: application/json' \
  --data-binary "@$WORK/job.json" "http://127.0.0.1:$a_PORT/v1/jobs" || die "POST /v1/jobs to replica a failed"
grep -q '^HTTP/1.1 202' "$hdrs" || die "POST /v1/jobs did not answer 202: $(head -n 1 "$hdrs")"
job_id=$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["id"])' "$WORK/job.reply")
end=$(( $(date +%s) + 180 ))
state=""
while [ "$(date +%s)" -lt "$end" ]; do
  state=$(curl -s --max-time 5 "http://127.0.0.1:$b_PORT/v1/jobs/$job_id" \
    | /usr/bin/python3 -c 'import json,sys
try: print(json.load(sys.stdin).get("state", ""))
except Exception: print("")')
  case "$state" in done | failed | cancelled) break ;; esac
  sleep 0.5
done
[ "$state" = done ] || die "job $job_id through replica b: state '${state:-not found}' (want done)"
code=$(curl -s -o "$WORK/job-result.exr" -w '%{http_code}' --max-time 60 "http://127.0.0.1:$b_PORT/v1/jobs/$job_id/result")
[ "$code" = 200 ] || die "GET /v1/jobs/$job_id/result through replica b: HTTP $code"
exrheader "$WORK/job-result.exr" >/dev/null || die "job result is not a readable EXR"
parts=$(exrheader "$WORK/job-result.exr" | grep -c '^dataWindow' || true)
[ "$parts" = 3 ] || die "job result has $parts parts, want 3"
code=$(curl -s -o "$WORK/job-frame.exr" -w '%{http_code}' --max-time 60 --cacert "$CACERT" "$LB/v1/jobs/$job_id/frames/1")
[ "$code" = 200 ] || die "GET /v1/jobs/$job_id/frames/1 through nginx: HTTP $code"
check_exr "$WORK/job-frame.exr" 160 120
log "job $job_id: done, 3-part result fetched through replica b"

# Each batch render is held 250 ms in its worker (test hook), so the batch lasts >= 2 s on any
# machine and the kill below lands mid-batch instead of racing a fast render.
log "batch: $BATCH renders through nginx, 4 at a time; replica a is killed (-9) in the middle"
mkdir -p "$WORK/batch"
seq 1 "$BATCH" > "$WORK/batch/list"
start_bg "$WORK/batch/xargs.log" xargs -a "$WORK/batch/list" -P 4 -I{} sh -c \
  'curl -s -o "$1/{}.exr" -w "%{http_code}" --max-time 240 --cacert "$4" -X POST -H "Content-Type: application/json" \
     -H "X-Clshade-Test-Hook: slow:250" \
     --data-binary "@$2" "$3/v1/render" > "$1/{}.code.tmp"; mv "$1/{}.code.tmp" "$1/{}.code"' \
  _ "$WORK/batch" "$WORK/small.json" "$LB" "$CACERT"
batch_pid=$BG_PID
end=$(( $(date +%s) + 120 ))
while [ "$(find "$WORK/batch" -name '*.code' | wc -l)" -lt 3 ] && [ "$(date +%s)" -lt "$end" ]; do sleep 0.1; done
done_at_kill=$(find "$WORK/batch" -name '*.code' | wc -l)
[ "$done_at_kill" -lt "$BATCH" ] || die "the batch finished before the kill (raise CLSHADE_DEPLOY_BATCH)"
{ kill -KILL "$a_PID"; wait "$a_PID"; } 2>/dev/null || true
kill_line=$(wc -l < "$WORK/nginx/access.log")
log "killed replica a (pid $a_PID) with $done_at_kill of $BATCH renders done"
end=$(( $(date +%s) + 300 ))
while kill -0 "$batch_pid" 2>/dev/null && [ "$(date +%s)" -lt "$end" ]; do sleep 0.2; done
kill -0 "$batch_pid" 2>/dev/null && die "the batch did not finish within 300 s"
failed=0
for i in $(seq 1 "$BATCH"); do
  code=$(cat "$WORK/batch/$i.code" 2>/dev/null || echo none)
  if [ "$code" != 200 ]; then
    echo "  render $i: HTTP $code $(head -c 300 "$WORK/batch/$i.exr" 2>/dev/null | tr -c '[:print:]' ' ')"
    failed=$((failed + 1))
    continue
  fi
  check_exr "$WORK/batch/$i.exr" 160 120
done
[ "$failed" = 0 ] || die "$failed of $BATCH renders through nginx failed after replica a was killed"
retried=$(grep -c 'POST /v1/render.*upstream=[^ ]*, ' "$WORK/nginx/access.log" || true)
after_b=$(tail -n +"$((kill_line + 1))" "$WORK/nginx/access.log" | grep 'POST /v1/render' | grep '" 200 ' \
  | grep -c "127.0.0.1:$b_PORT" || true)
[ "$after_b" -ge 1 ] || die "no render after the kill was served by replica b"
log "batch: $BATCH of $BATCH renders 200 and valid EXRs; $retried retried on the other replica by nginx," \
  "$after_b served by b after the kill"

# The killed replica's worker processes must not outlive it for long (they lose their parent).
sleep 1
left=$(pgrep -g "$a_PID" 2>/dev/null | wc -l || true)
[ "$left" = 0 ] || log "note: $left process(es) of the killed replica a still alive 1 s after kill -9"
for _ in 1 2 3 4 5; do
  code=$(curl -s -o /dev/null -w '%{http_code}' --max-time 10 --cacert "$CACERT" "$LB/v1/info")
  [ "$code" = 200 ] || die "GET /v1/info through nginx after the kill: HTTP $code"
done

log "SIGTERM to replica b: exit 0 within its grace (10 s)"
t0=$(date +%s%N)
kill -TERM "$b_PID"
wait_exit "$b_PID" 30 && rc=0 || rc=$?
stop_ms=$(( ($(date +%s%N) - t0) / 1000000 ))
[ "$rc" != 124 ] || die "replica b still running 30 s after SIGTERM"
[ "$rc" = 0 ] || die "replica b exited with $rc after SIGTERM"
[ "$stop_ms" -lt 10000 ] || die "replica b took ${stop_ms} ms to stop, beyond its 10 s grace"
log "replica b exited 0 after ${stop_ms} ms"
ok=1
log "scale-out checks passed"
