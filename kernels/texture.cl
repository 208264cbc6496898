// Texture sampling (docs/recipe.md section 11): coordinate wrap, texel fetch, bilinear and trilinear
// filtering and the LOD, one pixel at a time (the fetches are gathers). CPU twin: render/ref/texture.cpp
// (same names). Prepended to raster.cl. FP: FP_CONTRACT OFF; every expression in the order the
// reference writes it; log2 is the only step that is not correctly rounded (3 ulp in OpenCL C), so
// the LOD, and through it the trilinear blend, may differ from the reference in the last bits.
#pragma OPENCL FP_CONTRACT OFF

// Recipe 11.4: the coordinate reduced to one period.
INLINE float wrap_coordinate(float u, uint mode) {
  if (!isfinite(u)) u = 0.0f;
  if (mode == TEX_REPEAT) return u - floor(u);
  if (mode == TEX_MIRRORED) return u - 2.0f * floor(u * 0.5f);
  return min(max(u, 0.0f), 1.0f);
}

// Recipe 11.4: a texel index i in [-1, 2n] into [0, n-1].
INLINE int wrap_texel(int i, int n, uint mode) {
  if (mode == TEX_REPEAT) return i < 0 ? i + n : (i >= n ? i - n : i);
  if (mode == TEX_MIRRORED) {
    const int k = i < 0 ? -1 - i : (i >= 2 * n ? i - 2 * n : i);
    return k < n ? k : 2 * n - 1 - k;
  }
  return min(max(i, 0), n - 1);
}

INLINE int level_width(const TextureParams* tp, int l) { return max(1, (int)tp->width >> l); }
INLINE int level_height(const TextureParams* tp, int l) { return max(1, (int)tp->height >> l); }

// Texel (x, y) of level l as linear RGB: t / 65535 per channel.
INLINE float3 fetch(const TextureParams* tp, const global ushort* texels, int l, int x, int y) {
  const uint at = tp->level_offset[l] + (uint)(y * level_width(tp, l) + x);
  const ushort4 t = vload4(at, texels);
  return (float3)((float)t.x / 65535.0f, (float)t.y / 65535.0f, (float)t.z / 65535.0f);
}

INLINE float3 lerp3(float3 a, float3 b, float f) {
  return (float3)(a.x + f * (b.x - a.x), a.y + f * (b.y - a.y), a.z + f * (b.z - a.z));
}

// Recipe 11.4: bilinear filtering on level l.
INLINE float3 sample_bilinear(const TextureParams* tp, const global ushort* texels, int l, float u, float v) {
  const int w = level_width(tp, l), h = level_height(tp, l);
  const float x = wrap_coordinate(u, tp->wrap_s) * (float)w - 0.5f;
  const float y = wrap_coordinate(v, tp->wrap_t) * (float)h - 0.5f;
  const float x0 = floor(x), y0 = floor(y);
  const float fx = x - x0, fy = y - y0;
  const int i0 = (int)x0, j0 = (int)y0;
  const int ia = wrap_texel(i0, w, tp->wrap_s), ib = wrap_texel(i0 + 1, w, tp->wrap_s);
  const int ja = wrap_texel(j0, h, tp->wrap_t), jb = wrap_texel(j0 + 1, h, tp->wrap_t);
  const float3 top = lerp3(fetch(tp, texels, l, ia, ja), fetch(tp, texels, l, ib, ja), fx);
  const float3 bottom = lerp3(fetch(tp, texels, l, ia, jb), fetch(tp, texels, l, ib, jb), fx);
  return lerp3(top, bottom, fy);
}

// Recipe 11.3: lambda = 0.5 log2(max(|d(uv)/dx|^2, |d(uv)/dy|^2)) in level-0 texels, in [0, levels-1].
INLINE float texture_lod(const TextureParams* tp, float dudx, float dvdx, float dudy, float dvdy) {
  const float w = (float)tp->width, h = (float)tp->height;
  const float ax = dudx * w, bx = dvdx * h, ay = dudy * w, by = dvdy * h;
  const float rx = ax * ax + bx * bx, ry = ay * ay + by * by;
  const float rho2 = rx < ry ? ry : rx;  // std::max(rx, ry), NaN included
  const float lambda = 0.5f * log2(rho2);
  const float top = (float)(tp->levels - 1u);
  if (!(lambda > 0.0f)) return 0.0f;
  return lambda > top ? top : lambda;
}

