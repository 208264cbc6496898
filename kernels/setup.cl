// Triangle stage: trivial accept/reject against the clip planes, Sutherland-Hodgman clipping of the
// rest, facing, culling, vertex swap and the record each rasterized triangle needs (recipe 3-5).
// CPU twin: the triangle loop of render/ref_renderer.cpp.
#pragma OPENCL FP_CONTRACT OFF

// Flat normal of the original triangle (world positions in mesh order), flipped for back faces.
INLINE void flat_normal(const global float* vp, uint vs, uint a, uint b, uint c, int back, float* n) {
  float ex = vp[VP_PX * vs + b] - vp[VP_PX * vs + a];
  float ey = vp[VP_PY * vs + b] - vp[VP_PY * vs + a];
  float ez = vp[VP_PZ * vs + b] - vp[VP_PZ * vs + a];
  float fx = vp[VP_PX * vs + c] - vp[VP_PX * vs + a];
  float fy = vp[VP_PY * vs + c] - vp[VP_PY * vs + a];
  float fz = vp[VP_PZ * vs + c] - vp[VP_PZ * vs + a];
  float cx = ey * fz - ez * fy;
  float cy = ez * fx - ex * fz;
  float cz = ex * fy - ey * fx;
  float len = sqrt((cx * cx + cy * cy) + cz * cz);
  float s = back ? -1.0f : 1.0f;
  n[0] = len == 0.0f ? 0.0f : s * (cx / len);
  n[1] = len == 0.0f ? 0.0f : s * (cy / len);
  n[2] = len == 0.0f ? 0.0f : s * (cz / len);
}

// Twice the signed area of the snapped triangle (a, b, c), int64 (recipe section 5).
INLINE long snapped_area2(const global int* vpi, uint vs, uint a, uint b, uint c) {
  long x0 = vpi[VP_X * vs + a], y0 = vpi[VP_Y * vs + a];
  long x1 = vpi[VP_X * vs + b], y1 = vpi[VP_Y * vs + b];
  long x2 = vpi[VP_X * vs + c], y2 = vpi[VP_Y * vs + c];
  return (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0);
}

// NDRange: 1D, one work-item per triangle of object `obj`, local size kLocalTriangle (extra items
// return). Writes record slot first_triangle + i: a rasterizable triangle, KEY_DEAD, or KEY_CLIP
// (vertex indices in mesh order; clip_triangles redoes it). FP: FP_CONTRACT OFF.
kernel void setup_triangles(const global FrameParams* fp, const global ObjectParams* objects, uint obj,
                            const global uint* indices, const global float* vplanes,
                            global uint* rplanes) {
  const global ObjectParams* o = objects + obj;
  uint i = get_global_id(0);
  if (i >= o->triangle_count) return;
  uint vs = fp->vertex_stride, rs = fp->record_stride;
  const global uint* vpu = (const global uint*)vplanes;
  const global int* vpi = (const global int*)vplanes;
  global float* rpf = (global float*)rplanes;
  uint t = o->first_triangle + i;
  uint ib = o->mesh_index_base + 3u * i;
  uint ia = indices[ib], ibb = indices[ib + 1], ic = indices[ib + 2];
  uint nv = o->vertex_count;
  int valid_index = ia < nv && ibb < nv && ic < nv;  // validate_mesh guarantees it; never trust it
  uint a = o->vertex_base + (valid_index ? ia : 0u);
  uint b = o->vertex_base + (valid_index ? ibb : 0u);
  uint c = o->vertex_base + (valid_index ? ic : 0u);
  uint fa = vpu[VP_FLAGS * vs + a], fb = vpu[VP_FLAGS * vs + b], fc = vpu[VP_FLAGS * vs + c];
  uint f_or = fa | fb | fc, f_and = fa & fb & fc;

  uint key = KEY_DEAD;
  uint info = obj;
  float inv_area = 0.0f;
  uint v1 = b, v2 = c;
  int back = 0;
  if (!valid_index || (f_or & VF_NONFINITE) != 0u || (f_and & VF_OUTSIDE) != 0u) {
    key = KEY_DEAD;                      // non-finite, or entirely outside one plane
  } else if ((f_or & VF_OUTSIDE) != 0u) {
    key = KEY_CLIP;                      // crosses a plane: clip_triangles handles it
  } else if ((f_and & VF_WINDOW) != 0u) {
    long area2 = snapped_area2(vpi, vs, a, b, c);
    int front = area2 < 0;
    back = !front;
    if (area2 != 0 && (front || o->double_sided != 0u)) {
      if (front) {                       // swap vertices 1 and 2 so that area2 > 0
        v1 = c;
        v2 = b;
        area2 = -area2;
      }
      key = t << 3;
      info = obj | (back ? BACK_FACE : 0u);
      inv_area = 1.0f / convert_float(area2);
    }
  }
  rplanes[RP_V0 * rs + t] = a;
  rplanes[RP_V1 * rs + t] = v1;
  rplanes[RP_V2 * rs + t] = v2;
  rplanes[RP_KEY * rs + t] = key;
  rplanes[RP_INFO * rs + t] = info;
  rpf[RP_INV_AREA * rs + t] = inv_area;
  if (fp->shading == SHADE_FLAT) {
    float n[3];
    flat_normal(vplanes, vs, a, b, c, back, n);
    rpf[RP_FNX * rs + t] = n[0];
    rpf[RP_FNY * rs + t] = n[1];
    rpf[RP_FNZ * rs + t] = n[2];
  }
}

