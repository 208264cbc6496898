"""Drives a clshade-server with Drake's own glTF render client and compares against Drake's
in-process VTK renderer (tests/drake/run.sh starts the server).

The scene is our own: a floor, a box, a sphere, a cylinder, an OBJ mesh with a texture and an OBJ
mesh with a per-geometry diffuse colour, each with its own render label. It is rendered as colour,
depth and label through MakeRenderEngineGltfClient(base_url=URL) and MakeRenderEngineVtk, by two
cameras: Drake's default intrinsics (640x480, centred) and one with fx != fy and an off-centre
principal point. Checks (exit status 1 on a failure, a report either way):
  - labels equal on every pixel that is not a silhouette pixel (one whose 3x3 neighbourhood in
    either image holds two labels); background (Drake VTK: kEmpty, a render server: kDontCare)
    counts as one class;
  - depth within DEPTH_TOL_M where both see a surface, away from silhouettes;
  - the colour of each body of the same hue (its mean over its non-silhouette pixels) within
    HUE_TOL_DEG (grey bodies: both of low saturation). The lights differ (our rig vs VTK's).
Drake's CameraInfo documents the centre of the top-left pixel as (0, 0); its VTK (and GL) engines
apply center_x, center_y as if measured from the pixel corner, half a pixel off that. clshade
follows the documentation (docs/scene.md), so the VTK ground truth is rendered with the principal
point moved by +0.5 px, which puts both on the same geometry.
"""
import argparse
import colorsys
import json
import math
import os
import struct
import sys
import time
import zlib

import numpy as np
from pydrake.all import (Box, CameraInfo, ClippingRange, ColorRenderCamera, Cylinder, DepthRange,
                         DepthRenderCamera, DiagramBuilder, GeometryInstance, ImageIo,
                         MakeRenderEngineGltfClient, MakeRenderEngineVtk, Mesh, PerceptionProperties,
                         RenderCameraCore, RenderEngineGltfClientParams, RenderEngineVtkParams,
                         RenderLabel, Rgba, RigidTransform, RollPitchYaw, SceneGraph, Sphere)

DEPTH_TOL_M = 0.003
HUE_TOL_DEG = 12.0
# The textured mesh (an OBJ whose MTL names a PNG; Drake's client sends it as a glTF with the image
# inline) is checked like every other body: its mean colour of VTK's hue.


def write_png_rgb(path, width, height, rgb_rows):
    """A minimal 8-bit RGB PNG (stdlib zlib) for the texture the OBJ names."""
    raw = b"".join(b"\x00" + bytes(row) for row in rgb_rows)
    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xffffffff)
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
    with open(path, "wb") as f:
        f.write(png)


