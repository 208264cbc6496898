# The two images docker/compose.yaml and docker/k8s/redis.yaml take from a registry (redis, nginx),
# built instead from Debian bookworm's own packages, for machines without a registry: CI runs the
# compose file and the manifests with these (tests/deploy/fleet.sh; docs/deploy.md, "Compose and
# kube play in CI"). Each behaves as the official image does where the shipped files rely on it:
#   redis: uid/gid 999, data in /data, arguments that start with "-" go to redis-server
#          (the manifest passes only args:), any other command runs as given (compose's command:);
#          plus netcat, since podman runs a tcpSocket probe as `nc -z` inside the container
#   lb:    nginx in the foreground with /etc/nginx/nginx.conf, curl for the health check
#   podman build -f docker/services.Dockerfile --target redis -t clshade-redis .
# Debian has Redis 7.0 (as the official tag the shipped files name) and nginx 1.22 (they name 1.26;
# docker/nginx.conf uses nothing newer than 1.22, and tests/deploy/static.sh runs nginx -t on 1.22).

FROM debian:bookworm-slim AS redis
# The user first, with the official image's ids, so the package's postinst reuses it. policy-rc.d:
# no package may start its service while the image is built.
RUN groupadd --system --gid 999 redis \
 && useradd --system --uid 999 --gid 999 --home-dir /data --no-create-home --shell /usr/sbin/nologin redis \
 && printf '#!/bin/sh\nexit 101\n' > /usr/sbin/policy-rc.d && chmod 0755 /usr/sbin/policy-rc.d \
 && apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends redis-server netcat-openbsd \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/archives/*.deb /usr/sbin/policy-rc.d \
 && mkdir -p /data && chown redis:redis /data
WORKDIR /data
VOLUME ["/data"]
USER redis
EXPOSE 6379
ENTRYPOINT ["/bin/sh", "-c", "case \"${1:-}\" in ''|-*) exec redis-server \"$@\" ;; *) exec \"$@\" ;; esac", "redis-entrypoint"]
CMD []

FROM debian:bookworm-slim AS lb
RUN printf '#!/bin/sh\nexit 101\n' > /usr/sbin/policy-rc.d && chmod 0755 /usr/sbin/policy-rc.d \
 && apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends nginx-light curl \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/archives/*.deb /usr/sbin/policy-rc.d /etc/nginx/sites-enabled/*
EXPOSE 8080 8443
STOPSIGNAL SIGQUIT
CMD ["nginx", "-g", "daemon off;"]
