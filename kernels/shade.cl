// Shading kernels: shade_gbuffer reads G-buffer planes wherever they came from (the split path's
// resolve_gbuffer, CLSHADE_CL_SPLIT_PHASES=1, or an uploaded G-buffer being relit, laid out row-major
// then: render/cl/cl_renderer.cpp shade_gbuffer); and per-vertex lighting for gouraud (shade_vertices).
// Lighting itself: kernels/lighting.cl. CPU twins (same names): render/ref/shade.cpp shade_gbuffer,
// render/ref/raster.cpp shade_vertices.
#pragma OPENCL FP_CONTRACT OFF

// NDRange: 1D, one work-item per SW pixels (one tile row: SW == TILE) of the band's first
// `chunks` * SW elements (rounded up to kLocalShade; extra items return). Reads GP_NX..GP_PZ and
// GP_OBJ (GP_CR..GP_CB for gouraud; GP_KR..GP_KB, the kd multipliers, when fp->any_color, or kd
// itself when also fp->kd_replace: a relit G-buffer's albedo), and with fp->any_table the record of
// GP_VIS (records, tri_materials: the triangle's material, record_material); writes
// OP_R..OP_A and, when asked, the albedo planes (float or half per WANT_HALF). Empty pixels get the
// background.
kernel void shade_gbuffer(const global FrameParams* fp, const global ObjectParams* objects,
                         const global MaterialParams* materials, const global LightParams* lights,
                         const global float* gplanes, uint chunks, global float* oplanes,
                         const global uint8* records, const global uint* tri_materials) {
  uint chunk = get_global_id(0);
  uint ps = fp->plane_stride;
  if (chunk >= chunks) return;
  uint at = chunk * SW;
  const global uint* gpu = (const global uint*)gplanes;
  vuint obj = VLOAD(0, gpu + GP_OBJ * ps + at);
  // Each covered lane's material (an uploaded G-buffer: its object's). Without material tables,
  // lanes of one object (the usual chunk) take its material without a per-lane lookup.
  const uint o0 = min_lane(obj);  // a covered lane's object (ID_EMPTY where uncovered)
  const vint cov = obj != (vuint)(ID_EMPTY);
  if (o0 == ID_EMPTY) {  // no covered lane: the background, without reading the other planes
    if (fp->want & WANT_RGBA) {
      for (int c = 0; c < 4; ++c) store_output(fp, oplanes, OP_R + c, at, (vfloat)(fp->background[c]));
    }
    if (fp->want & WANT_ALBEDO) {
      for (int c = 0; c < 3; ++c) store_output(fp, oplanes, OP_ALBEDO + c, at, (vfloat)(0.0f));
    }
    return;
  }
  vuint mat = (vuint)(ID_EMPTY);
  if (!fp->any_table && o0 != ID_EMPTY && !vany(cov & (obj != (vuint)(o0)))) {
    mat = (vuint)(objects[o0].material);
  } else if (o0 != ID_EMPTY) {
    uint ol[SW], ml[SW];
    VSTORE(obj, 0, ol);
    for (int l = 0; l < SW; ++l) {
      if (ol[l] == ID_EMPTY) {
        ml[l] = ID_EMPTY;
      } else if (fp->any_table) {
        const uint r = gpu[GP_VIS * ps + at + (uint)l];
        ml[l] = record_material(objects, tri_materials, ol[l], records[r].s3);
      } else {
        ml[l] = objects[ol[l]].material;
      }
    }
    mat = VLOAD(0, ml);
  }
  V3 n, p, gc;
  int gouraud = fp->shading == SHADE_GOURAUD;
  n.x = VLOAD(0, gplanes + (gouraud ? GP_CR : GP_NX) * ps + at);
  n.y = VLOAD(0, gplanes + (gouraud ? GP_CG : GP_NY) * ps + at);
  n.z = VLOAD(0, gplanes + (gouraud ? GP_CB : GP_NZ) * ps + at);
  gc = n;
  p.x = VLOAD(0, gplanes + GP_PX * ps + at);
  p.y = VLOAD(0, gplanes + GP_PY * ps + at);
  p.z = VLOAD(0, gplanes + GP_PZ * ps + at);
  V3 tint;
  const int tinted = fp->any_color == 0u ? 0 : (fp->kd_replace != 0u ? 2 : 1);
  tint.x = tint.y = tint.z = (vfloat)(1.0f);
  if (tinted) {
    tint.x = VLOAD(0, gplanes + GP_KR * ps + at);
    tint.y = VLOAD(0, gplanes + GP_KG * ps + at);
    tint.z = VLOAD(0, gplanes + GP_KB * ps + at);
  }
  V3 rgb, alb;
  vfloat alpha;
  shade_chunk(fp, materials, lights, obj, mat, n, p, gc, tint, tinted, &rgb, &alpha, &alb);
  if (fp->want & WANT_RGBA) {
    store_output(fp, oplanes, OP_R + 0, at, rgb.x);
    store_output(fp, oplanes, OP_R + 1, at, rgb.y);
    store_output(fp, oplanes, OP_R + 2, at, rgb.z);
    store_output(fp, oplanes, OP_A, at, alpha);
  }
  if (fp->want & WANT_ALBEDO) {
    store_output(fp, oplanes, OP_ALBEDO + 0, at, alb.x);
    store_output(fp, oplanes, OP_ALBEDO + 1, at, alb.y);
    store_output(fp, oplanes, OP_ALBEDO + 2, at, alb.z);
  }
}