def write_assets(folder):
    """A textured quad-box OBJ (orange/magenta checker texture) and a plain OBJ tetrahedron."""
    rows = []
    for y in range(16):
        rows.append([c for x in range(16) for c in ((255, 120, 0) if (x // 4 + y // 4) % 2 else (230, 90, 20))])
    write_png_rgb(os.path.join(folder, "checker.png"), 16, 16, rows)
    with open(os.path.join(folder, "textured.mtl"), "w") as f:
        f.write("newmtl tex\nKd 1 1 1\nmap_Kd checker.png\n")
    # A box of 0.16 x 0.16 x 0.16 with UVs and face normals, faces counter-clockwise seen from outside.
    v = [(x, y, z) for x in (-0.08, 0.08) for y in (-0.08, 0.08) for z in (-0.08, 0.08)]
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    with open(os.path.join(folder, "textured.obj"), "w") as f:
        f.write("mtllib textured.mtl\nusemtl tex\n")
        for p in v:
            f.write("v %g %g %g\n" % p)
        f.write("vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n")
        for a, b, c, d in faces:
            f.write("vn %g %g %g\n" % tuple(face_normal(v[a], v[b], v[c])))
        for n, (a, b, c, d) in enumerate(faces):
            f.write("f %d/1/%d %d/2/%d %d/3/%d\n" % (a + 1, n + 1, b + 1, n + 1, c + 1, n + 1))
            f.write("f %d/1/%d %d/3/%d %d/4/%d\n" % (a + 1, n + 1, c + 1, n + 1, d + 1, n + 1))
    t = [(0, 0, 0.2), (0.1, 0, 0), (-0.05, 0.0866, 0), (-0.05, -0.0866, 0)]
    tfaces = [(0, 1, 2), (0, 2, 3), (0, 3, 1), (1, 3, 2)]
    with open(os.path.join(folder, "tetra.obj"), "w") as f:
        for p in t:
            f.write("v %g %g %g\n" % p)
        for a, b, c in tfaces:
            f.write("vn %g %g %g\n" % tuple(face_normal(t[a], t[b], t[c])))
        for n, (a, b, c) in enumerate(tfaces):
            f.write("f %d//%d %d//%d %d//%d\n" % (a + 1, n + 1, b + 1, n + 1, c + 1, n + 1))


def face_normal(a, b, c):
    n = np.cross(np.subtract(b, a), np.subtract(c, a))
    return n / np.linalg.norm(n)


# name, label, diffuse colour (None: the mesh's own material), pose, shape factory
def bodies(folder):
    return [
        ("floor", 10, (0.6, 0.6, 0.6, 1), RigidTransform([0, 0, -0.025]), lambda: Box(2.0, 2.0, 0.05)),
        ("box", 11, (0.85, 0.15, 0.1, 1), RigidTransform(RollPitchYaw(0, 0, 0.4), [-0.25, 0.05, 0.1]),
         lambda: Box(0.2, 0.2, 0.2)),
        ("sphere", 12, (0.15, 0.75, 0.2, 1), RigidTransform([0.2, 0.2, 0.12]), lambda: Sphere(0.12)),
        ("cylinder", 13, (0.15, 0.3, 0.9, 1), RigidTransform([0.15, -0.25, 0.15]), lambda: Cylinder(0.08, 0.3)),
        ("textured", 14, None, RigidTransform(RollPitchYaw(0, 0, -0.5), [-0.3, -0.3, 0.08]),
         lambda: Mesh(os.path.join(folder, "textured.obj"))),
        ("tinted", 15, (0.9, 0.85, 0.1, 1), RigidTransform([0.45, -0.05, 0.0]),
         lambda: Mesh(os.path.join(folder, "tetra.obj"))),
    ]


def build(url, folder):
    builder = DiagramBuilder()
    sg = builder.AddSystem(SceneGraph())
    sg.AddRenderer("clshade", MakeRenderEngineGltfClient(RenderEngineGltfClientParams(base_url=url)))
    sg.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    src = sg.RegisterSource("drake_client")
    for name, label, rgba, pose, shape in bodies(folder):
        gid = sg.RegisterAnchoredGeometry(src, GeometryInstance(pose, shape(), name))
        props = PerceptionProperties()
        if rgba is not None:
            props.AddProperty("phong", "diffuse", Rgba(*rgba))
        props.AddProperty("label", "id", RenderLabel(label))
        sg.AssignRole(src, gid, props)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return sg, sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(context))


def cameras(width, height):
    # Camera frame: x right, y down, z forward, looking at the origin from (0, -1.1, 0.8).
    X_WC = RigidTransform(RollPitchYaw(-math.pi / 2 - 0.6, 0, 0), [0.0, -1.1, 0.8])
    default = CameraInfo(width, height, math.pi / 4)  # fy = fx, principal point centred
    s = width / 640.0
    skewed = CameraInfo(width, height, 620.0 * s, 540.0 * s, 300.3 * s, 262.7 * s)
    return [("default", default, X_WC), ("fx_fy_offcentre", skewed, X_WC)]


def shifted(info):
    """The same camera with the principal point half a pixel right and down (see the header)."""
    return CameraInfo(info.width(), info.height(), info.focal_x(), info.focal_y(),
                      info.center_x() + 0.5, info.center_y() + 0.5)


def render(query, sg, engine, info, X_WC, timings):
    core = RenderCameraCore(engine, info, ClippingRange(0.01, 10.0), RigidTransform())
    out = {}
    for kind in ("color", "depth", "label"):
        t0 = time.perf_counter()
        if kind == "color":
            img = query.RenderColorImage(ColorRenderCamera(core), sg.world_frame_id(), X_WC)
        elif kind == "depth":
            img = query.RenderDepthImage(DepthRenderCamera(core, DepthRange(0.05, 5.0)), sg.world_frame_id(), X_WC)
        else:
            img = query.RenderLabelImage(ColorRenderCamera(core), sg.world_frame_id(), X_WC)
        timings.setdefault(engine, {}).setdefault(kind, []).append(time.perf_counter() - t0)
        out[kind] = (img, np.array(img.data, copy=True))
    return out


def silhouettes(*labels):
    edge = np.zeros(labels[0].shape, bool)
    for lab in labels:
        p = np.pad(lab, 1, mode="edge")
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                edge |= p[1 + dy:1 + dy + lab.shape[0], 1 + dx:1 + dx + lab.shape[1]] != lab
    return edge


def hue_sat(rgb):
    h, s, _ = colorsys.rgb_to_hsv(*(np.asarray(rgb) / 255.0))
    return h * 360.0, s


def compare(ours, truth, name, report):
    """Appends failures to report['failures'] and figures to report[name]."""
    fails = report["failures"]
    background = {int(RenderLabel.kEmpty), int(RenderLabel.kDontCare)}
    lo = ours["label"][1][:, :, 0].astype(np.int64)
    lt = truth["label"][1][:, :, 0].astype(np.int64)
    for lab in (lo, lt):
        lab[np.isin(lab, list(background))] = -1
    edge = silhouettes(lo, lt)
    inner = ~edge
    label_bad = int(np.count_nonzero((lo != lt) & inner))
    fig = {"pixels": int(lo.size), "silhouette": int(edge.sum()), "label_mismatch_inner": label_bad}
    if label_bad:
        fails.append(f"{name}: {label_bad} non-silhouette pixels with different labels")
    do = ours["depth"][1][:, :, 0]
    dt = truth["depth"][1][:, :, 0]
    both = inner & np.isfinite(do) & np.isfinite(dt) & (do > 0) & (dt > 0)
    diff = np.abs(do[both] - dt[both])
    fig["depth_pixels"] = int(both.sum())
    fig["depth_max_mm"] = float(diff.max() * 1000) if diff.size else None
    fig["depth_p99_mm"] = float(np.percentile(diff, 99) * 1000) if diff.size else None
    fig["depth_far_mismatch"] = int(np.count_nonzero(inner & (np.isfinite(do) != np.isfinite(dt))))
    if not diff.size or diff.max() > DEPTH_TOL_M:
        fails.append(f"{name}: depth differs by up to {fig['depth_max_mm']} mm (tolerance {DEPTH_TOL_M * 1000} mm)")
    if fig["depth_far_mismatch"]:
        fails.append(f"{name}: {fig['depth_far_mismatch']} pixels are a surface in one depth image only")
    co = ours["color"][1][:, :, :3].astype(np.float64)
    ct = truth["color"][1][:, :, :3].astype(np.float64)
    fig["bodies"] = {}
    for body, label, rgba, _, _ in bodies(report["assets"]):
        mask = inner & (lo == label) & (lt == label)
        if mask.sum() < 20:
            fig["bodies"][body] = "not visible"
            continue
        mo, mt = co[mask].mean(axis=0), ct[mask].mean(axis=0)
        (ho, so), (ht, st) = hue_sat(mo), hue_sat(mt)
        dh = min(abs(ho - ht), 360 - abs(ho - ht))
        entry = {"ours_rgb": [round(x, 1) for x in mo], "vtk_rgb": [round(x, 1) for x in mt],
                 "hue_diff_deg": round(dh, 1), "sat": [round(so, 2), round(st, 2)]}
        fig["bodies"][body] = entry
        grey = so < 0.15 and st < 0.15
        ok = grey or (so >= 0.15 and st >= 0.15 and dh <= HUE_TOL_DEG)
        if not ok:
            fails.append(f"{name}: {body} hue {ho:.0f} vs {ht:.0f} deg (saturation {so:.2f} vs {st:.2f})")
    report[name] = fig


def save(images, folder, prefix):
    for kind, (img, _) in images.items():
        ImageIo().Save(img, os.path.join(folder, f"{prefix}_{kind}.png" if kind != "depth" else f"{prefix}_{kind}.tiff"))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--repeat", type=int, default=1, help="render each camera this many times (timings)")
    args = ap.parse_args()
    width, height = (int(x) for x in args.size.split("x"))
    os.makedirs(args.out, exist_ok=True)
    assets = os.path.join(args.out, "assets")
    os.makedirs(assets, exist_ok=True)
    write_assets(assets)
    sg, query = build(args.url, assets)
    report = {"failures": [], "assets": assets, "size": [width, height]}
    timings = {}
    t_all = time.perf_counter()
    for name, info, X_WC in cameras(width, height):
        for _ in range(args.repeat):
            ours = render(query, sg, "clshade", info, X_WC, timings)
            truth = render(query, sg, "vtk", shifted(info), X_WC, timings)
        compare(ours, truth, name, report)
        save(ours, args.out, f"{name}_clshade")
        save(truth, args.out, f"{name}_vtk")
    report["seconds_total"] = time.perf_counter() - t_all
    report["timings_ms_median"] = {e: {k: round(1000 * float(np.median(v)), 2) for k, v in kinds.items()}
                                   for e, kinds in timings.items()}
    report["timings_ms_per_camera_median"] = {e: round(sum(kinds.values()), 2)
                                              for e, kinds in report["timings_ms_median"].items()}
    del report["assets"]
    print(json.dumps(report, indent=1))
    with open(os.path.join(args.out, "report.json"), "w") as f:
        json.dump(report, f, indent=1)
    if report["failures"]:
        print("drake_client: FAILED:\n  " + "\n  ".join(report["failures"]))
        return 1
    print("drake_client: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
