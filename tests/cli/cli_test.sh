#!/usr/bin/env bash
# The CLI as a user runs it: gen, render, preview, exit codes and messages.
# usage: cli_test.sh PATH/TO/clshade SOURCE_DIR [PATH/TO/clshade-server]
set -u
CLI=$1
SRC=$2
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
fail=0
check() {  # check NAME EXPECTED_RC COMMAND...   (stdout+stderr in $T/out)
  local name=$1 want=$2
  shift 2
  "$@" >"$T/out" 2>&1
  local rc=$?
  if [ "$rc" -ne "$want" ]; then
    echo "FAIL $name: exit $rc, expected $want"; sed 's/^/  | /' "$T/out" | head -20; fail=$((fail + 1))
  else
    echo "ok   $name"
  fi
}
expect_text() {  # expect_text NAME TEXT  (in $T/out)
  if ! grep -qF -- "$2" "$T/out"; then echo "FAIL $1: output lacks '$2'"; sed 's/^/  | /' "$T/out" | head; fail=$((fail + 1)); fi
}

check help 0 "$CLI" --help
expect_text help "render SCENE.json -o OUT.exr"
check render-help 0 "$CLI" render --help
expect_text render-help "--mesh NAME=PATH"
check no-command 2 "$CLI"
check unknown-command 2 "$CLI" frobnicate

check gen-torus 0 "$CLI" gen torus -o "$T/torus.ply"
check gen-sphere 0 "$CLI" gen sphere --radius 0.6 -o "$T/sphere.obj"
check gen-plane 0 "$CLI" gen plane --size 12 -o "$T/ground.ply"
check gen-bad 2 "$CLI" gen teapot -o "$T/x.ply"

MESHES=(--mesh "torus=$T/torus.ply" --mesh "sphere=$T/sphere.obj" --mesh "ground=$T/ground.ply")
check render-sample 0 "$CLI" render "$SRC/scenes/sample.json" -o "$T/out.exr" "${MESHES[@]}" --backend reference
expect_text render-sample "wrote $T/out.exr"
[ -s "$T/out.exr" ] || { echo "FAIL render-sample: no EXR"; fail=$((fail + 1)); }
if command -v exrheader >/dev/null; then
  check exrheader 0 exrheader "$T/out.exr"
  expect_text exrheader "worldToNDC"
  expect_text exrheader "clshade/backend"
fi
check preview 0 "$CLI" preview "$T/out.exr" -o "$T/out.png" --exposure 0.5
head -c 8 "$T/out.png" | od -An -tx1 | grep -q "89 50 4e 47" || { echo "FAIL preview: not a PNG"; fail=$((fail + 1)); }

# Bad requests: exit 2 with the JSON path / file line in the message.
echo '{"width": 0, "height": 10}' >"$T/bad.json"
check bad-width 2 "$CLI" render "$T/bad.json" -o "$T/bad.exr" --backend reference
expect_text bad-width "/width"
sed 's/"part:torus"/"part:nosuch"/' "$SRC/scenes/sample.json" >"$T/nopart.json"
check missing-part 2 "$CLI" render "$T/nopart.json" -o "$T/x.exr" "${MESHES[@]}" --backend reference
expect_text missing-part "/mesh"
printf 'v 0 0 0\nv 1 0 0\nf 1 2 7\n' >"$T/bad.obj"
check bad-mesh 2 "$CLI" render "$SRC/scenes/sample.json" -o "$T/x.exr" --mesh "torus=$T/bad.obj" \
  --mesh "sphere=$T/sphere.obj" --mesh "ground=$T/ground.ply" --backend reference
expect_text bad-mesh "line 3"
printf 'v 0 0 0 1 0 0\nv 1 0 0 0 nan 0\nv 0 1 0 0 0 1\nf 1 2 3\n' >"$T/nan_colour.obj"
check bad-vertex-colour 2 "$CLI" render "$SRC/scenes/sample.json" -o "$T/x.exr" --mesh "torus=$T/nan_colour.obj" \
  --mesh "sphere=$T/sphere.obj" --mesh "ground=$T/ground.ply" --backend reference
expect_text bad-vertex-colour "line 2"
printf 'v 0 0 0 1 0 0\nv 1 0 0\nv 0 1 0 0 0 1\nf 1 2 3\n' >"$T/some_colours.obj"
check partial-vertex-colours 2 "$CLI" render "$SRC/scenes/sample.json" -o "$T/x.exr" --mesh "torus=$T/some_colours.obj" \
  --mesh "sphere=$T/sphere.obj" --mesh "ground=$T/ground.ply" --backend reference
