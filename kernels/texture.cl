// Texture sampling (docs/recipe.md section 11): coordinate wrap, texel fetch, bilinear and trilinear
// filtering and the LOD, eight pixels at a time (float8; only the texel fetches go lane by lane). CPU
// twin: render/ref/texture.cpp (the same names without the 8). Prepended to raster.cl.
// FP: FP_CONTRACT OFF; every expression in the order the reference writes it, every step a correctly
// rounded float operation (the LOD's log2 is the recipe's own polynomial, not OpenCL's log2), so
// the values are the reference's.
#pragma OPENCL FP_CONTRACT OFF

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

// Eight lanes at a time: recipe 11 with the reference's operations in the reference's order per lane
// on float8 / int8 (so the same values, log2 aside). The lanes of one call share one texture; `m`
// selects the lanes that sample (the others fetch nothing and their results are unused).

// floor(x) where |x| < 2^23, as a float: truncation and a correction for negative non-integers (only
// -0 comes back as +0, which no caller can tell apart: u - floor(u) and every product of it give the
// same texel indices and weights). Elsewhere the value is meaningless: the caller selects (every
// float of magnitude >= 2^23 is an integer). PoCL's floor is a generic sequence of ~15 vector
// instructions.
INLINE float8 floor_trunc8(float8 x) {
  const float8 t = convert_float8(convert_int8(x));  // toward zero; exact where |x| < 2^23
  return t - select((float8)(0.0f), (float8)(1.0f), x < t);
}

// floor(x) for |x| < 2^23 (a footprint's texel coordinate, u_r * n - 0.5 with u_r in [0, 2] and
// n <= 2^14; an LOD in [0, 15]) as an integer, and as a float in *x0: floor_trunc8's values and their
// int8, with one conversion fewer than floor_trunc8 followed by convert_int8.
INLINE int8 floor_small8(float8 x, float8* x0) {
  const int8 t = convert_int8(x);                  // toward zero, exact
  const int8 i = t + (x < convert_float8(t));      // the comparison is -1 where x is a negative non-integer
  *x0 = convert_float8(i);
  return i;
}

// Recipe 11.4: the coordinate reduced to one period. Repeat and mirrored repeat take one test for
// both of the reference's special cases: where |q| >= 2^23 (q = u, or u * 0.5 for mirrored) q is an
// integer, so u - floor(u) and u - 2 floor(u * 0.5) are exactly 0, and a non-finite u (which the
// reference reads as 0) gives 0 as well; below 2^23 the floor is floor_trunc8's.
INLINE float8 wrap_coordinate8(float8 u, uint mode) {
  if (mode == TEX_CLAMP) {
    u = select((float8)(0.0f), u, fabs(u) < (float8)(INFINITY));  // isfinite: NaN and +-inf compare false
    return min(max(u, (float8)(0.0f)), (float8)(1.0f));
  }
  const float8 q = mode == TEX_MIRRORED ? u * 0.5f : u;
  const float8 f = floor_trunc8(q);
  const float8 r = mode == TEX_MIRRORED ? u - 2.0f * f : u - f;
  return select((float8)(0.0f), r, fabs(q) < (float8)(8388608.0f));  // NaN compares false
}

// Recipe 11.4: a texel index i in [-1, 2n] into [0, n-1].
INLINE int8 wrap_texel8(int8 i, int8 n, uint mode) {
  if (mode == TEX_REPEAT) return select(select(i, i - n, i >= n), i + n, i < (int8)(0));
  if (mode == TEX_MIRRORED) {
    const int8 k = select(select(i, i - 2 * n, i >= 2 * n), -1 - i, i < (int8)(0));
    return select(2 * n - 1 - k, k, k < n);
  }
  return min(max(i, (int8)(0)), n - 1);
}

// Recipe 11.4's wrap of a footprint's two indices i0 and i0 + 1, for i0 = floor(u_r * n - 0.5) of a
// reduced coordinate: u_r in [0, 1] (repeat, clamp; u_r * n <= n) gives i0 in [-1, n - 1], so each
// rule has only one side to test; mirrored (u_r in [0, 2]) takes the whole rule. Same values as
// wrap_texel8 on both indices.
INLINE void wrap_pair8(int8 i0, int8 n, uint mode, int8* ia, int8* ib) {
  const int8 i1 = i0 + 1;
  if (mode == TEX_REPEAT) {
    *ia = select(i0, i0 + n, i0 < (int8)(0));
    *ib = select(i1, i1 - n, i1 >= n);
  } else if (mode == TEX_CLAMP) {
    *ia = max(i0, (int8)(0));
    *ib = min(i1, n - 1);
  } else {
    *ia = wrap_texel8(i0, n, mode);
    *ib = wrap_texel8(i1, n, mode);
  }
}

