#!/usr/bin/env bash
# Drake's own glTF render client against a live clshade-server on loopback:
#   1. tests/drake/bad_input.py: malformed forms and scenes, each a 4xx with a short text, the server
#      alive and a crashed worker replaced;
#   2. tests/drake/drake_client.py: a SceneGraph rendered as colour, depth and label through
#      RenderEngineGltfClient and through Drake's in-process RenderEngineVtk (ground truth), compared.
# usage: tests/drake/run.sh [BUILD_DIR]   (env: DRAKE_SIZE=640x480, DRAKE_REPEAT=1,
#        CLSHADE_DRAKE_BACKEND=auto). Uses BUILD_DIR/drake-venv (PyPI drake, ~430 MB), made by scripts/install-deps.sh on first use
#        and again only when tests/drake/requirements.txt changes. Outputs in BUILD_DIR/drake-out.
set -euo pipefail
SRC=$(cd "$(dirname "$0")/../.." && pwd)
BUILD=$(cd "${1:-$SRC/build}" && pwd)
SERVER="$BUILD/server/clshade-server"
[ -x "$SERVER" ] || { echo "run.sh: no $SERVER (build the clshade-server target first)"; exit 1; }

VENV="$BUILD/drake-venv"  # made by scripts/install-deps.sh (test.sh's deps stage), checked here
bash "$SRC/scripts/install-deps.sh" --venv drake "$BUILD"

OUT="$BUILD/drake-out"
rm -rf "$OUT"
mkdir -p "$OUT"
WORK=$(mktemp -d "$BUILD/drake-run.XXXXXX")
SERVER_PID=""
cleanup() {
  if [ -n "$SERVER_PID" ] && kill -0 "$SERVER_PID" 2>/dev/null; then
    kill -TERM "$SERVER_PID"
    wait "$SERVER_PID" || true
  fi
  rm -rf "$WORK"
}
trap cleanup EXIT

"$SERVER" --listen 127.0.0.1:0 --port-file "$WORK/port" --store "$WORK/store" --workers 2 \
  --backend "${CLSHADE_DRAKE_BACKEND:-auto}" --render-timeout-s 60 --test-hooks > "$OUT/server.log" 2>&1 &
SERVER_PID=$!
for _ in $(seq 1 600); do
  [ -s "$WORK/port" ] && break
  sleep 0.1
done
PORT=$(cat "$WORK/port")
URL="http://127.0.0.1:$PORT"
for _ in $(seq 1 1800); do
  curl -sf "$URL/readyz" > /dev/null && break
  sleep 0.1
done
echo "run.sh: server pid $SERVER_PID on $URL"

status=0
"$VENV/bin/python" "$SRC/tests/drake/bad_input.py" --port "$PORT" || status=1
"$VENV/bin/python" "$SRC/tests/drake/drake_client.py" --url "$URL" --out "$OUT" \
  --size "${DRAKE_SIZE:-640x480}" --repeat "${DRAKE_REPEAT:-1}" || status=1
curl -s "$URL/metrics" | grep -E "^clshade_drake|route=\"/render\"" > "$OUT/metrics.txt" || true
if [ $status -ne 0 ]; then
  echo "run.sh: server log tail ($OUT/server.log):"
  tail -40 "$OUT/server.log"
fi
exit $status