expect_text partial-vertex-colours "vertex colours on some 'v' lines only"
# An OBJ's mtllib / map_Kd files are read next to it only: a path out of its folder is exit 2, named.
mkdir -p "$T/objdir"
printf 'newmtl a\nKd 1 0 0\n' >"$T/outside.mtl"
printf 'mtllib ../outside.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nusemtl a\nf 1/1 2/1 3/1\n' >"$T/objdir/tri.obj"
check mtl-outside-folder 2 "$CLI" render "$SRC/scenes/sample.json" -o "$T/x.exr" --mesh "torus=$T/objdir/tri.obj" \
  --mesh "sphere=$T/sphere.obj" --mesh "ground=$T/ground.ply" --backend reference
expect_text mtl-outside-folder "mtllib '../outside.mtl': '../outside.mtl' leaves the mesh file's folder"
printf 'newmtl a\nmap_Kd missing.png\n' >"$T/objdir/m.mtl"
sed 's|../outside.mtl|m.mtl|' "$T/objdir/tri.obj" >"$T/objdir/tri2.obj"
check map-kd-missing 2 "$CLI" render "$SRC/scenes/sample.json" -o "$T/x.exr" --mesh "torus=$T/objdir/tri2.obj" \
  --mesh "sphere=$T/sphere.obj" --mesh "ground=$T/ground.ply" --backend reference
expect_text map-kd-missing "map_Kd 'missing.png': cannot open 'missing.png'"
check texture-flag-bad 2 "$CLI" render "$SRC/scenes/sample.json" -o "$T/x.exr" "${MESHES[@]}" --texture oops \
  --backend reference
expect_text texture-flag-bad "--texture: expected NAME=PATH"
# A vertex-coloured mesh renders (both channels of colour and albedo come back).
printf 'v -1 -1 0 1 0 0\nv 1 -1 0 0 1 0\nv 0 1 0 0 0 1\nf 1 2 3\n' >"$T/rgb.obj"
check vertex-colours 0 "$CLI" render "$SRC/scenes/sample.json" -o "$T/rgb.exr" --mesh "torus=$T/rgb.obj" \
  --mesh "sphere=$T/sphere.obj" --mesh "ground=$T/ground.ply" --backend reference
# The program-binary cache is on by default in a per-user folder: the first OpenCL start writes it,
# the next loads every program from it; --cl-binary-cache off (or CLSHADE_CL_BINARY_CACHE=off) builds
# from source and writes nothing. Skipped without an OpenCL device (the reference has no programs).
if "$CLI" devices 2>/dev/null | grep -q '^[0-9]*:[0-9]'; then
  sed 's/"width": 640/"width": 64/; s/"height": 480/"height": 48/' "$SRC/scenes/sample.json" >"$T/small.json"
  check binary-cache-cold 0 env -u CLSHADE_CL_BINARY_CACHE XDG_CACHE_HOME="$T/xdg" \
    "$CLI" render "$T/small.json" -o "$T/cl.exr" "${MESHES[@]}" --backend opencl
  expect_text binary-cache-cold " 0 of "
  ls "$T/xdg/clshade/cl-binaries/"*.bin >/dev/null 2>&1 || { echo "FAIL binary-cache-cold: nothing in $T/xdg/clshade/cl-binaries"; fail=$((fail + 1)); }
  check binary-cache-warm 0 env -u CLSHADE_CL_BINARY_CACHE XDG_CACHE_HOME="$T/xdg" \
    "$CLI" render "$T/small.json" -o "$T/cl.exr" "${MESHES[@]}" --backend opencl
  grep -qE ' ([1-9][0-9]*) of \1 programs from the binary cache' "$T/out" ||
    { echo "FAIL binary-cache-warm: not every program from the cache"; sed 's/^/  | /' "$T/out" | head -5; fail=$((fail + 1)); }
  check binary-cache-off 0 env XDG_CACHE_HOME="$T/xdg-off" \
    "$CLI" render "$T/small.json" -o "$T/cl.exr" "${MESHES[@]}" --backend opencl --cl-binary-cache off
  expect_text binary-cache-off " 0 of "
  [ ! -e "$T/xdg-off/clshade" ] || { echo "FAIL binary-cache-off: wrote $T/xdg-off/clshade"; fail=$((fail + 1)); }
else
  echo "skip binary-cache: no OpenCL device"
fi
check missing-output 2 "$CLI" render "$SRC/scenes/sample.json"
check unreadable-exr 1 "$CLI" preview "$T/nonexistent.exr" -o "$T/y.png"

# Remote mode with a glTF scene (needs SERVER, the third argument): the file goes up to /v1/scenes
# and renders by a wrapper carrying --size / --camera / --channels; a bad option is the server's
# 400 naming its path (exit 2). The glTF is written here: a quad in two primitives with two
# materials, and two cameras.
SERVER=${3:-}
if [ -n "$SERVER" ] && [ -x "$SERVER" ] && command -v python3 >/dev/null && command -v curl >/dev/null; then
  python3 - "$T/two.gltf" <<'PY'
