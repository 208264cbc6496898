#!/usr/bin/env bash
# TLS at the proxy, on loopback: a throwaway CA and certificate made with the openssl CLI at test
# time, docker/nginx.conf rendered with them (tests/deploy/nginx_conf.py) in front of two
# clshade-server replicas that require API keys: T with --trusted-proxies 127.0.0.1/32, U without.
# Checks: HTTPS end to end with a key (curl --cacert, Basic in the URL, the CLI with --cacert, a
# render); the certificate is really verified; plain HTTP is refused (403 https_required) and never
# reaches a replica; X-Forwarded-For/-Proto set by nginx are believed by T only (/v1/info "client",
# the request log, the failed-attempt log), and a client's own X-Forwarded-* do not count.
# The client side binds 127.0.0.2, so "the client's address" differs from nginx's (127.0.0.1).
# Usage: tests/deploy/tls.sh BUILD_DIR   (BUILD_DIR holds server/clshade-server, client/clshade)
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
source "$HERE/lib.sh"
BUILD=$(cd "${1:?usage: tls.sh BUILD_DIR}" && pwd)
SERVER=$BUILD/server/clshade-server
CLI=$BUILD/client/clshade
BACKEND=${CLSHADE_DEPLOY_BACKEND:-auto}
[ -x "$SERVER" ] || die "$SERVER not built"
[ -x "$CLI" ] || die "$CLI not built"
for tool in nginx curl openssl setsid; do command -v $tool >/dev/null || die "$tool missing (scripts/install-deps.sh)"; done

WORK=$(mktemp -d /tmp/clshade-deploy-tls.XXXXXX)
chmod 755 "$WORK"  # nginx workers (user nobody when run as root) write their temp files below it
ok=0
on_exit() {
  cleanup_bg
  if [ "$ok" != 1 ]; then
    for f in "$WORK"/t.log "$WORK"/u.log "$WORK"/nginx-t/error.log "$WORK"/nginx-u/error.log; do
      [ -f "$f" ] && { echo "---- tail of ${f#"$WORK"/}"; tail -n 25 "$f"; }
    done
  fi
  rm -rf "$WORK"
}
trap on_exit EXIT
trap 'exit 1' INT TERM

make_tls "$WORK/tls"
export CACERT=$WORK/tls/ca.crt
log "throwaway CA and certificate for localhost/127.0.0.1: $(openssl x509 -in "$WORK/tls/tls.crt" -noout -subject)"

KEY=$(openssl rand -hex 32)
printf '%s\n' "$KEY" > "$WORK/key.txt"
printf '[{"tenant": "tls-test", "key": "sha256:%s", "role": "user"}]\n' \
  "$(printf %s "$KEY" | sha256sum | cut -d' ' -f1)" > "$WORK/keys.json"
AUTH=(-H "Authorization: Bearer $KEY")

# start_server NAME FLAGS...: a replica on a free loopback port; sets <NAME>_PID/_PORT.
start_server() {
  local name=$1; shift
  start_bg "$WORK/$name.log" "$SERVER" --listen 127.0.0.1:0 --port-file "$WORK/$name.port" --store "$WORK/store" \
    --workers 1 --backend "$BACKEND" --api-keys "$WORK/keys.json" --grace-s 5 "$@"
  printf -v "${name}_PID" %s "$BG_PID"
  wait_file "$WORK/$name.port" 60 || die "replica $name wrote no port file (see its log)"
  printf -v "${name}_PORT" %s "$(cat "$WORK/$name.port")"
}
start_server t --trusted-proxies 127.0.0.1/32
start_server u

# start_nginx NAME UPSTREAM_PORT: docker/nginx.conf rendered for loopback; sets <NAME>_PLAIN/_TLS.
start_nginx() {
  local name=$1 upstream=$2 plain tls
  plain=$(free_port)
  tls=$(free_port)
  mkdir -p "$WORK/nginx-$name"
  /usr/bin/python3 "$HERE/nginx_conf.py" "$ROOT/docker/nginx.conf" --listen "127.0.0.1:$plain" \
    --listen-tls "127.0.0.1:$tls" --tls-cert "$WORK/tls/tls.crt" --tls-key "$WORK/tls/tls.key" \
    --upstream "127.0.0.1:$upstream" --prefix "$WORK/nginx-$name" -o "$WORK/nginx-$name/nginx.conf"
  start_bg "$WORK/nginx-$name/stdout.log" nginx -p "$WORK/nginx-$name" -c "$WORK/nginx-$name/nginx.conf" \
    -e "$WORK/nginx-$name/error.log" -g 'daemon off;'
  printf -v "${name}_PLAIN" %s "$plain"
  printf -v "${name}_TLS" %s "$tls"
}
start_nginx t "$t_PORT"
start_nginx u "$u_PORT"
T=https://127.0.0.1:$t_TLS
U=https://127.0.0.1:$u_TLS
wait_http "$T/nginx-healthz" 20 || die "nginx (T) does not answer over TLS"
wait_http "$U/nginx-healthz" 20 || die "nginx (U) does not answer over TLS"
wait_http "$T/readyz" 180 || die "replica T not ready through nginx"
wait_http "$U/readyz" 180 || die "replica U not ready through nginx"
log "replica T 127.0.0.1:$t_PORT (--trusted-proxies 127.0.0.1/32) behind $T; U 127.0.0.1:$u_PORT behind $U"

