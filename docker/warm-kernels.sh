#!/bin/sh
# Image build step: starts clshade-server once with the OpenCL backend, waits until it is ready
# (its workers have built and run every kernel), then stops it, leaving PoCL's kernel cache in
# POCL_CACHE_DIR and clshade's program binaries in CLSHADE_CL_BINARY_CACHE (when set). The same server code path as at run time, so the cache keys match.
set -eu
dir=$(mktemp -d)
clshade-server --listen 127.0.0.1:0 --port-file "$dir/port" --store "$dir/store" --workers 1 \
  --backend opencl --log-requests=0 > "$dir/log" 2>&1 &
pid=$!
i=0
until [ -s "$dir/port" ] && curl -fsS --max-time 2 "http://127.0.0.1:$(cat "$dir/port")/readyz" > /dev/null 2>&1; do
  i=$((i + 1))
  if [ "$i" -gt 600 ] || ! kill -0 "$pid" 2>/dev/null; then
    cat "$dir/log" >&2
    echo "warm-kernels: the server did not become ready" >&2
    kill -KILL "$pid" 2>/dev/null || true
    exit 1
  fi
  sleep 0.5
done
kill -TERM "$pid"
wait "$pid"
cat "$dir/log"
rm -rf "$dir"
[ -n "$(ls -A "$POCL_CACHE_DIR")" ] || { echo "warm-kernels: $POCL_CACHE_DIR is empty" >&2; exit 1; }
echo "warm-kernels: $(find "$POCL_CACHE_DIR" -name '*.so' | wc -l) kernel binaries in $POCL_CACHE_DIR"
if [ -n "${CLSHADE_CL_BINARY_CACHE:-}" ]; then
  [ -n "$(ls -A "$CLSHADE_CL_BINARY_CACHE")" ] || { echo "warm-kernels: $CLSHADE_CL_BINARY_CACHE is empty" >&2; exit 1; }
  echo "warm-kernels: $(ls "$CLSHADE_CL_BINARY_CACHE" | wc -l) program binaries in $CLSHADE_CL_BINARY_CACHE"
fi