// Recipe 11.5: the sampler's filter at (u, v).
INLINE float3 sample_texture(const TextureParams* tp, const global ushort* texels, float u, float v,
                             float dudx, float dvdx, float dudy, float dvdy) {
  if (tp->filter == TEX_NEAREST) {
    const int w = (int)tp->width, h = (int)tp->height;
    const int i = (int)floor(wrap_coordinate(u, tp->wrap_s) * (float)w);
    const int j = (int)floor(wrap_coordinate(v, tp->wrap_t) * (float)h);
    return fetch(tp, texels, 0, wrap_texel(i, w, tp->wrap_s), wrap_texel(j, h, tp->wrap_t));
  }
  if (tp->filter == TEX_BILINEAR) return sample_bilinear(tp, texels, 0, u, v);
  const float lambda = texture_lod(tp, dudx, dvdx, dudy, dvdy);
  const float l0 = floor(lambda);
  const float f = lambda - l0;
  const int a = (int)l0, b = min(a + 1, (int)tp->levels - 1);
  const float3 ca = sample_bilinear(tp, texels, a, u, v);
  // c_a + f (c_b - c_a) is exactly c_a when f == 0 or b == a (finite texels): skip the second level.
  if (f == 0.0f || b == a) return ca;
  return lerp3(ca, sample_bilinear(tp, texels, b, u, v), f);
}

// One record's constants for recipe 11.2: vertex uvs, d pw_k / dx and / dy summed with and without
// the uvs (they do not vary over the triangle), and the material's texture.
typedef struct {
  float u[3], v[3];
  float sx, sy;            // d s / dx, d s / dy
  float nux, nvx, nuy, nvy;  // d(sum pw_k u_k) / dx, ... (N of d(N/s))
  int tex;                 // index into the texture table, -1: untextured
} TexRecord;

// Recipe 11.2 set-up of record (a, b, c) (rasterization order, window positions w0..w2, 1/w r0..r2).
INLINE TexRecord tex_record(const global float2* vuv, uint a, uint b, uint c, long x0, long y0, long x1, long y1,
                            long x2, long y2, float r0, float r1, float r2, float inv_area, int tex) {
  TexRecord t;
  t.tex = tex;
  const float2 A = vuv[a], B = vuv[b], C = vuv[c];
  t.u[0] = A.x, t.u[1] = B.x, t.u[2] = C.x;
  t.v[0] = A.y, t.v[1] = B.y, t.v[2] = C.y;
  // Edge k: E0 v1 -> v2, E1 v2 -> v0, E2 v0 -> v1; a pixel step in x changes E_k by -(b.y - a.y) * 256.
  const float gx0 = convert_float(-(y2 - y1) * 256) * inv_area;
  const float gx1 = convert_float(-(y0 - y2) * 256) * inv_area;
  const float gx2 = convert_float(-(y1 - y0) * 256) * inv_area;
  const float gy0 = convert_float((x2 - x1) * 256) * inv_area;
  const float gy1 = convert_float((x0 - x2) * 256) * inv_area;
  const float gy2 = convert_float((x1 - x0) * 256) * inv_area;
  const float qx0 = gx0 * r0, qx1 = gx1 * r1, qx2 = gx2 * r2;
  const float qy0 = gy0 * r0, qy1 = gy1 * r1, qy2 = gy2 * r2;
  t.sx = (qx0 + qx1) + qx2;
  t.sy = (qy0 + qy1) + qy2;
  t.nux = (qx0 * t.u[0] + qx1 * t.u[1]) + qx2 * t.u[2];
  t.nvx = (qx0 * t.v[0] + qx1 * t.v[1]) + qx2 * t.v[2];
  t.nuy = (qy0 * t.u[0] + qy1 * t.u[1]) + qy2 * t.u[2];
  t.nvy = (qy0 * t.v[0] + qy1 * t.v[1]) + qy2 * t.v[2];
  return t;
}

// Recipe 11.1-11.2 at one sample with perspective weights p0..p2 and pw sum s: the texture colour.
// `tp`: a private copy of the record's texture (PoCL reloads global fields after every private store).
INLINE float3 texel_colour(const TexRecord* r, const TextureParams* tp, const global ushort* texels,
                           float p0, float p1, float p2, float s) {
  const float u = (p0 * r->u[0] + p1 * r->u[1]) + p2 * r->u[2];
  const float v = (p0 * r->v[0] + p1 * r->v[1]) + p2 * r->v[2];
  const float dudx = (r->nux - u * r->sx) / s, dvdx = (r->nvx - v * r->sx) / s;
  const float dudy = (r->nuy - u * r->sy) / s, dvdy = (r->nvy - v * r->sy) / s;
  const float m0 = tp->transform[0], m1 = tp->transform[1], m2 = tp->transform[2];
  const float m3 = tp->transform[3], m4 = tp->transform[4], m5 = tp->transform[5];
  const float tdudx = m0 * dudx + m1 * dvdx, tdvdx = m3 * dudx + m4 * dvdx;
  const float tdudy = m0 * dudy + m1 * dvdy, tdvdy = m3 * dudy + m4 * dvdy;
  const float ut = (m0 * u + m1 * v) + m2, vt = (m3 * u + m4 * v) + m5;
  return sample_texture(tp, texels, ut, vt, tdudx, tdvdx, tdudy, tdvdy);
}
