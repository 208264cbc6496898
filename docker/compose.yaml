# N clshade-server replicas behind nginx, sharing one volume for meshes, G-buffers and job results,
# and one Redis (AOF on its own volume) through which every replica works on every job
# (docs/deploy.md, "Jobs over Redis"). From the repository root:
#   KEY=$(openssl rand -hex 32); echo "$KEY" > docker/api-key.txt   # the key, for clients
#   printf '[{"tenant": "me", "key": "sha256:%s", "role": "admin"}]' \
#     "$(printf %s "$KEY" | sha256sum | cut -d' ' -f1)" > docker/api-keys.json   # hashes, for the servers
#   mkdir -p docker/tls   # the proxy's certificate: your own, or a self-signed one for a trial:
#   openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 365 -subj /CN=localhost \
#     -addext subjectAltName=DNS:localhost,IP:127.0.0.1 -keyout docker/tls/tls.key -out docker/tls/tls.crt
#   docker compose -p clshade -f docker/compose.yaml up -d --build   (podman-compose: the same, but
#   Debian 12's podman-compose 1.0.3 ignores the fixed subnet below: docs/deploy.md, "Compose and kube play in CI")
#   clshade --server https://127.0.0.1:8443 --cacert docker/tls/tls.crt --api-key-file docker/api-key.txt info
# Plain HTTP (port 8080) answers 403 https_required; TLS ends at nginx (docs/deploy.md, "TLS").
# Scale with `--scale server=N`, then `docker compose -p clshade -f docker/compose.yaml exec lb nginx -s reload`
# (nginx resolves the replicas at start-up). See docs/deploy.md, "Running at scale".
services:
  server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: runtime
    image: localhost/clshade:latest
    deploy:
      replicas: 3
      resources:
        limits:
          cpus: "2"
          memory: 2g
    environment:
      CLSHADE_LISTEN: 0.0.0.0:8080
      CLSHADE_STORE: /var/lib/clshade/store
      CLSHADE_GRACE_S: "30"
      # Who may call (docs/api.md, "Access"); re-read on SIGHUP (docker compose kill -s HUP server).
      CLSHADE_API_KEYS: /run/secrets/api_keys
      # lb's address on this network: its X-Forwarded-For names the client (throttle, logs).
      CLSHADE_TRUSTED_PROXIES: 172.29.88.0/24
      CLSHADE_QUEUE: redis://redis:6379/0
      # The lease after which a dead replica's task is taken over (default 3 x the render timeout).
      CLSHADE_QUEUE_LEASE_S: "60"
    secrets:
      - api_keys
    depends_on:
      redis:
        condition: service_healthy
    volumes:
      - store:/var/lib/clshade/store
    # The image is read-only; the PoCL cache and temp files live in memory (the cache needs exec:
    # PoCL loads its kernel binaries from there).
    read_only: true
    tmpfs:
      - /tmp
      - /var/cache/clshade:exec,mode=1777,size=512m
    expose:
      - "8080"
    # SIGTERM: the server stops taking work and finishes in-flight renders within --grace-s (30 s).
    stop_signal: SIGTERM
    stop_grace_period: 45s
    healthcheck:
      test: ["CMD", "curl", "-fsS", "--max-time", "2", "http://127.0.0.1:8080/readyz"]
      interval: 10s
      timeout: 3s
      start_period: 120s
      retries: 3
    restart: unless-stopped

  # Jobs, tasks and their counters. AOF with fsync on every write: a restarted Redis comes back with
  # every job and every acknowledged frame. No port on the host: only the replicas reach it.
  redis:
    image: docker.io/library/redis:7.0
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "always", "--save", "",
              "--dir", "/data", "--maxmemory-policy", "noeviction"]
    volumes:
      - redis:/data
    expose:
      - "6379"
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 5
    restart: unless-stopped

  lb:
    image: docker.io/library/nginx:1.26
    depends_on:
      server:
        condition: service_healthy
    ports:
      - "127.0.0.1:8443:8443"
      - "127.0.0.1:8080:8080"
    volumes:
      - ./nginx.conf:/etc/nginx/nginx.conf:ro
      - ./tls:/etc/nginx/tls:ro
    healthcheck:
      test: ["CMD", "curl", "-fsS", "--max-time", "2", "http://127.0.0.1:8080/nginx-healthz"]
      interval: 10s
      timeout: 3s
      retries: 3
    restart: unless-stopped

# A fixed subnet, so the servers can name the proxy they trust (CLSHADE_TRUSTED_PROXIES).
networks:
  default:
    ipam:
      config:
        - subnet: 172.29.88.0/24

volumes:
  store: {}
  redis: {}

secrets:
  api_keys:
    file: ./api-keys.json
