// Triangle stage: trivial accept/reject against the clip planes, Sutherland-Hodgman clipping of the
// rest, facing, culling, vertex swap and the record each rasterized triangle needs (recipe 3-5).
// CPU twins (same names): setup_triangles and clip_triangles in render/ref/raster.cpp.
#pragma OPENCL FP_CONTRACT OFF

// Flat normal of the original triangle (world positions in mesh order), flipped for back faces.
INLINE float4 flat_normal(const global float* vattr, uint a, uint b, uint c, int back) {
  const float8 A = vload8(a, vattr), B = vload8(b, vattr), Cv = vload8(c, vattr);
  const float ex = B.s2 - A.s2, ey = B.s3 - A.s3, ez = B.s4 - A.s4;    // P1 - P0
  const float fx = Cv.s2 - A.s2, fy = Cv.s3 - A.s3, fz = Cv.s4 - A.s4; // P2 - P0
  const float cx = ey * fz - ez * fy;
  const float cy = ez * fx - ex * fz;
  const float cz = ex * fy - ey * fx;
  const float len = sqrt((cx * cx + cy * cy) + cz * cz);
  const float s = back ? -1.0f : 1.0f;
  if (len == 0.0f) return (float4)(0.0f);
  return (float4)(s * (cx / len), s * (cy / len), s * (cz / len), 0.0f);
}

// Twice the signed area of the snapped triangle (a, b, c), int64 (recipe section 5).
INLINE long snapped_area2(int4 a, int4 b, int4 c) {
  return ((long)b.x - a.x) * ((long)c.y - a.y) - ((long)b.y - a.y) * ((long)c.x - a.x);
}

// NDRange: 1D, one work-item per triangle of object `obj`, local size kLocalTriangle (extra items
// return). Writes record first_triangle + i: a rasterizable triangle with its pixel box (counted into
// the tiles it touches), KEY_DEAD (also when its box holds no pixel centre), or KEY_CLIP (vertex
// indices in mesh order, appended to the clip list; clip_triangles redoes it). FP: FP_CONTRACT OFF.
// Atomics: tile_counts, counters[CT_CLIP].
kernel void setup_triangles(const global FrameParams* fp, const global ObjectParams* objects, uint obj,
                            const global uint* indices, const global uint4* vraster, const global float* vattr,
                            global uint8* records, global float4* flat_normals, global uint* clip_list,
                            global uint* counters, global uint* tile_counts) {
  const global ObjectParams* o = objects + obj;
  const uint i = get_global_id(0);
  if (i >= o->triangle_count) return;
  const uint t = o->first_triangle + i;
  const uint ib = o->mesh_index_base + 3u * i;
  const uint ia = indices[ib], ibb = indices[ib + 1], ic = indices[ib + 2];
  const uint nv = o->vertex_count;
  const int valid_index = ia < nv && ibb < nv && ic < nv;  // validate_mesh guarantees it; never trust it
  const uint a = o->vertex_base + (valid_index ? ia : 0u);
  const uint b = o->vertex_base + (valid_index ? ibb : 0u);
  const uint c = o->vertex_base + (valid_index ? ic : 0u);
  const int4 ra = as_int4(vraster[a]), rb = as_int4(vraster[b]), rc = as_int4(vraster[c]);
  const uint fa = (uint)ra.w, fb = (uint)rb.w, fc = (uint)rc.w;
  const uint f_or = fa | fb | fc, f_and = fa & fb & fc;

  uint key = KEY_DEAD, info = obj, v1 = b, v2 = c;
  float inv_area = 0.0f;
  int back = 0;
  if (!valid_index || (f_or & VF_NONFINITE) != 0u || (f_and & VF_OUTSIDE) != 0u) {
    key = KEY_DEAD;                      // non-finite, or entirely outside one plane
  } else if ((f_or & VF_OUTSIDE) != 0u) {
    key = KEY_CLIP;                      // crosses a plane: clip_triangles handles it
  } else if ((f_and & VF_WINDOW) != 0u) {
    long area2 = snapped_area2(ra, rb, rc);
    const int front = area2 < 0;         // counter-clockwise in NDC (y up)
    back = !front;
    if (area2 != 0 && (front || o->double_sided != 0u)) {
      if (front) {                       // swap vertices 1 and 2 so that area2 > 0
        v1 = c;
        v2 = b;
        area2 = -area2;
      }
      key = t << 3;
      info = obj | (back ? BACK_FACE : 0u);
      inv_area = 1.0f / convert_float(area2);   // int64 -> float rounds to nearest even
    }
  }
  uint2 packed = (uint2)(0u, 0u);
  if (key < KEY_CLIP) {
    const int4 box = triangle_pixel_box(fp, vraster, a, v1, v2);
    if (box.x > box.y || box.z > box.w) {
      key = KEY_DEAD;                    // covers no pixel centre
    } else {
      packed = pack_box(box);
      count_tiles(fp, ra, as_int4(vraster[v1]), as_int4(vraster[v2]), box, tile_counts);
    }
  } else if (key == KEY_CLIP) {
    clip_list[atomic_inc(&counters[CT_CLIP])] = t;  // capacity triangle_count: listed at most once
  }
  records[t] = (uint8)(a, v1, v2, key, info, as_uint(inv_area), packed.x, packed.y);
  if (fp->shading == SHADE_FLAT && key < KEY_CLIP) flat_normals[t] = flat_normal(vattr, a, b, c, back);
}