// The two texels of one row of a bilinear footprint for eight lanes at element offset at[q] (the
// padded-row index of the pair's first texel, rows are padded by their wrapped neighbours on the
// host: cl_pack::pad_texture_rows), for the two rows q = 0, 1; the 16-bit values t as floats (exact;
// recipe 11.4 filters in these units) into c[q][side][channel], side 0 the texel at the lower index.
// The buffer holds two planes: R and G interleaved (texel i's R at element 2i, G at 2i + 1), then B
// from element 2 * plane (cl_pack::pad_texture_rows), so a row's pair is one 8-byte load of R0 G0 R1
// G1 and one 4-byte load of B0 B1 per lane: 32 loads per level and chunk instead of 48 from three
// planes (and 6 bytes a texel, as before). Lanes outside m read texel 0 (their results are unused).
INLINE void gather_pairs8(const global ushort* texels, uint plane, const uint8 at[2], int8 m, float8 c[2][2][3]) {
  uint ai[2][CW] __attribute__((aligned(32)));
  // Both loops unrolled: else LLVM kept q a loop variable, so c lived in memory (12 stores here and 12
  // loads in the lerps per level; callgrind: -18.7 M instructions over the bench's two textured frames).
#pragma unroll
  for (int q = 0; q < 2; ++q) *(uint8*)(ai[q]) = select((uint8)(0u), at[q], as_uint8(m));
  const global uint* rg = (const global uint*)texels;  // texel i's (R, G) as one little-endian uint
  const global ushort* pb = texels + 2u * plane;
#pragma unroll
  for (int q = 0; q < 2; ++q) {
    const uint16 x = (uint16)(vload2(0, rg + ai[q][0]), vload2(0, rg + ai[q][1]), vload2(0, rg + ai[q][2]),
                              vload2(0, rg + ai[q][3]), vload2(0, rg + ai[q][4]), vload2(0, rg + ai[q][5]),
                              vload2(0, rg + ai[q][6]), vload2(0, rg + ai[q][7]));
    const uint8 t0 = x.even, t1 = x.odd;  // the pair's first and second texel, R in the low half
    c[q][0][0] = convert_float8(t0 & (uint8)(0xFFFFu));
    c[q][0][1] = convert_float8(t0 >> 16);
    c[q][1][0] = convert_float8(t1 & (uint8)(0xFFFFu));
    c[q][1][1] = convert_float8(t1 >> 16);
    const uint8 y = (uint8)(as_uint(vload2(0, pb + ai[q][0])), as_uint(vload2(0, pb + ai[q][1])),
                            as_uint(vload2(0, pb + ai[q][2])), as_uint(vload2(0, pb + ai[q][3])),
                            as_uint(vload2(0, pb + ai[q][4])), as_uint(vload2(0, pb + ai[q][5])),
                            as_uint(vload2(0, pb + ai[q][6])), as_uint(vload2(0, pb + ai[q][7])));
    c[q][0][2] = convert_float8(y & (uint8)(0xFFFFu));  // the lower address: little-endian low half
    c[q][1][2] = convert_float8(y >> 16);
  }
}

// One tap of eight lanes (nearest): texel at (gather_pairs8's layout) per lane and channel, t / 65535.
INLINE void gather8(const global ushort* texels, uint plane, uint8 at, int8 m, float8* r, float8* g, float8* b) {
  uint ai[CW] __attribute__((aligned(32)));
  *(uint8*)(ai) = select((uint8)(0u), at, as_uint8(m));
  const global uint* rg = (const global uint*)texels;
  const global ushort* pb = texels + 2u * plane;
  const uint8 x = (uint8)(rg[ai[0]], rg[ai[1]], rg[ai[2]], rg[ai[3]], rg[ai[4]], rg[ai[5]], rg[ai[6]], rg[ai[7]]);
  const ushort8 y = (ushort8)(pb[ai[0]], pb[ai[1]], pb[ai[2]], pb[ai[3]], pb[ai[4]], pb[ai[5]], pb[ai[6]], pb[ai[7]]);
  *r = convert_float8(x & (uint8)(0xFFFFu)) / 65535.0f;
  *g = convert_float8(x >> 16) / 65535.0f;
  *b = convert_float8(y) / 65535.0f;
}

// a + f (b - a), one rounding (recipe 11.4): vfmadd where the device has FMA; correctly rounded on any.
INLINE float8 lerp8(float8 a, float8 b, float8 f) { return fma(f, b - a, a); }

