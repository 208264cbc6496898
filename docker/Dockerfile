# clshade-server image. Stages: build (the project's own install script, Release build, unit tests),
# runtime-base (bookworm-slim, PoCL and only the runtime libraries), then two final targets:
# runtime (default; binaries from the build stage) and runtime-prebuilt (binaries from prebuilt/ in the
# context, built on a Debian bookworm host; CI uses it to skip a second build; see docs/deploy.md).
#   podman build -f docker/Dockerfile -t clshade .            (or docker build, same arguments)

FROM debian:bookworm-slim AS build
ARG JOBS=2
WORKDIR /src
# Dependencies first, so this layer is cached while the sources change.
COPY scripts/install-deps.sh scripts/install-deps.sh
RUN CLSHADE_DEPS_OPS=0 bash scripts/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . .
# Warnings are gated by CI's -Werror build (preset ci); -O3 adds false positives, so not here.
RUN cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release -DCLSHADE_BUILD_BENCH=OFF \
 && cmake --build /build -j "$JOBS" \
 && ctest --test-dir /build -L unit --output-on-failure --no-tests=error -j "$JOBS" \
 && mkdir -p /out \
 && cp /build/server/clshade-server /build/client/clshade /out/ \
 && strip --strip-debug /out/*

FROM debian:bookworm-slim AS runtime-base
# PoCL (OpenCL on the CPU; it pulls in the LLVM/clang libraries it compiles kernels with) and the
# shared libraries the two binaries link, nothing else; curl is for HEALTHCHECK only. The final
# stages fail the build if a library is missing (ldd), so this list cannot silently fall behind.
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      pocl-opencl-icd ocl-icd-libopencl1 \
      libopenexr-3-1-30 libimath-3-1-29 libdeflate0 libisal2 libpng16-16 libjpeg62-turbo zlib1g libtinygltf2d libtinyobjloader2rc10 \
      libcpp-httplib0.11 libssl3 libbrotli1 libhiredis0.14 libtiff6 \
      curl \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/archives/*.deb \
 && useradd --system --uid 10001 --user-group --home-dir /var/lib/clshade --shell /usr/sbin/nologin clshade \
 && mkdir -p /var/lib/clshade/store /var/cache/clshade/pocl /var/cache/clshade/cl-binaries \
      /opt/clshade/pocl-cache /opt/clshade/cl-binaries \
 && chown -R clshade:clshade /var/lib/clshade /var/cache/clshade /opt/clshade/pocl-cache /opt/clshade/cl-binaries
COPY docker/entrypoint.sh /usr/local/bin/clshade-entrypoint
COPY docker/warm-kernels.sh /usr/local/bin/clshade-warm-kernels
RUN chmod 0755 /usr/local/bin/clshade-entrypoint /usr/local/bin/clshade-warm-kernels
# The server reads CLSHADE_<FLAG> for every flag; flags given as CMD arguments win.
# CLSHADE_CL_BINARY_CACHE: clshade's own OpenCL program binaries (docs/opencl.md, "Device choice and
# start-up"), on by default here: a worker's start skips PoCL's preprocessing of every program.
# Keyed by the device (PoCL's names the CPU model), driver and sources: on another CPU the seeded
# files do not match and are rebuilt from source, never loaded.
ENV CLSHADE_LISTEN=0.0.0.0:8080 \
    CLSHADE_STORE=/var/lib/clshade/store \
    POCL_CACHE_DIR=/var/cache/clshade/pocl \
    CLSHADE_CL_BINARY_CACHE=/var/cache/clshade/cl-binaries
WORKDIR /var/lib/clshade
EXPOSE 8080
VOLUME ["/var/lib/clshade/store"]
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=10s --timeout=3s --start-period=120s --retries=3 \
  CMD curl -fsS --max-time 2 "http://127.0.0.1:${CLSHADE_LISTEN##*:}/healthz" >/dev/null || exit 1

# Both final targets end with the same steps (Dockerfile has no include): binaries in place, every
# library resolved, then the server started once as the service user to build and warm its kernels
# into the seed caches the entrypoint copies into POCL_CACHE_DIR and CLSHADE_CL_BINARY_CACHE (both
# are keyed by device, so on a different CPU model the kernels are compiled at start-up instead).
FROM runtime-base AS runtime-prebuilt
COPY prebuilt/clshade-server prebuilt/clshade /usr/local/bin/
RUN ! ldd /usr/local/bin/clshade-server /usr/local/bin/clshade | grep "not found"
USER clshade
RUN POCL_CACHE_DIR=/opt/clshade/pocl-cache CLSHADE_CL_BINARY_CACHE=/opt/clshade/cl-binaries clshade-warm-kernels
ENTRYPOINT ["/usr/local/bin/clshade-entrypoint"]
CMD []

FROM runtime-base AS runtime
COPY --from=build /out/clshade-server /out/clshade /usr/local/bin/
RUN ! ldd /usr/local/bin/clshade-server /usr/local/bin/clshade | grep "not found"
USER clshade
RUN POCL_CACHE_DIR=/opt/clshade/pocl-cache CLSHADE_CL_BINARY_CACHE=/opt/clshade/cl-binaries clshade-warm-kernels
ENTRYPOINT ["/usr/local/bin/clshade-entrypoint"]
CMD []
