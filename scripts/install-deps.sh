#!/usr/bin/env bash
# Installs every Debian package clshade's build, tests and tools need, and the PyPI test tooling.
# Idempotent: packages already present are left alone; safe to run on every CI start.
# usage: scripts/install-deps.sh [--venvs BUILD_DIR]   Debian packages; with --venvs also the PyPI
#                                                       venvs of tests/api and tests/drake in BUILD_DIR
#        scripts/install-deps.sh --venv NAME BUILD_DIR  only BUILD_DIR/NAME-venv (tests/NAME/requirements.txt)
# A venv is (re)made only when it is missing or its requirements.txt changed (a hash stamp inside it):
# the Drake one is about 430 MB of downloads the first time. Tests never install anything.
set -euo pipefail
SRC=$(cd "$(dirname "$0")/.." && pwd)

venv() {  # venv NAME BUILD_DIR
  local req="$SRC/tests/$1/requirements.txt" dir="$2/$1-venv" want
  [ -f "$req" ] || { echo "install-deps: no $req" >&2; exit 2; }
  want=$(sha256sum "$req" | cut -d' ' -f1)
  if [ -x "$dir/bin/python" ] && [ "$(cat "$dir/.requirements.sha256" 2>/dev/null)" = "$want" ]; then
    return 0
  fi
  echo "install-deps: creating $dir from tests/$1/requirements.txt (PyPI)"
  mkdir -p "$2"
  python3 -m venv "$dir"
  "$dir/bin/pip" install --quiet --disable-pip-version-check -r "$req"
  echo "$want" > "$dir/.requirements.sha256"
}

VENVS_DIR=""
case "${1:-}" in
  --venv) [ $# -eq 3 ] || { echo "usage: $0 --venv NAME BUILD_DIR" >&2; exit 2; }; venv "$2" "$3"; exit 0 ;;
  --venvs) [ $# -eq 2 ] || { echo "usage: $0 --venvs BUILD_DIR" >&2; exit 2; }; VENVS_DIR=$2 ;;
  "") ;;
  *) echo "usage: $0 [--venvs BUILD_DIR] | --venv NAME BUILD_DIR" >&2; exit 2 ;;
esac

# Build and runtime libraries (redis-server: the queue tests start one on loopback).
DEB_BUILD=(
  build-essential cmake ninja-build pkg-config git ca-certificates
  clang libclang-rt-14-dev clang-format
  ocl-icd-opencl-dev opencl-c-headers opencl-clhpp-headers pocl-opencl-icd clinfo
  libglm-dev libopenexr-dev openexr
  libcpp-httplib-dev nlohmann-json3-dev
  libssl-dev openssl
  libtinygltf-dev
  libpng-dev libjpeg62-turbo-dev zlib1g-dev libdeflate-dev libisal-dev libtiff-dev
  libhiredis-dev redis-server
  googletest libgtest-dev libgmock-dev libbenchmark-dev
  python3 python3-venv python3-pip curl
)
# Deployment and scale-out checks (container image, load balancer, compose file and manifests run
# with podman-compose and podman kube play; catatonit: podman builds its pods' pause image with it,
# without a registry), and the llvmpipe comparison bench.
DEB_OPS=(
  nginx-light podman runc debootstrap uidmap fuse-overlayfs slirp4netns catatonit
  docker-compose podman-compose python3-yaml procps
  libosmesa6-dev libgl-dev mesa-utils
)

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

want=("${DEB_BUILD[@]}")
if [ "${CLSHADE_DEPS_OPS:-1}" = "1" ]; then want+=("${DEB_OPS[@]}"); fi

missing=()
for p in "${want[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -gt 0 ]; then
  echo "install-deps: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "install-deps: all Debian packages present"
fi

if [ -n "$VENVS_DIR" ]; then
  venv api "$VENVS_DIR"
  venv drake "$VENVS_DIR"
fi