// Do the lanes m (some lane samples) all sample one level? Then it is *lv. One reduction (the
// largest level among them) and one comparison.
INLINE int one_level8(int8 l, int8 m, int* lv) {
  const int8 v = select((int8)(INT_MIN), l, m);
  const int4 a = max(v.lo, v.hi);
  const int2 b = max(a.lo, a.hi);
  *lv = max(b.x, b.y);
  return !mask_any8(m & (l != (int8)(*lv)));
}

// Level l's size w x h and first texel o per lane (recipe 11.1): when the lanes sample one level
// (`one`, the usual case: the LOD varies slowly over eight pixels) that level lv's, broadcast from
// one scalar look-up; else each lane's own.
INLINE void tex_level8(const TextureParams* tp, int8 l, int one, int lv, int8* w, int8* h, uint8* o) {
  if (one) {
    lv &= TEX_MAX_LEVELS - 1;
    *w = (int8)(max(1, (int)tp->width >> lv));
    *h = (int8)(max(1, (int)tp->height >> lv));
    *o = (uint8)(tp->level_offset[lv]);
    return;
  }
  *w = max((int8)(1), (int8)((int)tp->width) >> l);
  *h = max((int8)(1), (int8)((int)tp->height) >> l);
  int li[8];
  uint base[8];
  vstore8(l, 0, li);
  for (int k = 0; k < 8; ++k) base[k] = tp->level_offset[li[k] & (TEX_MAX_LEVELS - 1)];
  *o = vload8(0, base);
}

// Recipe 11.4: bilinear filtering of one level (size w x h, first texel o, per lane) at the reduced
// coordinates ur, vr, in texel units (t, not t / 65535: the division comes once, after filtering).
INLINE void bilinear_texels8(const global ushort* texels, const TextureParams* tp, float8 ur, float8 vr, int8 w,
                             int8 h, uint8 o, int8 m, uint wrap_s, uint wrap_t, float8* cr, float8* cg, float8* cb) {
  const float8 x = ur * convert_float8(w) - 0.5f;
  const float8 y = vr * convert_float8(h) - 0.5f;
  float8 x0, y0;
  const int8 i0 = floor_small8(x, &x0), j0 = floor_small8(y, &y0);
  const float8 fx = x - x0, fy = y - y0;
  int8 ja, jb;
  wrap_pair8(j0, h, wrap_t, &ja, &jb);
  // Where the row pair (ia, ib) starts in a padded row (element x + 1 holds texel wrap(x) for x in
  // [-1, w]: cl_pack::pad_texture_rows). Repeat and clamp (u_r in [0, 1], so i0 in [-1, w - 1]): at
  // i0 + 1, whose two elements are wrap(i0) = ia and wrap(i0 + 1) = ib themselves, so neither index
  // is wrapped here. Mirrored repeat (i0 in [-1, 2w - 1]): both wrapped; at ia + 1 when ib = ia + 1;
  // at ib + 1, the two swapped, when ib = ia - 1 (the reversed half); else (ia = ib at an edge) at w
  // when ia = w - 1, at 0 when ia = 0: always the same two texels as two loads would fetch.
  int8 start = i0 + 1, swap = (int8)(0);
  const int mirrored = wrap_s == TEX_MIRRORED;
  if (mirrored) {
    int8 ia, ib;
    wrap_pair8(i0, w, wrap_s, &ia, &ib);
    swap = ib == ia - 1;
    start = select(select(select((int8)(0), w, ia == w - 1), ib + 1, swap), ia + 1, ib == ia + 1);
  }
  const int8 ws = w + 2;
  const uint8 at[2] = {o + convert_uint8(ja * ws + start), o + convert_uint8(jb * ws + start)};
  float8 c[2][2][3];
  gather_pairs8(texels, tp->plane, at, m, c);
  if (mirrored && mask_any8(m & swap)) {  // only mirrored repeat swaps: the others skip the selects
    for (int q = 0; q < 2; ++q)
      for (int k = 0; k < 3; ++k) {
        const float8 l = c[q][0][k], r = c[q][1][k];
        c[q][0][k] = select(l, r, swap);
        c[q][1][k] = select(r, l, swap);
      }
  }
  *cr = lerp8(lerp8(c[0][0][0], c[0][1][0], fx), lerp8(c[1][0][0], c[1][1][0], fx), fy);
  *cg = lerp8(lerp8(c[0][0][1], c[0][1][1], fx), lerp8(c[1][0][1], c[1][1][1], fx), fy);
  *cb = lerp8(lerp8(c[0][0][2], c[0][1][2], fx), lerp8(c[1][0][2], c[1][1][2], fx), fy);
}

