#!/usr/bin/env bash
# Installs every Debian (and PyPI test-tooling) package clshade's build, tests and tools need.
# Idempotent: packages already present are left alone; safe to run on every CI start.
set -euo pipefail

# Build and runtime libraries (redis-server: the queue tests start one on loopback).
DEB_BUILD=(
  build-essential cmake ninja-build pkg-config git ca-certificates
  clang libclang-rt-14-dev clang-format
  ocl-icd-opencl-dev opencl-c-headers opencl-clhpp-headers pocl-opencl-icd clinfo
  libglm-dev libopenexr-dev openexr
  libcpp-httplib-dev nlohmann-json3-dev
  libssl-dev openssl
  libtinygltf-dev
  libpng-dev libjpeg62-turbo-dev zlib1g-dev libdeflate-dev libtiff-dev
  libhiredis-dev redis-server
  googletest libgtest-dev libgmock-dev libbenchmark-dev
  python3 python3-venv python3-pip curl
)
# Deployment and scale-out checks (container image, load balancer), and the llvmpipe comparison bench.
DEB_OPS=(
  nginx-light podman runc debootstrap uidmap fuse-overlayfs slirp4netns
  docker-compose python3-yaml procps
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