import base64, json, struct, sys
pos = [-1, -1, 0, 1, -1, 0, 1, 1, 0, -1, 1, 0]
idx = [0, 1, 2, 0, 2, 3]
data = struct.pack("<12f", *pos) + struct.pack("<6H", *idx) + b"\0\0"
doc = {"asset": {"version": "2.0"}, "scenes": [{"nodes": [0, 1, 2]}],
       "nodes": [{"mesh": 0}, {"camera": 0, "translation": [0, 0, 3]}, {"camera": 0, "translation": [0.5, 0, 4]}],
       "cameras": [{"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.1}}],
       "buffers": [{"byteLength": len(data), "uri": "data:application/octet-stream;base64," + base64.b64encode(data).decode()}],
       "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48}, {"buffer": 0, "byteOffset": 48, "byteLength": 12}],
       "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [-1, -1, 0], "max": [1, 1, 0]},
                     {"bufferView": 1, "componentType": 5123, "count": 3, "type": "SCALAR"},
                     {"bufferView": 1, "byteOffset": 6, "componentType": 5123, "count": 3, "type": "SCALAR"}],
       "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [1, 0, 0, 1], "metallicFactor": 0}},
                     {"pbrMetallicRoughness": {"baseColorFactor": [0, 0, 1, 1], "metallicFactor": 0}}],
       "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "material": 0},
                                  {"attributes": {"POSITION": 0}, "indices": 2, "material": 1}]}]}
json.dump(doc, open(sys.argv[1], "w"))
PY
  "$SERVER" --listen 127.0.0.1:0 --port-file "$T/port" --store "$T/store" --workers 1 --backend reference \
    >"$T/server.log" 2>&1 &
  SERVER_PID=$!
  trap 'kill -TERM $SERVER_PID 2>/dev/null; wait $SERVER_PID 2>/dev/null; rm -rf "$T"' EXIT
  for _ in $(seq 1 300); do [ -s "$T/port" ] && break; sleep 0.1; done
  URL="http://127.0.0.1:$(cat "$T/port" 2>/dev/null)"
  for _ in $(seq 1 300); do curl -sf "$URL/readyz" >/dev/null && break; sleep 0.1; done
  check remote-gltf 0 "$CLI" --server "$URL" render "$T/two.gltf" -o "$T/remote.exr" --size 32x24 --camera 1 \
    --channels rgba,id
  expect_text remote-gltf "uploaded $T/two.gltf as sha256:"
  expect_text remote-gltf "wrote $T/remote.exr"
  if command -v exrheader >/dev/null; then
    check remote-gltf-exr 0 exrheader "$T/remote.exr"
    expect_text remote-gltf-exr "dataWindow (type box2i): (0 0) - (31 23)"
    expect_text remote-gltf-exr "id, 32-bit unsigned integer"
  fi
  check remote-gltf-camera 2 "$CLI" --server "$URL" render "$T/two.gltf" -o "$T/x.exr" --camera 7
  expect_text remote-gltf-camera "/gltf_camera"
  check remote-gltf-mesh-flag 2 "$CLI" --server "$URL" render "$T/two.gltf" -o "$T/x.exr" --mesh "a=$T/rgb.obj"
  # An OBJ naming an mtllib goes up as it is, and the CLI says the server will ignore its materials.
  printf 'mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl a\nf 1 2 3\n' >"$T/mtl.obj"
  check remote-obj-mtllib 0 "$CLI" --server "$URL" upload "$T/mtl.obj"
  expect_text remote-obj-mtllib "names an mtllib: a server ignores OBJ materials"
  check remote-obj-plain 0 "$CLI" --server "$URL" upload "$T/rgb.obj"
  if grep -q "mtllib" "$T/out"; then echo "FAIL remote-obj-plain: warned without an mtllib"; fail=$((fail + 1)); fi
  check remote-json-size 2 "$CLI" --server "$URL" render "$SRC/scenes/sample.json" -o "$T/x.exr" --size 8x8
  check remote-gltf-job 0 "$CLI" --server "$URL" submit "$T/two.gltf" --wait -q -o "$T/job.exr" --size 16x12
  [ -s "$T/job.exr" ] || { echo "FAIL remote-gltf-job: no EXR"; fail=$((fail + 1)); }
else
  echo "skip remote-gltf: no clshade-server given (third argument), or no python3 / curl"
fi

if [ "$fail" -eq 0 ]; then echo "cli_test: all checks passed"; else echo "cli_test: $fail check(s) failed"; fi
[ "$fail" -eq 0 ]