// Recipe 11.3's log2 per lane (r >= 0 or NaN): the exponent plus a fixed polynomial of the
// mantissa, the reference's operations in its order, so the LOD is the reference's bit for bit
// (PoCL's log2 was a table look-up per lane: ~120 instructions for eight lanes, this ~30).
INLINE float8 lod_log2_8(float8 r) {
  const uint8 bits = as_uint8(r);
  const float8 e = convert_float8(convert_int8((bits >> 23) & (uint8)(0xFFu)) - 127);
  const float8 x = as_float8((bits & (uint8)(0x7FFFFFu)) | (uint8)(0x3F800000u)) - 1.0f;  // mantissa - 1, [0, 1)
  float8 p = (float8)(0.0073954020626842976f);
  p = fma(p, x, (float8)(-0.04194501042366028f));
  p = fma(p, x, (float8)(0.11183207482099533f));
  p = fma(p, x, (float8)(-0.1962389498949051f));
  p = fma(p, x, (float8)(0.27522119879722595f));
  p = fma(p, x, (float8)(-0.3582990765571594f));
  p = fma(p, x, (float8)(0.48067888617515564f));
  p = fma(p, x, (float8)(-0.7213395237922668f));
  p = fma(p, x, (float8)(1.4426950216293335f));
  return fma(x, p, e);
}

// Recipe 11.3's rho^2 per lane, from the numerators d(u')/dx * s ... of the transformed uv's
// derivatives (tex_coords8) on a level-0 of w x h texels: one division (by s^2) instead of four.
INLINE float8 texture_rho2_8(float8 nux, float8 nvx, float8 nuy, float8 nvy, float8 s, float8 w, float8 h) {
  const float8 ax = nux * w, bx = nvx * h, ay = nuy * w, by = nvy * h;
  const float8 rx = fma(ax, ax, bx * bx), ry = fma(ay, ay, by * by);
  return select(rx, ry, rx < ry) / (s * s);  // std::max(rx, ry), NaN included, over s^2
}

// Recipe 11.3 per lane, from rho^2 (texture_rho2_8, computed in the resolve).
INLINE float8 texture_lod8(const TextureParams* tp, float8 rho2) {
  const float8 lambda = select((float8)(0.0f), 0.5f * lod_log2_8(rho2), rho2 == rho2);  // NaN: 0
  const float top = (float)(tp->levels - 1u);
  return select(select(lambda, (float8)(top), lambda > top), (float8)(0.0f), (lambda > 0.0f) == (int8)(0));
}

// Recipe 11.5 per lane (the lanes m; some lane of m samples) with the sampler's modes wrap_s, wrap_t,
// filter (constants where sample_texture8 knows them, so that copy has no mode tests).
INLINE void sample_modes8(const TextureParams* tp, const global ushort* texels, float8 u, float8 v, float8 rho2,
                          int8 m, uint wrap_s, uint wrap_t, uint filter, float8* cr, float8* cg, float8* cb) {
  const float8 ur = wrap_coordinate8(u, wrap_s), vr = wrap_coordinate8(v, wrap_t);  // both levels' too
  if (filter == TEX_NEAREST) {
    const int w = (int)tp->width, h = (int)tp->height;
    float8 xf, yf;  // unused
    const int8 i = floor_small8(ur * (float)w, &xf), j = floor_small8(vr * (float)h, &yf);
    const int8 x = wrap_texel8(i, (int8)(w), wrap_s), y = wrap_texel8(j, (int8)(h), wrap_t);
    gather8(texels, tp->plane, (uint8)(tp->level_offset[0]) + convert_uint8(y * (w + 2) + x + 1), m, cr, cg, cb);
    return;
  }
  float8 r, g, b;
  if (filter == TEX_BILINEAR) {
    bilinear_texels8(texels, tp, ur, vr, (int8)((int)tp->width), (int8)((int)tp->height),
                     (uint8)(tp->level_offset[0]), m, wrap_s, wrap_t, &r, &g, &b);
  } else {
    const float8 lambda = texture_lod8(tp, rho2);
    float8 l0;
    const int8 a = floor_small8(lambda, &l0), lb = min(a + 1, (int8)((int)tp->levels - 1));
    const float8 f = lambda - l0;
    int8 w, h;
    uint8 o;
    int la;
    const int one = one_level8(a, m, &la);  // then level lb is one level as well, la + 1 or the top
    tex_level8(tp, a, one, la, &w, &h, &o);
    bilinear_texels8(texels, tp, ur, vr, w, h, o, m, wrap_s, wrap_t, &r, &g, &b);
    // c_a + f (c_b - c_a) is exactly c_a when f == 0 or b == a: those lanes skip the second level.
    const int8 two = m & (f != 0.0f) & (lb != a);
    if (mask_any8(two)) {
      float8 r2, g2, b2;
      tex_level8(tp, lb, one, min(la + 1, (int)tp->levels - 1), &w, &h, &o);
      bilinear_texels8(texels, tp, ur, vr, w, h, o, two, wrap_s, wrap_t, &r2, &g2, &b2);
      r = select(r, lerp8(r, r2, f), two);
      g = select(g, lerp8(g, g2, f), two);
      b = select(b, lerp8(b, b2, f), two);
    }
  }
  *cr = r / 65535.0f;  // recipe 11.5: one division per channel, after filtering
  *cg = g / 65535.0f;
  *cb = b / 65535.0f;
}

