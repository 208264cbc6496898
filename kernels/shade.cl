// Shading kernels of the split path (diagnostics: CLSHADE_CL_SPLIT_PHASES=1): shade_pixels reads
// the G-buffer that resolve_tiles wrote; and per-vertex lighting for gouraud (shade_vertices, always).
// Lighting itself: kernels/lighting.cl. CPU twin: render/ref_shade.cpp.
#pragma OPENCL FP_CONTRACT OFF

// NDRange: 1D, one work-item per SW pixels (one tile row: SW == TILE) of the band's first
// `chunks` * SW elements (rounded up to kLocalShade; extra items return). Reads GP_NX..GP_PZ, GP_OBJ (and GP_CR..GP_CB for gouraud),
// writes OP_R..OP_A and, when asked, the albedo planes. Empty pixels get the background.
kernel void shade_pixels(const global FrameParams* fp, const global ObjectParams* objects,
                         const global MaterialParams* materials, const global LightParams* lights,
                         const global float* gplanes, uint chunks, global float* oplanes) {
  uint chunk = get_global_id(0);
  uint ps = fp->plane_stride;
  if (chunk >= chunks) return;
  uint at = chunk * SW;
  const global uint* gpu = (const global uint*)gplanes;
  vuint obj = VLOAD(0, gpu + GP_OBJ * ps + at);
  V3 n, p, gc;
  int gouraud = fp->shading == SHADE_GOURAUD;
  n.x = VLOAD(0, gplanes + (gouraud ? GP_CR : GP_NX) * ps + at);
  n.y = VLOAD(0, gplanes + (gouraud ? GP_CG : GP_NY) * ps + at);
  n.z = VLOAD(0, gplanes + (gouraud ? GP_CB : GP_NZ) * ps + at);
  gc = n;
  p.x = VLOAD(0, gplanes + GP_PX * ps + at);
  p.y = VLOAD(0, gplanes + GP_PY * ps + at);
  p.z = VLOAD(0, gplanes + GP_PZ * ps + at);
  V3 rgb, alb;
  vfloat alpha;
  shade_chunk(fp, objects, materials, lights, obj, n, p, gc, &rgb, &alpha, &alb);
  if (fp->want & WANT_RGBA) {
    VSTORE(rgb.x, 0, oplanes + (OP_R + 0) * ps + at);
    VSTORE(rgb.y, 0, oplanes + (OP_R + 1) * ps + at);
    VSTORE(rgb.z, 0, oplanes + (OP_R + 2) * ps + at);
    VSTORE(alpha, 0, oplanes + OP_A * ps + at);
  }
  if (fp->want & WANT_ALBEDO) {
    VSTORE(alb.x, 0, oplanes + (OP_ALBEDO + 0) * ps + at);
    VSTORE(alb.y, 0, oplanes + (OP_ALBEDO + 1) * ps + at);
    VSTORE(alb.z, 0, oplanes + (OP_ALBEDO + 2) * ps + at);
  }
}

// NDRange: 1D, one work-item per SW vertices of object `obj` (gouraud only), local kLocalShade.
// N = normalize(world normal); front colour with N, back colour with -N (recipe sections 8-9).
// Lanes past the object's last vertex are written back unchanged (vertex planes have SW slack).
kernel void shade_vertices(const global FrameParams* fp, const global ObjectParams* objects, uint obj,
                           const global MaterialParams* materials, const global LightParams* lights,
                           global float* vplanes) {
  const global ObjectParams* o = objects + obj;
  uint chunk = get_global_id(0);
  if (chunk * SW >= o->vertex_count) return;
  uint vs = fp->vertex_stride;
  uint at = o->vertex_base + chunk * SW;
  int lane_idx[SW];
  for (int l = 0; l < SW; ++l) lane_idx[l] = l;
  vint live = VLOAD(0, lane_idx) < (vint)((int)(o->vertex_count - chunk * SW));
  Mat m = load_material(materials + o->material);
  V3 nw, p;
  nw.x = VLOAD(0, vplanes + VP_NX * vs + at);
  nw.y = VLOAD(0, vplanes + VP_NY * vs + at);
  nw.z = VLOAD(0, vplanes + VP_NZ * vs + at);
  p.x = VLOAD(0, vplanes + VP_PX * vs + at);
  p.y = VLOAD(0, vplanes + VP_PY * vs + at);
  p.z = VLOAD(0, vplanes + VP_PZ * vs + at);
  V3 n = normalize3(nw);
  V3 front = shade_lanes(fp, lights, n, p, &m, live);
  n.x = -n.x;
  n.y = -n.y;
  n.z = -n.z;
  V3 back = shade_lanes(fp, lights, n, p, &m, live);
  vfloat out[6] = {front.x, front.y, front.z, back.x, back.y, back.z};
  for (int k = 0; k < 6; ++k) {
    global float* pl = vplanes + (VP_CFR + k) * vs + at;
    VSTORE(select(VLOAD(0, pl), out[k], live), 0, pl);
  }
}
