#!/usr/bin/env bash
# API checks by real clients against a live clshade-server on loopback:
#   1. schemathesis (PyPI, pinned in requirements.txt) against /openapi.json: a bounded number of
#      examples per operation; no 5xx, responses match the documented statuses, types and schemas;
#   2. tests/api/load_test.py: many concurrent clients for a bounded time; throughput, p50/p99,
#      no 5xx other than 503, RSS back to a plateau; in alternating slices against a second server
#      without a key file, so p50/p99 with and without the key check come from one run.
# usage: tests/api/run.sh [BUILD_DIR]   (env: API_EXAMPLES=30, LOAD_SECONDS=20 (half per server), LOAD_CLIENTS=16,
#        CLSHADE_API_BACKEND=reference). Uses BUILD_DIR/api-venv (made by scripts/install-deps.sh on first use). Loopback only.
set -euo pipefail
SRC=$(cd "$(dirname "$0")/../.." && pwd)
BUILD=$(cd "${1:-$SRC/build}" && pwd)
SERVER="$BUILD/server/clshade-server"
[ -x "$SERVER" ] || { echo "run.sh: no $SERVER (build the clshade-server target first)"; exit 1; }

VENV="$BUILD/api-venv"  # made by scripts/install-deps.sh (test.sh's deps stage), checked here
bash "$SRC/scripts/install-deps.sh" --venv api "$BUILD"

WORK=$(mktemp -d "$BUILD/api-run.XXXXXX")
SERVER_PID=""
ANON_PID=""
cleanup() {
  for pid in "$SERVER_PID" "$ANON_PID"; do
    if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then
      kill -TERM "$pid"
      wait "$pid" || true
    fi
  done
  rm -rf "$WORK/store" "$WORK/anon-store"
}
trap cleanup EXIT

# With an API key file, as a shared deployment runs: every request below carries the key, so the
# load test's latencies include the key check (docs/api.md, "Access").
KEY=$(openssl rand -hex 32)
printf '[{"tenant": "api-test", "key": "sha256:%s", "role": "admin"}]\n' "$(printf %s "$KEY" | sha256sum | cut -d' ' -f1)" \
  > "$WORK/keys.json"
FLAGS=(--listen 127.0.0.1:0 --workers 2 --backend "${CLSHADE_API_BACKEND:-reference}" --max-pixels-per-request 262144
  --max-json-bytes 1048576 --max-mesh-bytes 1048576 --max-gbuffer-bytes 4194304 --max-cameras 16
  --render-timeout-s 30 --max-queue 64 --log-requests=0)
"$SERVER" "${FLAGS[@]}" --port-file "$WORK/port" --store "$WORK/store" --api-keys "$WORK/keys.json" \
  > "$WORK/server.log" 2>&1 &
SERVER_PID=$!
for _ in $(seq 1 600); do
  [ -s "$WORK/port" ] && break
  sleep 0.1
done
PORT=$(cat "$WORK/port")
URL="http://127.0.0.1:$PORT"
for _ in $(seq 1 600); do
  curl -sf "$URL/readyz" > /dev/null && break
  sleep 0.1
done
echo "run.sh: server pid $SERVER_PID on $URL"
status=0

curl -sf -o /dev/null "$URL/openapi.json" || { echo "run.sh: /openapi.json must not need a key"; status=1; }
[ "$(curl -s -o /dev/null -w '%{http_code}' "$URL/v1/info")" = 401 ] || { echo "run.sh: /v1/info without a key is not 401"; status=1; }
"$VENV/bin/st" run "$URL/openapi.json" --base-url "$URL" -H "Authorization: Bearer $KEY" \
  --checks not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance,response_headers_conformance \
  --hypothesis-max-examples "${API_EXAMPLES:-30}" --hypothesis-seed 1 --hypothesis-suppress-health-check all \
  --request-timeout 60000 --workers 2 --no-color || status=1

# The cost of the key check: the same load against this server and one with the same flags and no
# key file (anonymous, loopback), in alternating slices of one run (docs/api.md, "Access").
"$SERVER" "${FLAGS[@]}" --port-file "$WORK/anon-port" --store "$WORK/anon-store" > "$WORK/anon-server.log" 2>&1 &
ANON_PID=$!
for _ in $(seq 1 600); do
  [ -s "$WORK/anon-port" ] && curl -sf "http://127.0.0.1:$(cat "$WORK/anon-port")/readyz" > /dev/null && break
  sleep 0.1
done
CLSHADE_API_KEY=$KEY "$VENV/bin/python" "$SRC/tests/api/load_test.py" --port "$PORT" --pid "$SERVER_PID" \
  --anon-port "$(cat "$WORK/anon-port")" --clients "${LOAD_CLIENTS:-16}" --seconds "${LOAD_SECONDS:-20}" || status=1

if [ $status -ne 0 ]; then
  echo "run.sh: server log tail ($WORK/server.log):"
  tail -40 "$WORK/server.log"
else
  cleanup
  SERVER_PID=""
  rm -rf "$WORK"
fi
exit $status