// Clip-space attributes carried through clipping: q (4), world position (3), eye depth, world normal
// (3), gouraud front and back colours (6). Order = recipe: clip xyzw first, then the rest.
#define CA_COUNT 17
#define CLIP_MAX 9

INLINE float plane_distance(int p, const float* v) {
  float gw = GUARD_BAND * v[3];
  switch (p) {
    case 0: return v[2] + v[3];   // near
    case 1: return v[3] - v[2];   // far
    case 2: return v[0] + gw;     // left
    case 3: return gw - v[0];     // right
    case 4: return v[1] + gw;     // bottom
    default: return gw - v[1];    // top
  }
}

// NDRange: 1D, one work-item per clip-list entry, local size kLocalClip; the host launches
// counters[CT_CLIP] items rounded up. Appends new vertices after fp->vertex_count and records after
// fp->triangle_count (atomics: positions vary, contents do not; the raster is order-independent).
// FP: FP_CONTRACT OFF; t = d_a / (d_a - d_b), attribute a + t * (b - a) (recipe section 3).
kernel void clip_triangles(const global FrameParams* fp, const global ObjectParams* objects,
                           global float* vplanes, global uint* rplanes, const global uint* clip_list,
                           global uint* counters) {
  uint e = get_global_id(0);
  if (e >= counters[CT_CLIP]) return;
  uint vs = fp->vertex_stride, rs = fp->record_stride;
  global uint* vpu = (global uint*)vplanes;
  global int* vpi = (global int*)vplanes;
  global float* rpf = (global float*)rplanes;
  uint t = clip_list[e];
  uint src[3] = {rplanes[RP_V0 * rs + t], rplanes[RP_V1 * rs + t], rplanes[RP_V2 * rs + t]};
  uint obj = rplanes[RP_INFO * rs + t] & ~BACK_FACE;
  const global ObjectParams* o = objects + obj;
  int gouraud = fp->shading == SHADE_GOURAUD;
  const int attr_planes[CA_COUNT] = {VP_QX, VP_QY, VP_QZ, VP_QW, VP_PX, VP_PY, VP_PZ, VP_ZE, VP_NX,
                                     VP_NY, VP_NZ, VP_CFR, VP_CFG, VP_CFB, VP_CBR, VP_CBG, VP_CBB};
  int na = gouraud ? CA_COUNT : 11;

  // Two polygon buffers (ping-pong); origin[k] = source vertex index, or ~0u for a new vertex.
  float poly[2][CLIP_MAX][CA_COUNT];
  uint origin[2][CLIP_MAX];
  int n = 3, cur = 0;
  for (int k = 0; k < 3; ++k) {
    for (int a = 0; a < CA_COUNT; ++a) poly[0][k][a] = a < na ? vplanes[attr_planes[a] * vs + src[k]] : 0.0f;
    origin[0][k] = src[k];
  }
  for (int p = 0; p < 6 && n >= 3; ++p) {
    float d[CLIP_MAX];
    int inside = 0;
    for (int k = 0; k < n; ++k) {
      d[k] = plane_distance(p, poly[cur][k]);
      inside += d[k] >= 0.0f;
    }
    if (inside == n) continue;          // nothing to clip against this plane
    int m = 0, nxt = 1 - cur;
    for (int k = 0; k < n; ++k) {
      int k1 = k + 1 == n ? 0 : k + 1;
      int in_a = d[k] >= 0.0f, in_b = d[k1] >= 0.0f;
      if (in_a && m < CLIP_MAX) {
        for (int a = 0; a < CA_COUNT; ++a) poly[nxt][m][a] = poly[cur][k][a];
        origin[nxt][m] = origin[cur][k];
        ++m;
      }
      if (in_a != in_b && m < CLIP_MAX) {
        float tt = d[k] / (d[k] - d[k1]);
        for (int a = 0; a < CA_COUNT; ++a)
          poly[nxt][m][a] = poly[cur][k][a] + tt * (poly[cur][k1][a] - poly[cur][k][a]);
        origin[nxt][m] = ~0u;
        ++m;
      }
    }
    n = m;
    cur = nxt;
  }
  if (n < 3) return;

  // Place the polygon's vertices: originals keep their index, new ones are appended.
  uint vidx[CLIP_MAX];
  uint vflag[CLIP_MAX];
  int fresh = 0;
  for (int k = 0; k < n; ++k) fresh += origin[cur][k] == ~0u;
  uint vbase = fresh > 0 ? atomic_add(&counters[CT_CLIP_VERTS], (uint)fresh) : 0u;
  if (vbase + (uint)fresh > fp->clip_vertex_capacity) return;  // host sized it; never expected
  for (int k = 0; k < n; ++k) {
    if (origin[cur][k] != ~0u) {
      vidx[k] = origin[cur][k];
      vflag[k] = vpu[VP_FLAGS * vs + vidx[k]] & VF_WINDOW;
      continue;
    }
    uint v = fp->vertex_count + vbase++;
    vidx[k] = v;
    const float* q = poly[cur][k];
    for (int a = 0; a < na; ++a) vplanes[attr_planes[a] * vs + v] = q[a];
    int X = 0, Y = 0;
    float zn = 0.0f, rw = 0.0f;
    int finite = isfinite(q[0]) && isfinite(q[1]) && isfinite(q[2]) && isfinite(q[3]);
    uint win = finite ? project_vertex(fp, q[0], q[1], q[2], q[3], &X, &Y, &zn, &rw) : 0u;
    vpi[VP_X * vs + v] = X;
    vpi[VP_Y * vs + v] = Y;
    vplanes[VP_ZN * vs + v] = zn;
    vplanes[VP_RW * vs + v] = rw;
    vpu[VP_FLAGS * vs + v] = win;
    vflag[k] = win;
  }

  // Fan (v0, v_i, v_{i+1}); each sub-triangle is faced, culled and swapped on its own.
  float fn[3] = {0.0f, 0.0f, 0.0f};
  for (int k = 1; k + 1 < n; ++k) {
    uint a = vidx[0], b = vidx[k], c = vidx[k + 1];
    if ((vflag[0] & vflag[k] & vflag[k + 1] & VF_WINDOW) == 0u) continue;
    long area2 = snapped_area2(vpi, vs, a, b, c);
    int front = area2 < 0;
    if (area2 == 0 || (!front && o->double_sided == 0u)) continue;
    uint v1 = b, v2 = c;
    if (front) {
      v1 = c;
      v2 = b;
      area2 = -area2;
    }
    uint r = atomic_inc(&counters[CT_CLIP_RECS]);
    if (r >= fp->clip_record_capacity) return;
    r += fp->triangle_count;
    rplanes[RP_V0 * rs + r] = a;
    rplanes[RP_V1 * rs + r] = v1;
    rplanes[RP_V2 * rs + r] = v2;
    rplanes[RP_KEY * rs + r] = (t << 3) | (uint)(k - 1);
    rplanes[RP_INFO * rs + r] = obj | (front ? 0u : BACK_FACE);
    rpf[RP_INV_AREA * rs + r] = 1.0f / convert_float(area2);
    if (fp->shading == SHADE_FLAT) {
      flat_normal(vplanes, vs, src[0], src[1], src[2], !front, fn);
      rpf[RP_FNX * rs + r] = fn[0];
      rpf[RP_FNY * rs + r] = fn[1];
      rpf[RP_FNZ * rs + r] = fn[2];
    }
  }
}
