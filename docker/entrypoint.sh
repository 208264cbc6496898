#!/bin/sh
# Container entrypoint of clshade-server: sizes the server to the container's cgroup limits (not the
# host's), seeds the PoCL kernel cache baked at image build time, then execs the server as PID 1.
# Variables already set win; CLSHADE_ENTRYPOINT_PRINT=1 only prints what it would set (tests).
set -eu

cgroup_root=${CLSHADE_CGROUP_ROOT:-/sys/fs/cgroup}
server=${CLSHADE_SERVER_BIN:-/usr/local/bin/clshade-server}

# First line of a file, or nothing when it is absent or unreadable.
read_first() { [ -r "$1" ] && head -n 1 "$1" 2>/dev/null || true; }

# CPU limit in millicores from the CFS quota (cgroup v2 cpu.max, v1 cpu.cfs_quota_us); empty: none.
cpu_limit_milli() {
  if [ -f "$cgroup_root/cgroup.controllers" ]; then
    set -- $(read_first "$cgroup_root/cpu.max")
    [ $# -eq 2 ] && [ "$1" != max ] && [ "$2" -gt 0 ] && echo $(( $1 * 1000 / $2 ))
    return 0
  fi
  for d in "$cgroup_root/cpu" "$cgroup_root/cpu,cpuacct" "$cgroup_root/cpuacct,cpu"; do
    quota=$(read_first "$d/cpu.cfs_quota_us")
    period=$(read_first "$d/cpu.cfs_period_us")
    if [ -n "$quota" ] && [ -n "$period" ]; then
      [ "$quota" -gt 0 ] && [ "$period" -gt 0 ] && echo $(( quota * 1000 / period ))
      return 0
    fi
  done
}

# Memory limit in MiB (cgroup v2 memory.max, v1 memory.limit_in_bytes); empty: none.
mem_limit_mib() {
  if [ -f "$cgroup_root/cgroup.controllers" ]; then
    v=$(read_first "$cgroup_root/memory.max")
  else
    v=$(read_first "$cgroup_root/memory/memory.limit_in_bytes")
  fi
  case "$v" in
    '' | max | *[!0-9]*) return 0 ;;
  esac
  # cgroup v1 reports "no limit" as a huge number (2^63 rounded down to a page).
  [ ${#v} -ge 19 ] && return 0
  echo $(( v / 1048576 ))
}

online_cpus=$(nproc 2>/dev/null || echo 1)
mem_total_mib=$(awk '/^MemTotal:/ { print int($2 / 1024) }' /proc/meminfo 2>/dev/null || echo 0)

milli=$(cpu_limit_milli)
cpus=$online_cpus
if [ -n "$milli" ]; then
  cpus=$(( (milli + 500) / 1000 ))  # round to whole CPUs: 1.5 -> 2, 0.25 -> 1 below
  [ "$cpus" -lt 1 ] && cpus=1
  [ "$cpus" -gt "$online_cpus" ] && cpus=$online_cpus
fi
mem=$(mem_limit_mib)
if [ -z "$mem" ] || { [ "$mem_total_mib" -gt 0 ] && [ "$mem" -gt "$mem_total_mib" ]; }; then
  mem=$mem_total_mib
fi

# One worker process per CPU (each with its own OpenCL context and PoCL thread pool), at most 8, and
# at most one per 512 MiB left after 256 MiB for the server itself.
server_reserve_mib=256
worker_min_mib=512
workers=${CLSHADE_WORKERS:-0}
if [ "$workers" -le 0 ]; then
  workers=$cpus
  [ "$workers" -gt 8 ] && workers=8
  if [ "$mem" -gt 0 ]; then
    by_mem=$(( (mem - server_reserve_mib) / worker_min_mib ))
    [ "$by_mem" -lt "$workers" ] && workers=$by_mem
  fi
  [ "$workers" -lt 1 ] && workers=1
fi
# PoCL threads per worker: the CPUs shared out, so workers x threads does not oversubscribe the quota.
threads=${POCL_MAX_PTHREAD_COUNT:-$(( cpus / workers ))}
[ "$threads" -lt 1 ] && threads=1
# PoCL's device memory (whole GiB) per worker: its share of the memory limit.
if [ -z "${POCL_MEMORY_LIMIT:-}" ]; then
  POCL_MEMORY_LIMIT=1
  if [ "$mem" -gt 0 ]; then
    share=$(( (mem - server_reserve_mib) / workers / 1024 ))
    [ "$share" -gt 1 ] && POCL_MEMORY_LIMIT=$share
  fi
fi
export CLSHADE_WORKERS=$workers POCL_MAX_PTHREAD_COUNT=$threads POCL_MEMORY_LIMIT

if [ "${CLSHADE_ENTRYPOINT_PRINT:-0}" = 1 ]; then
  echo "cpus=$cpus mem_mib=$mem"
  echo "CLSHADE_WORKERS=$CLSHADE_WORKERS"
  echo "POCL_MAX_PTHREAD_COUNT=$POCL_MAX_PTHREAD_COUNT"
  echo "POCL_MEMORY_LIMIT=$POCL_MEMORY_LIMIT"
  exit 0
fi

# The kernel caches baked into the image are read-only (and may sit under a read-only root file
# system): copy each into its writable folder once (PoCL's POCL_CACHE_DIR, clshade's program
# binaries CLSHADE_CL_BINARY_CACHE), so the first request pays no compile.
seed_cache() {  # seed_cache SEED DIR: DIR gets SEED's files when DIR is set (not off) and empty
  case "$2" in '' | off | 0) return 0 ;; esac
  mkdir -p "$2"
  if [ -d "$1" ] && [ -z "$(ls -A "$2" 2>/dev/null)" ]; then
    cp -R "$1/." "$2/"
  fi
}
seed_cache "${CLSHADE_POCL_SEED:-/opt/clshade/pocl-cache}" "${POCL_CACHE_DIR:-}"
seed_cache "${CLSHADE_CL_BINARY_SEED:-/opt/clshade/cl-binaries}" "${CLSHADE_CL_BINARY_CACHE:-}"

echo "clshade-entrypoint: cpus $cpus (limit ${milli:-none} millicores, $online_cpus online), memory" \
  "${mem} MiB -> CLSHADE_WORKERS=$CLSHADE_WORKERS POCL_MAX_PTHREAD_COUNT=$POCL_MAX_PTHREAD_COUNT" \
  "POCL_MEMORY_LIMIT=$POCL_MEMORY_LIMIT" >&2

# Flags (or nothing) go to the server; any other command runs as given (e.g. `clshade info`).
case "${1:-}" in
  '' | -*) exec "$server" "$@" ;;
  *) exec "$@" ;;
esac