# json_field FILE EXPR: a field of a JSON file, as Python prints it (EXPR indexes j).
json_field() { /usr/bin/python3 -c "import json,sys; j=json.load(open(sys.argv[1])); print($2)" "$1"; }
# get CODE_VAR URL CURL_ARGS...: GET with curl --cacert; the body goes to $WORK/body, the headers to $WORK/headers.
get() {
  local var=$1 url=$2; shift 2
  printf -v "$var" %s "$(curl -sS --max-time 20 --cacert "$CACERT" -o "$WORK/body" -D "$WORK/headers" \
    -w '%{http_code}' "$@" "$url")"
}

log "HTTPS with a key: curl --cacert, Bearer and Basic in the URL"
get code "$T/v1/info" "${AUTH[@]}"
[ "$code" = 200 ] || die "GET /v1/info over TLS with the key: HTTP $code $(head -c 300 "$WORK/body")"
[ "$(json_field "$WORK/body" 'j["auth"]["tenant"], j["auth"]["mode"]')" = "tls-test api_keys" ] \
  || die "/v1/info over TLS names another caller: $(json_field "$WORK/body" 'j["auth"]')"
grep -qi '^strict-transport-security: max-age=' "$WORK/headers" || die "no Strict-Transport-Security header over TLS"
get code "https://clshade:$KEY@127.0.0.1:$t_TLS/v1/info"
[ "$code" = 200 ] || die "Basic with the key as the URL's password over TLS: HTTP $code"
get code "$T/v1/info"
[ "$code" = 401 ] || die "GET /v1/info over TLS without a key: HTTP $code, want 401"
grep -qi '^www-authenticate: Bearer' "$WORK/headers" || die "the 401 over TLS has no WWW-Authenticate: Bearer"
get code "$T/v1/info" -H "Authorization: Bearer ${KEY:0:32}"
[ "$code" = 401 ] || die "a truncated key over TLS: HTTP $code, want 401"

log "the certificate is verified: without the test CA curl refuses it (exit 60)"
rc=0
curl -sS --max-time 10 -o /dev/null "${AUTH[@]}" "$T/v1/info" 2>"$WORK/curl.err" || rc=$?
[ "$rc" = 60 ] || die "curl without --cacert: exit $rc (want 60, certificate not trusted): $(cat "$WORK/curl.err")"

log "the CLI over HTTPS: --cacert and --api-key-file; info, then a render through nginx"
"$CLI" --server "$T" --cacert "$CACERT" --api-key-file "$WORK/key.txt" info > "$WORK/cli-info.txt" \
  || die "clshade --server $T --cacert ... info failed"
rc=0
"$CLI" --server "$T" --api-key-file "$WORK/key.txt" info > /dev/null 2>"$WORK/cli.err" || rc=$?
[ "$rc" = 1 ] || die "the CLI without --cacert: exit $rc (want 1, certificate not trusted)"
mkdir -p "$WORK/meshes"
"$CLI" gen torus -o "$WORK/meshes/torus.ply" >/dev/null
"$CLI" gen sphere --radius 0.6 -o "$WORK/meshes/sphere.ply" >/dev/null
"$CLI" gen plane --size 12 -o "$WORK/meshes/ground.ply" >/dev/null
/usr/bin/python3 - "$ROOT/scenes/sample.json" "$WORK/small.json" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
s["width"], s["height"] = 160, 120
json.dump(s, open(sys.argv[2], "w"))
EOF
timeout 120 "$CLI" --server "$T" --cacert "$CACERT" --api-key-file "$WORK/key.txt" render "$WORK/small.json" \
  -o "$WORK/small.exr" --mesh torus="$WORK/meshes/torus.ply" --mesh sphere="$WORK/meshes/sphere.ply" \
  --mesh ground="$WORK/meshes/ground.ply" || die "CLI render over TLS failed"
