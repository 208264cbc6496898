#!/usr/bin/env bash
# The podman that tests/deploy/fleet.sh gives podman-compose (--podman-path): the deploy stages'
# storage and settings (lib.sh's podman_setup, passed in CLSHADE_PODMAN_GLOBAL, one flag a line), and
# one mend of podman-compose 1.0.3, which adds `--net PROJECT_default --network-alias NAME` to every
# container, also to one with `network_mode: host`, which podman 4.3 then refuses ("cannot set
# multiple networks without bridge network mode"). Later podman-compose releases leave them out for
# host networking; so does this wrapper, for a run or create that has `--network host`.
set -euo pipefail
mapfile -t global <<< "${CLSHADE_PODMAN_GLOBAL:?set by tests/deploy/fleet.sh}"
args=("$@")
if [ "${1:-}" = run ] || [ "${1:-}" = create ]; then
  host=0
  for ((i = 1; i + 1 < ${#args[@]}; i++)); do
    [ "${args[i]}" = --network ] && [ "${args[i + 1]}" = host ] && host=1
  done
  if [ "$host" = 1 ]; then
    kept=()
    for ((i = 0; i < ${#args[@]}; i++)); do
      case ${args[i]} in
        --net | --network-alias) i=$((i + 1)) ;;  # the flag and its value
        *) kept+=("${args[i]}") ;;
      esac
    done
    args=("${kept[@]}")
  fi
fi
exec podman "${global[@]}" "${args[@]}"