// Recipe 11.5 per lane (the lanes m; some lane of m samples). Trilinear with repeat on both axes
// (glTF's default) or clamp on both runs a copy compiled for those modes: LLVM kept the generic copy's
// mode tests as branches at each of the six places they decide, with the registers spilled around
// them. Everything else (mirrored repeat, mixed modes, nearest, bilinear) takes the generic copy;
// every copy computes the same values.
INLINE void sample_texture8(const TextureParams* tp, const global ushort* texels, float8 u, float8 v, float8 rho2,
                            int8 m, float8* cr, float8* cg, float8* cb) {
  const uint ws = tp->wrap_s, wt = tp->wrap_t, f = tp->filter;
  if (f == TEX_TRILINEAR && ws == wt && ws == TEX_REPEAT)
    sample_modes8(tp, texels, u, v, rho2, m, TEX_REPEAT, TEX_REPEAT, TEX_TRILINEAR, cr, cg, cb);
  else if (f == TEX_TRILINEAR && ws == wt && ws == TEX_CLAMP)
    sample_modes8(tp, texels, u, v, rho2, m, TEX_CLAMP, TEX_CLAMP, TEX_TRILINEAR, cr, cg, cb);
  else
    sample_modes8(tp, texels, u, v, rho2, m, ws, wt, f, cr, cg, cb);
}

// Eight lanes' record constants (TexRecord per lane: broadcast from one record, or gathered).
typedef struct {
  float8 u0, u1, u2, v0, v1, v2;
  float8 sx, sy, nux, nvx, nuy, nvy;
} TexLanes;

INLINE TexLanes tex_lanes_of(const TexRecord* r) {
  TexLanes t;
  t.u0 = (float8)(r->u[0]), t.u1 = (float8)(r->u[1]), t.u2 = (float8)(r->u[2]);
  t.v0 = (float8)(r->v[0]), t.v1 = (float8)(r->v[1]), t.v2 = (float8)(r->v[2]);
  t.sx = (float8)(r->sx), t.sy = (float8)(r->sy);
  t.nux = (float8)(r->nux), t.nvx = (float8)(r->nvx), t.nuy = (float8)(r->nuy), t.nvy = (float8)(r->nvy);
  return t;
}

// Recipe 11.1-11.3 for eight lanes: the perspective-correct uv at weights p0..p2 (pw sum s) through
// the material's uv transform `mt` (6 floats), and rho^2 of the LOD from the analytic derivatives'
// numerators (d(N/s) = (dN - u ds) / s: the numerator dN - u ds, transformed, and s^2 once) on a
// texture of w x h texels: c[0..2] = u', v', rho^2.
INLINE void tex_coords8(const TexLanes* r, const float* mt, float w, float h, float8 p0, float8 p1, float8 p2,
                        float8 s, float8 c[3]) {
  const float8 u = (p0 * r->u0 + p1 * r->u1) + p2 * r->u2;
  const float8 v = (p0 * r->v0 + p1 * r->v1) + p2 * r->v2;
  const float8 nux = r->nux - u * r->sx, nvx = r->nvx - v * r->sx;  // du/dx * s, ...
  const float8 nuy = r->nuy - u * r->sy, nvy = r->nvy - v * r->sy;
  const float m0 = mt[0], m1 = mt[1], m2 = mt[2], m3 = mt[3], m4 = mt[4], m5 = mt[5];
  c[0] = (m0 * u + m1 * v) + m2;
  c[1] = (m3 * u + m4 * v) + m5;
  c[2] = texture_rho2_8(m0 * nux + m1 * nvx, m3 * nux + m4 * nvx, m0 * nuy + m1 * nvy, m3 * nuy + m4 * nvy, s,
                        (float8)(w), (float8)(h));
}