command -v exrheader >/dev/null && check_exr "$WORK/small.exr" 160 120
log "CLI render over TLS: $(stat -c %s "$WORK/small.exr") bytes of EXR"

log "plain HTTP is refused by nginx (403 https_required) and never reaches a replica"
seen_before=$(grep -c '"route":"/v1/info"' "$WORK/t.log" || true)
for path in /v1/info /v1/jobs /healthz; do
  code=$(curl -sS --max-time 10 -o "$WORK/body" -w '%{http_code}' "${AUTH[@]}" "http://127.0.0.1:$t_PLAIN$path")
  [ "$code" = 403 ] || die "plain HTTP GET $path: HTTP $code, want 403"
  [ "$(json_field "$WORK/body" 'j["error"]')" = https_required ] || die "plain HTTP GET $path: body $(cat "$WORK/body")"
done
code=$(curl -sS --max-time 10 -o "$WORK/body" -w '%{http_code}' "${AUTH[@]}" -X POST -H 'Content-Type: application/json' \
  --data-binary "@$WORK/small.json" "http://127.0.0.1:$t_PLAIN/v1/render")
[ "$code" = 403 ] || die "plain HTTP POST /v1/render: HTTP $code, want 403"
code=$(curl -sS --max-time 10 -o /dev/null -w '%{http_code}' "http://127.0.0.1:$t_PLAIN/nginx-healthz")
[ "$code" = 200 ] || die "plain HTTP /nginx-healthz (the balancer's liveness): HTTP $code, want 200"
sleep 0.3
[ "$(grep -c '"route":"/v1/info"' "$WORK/t.log" || true)" = "$seen_before" ] \
  || die "a plain-HTTP request reached replica T"
grep -q "\"GET /v1/info HTTP/1.1\" 403 .*upstream=- " "$WORK/nginx-t/access.log" \
  || die "nginx's access log shows no unproxied 403 for plain HTTP"

log "X-Forwarded-For/-Proto: believed from nginx by T (--trusted-proxies), not by U"
# client_of URL CURL_ARGS...: "address scheme" of /v1/info's "client", called from 127.0.0.2.
client_of() {
  local url=$1 code; shift
  code=$(curl -sS --max-time 20 --cacert "$CACERT" --interface 127.0.0.2 -o "$WORK/body" -w '%{http_code}' \
    "${AUTH[@]}" "$@" "$url/v1/info")
  [ "$code" = 200 ] || die "GET $url/v1/info from 127.0.0.2: HTTP $code"
  json_field "$WORK/body" 'j["client"]["address"] + " " + j["client"]["scheme"]'
}
expect_client() {
  local what=$1 want=$2 got=$3
  [ "$got" = "$want" ] || die "$what: /v1/info says the client is '$got', want '$want'"
  echo "  $what: $got"
}
expect_client "T through nginx" "127.0.0.2 https" "$(client_of "$T")"
expect_client "T through nginx, client sends its own X-Forwarded-*" "127.0.0.2 https" \
  "$(client_of "$T" -H 'X-Forwarded-For: 203.0.113.7' -H 'X-Forwarded-Proto: http')"
expect_client "U through nginx (no --trusted-proxies)" "127.0.0.1 http" "$(client_of "$U")"
expect_client "T directly from 127.0.0.2 with X-Forwarded-* (peer not trusted)" "127.0.0.2 http" \
  "$(client_of "http://127.0.0.1:$t_PORT" -H 'X-Forwarded-For: 203.0.113.7' -H 'X-Forwarded-Proto: https')"

log "the logs name the same client: T's request log and failed-attempt log say 127.0.0.2, U's 127.0.0.1"
curl -sS --max-time 10 --cacert "$CACERT" --interface 127.0.0.2 -o /dev/null -H "Authorization: Bearer wrong" "$T/v1/info"
curl -sS --max-time 10 --cacert "$CACERT" --interface 127.0.0.2 -o /dev/null -H "Authorization: Bearer wrong" "$U/v1/info"
sleep 0.3
grep -q '"client":"127.0.0.2".*"route":"/v1/info"' "$WORK/t.log" || die "T's request log has no line with client 127.0.0.2"
grep -q '"event":"auth_failed".*"remote":"127.0.0.2"' "$WORK/t.log" || die "T's failed-attempt log does not name 127.0.0.2"
grep -q '"event":"auth_failed".*"remote":"127.0.0.1"' "$WORK/u.log" || die "U's failed-attempt log does not name nginx (127.0.0.1)"
grep -q '"remote":"127.0.0.2"' "$WORK/u.log" && die "U's log names 127.0.0.2: it believed X-Forwarded-For"
ok=1
log "TLS checks passed"