// NDRange: 1D, one work-item per SW consecutive vertices of object `obj` (gouraud only), local
// kLocalShade; extra items return. N = normalize(world normal); front colour with N, back colour
// with -N (recipe sections 8-9), written to the vcolor records. A mesh with vertex colours lights
// each vertex with kd * its colour (vtint).
kernel void shade_vertices(const global FrameParams* fp, const global ObjectParams* objects, uint obj,
                           const global MaterialParams* materials, const global LightParams* lights,
                           const global float* vattr, global float* vcolor, const global float4* vtint) {
  const global ObjectParams* o = objects + obj;
  const uint n = o->vertex_count, base = get_global_id(0) * SW;
  if (base >= n) return;
  const uint count = min((uint)SW, n - base), v0 = o->vertex_base + base;
  float px[SW], py[SW], pz[SW], nx[SW], ny[SW], nz[SW], tr[SW], tg[SW], tb[SW];
  int live[SW];
  const int tinted = o->has_color != 0u;
  for (uint l = 0; l < SW; ++l) {
    const float8 a = vload8(v0 + min(l, count - 1u), vattr);
    px[l] = a.s2, py[l] = a.s3, pz[l] = a.s4, nx[l] = a.s5, ny[l] = a.s6, nz[l] = a.s7;
    live[l] = l < count ? -1 : 0;
    const float4 t = tinted ? vtint[v0 + min(l, count - 1u)] : (float4)(1.0f);
    tr[l] = t.x, tg[l] = t.y, tb[l] = t.z;
  }
  V3 p, nw;
  p.x = VLOAD(0, px), p.y = VLOAD(0, py), p.z = VLOAD(0, pz);
  nw.x = VLOAD(0, nx), nw.y = VLOAD(0, ny), nw.z = VLOAD(0, nz);
  // The G-buffer normal's normalize (exact recipe), not the shading directions' normalize3.
  const vfloat len = sqrt(dot3(nw, nw));
  const vint zero = len == 0.0f;
  V3 nn;
  nn.x = select(nw.x / len, (vfloat)(0.0f), zero);
  nn.y = select(nw.y / len, (vfloat)(0.0f), zero);
  nn.z = select(nw.z / len, (vfloat)(0.0f), zero);
  const vint lanes = VLOAD(0, live);
  Mat m = load_material(materials + o->material);
  V3 kdv;  // kd * vertex colour (tinted only)
  kdv.x = m.kd[0] * VLOAD(0, tr);
  kdv.y = m.kd[1] * VLOAD(0, tg);
  kdv.z = m.kd[2] * VLOAD(0, tb);
  const V3 kav = tinted ? ambient_of(fp, &m, &kdv) : kdv;  // ka with the vertex colour (unread untinted)
  const V3 front = shade_sample(fp, lights, nn, p, &m, &kdv, &kav, tinted, lanes);
  nn.x = -nn.x;
  nn.y = -nn.y;
  nn.z = -nn.z;
  const V3 back = shade_sample(fp, lights, nn, p, &m, &kdv, &kav, tinted, lanes);
  float fr[SW], fg[SW], fb[SW], br[SW], bg[SW], bb[SW];
  VSTORE(front.x, 0, fr);
  VSTORE(front.y, 0, fg);
  VSTORE(front.z, 0, fb);
  VSTORE(back.x, 0, br);
  VSTORE(back.y, 0, bg);
  VSTORE(back.z, 0, bb);
  for (uint l = 0; l < count; ++l)
    vstore8((float8)(fr[l], fg[l], fb[l], br[l], bg[l], bb[l], 0.0f, 0.0f), v0 + l, vcolor);
}
