#!/usr/bin/env bash
# The whole test suite, from a fresh clone: installs dependencies, builds with -Werror, runs every
# CTest test (OpenCL required), the unit tests again under ASan+UBSan, then the bounded fuzz runs.
# Stages can be narrowed for development: CLSHADE_STAGES="build test asan fuzz" (default: all).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
STAGES=${CLSHADE_STAGES:-"deps build test asan fuzz extra"}
JOBS=${CLSHADE_JOBS:-$(nproc)}
has() { [[ " $STAGES " == *" $1 "* ]]; }
stage() { echo; echo "=== $* ($(date +%H:%M:%S))"; }

if has deps; then
  stage "dependencies"
  bash scripts/install-deps.sh --venvs build/ci  # + the PyPI venvs the extra stage's clients use
fi

export CLSHADE_REQUIRE_OPENCL=${CLSHADE_REQUIRE_OPENCL:-1}
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-$ROOT/build/pocl-cache}
mkdir -p "$POCL_CACHE_DIR"

if has build; then
  stage "build (preset ci: -Werror)"
  cmake --preset ci >/dev/null
  cmake --build build/ci -j "$JOBS" 2>&1 | tail -n 3 || { cmake --build build/ci -j 1 2>&1 | tail -n 60; exit 1; }
fi

if has test; then
  stage "tests"
  ctest --test-dir build/ci --output-on-failure --no-tests=error -j "$JOBS" --timeout 900 | tee build/ci/ctest.log
fi

if has asan; then
  stage "unit tests under ASan+UBSan (preset asan)"
  cmake --preset asan >/dev/null
  # Only the tests this stage runs (CLSHADE_SANITIZED_LABELS in tests/CMakeLists.txt), not the servers.
  cmake --build build/asan -j "$JOBS" --target sanitized_tests 2>&1 | tail -n 3
  # PoCL's own runtime is not instrumented and keeps allocations to exit: leak checks off for it.
  ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    ctest --test-dir build/asan --output-on-failure --no-tests=error -L 'unit|golden|opencl|queue' -j "$JOBS" --timeout 1800 \
    | tee build/asan/ctest.log
fi

if has fuzz && [ -f .ci/fuzz.sh ]; then
  stage "fuzzing (bounded)"
  FUZZ_SECONDS=${FUZZ_SECONDS:-12} bash .ci/fuzz.sh
fi

if has extra; then
  for script in tests/api/run.sh tests/drake/run.sh tests/deploy/run.sh; do
    if [ -f "$script" ]; then
      stage "$script"
      bash "$script" "$ROOT/build/ci"
    fi
  done
fi
stage "all stages passed: $STAGES"
# One closing line with the CTest totals of the stages that ran ("N passed, N failed").
total=0; failed=0
for log in build/ci/ctest.log build/asan/ctest.log; do
  line=$(grep -E "tests passed, [0-9]+ tests? failed out of [0-9]+" "$log" 2>/dev/null | tail -n 1) || continue
  [ -n "$line" ] || continue
  f=$(sed -E 's/.* ([0-9]+) tests? failed out of ([0-9]+).*/\1/' <<<"$line")
  t=$(sed -E 's/.* ([0-9]+) tests? failed out of ([0-9]+).*/\2/' <<<"$line")
  total=$((total + t)); failed=$((failed + f))
done
echo "ctest: $((total - failed)) passed, $failed failed"
