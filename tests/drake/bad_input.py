"""Bad input to POST /render (Drake's render-server route): each case must be answered with the
expected 4xx and a short text/plain body, and the server must stay up (a crashed worker is
replaced). Standard library only; tests/drake/run.sh starts the server (with --test-hooks)."""
import argparse
import hashlib
import http.client
import json
import socket
import sys

B = "clshadeTestBoundary"


def form(fields, scene=None, scene_type="model/gltf+json", boundary=B):
    out = b""
    for k, v in fields.items():
        out += f"--{boundary}\r\nContent-Disposition: form-data; name=\"{k}\"\r\n\r\n{v}\r\n".encode()
    if scene is not None:
        out += (f"--{boundary}\r\nContent-Disposition: form-data; name=\"scene\"; filename=\"s.gltf\"\r\n"
                f"Content-Type: {scene_type}\r\n\r\n").encode() + scene + b"\r\n"
    return out + f"--{boundary}--\r\n".encode()


def good_scene():
    """A one-triangle glTF with a camera node, as small as a valid scene gets."""
    import base64, struct
    pos = struct.pack("<9f", -1, -1, 0, 1, -1, 0, 0, 1, 0)
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 1]}],
           "nodes": [{"mesh": 0}, {"camera": 0, "translation": [0, 0, 3]}],
           "cameras": [{"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.01, "zfar": 10}}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
           "buffers": [{"byteLength": 36, "uri": "data:application/octet-stream;base64," + base64.b64encode(pos).decode()}],
           "bufferViews": [{"buffer": 0, "byteLength": 36}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}]}
    return json.dumps(doc).encode()


def fields_for(scene, **over):
    f = {"scene_sha256": hashlib.sha256(scene).hexdigest(), "image_type": "color", "width": "64", "height": "48",
         "near": "0.010000", "far": "10.000000", "focal_x": "50.000000", "focal_y": "50.000000",
         "fov_x": "1.0", "fov_y": "0.8", "center_x": "31.500000", "center_y": "23.500000", "submit": "Render"}
    f.update(over)
    return {k: v for k, v in f.items() if v is not None}


def post(port, body, content_type=f"multipart/form-data; boundary={B}", headers=None):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    h = {"Content-Type": content_type}
    h.update(headers or {})
    c.request("POST", "/render", body=body, headers=h)
    r = c.getresponse()
    return r.status, r.getheader("Content-Type", ""), r.read()


def huge_part(port, size=1 << 30):
    """Announces a 1 GiB scene part (Content-Length), sends its first bytes and waits for the answer."""
    s = socket.create_connection(("127.0.0.1", port), timeout=30)
    head = (f"POST /render HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary={B}\r\n"
            f"Content-Length: {size}\r\n\r\n").encode()
    s.sendall(head + f"--{B}\r\nContent-Disposition: form-data; name=\"scene\"\r\n\r\n".encode() + b"{" * 65536)
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = s.recv(65536)
        if not chunk:
            break
        data += chunk
    s.close()
    return int(data.split(b" ")[1]) if data.startswith(b"HTTP/1.1") else 0, data


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    port = ap.parse_args().port
    scene = good_scene()
    cases = [
        ("malformed multipart", f"--{B}\r\nno headers and no end".encode(), None, 400),
        ("not multipart", b'{"scene": 1}', "application/json", 415),
        ("missing field", form(fields_for(scene, focal_x=None), scene), None, 400),
        ("unknown image_type", form(fields_for(scene, image_type="normals"), scene), None, 400),
        ("width 0", form(fields_for(scene, width="0"), scene), None, 400),
        ("scene_sha256 mismatch", form(fields_for(scene, scene_sha256="0" * 64), scene), None, 400),
        ("scene is not glTF", form(fields_for(b"hello, not a glTF"), b"hello, not a glTF"), None, 422),
        ("glTF 1.0", form(fields_for(b'{"asset": {"version": "1.0"}}'), b'{"asset": {"version": "1.0"}}'), None, 422),
        ("external URI", form(fields_for(scene.replace(b"data:application/octet-stream;base64,", b"file:///etc/")),
                              scene.replace(b"data:application/octet-stream;base64,", b"file:///etc/")), None, 422),
        ("no camera node", form(fields_for(scene.replace(b'"camera": 0, ', b'')), scene.replace(b'"camera": 0, ', b'')),
         None, 400),
    ]
    failures = []
    for name, body, ctype, want in cases:
        status, rtype, text = post(port, body, ctype or f"multipart/form-data; boundary={B}")
        ok = status == want and rtype.startswith("text/plain") and 0 < len(text) < 400
        print(f"{'ok  ' if ok else 'FAIL'} {name}: {status} {rtype} {text[:160]!r}")
        if not ok:
            failures.append(name)
    status, raw = huge_part(port)
    ok = status == 413
    print(f"{'ok  ' if ok else 'FAIL'} 1 GiB scene part: {status} {raw[:200]!r}")
    if not ok:
        failures.append("1 GiB scene part")
    # A worker that dies mid-request fails that request only; the next one is served.
    status, _, text = post(port, form(fields_for(scene), scene), headers={"X-Clshade-Test-Hook": "crash"})
    status2, rtype2, png = post(port, form(fields_for(scene), scene))
    ok = status == 500 and status2 == 200 and png[:8] == b"\x89PNG\r\n\x1a\n"
    print(f"{'ok  ' if ok else 'FAIL'} crashed worker: {status} {text[:100]!r}, then {status2} {rtype2}")
    if not ok:
        failures.append("crashed worker")
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    c.request("GET", "/healthz")
    alive = c.getresponse().status == 200
    print(f"{'ok  ' if alive else 'FAIL'} server alive after all of it")
    if not alive:
        failures.append("server alive")
    if failures:
        print("bad_input: FAILED: " + ", ".join(failures))
        return 1
    print("bad_input: all cases answered as expected")
    return 0


if __name__ == "__main__":
    sys.exit(main())
