#!/usr/bin/env bash
# Bounded fuzzing: builds the libFuzzer targets (preset "fuzz": clang, ASan+UBSan) and runs each for
# FUZZ_SECONDS (default 30) seeded from tests/data/mesh and tests/data/fuzz/<fmt>/; fails on any crash,
# leak, sanitizer report or timeout. A failing input is left in build/fuzz/artifacts/: fix the bug,
# then keep the input under tests/data/fuzz/<fmt>/ (mesh_test, image_decode_test and scene tests read every
# stored one).
set -euo pipefail
cd "$(dirname "$0")/.."
FUZZ_SECONDS=${FUZZ_SECONDS:-30}
JOBS=${CLSHADE_JOBS:-$(nproc)}
BUILD=build/fuzz
TARGETS=${FUZZ_TARGETS:-"fuzz_obj fuzz_ply fuzz_stl fuzz_gltf fuzz_image fuzz_scene fuzz_worker_reply"}

cmake --preset fuzz >/dev/null
cmake --build "$BUILD" --target fuzzers -j "$JOBS" 2>&1 | tail -n 3

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$BUILD/artifacts"
export ASAN_OPTIONS=${ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}
failed=()
for target in $TARGETS; do
  bin="$BUILD/fuzz/$target"
  [ -x "$bin" ] || { echo "($target not built, skipped)"; continue; }
  fmt=${target#fuzz_}
  seeds="$work/seeds-$fmt"
  mkdir -p "$work/corpus-$fmt" "$seeds"
  # Seeds: the stored inputs of this format, plus the matching valid fixtures.
  case $fmt in
    gltf) exts="gltf glb" ;;
    scene) exts="json" ;;
    worker_reply) exts="json" ;;  # scenes as seeds; the first byte picks the operation
    image) exts="png jpg jpeg" ;;
    *) exts=$fmt ;;
  esac
  for ext in $exts; do
    for f in tests/data/mesh/*."$ext" scenes/*."$ext"; do
      [ -f "$f" ] && cp "$f" "$seeds/"
    done
  done
  if [ "$fmt" = worker_reply ]; then  # each scene seed once as a render (byte 0) and once as a relight (3)
    for f in "$seeds"/*; do
      [ -f "$f" ] || continue
      { printf '\x00'; cat "$f"; } > "$f.render"; { printf '\x03'; cat "$f"; } > "$f.shade"; rm -f "$f"
    done
  fi
  dirs=("$work/corpus-$fmt" "$seeds")
  [ -d "tests/data/fuzz/$fmt" ] && dirs+=("tests/data/fuzz/$fmt")
  dict=()
  d=$fmt; [ "$fmt" = worker_reply ] && d=scene  # the scene dictionary serves the worker target too
  [ -f "fuzz/$d.dict" ] && dict=(-dict="fuzz/$d.dict")
  echo "=== $target: ${FUZZ_SECONDS}s"
  if ! "$bin" -max_total_time="$FUZZ_SECONDS" -timeout=10 -rss_limit_mb=2048 -max_len=65536 \
      -print_final_stats=1 -artifact_prefix="$BUILD/artifacts/$fmt-" "${dict[@]}" "${dirs[@]}" \
      >"$work/$target.log" 2>&1; then
    tail -n 60 "$work/$target.log"
    failed+=("$target")
  else
    grep -E "^stat::number_of_executed_units|^#[0-9]+.*DONE" "$work/$target.log" | tail -n 2 || true
  fi
done
if [ ${#failed[@]} -gt 0 ]; then
  echo "fuzzing FAILED: ${failed[*]} (inputs in $BUILD/artifacts/)"
  exit 1
fi
echo "fuzzing passed: $TARGETS"