// Clip-space attributes carried through clipping: q (4), world position (3), eye depth, world normal
// (3), gouraud front and back colours (6), the vertex colour (3; objects with colours). Order =
// recipe: clip xyzw first, then the rest.
#define CA_COUNT 22
#define CLIP_MAX 9

INLINE float plane_distance(int p, const float* v) {
  const float gw = GUARD_BAND * v[3];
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
// fp->triangle_count, counted into their tiles (atomics: positions vary, contents do not; the raster
// is order-independent). FP: FP_CONTRACT OFF; t = d_a / (d_a - d_b), attribute a + t * (b - a)
// (recipe section 3).
kernel void clip_triangles(const global FrameParams* fp, const global ObjectParams* objects,
                           global uint4* vraster, global float* vattr, global float* vcolor, global float4* vclip,
                           global uint8* records, global float4* flat_normals, const global uint* clip_list,
                           global uint* counters, global uint* tile_counts, global float4* vtint, global float2* vuv) {
  const uint e = get_global_id(0);
  if (e >= counters[CT_CLIP]) return;
  const uint t = clip_list[e];
  const uint8 rec = records[t];
  const uint src[3] = {rec.s0, rec.s1, rec.s2};   // mesh order (setup_triangles does not swap KEY_CLIP)
  const uint obj = rec.s4 & ~BACK_FACE;
  const global ObjectParams* o = objects + obj;
  const int gouraud = fp->shading == SHADE_GOURAUD;
  const int tinted = o->has_color != 0u;
  const int uvd = fp->any_uv != 0u && o->has_uv != 0u;

  // Two polygon buffers (ping-pong); origin[k] = source vertex index, or ~0u for a new vertex.
  float poly[2][CLIP_MAX][CA_COUNT];
  uint origin[2][CLIP_MAX];
  int n = 3, cur = 0;
  for (int k = 0; k < 3; ++k) {
    const float4 q = vclip[src[k]];
    const float8 va = vload8(src[k], vattr);
    const float8 vc = gouraud ? vload8(src[k], vcolor) : (float8)(0.0f);
    const float4 vt = tinted ? vtint[src[k]] : (float4)(0.0f);
    const float2 vu = uvd ? vuv[src[k]] : (float2)(0.0f);
    const float v[CA_COUNT] = {q.x,  q.y,  q.z,  q.w,  va.s2, va.s3, va.s4, va.s1, va.s5,  va.s6, va.s7,
                               vc.s0, vc.s1, vc.s2, vc.s3, vc.s4, vc.s5, vt.x, vt.y, vt.z, vu.x, vu.y};
    for (int a = 0; a < CA_COUNT; ++a) poly[0][k][a] = v[a];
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
    int m = 0;
    const int nxt = 1 - cur;
    for (int k = 0; k < n; ++k) {
      const int k1 = k + 1 == n ? 0 : k + 1;
      const int in_a = d[k] >= 0.0f, in_b = d[k1] >= 0.0f;
      if (in_a && m < CLIP_MAX) {
        for (int a = 0; a < CA_COUNT; ++a) poly[nxt][m][a] = poly[cur][k][a];
        origin[nxt][m] = origin[cur][k];
        ++m;
      }
      if (in_a != in_b && m < CLIP_MAX) {
        const float tt = d[k] / (d[k] - d[k1]);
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
  uint vidx[CLIP_MAX], vflag[CLIP_MAX];
  int4 vwin[CLIP_MAX];
  int fresh = 0;
  for (int k = 0; k < n; ++k) fresh += origin[cur][k] == ~0u;
  uint vbase = fresh > 0 ? atomic_add(&counters[CT_CLIP_VERTS], (uint)fresh) : 0u;
  if (vbase + (uint)fresh > fp->clip_vertex_capacity) return;  // host sized it; never expected
  for (int k = 0; k < n; ++k) {
    if (origin[cur][k] != ~0u) {
      vidx[k] = origin[cur][k];
      vwin[k] = as_int4(vraster[vidx[k]]);
      vflag[k] = (uint)vwin[k].w & VF_WINDOW;
      continue;
    }
    const uint v = fp->vertex_count + vbase++;
    const float* q = poly[cur][k];
    int X = 0, Y = 0;
    float zn = 0.0f, rw = 0.0f;
    const int finite = isfinite(q[0]) && isfinite(q[1]) && isfinite(q[2]) && isfinite(q[3]);
    const uint win = finite ? project_vertex(fp, q[0], q[1], q[2], q[3], &X, &Y, &zn, &rw) : 0u;
    vidx[k] = v;
    vflag[k] = win;
    vwin[k] = (int4)(X, Y, as_int(zn), (int)win);
    vraster[v] = as_uint4(vwin[k]);
    vclip[v] = (float4)(q[0], q[1], q[2], q[3]);
    vstore8((float8)(rw, q[7], q[4], q[5], q[6], q[8], q[9], q[10]), v, vattr);
    if (gouraud) vstore8((float8)(q[11], q[12], q[13], q[14], q[15], q[16], 0.0f, 0.0f), v, vcolor);
    if (tinted) vtint[v] = (float4)(q[17], q[18], q[19], 0.0f);
    if (fp->any_uv) vuv[v] = (float2)(q[20], q[21]);  // (0, 0) for a mesh without uvs
  }

  // Fan (v0, v_i, v_{i+1}); each sub-triangle is faced, culled and swapped on its own.
  for (int k = 1; k + 1 < n; ++k) {
    const uint a = vidx[0], b = vidx[k], c = vidx[k + 1];
    if ((vflag[0] & vflag[k] & vflag[k + 1] & VF_WINDOW) == 0u) continue;
    long area2 = snapped_area2(vwin[0], vwin[k], vwin[k + 1]);
    const int front = area2 < 0;
    if (area2 == 0 || (!front && o->double_sided == 0u)) continue;
    uint v1 = b, v2 = c;
    if (front) {
      v1 = c;
      v2 = b;
      area2 = -area2;
    }
    const int4 box = triangle_pixel_box(fp, vraster, a, v1, v2);
    if (box.x > box.y || box.z > box.w) continue;   // covers no pixel centre
    uint r = atomic_inc(&counters[CT_CLIP_RECS]);
    if (r >= fp->clip_record_capacity) return;
    r += fp->triangle_count;
    const uint2 packed = pack_box(box);
    records[r] = (uint8)(a, v1, v2, (t << 3) | (uint)(k - 1), obj | (front ? 0u : BACK_FACE),
                         as_uint(1.0f / convert_float(area2)), packed.x, packed.y);
    count_tiles(fp, as_int4(vraster[a]), as_int4(vraster[v1]), as_int4(vraster[v2]), box, tile_counts);
    if (fp->shading == SHADE_FLAT) flat_normals[r] = flat_normal(vattr, src[0], src[1], src[2], !front);
  }
}
