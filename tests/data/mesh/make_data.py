#!/usr/bin/env python3
"""Writes the binary mesh fixtures of tests/mesh/mesh_test.cpp (also the fuzz seed corpus).

The shape is a square pyramid: base (0,0,0) (1,0,0) (1,0,1) (0,0,1), apex (0.5,1,0.5); base quad
0 1 2 3 (normal -y) and sides 0 4 1, 1 4 2, 2 4 3, 3 4 0, counter-clockwise seen from outside.
Run from anywhere: python3 tests/data/mesh/make_data.py
"""
import base64, json, os, struct

HERE = os.path.dirname(os.path.abspath(__file__))
P = [(0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1), (0.5, 1, 0.5)]
FACES = [(0, 1, 2, 3), (0, 4, 1), (1, 4, 2), (2, 4, 3), (3, 4, 0)]
N = [(0, -1, 0)] * 4 + [(0, 1, 0)]  # deliberately simple per-vertex normals


def write(name, data):
    with open(os.path.join(HERE, name), "wb") as f:
        f.write(data)


def ply_binary(endian):
    e = "<" if endian == "little" else ">"
    head = ("ply\nformat binary_%s_endian 1.0\ncomment pyramid with extra properties\n"
            "element vertex 5\nproperty double x\nproperty double y\nproperty double z\n"
            "property uchar red\nproperty float nx\nproperty float ny\nproperty float nz\n"
            "element face 5\nproperty uchar flags\nproperty list ushort int vertex_indices\n"
            "element material 2\nproperty list uint uchar name\nproperty int id\n"
            "end_header\n" % endian).encode()
    body = b""
    for p, n in zip(P, N):
        body += struct.pack(e + "dddB", *p, 200) + struct.pack(e + "fff", *n)
    for f in FACES:
        body += struct.pack(e + "BH", 7, len(f)) + struct.pack(e + "i" * len(f), *f)
    for i, name in enumerate([b"stone", b"moss"]):
        body += struct.pack(e + "I", len(name)) + name + struct.pack(e + "i", i)
    return head + body


def tris():
    out = []
    for f in FACES:
        for k in range(1, len(f) - 1):
            out.append((f[0], f[k], f[k + 1]))
    return out


def stl_binary(header):
    t = tris()
    data = header.ljust(80, b" ")[:80] + struct.pack("<I", len(t))
    for a, b, c in t:
        data += struct.pack("<fff", 0, 0, 0)  # facet normal (ignored by the importer)
        for i in (a, b, c):
            data += struct.pack("<fff", *P[i])
        data += struct.pack("<H", 0)
    return data


def gltf_parts():
    """One mesh without normals (indices u16) under a node hierarchy, plus a lines primitive."""
    pos = b"".join(struct.pack("<fff", *p) for p in P)
    idx = b"".join(struct.pack("<HHH", *t) for t in tris())
    idx += b"\0" * ((4 - len(idx) % 4) % 4)
    lines = struct.pack("<HH", 0, 4)
    buf = pos + idx + lines
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        # parent: translate (10,0,0) and scale 2; child: rotate 90 degrees about +z.
        "nodes": [{"translation": [10, 0, 0], "scale": [2, 2, 2], "children": [1]},
                  {"rotation": [0, 0, 0.7071067811865476, 0.7071067811865476], "mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1},
                                   {"attributes": {"POSITION": 0}, "indices": 2, "mode": 1}]}],
        "buffers": [{"byteLength": len(buf)}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(pos)},
                        {"buffer": 0, "byteOffset": len(pos), "byteLength": 36},
                        {"buffer": 0, "byteOffset": len(pos) + len(idx), "byteLength": 4}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 5, "type": "VEC3",
                       "min": [0, 0, 0], "max": [1, 1, 1]},
                      {"bufferView": 1, "componentType": 5123, "count": 18, "type": "SCALAR"},
                      {"bufferView": 2, "componentType": 5123, "count": 2, "type": "SCALAR"}],
    }
    return doc, buf


def glb(doc, buf):
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * ((4 - len(js) % 4) % 4)
    buf = buf + b"\0" * ((4 - len(buf) % 4) % 4)
    total = 12 + 8 + len(js) + 8 + len(buf)
    return (b"glTF" + struct.pack("<II", 2, total) + struct.pack("<I", len(js)) + b"JSON" + js +
            struct.pack("<I", len(buf)) + b"BIN\0" + buf)


def main():
    write("pyramid_le.ply", ply_binary("little"))
    write("pyramid_be.ply", ply_binary("big"))
    write("pyramid_binary.stl", stl_binary(b"binary pyramid"))
    write("pyramid_solid_header.stl", stl_binary(b"solid pyramid, but binary"))
    doc, buf = gltf_parts()
    write("pyramid_hierarchy.glb", glb(doc, buf))
    # .gltf: the same document with the buffer embedded as a base64 data: URI.
    doc = json.loads(json.dumps(doc))
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(buf).decode()
    write("pyramid_embedded.gltf", json.dumps(doc, indent=1).encode())


if __name__ == "__main__":
    main()
