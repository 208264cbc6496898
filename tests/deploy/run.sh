#!/usr/bin/env bash
# Deployment tests (issue 5), called by scripts/test.sh as `bash tests/deploy/run.sh BUILD_DIR`:
#   static     k8s manifests, compose file, nginx config, entrypoint sizing (seconds)
#   tls        nginx's TLS termination with a throwaway CA, API keys, plain HTTP refused, X-Forwarded-*
#   scale      two servers + nginx (TLS) on loopback: batch with a replica killed, job across replicas
#   container  podman build of docker/Dockerfile and a run of the image (about 2-3 min cold)
#   fleet      docker/compose.yaml through podman-compose and docker/k8s through podman kube play, a
#              job across 3 replicas in each (after container: it reuses that stage's image)
# CLSHADE_DEPLOY_STAGES narrows them ("static tls scale container fleet" by default); CLSHADE_DEPLOY_FULL=1
# also builds the default multi-stage image (a second full project build: see docs/deploy.md).
# Root, traffic on 127.0.0.1 only; every stage cleans up after itself, also on failure.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
BUILD=${1:?usage: tests/deploy/run.sh BUILD_DIR}
STAGES=${CLSHADE_DEPLOY_STAGES:-"static tls scale container fleet"}
export DEPLOY_T0=$(date +%s)
# The full image build compiles the project a second time: its stage gets a longer ceiling.
stage_timeout=${CLSHADE_DEPLOY_STAGE_TIMEOUT:-600}
[ "${CLSHADE_DEPLOY_FULL:-0}" = 1 ] && stage_timeout=${CLSHADE_DEPLOY_STAGE_TIMEOUT:-3000}
passed=0
failed=0
summary=()
for stage in $STAGES; do
  case $stage in
    static) cmd=(bash "$HERE/static.sh") ;;
    tls) cmd=(bash "$HERE/tls.sh" "$BUILD") ;;
    scale) cmd=(bash "$HERE/scale_out.sh" "$BUILD") ;;
    container) cmd=(bash "$HERE/container.sh" "$BUILD") ;;
    fleet) cmd=(bash "$HERE/fleet.sh" "$BUILD") ;;
    *) echo "tests/deploy/run.sh: unknown stage '$stage'" >&2; exit 2 ;;
  esac
  echo "=== deploy: $stage"
  t0=$(date +%s)
  # Each stage has a hard ceiling too, so the whole run stays well under 15 minutes.
  if timeout --kill-after=60 "$stage_timeout" "${cmd[@]}"; then
    passed=$((passed + 1)); summary+=("$stage: passed in $(( $(date +%s) - t0 ))s")
  else
    failed=$((failed + 1)); summary+=("$stage: FAILED after $(( $(date +%s) - t0 ))s")
  fi
done
echo "=== deploy summary ($(( $(date +%s) - DEPLOY_T0 ))s)"
printf '  %s\n' "${summary[@]}"
echo "deploy: $passed passed, $failed failed"
[ "$failed" = 0 ]
