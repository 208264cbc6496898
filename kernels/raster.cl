// Per-tile rasterization (coverage with the top-left rule, depth test) into the visibility plane, and
// the attribute resolve of the winning triangle per pixel into the G-buffer (recipe sections 6-8).
// CPU twins (same names): raster_triangles and resolve_gbuffer in render/ref/raster.cpp; the fused
// resolve_shade_gbuffer is resolve_gbuffer then shade_gbuffer (render/ref/shade.cpp). Anti-aliasing's
// kernel is kernels/samples.cl, a program of its own built on first use, with this file's helpers
// (RASTER_HELPERS_ONLY, kernels/raster_helpers_only.cl, leaves this file's kernels out of it).
//
// Determinism: every pixel keeps the minimum of (z, key) over the fragments covering it, with
// key = (triangle << 3) | fan index and z compared as a value (-0 == +0). That is exactly what the
// recipe's sequential "z < stored, or equal and lower index" produces, independent of list order.
#pragma OPENCL FP_CONTRACT OFF

// Private tile arrays are 64-byte aligned and accessed CW elements at a time from multiples of CW:
// these aligned accesses let LLVM emit one 32-byte move, where a vstore8 (4-byte alignment) became
// two 16-byte stores and a shuffle in PoCL's code.
#define PRIV8F(p) (*(float8*)(p))
#define PRIV8U(p) (*(uint8*)(p))

// How covered_float16 converts a record's edge values (below).
#define CONV_LONG 0
#define CONV_INT 1
#ifdef cl_khr_fp64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#define CONV_MAGIC 2
#define CONV_FAST CONV_MAGIC   // area2 < 2^51
#define CONV_FAST_LIMIT (1l << 51)
#else
#define CONV_MAGIC CONV_LONG
#define CONV_FAST CONV_INT     // area2 < 2^31
#define CONV_FAST_LIMIT 0x7FFFFFFFl
#endif

// Edge set-up of one record: vertices, fixed-point edge coefficients, top-left thresholds.
typedef struct {
  long x[3], y[3];
  long t[3];        // 0 where edge k is top-left (E == 0 counts as inside), else 1
  long8 lane[3];    // E_k change along a chunk: -(b.y - a.y) * 256 * lane
  long8 row[3];     // E_k change from one pixel row to the next: (b.x - a.x) * 256
  long8 chunk[3];   // E_k change from one chunk to the next in a row: -(b.y - a.y) * 256 * CW
  long gx[3], gy[3]; // E_k change per 1/256 pixel of the sample in x: -(b.y - a.y), in y: (b.x - a.x)
  int4 box;         // candidate pixels clamped to the tile
  int conv;         // how covered_float16 converts this record's E_k (in [0, area2] where covered)
  long ox, oy;      // the pass's sample offset in the pixel (128: the centre; recipe 10's sample offsets)
} EdgeSetup;

// Also returns the three vertices' NDC z in *zn. `box`: the record's pixel box; (ox, oy): the
// sample's offset in the pixel.
INLINE EdgeSetup edge_setup(const global uint4* vraster, uint a, uint b, uint c, int4 box, int px0, int py0,
                            long ox, long oy, float* zn) {
  EdgeSetup s;
  const int4 w[3] = {as_int4(vraster[a]), as_int4(vraster[b]), as_int4(vraster[c])};
  for (int k = 0; k < 3; ++k) {
    s.x[k] = w[k].x;
    s.y[k] = w[k].y;
    zn[k] = as_float(w[k].z);
  }
  const long8 lanes = (long8)(0, 1, 2, 3, 4, 5, 6, 7);
  for (int k = 0; k < 3; ++k) {
    int ka = k == 0 ? 1 : (k == 1 ? 2 : 0);   // edge 0: v1 -> v2, edge 1: v2 -> v0, edge 2: v0 -> v1
    int kb = k == 0 ? 2 : (k == 1 ? 0 : 1);
    s.t[k] = is_top_left((int)s.x[ka], (int)s.y[ka], (int)s.x[kb], (int)s.y[kb]) ? 0 : 1;
    s.lane[k] = lanes * (-(s.y[kb] - s.y[ka]) * SUBPIXEL);
    s.row[k] = (long8)((s.x[kb] - s.x[ka]) * SUBPIXEL);
    s.chunk[k] = (long8)(-(s.y[kb] - s.y[ka]) * (SUBPIXEL * CW));
    s.gx[k] = -(s.y[kb] - s.y[ka]);
    s.gy[k] = s.x[kb] - s.x[ka];
  }
  s.box = (int4)(max(box.x, px0), min(box.y, px0 + TILE - 1), max(box.z, py0), min(box.w, py0 + TILE - 1));
  s.ox = ox;
  s.oy = oy;
  const long area2 = (s.x[2] - s.x[1]) * (s.y[0] - s.y[1]) - (s.y[2] - s.y[1]) * (s.x[0] - s.x[1]);  // E_0 at v0
  s.conv = area2 < CONV_FAST_LIMIT ? CONV_FAST : CONV_LONG;
  return s;
}

// Edge values E0, E1, E2 (recipe section 6, exact int64) for the CW samples starting at pixel (i, j).
INLINE void edge_values(const EdgeSetup* s, int i, int j, long8* e0, long8* e1, long8* e2) {
  long sx = (long)i * SUBPIXEL + s->ox, sy = (long)j * SUBPIXEL + s->oy;
  long v0 = (s->x[2] - s->x[1]) * (sy - s->y[1]) - (s->y[2] - s->y[1]) * (sx - s->x[1]);
  long v1 = (s->x[0] - s->x[2]) * (sy - s->y[2]) - (s->y[0] - s->y[2]) * (sx - s->x[2]);
  long v2 = (s->x[1] - s->x[0]) * (sy - s->y[0]) - (s->y[1] - s->y[0]) * (sx - s->x[0]);
  *e0 = (long8)(v0) + s->lane[0];
  *e1 = (long8)(v1) + s->lane[1];
  *e2 = (long8)(v2) + s->lane[2];
}

// E_k is affine in the sample position with integer coefficients, so stepping it by s->row and
// s->chunk (raster_triangles, resolve_by_record) gives exactly edge_values' results (same int64
// values, fewer multiplications).

// (float)E for lanes where E is a covered sample's edge value (in [0, area2]), exactly (the same
// float as convert_float16(e): one rounding to nearest of the same integer). AVX2 has no int64 ->
// float instruction (LLVM converts lane by lane), so CONV_FAST: where the device has doubles, for
// area2 < 2^51 (every triangle but a guard-band giant), through the exact double 2^52 + E (integer
// add to the bits of 2^52, one subtraction); else for area2 < 2^31 through int. Two variants only:
// each is inlined into every raster and resolve kernel (program size is start-up time). Other lanes' values are garbage with
// those and must be masked. `conv` is a constant after inlining. Measured on the bunny (CPU, load 7):
// raster_triangles + resolve 46 -> 39 ms at samples 1, samples 4 107 -> 79 ms.
INLINE float16 covered_float16(long16 e, const int conv) {
  if (conv == CONV_INT) return convert_float16(convert_int16(e));
#ifdef cl_khr_fp64
  if (conv == CONV_MAGIC) return convert_float16(as_double16(e + (long16)(0x4330000000000000l)) - (double16)(0x1p52));
#endif
  return convert_float16(e);
}

// The rows of one record for raster_tile (below); `conv`: EdgeSetup.conv, as a constant.
INLINE void raster_record_rows(const EdgeSetup* s, const long d[3][MAX_SAMPLE_GRID * MAX_SAMPLE_GRID + 1], int ns,
                               uint key, uint e, float inv_area, const float* zn, int px0, int py0,
                               float zt[][TILE * TILE], uint kt[][TILE * TILE], uint et[][TILE * TILE],
                               const int conv) {
  const float zn0 = zn[0], zn1 = zn[1], zn2 = zn[2];
  // One 16-lane pass per tile row of the box and position, lanes limited to the box's columns
  // (pixels outside the image are never rasterized).
  const int16 cols = (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15) + px0;
  const int16 in_box = (cols >= s->box.x) & (cols <= s->box.y);
  long8 er0, er1, er2;  // centre edge values at the first chunk of row j (the second: + s->chunk)
  edge_values(s, px0, s->box.z, &er0, &er1, &er2);
  for (int j = s->box.z; j <= s->box.w; ++j, er0 += s->row[0], er1 += s->row[1], er2 += s->row[2]) {
    const long16 c0 = (long16)(er0, er0 + s->chunk[0]), c1 = (long16)(er1, er1 + s->chunk[1]);
    const long16 c2 = (long16)(er2, er2 + s->chunk[2]);
    const int p = (j - py0) * TILE;
    for (int q = 0; q < ns; ++q) {
      const long16 e0 = c0 + d[0][q], e1 = c1 + d[1][q], e2 = c2 + d[2][q];
      const int16 cov = in_box & convert_int16((e0 >= s->t[0]) & (e1 >= s->t[1]) & (e2 >= s->t[2]));
      if (!mask_any16(cov)) continue;
      float16 z = ((covered_float16(e0, conv) * inv_area) * zn0 + (covered_float16(e1, conv) * inv_area) * zn1) +
                  (covered_float16(e2, conv) * inv_area) * zn2;
      float16 zo = *(float16*)(zt[q] + p);
      uint16 ko = *(uint16*)(kt[q] + p);
      int16 win = cov & ((z < zo) | ((z == zo) & ((uint16)(key) < ko)));
      *(float16*)(zt[q] + p) = select(zo, z, win);
      *(uint16*)(kt[q] + p) = select(ko, (uint16)(key), win);
      *(uint16*)(et[q] + p) = select(*(uint16*)(et[q] + p), (uint16)(e), win);
    }
  }
}

// raster_tile's small-record path: the record's box, clipped to the tile, holds at most
// SMALL_BOX_PIXELS pixels and one sample position (the pixel centre in raster_triangles) is
// rasterized, so each of its pixels is tested on its own with scalar int64 edge values: the same
// E_k (recipe section 6, exact; stepped by the integer gradients along the box), the same
// top-left thresholds, the same b_k = (float)E_k * inv_area (convert_float of the int64 rounds to
// nearest as covered_float16 does) and z = (b0*zn0 + b1*zn1) + b2*zn2, and the same (z, key)
// minimum. The 16-lane row pass costs about as much for a 1-pixel box as for a 16-pixel row, and
// most of a dense mesh's records are a few pixels (on the armadillo at 1080p: raster_triangles
// 378 -> 333 M instructions with at most 4 pixels, 276 M with 9, 245 M with 16).
#define SMALL_BOX_PIXELS 16
INLINE void raster_record_small(const global uint4* vraster, uint8 rec, int4 box, uint e, int px0, int py0,
                                int ox, int oy, float* zt, uint* kt, uint* et) {
  const int4 w0 = as_int4(vraster[rec.s0]), w1 = as_int4(vraster[rec.s1]), w2 = as_int4(vraster[rec.s2]);
  const long x0 = w0.x, y0 = w0.y, x1 = w1.x, y1 = w1.y, x2 = w2.x, y2 = w2.y;
  const long t0 = is_top_left(w1.x, w1.y, w2.x, w2.y) ? 0 : 1;   // edge 0: v1 -> v2
  const long t1 = is_top_left(w2.x, w2.y, w0.x, w0.y) ? 0 : 1;   // edge 1: v2 -> v0
  const long t2 = is_top_left(w0.x, w0.y, w1.x, w1.y) ? 0 : 1;   // edge 2: v0 -> v1
  const float zn0 = as_float(w0.z), zn1 = as_float(w1.z), zn2 = as_float(w2.z);
  const float inv_area = as_float(rec.s5);
  const uint key = rec.s3;
  // E_k at the sample of the box's first pixel; per pixel step in x: -(b.y - a.y) * 256, in y:
  // (b.x - a.x) * 256.
  const long sx = (long)box.x * SUBPIXEL + ox, sy = (long)box.z * SUBPIXEL + oy;
  long r0 = (x2 - x1) * (sy - y1) - (y2 - y1) * (sx - x1);
  long r1 = (x0 - x2) * (sy - y2) - (y0 - y2) * (sx - x2);
  long r2 = (x1 - x0) * (sy - y0) - (y1 - y0) * (sx - x0);
  const long ix0 = -(y2 - y1) * SUBPIXEL, ix1 = -(y0 - y2) * SUBPIXEL, ix2 = -(y1 - y0) * SUBPIXEL;
  const long jy0 = (x2 - x1) * SUBPIXEL, jy1 = (x0 - x2) * SUBPIXEL, jy2 = (x1 - x0) * SUBPIXEL;
  for (int j = box.z; j <= box.w; ++j, r0 += jy0, r1 += jy1, r2 += jy2) {
    long e0 = r0, e1 = r1, e2 = r2;
    for (int i = box.x; i <= box.y; ++i, e0 += ix0, e1 += ix1, e2 += ix2) {
      if (e0 < t0 || e1 < t1 || e2 < t2) continue;
      const float z = ((convert_float(e0) * inv_area) * zn0 + (convert_float(e1) * inv_area) * zn1) +
                      (convert_float(e2) * inv_area) * zn2;
      const int p = (j - py0) * TILE + (i - px0);
      const float zo = zt[p];
      if (z < zo || (z == zo && key < kt[p])) {
        zt[p] = z;
        kt[p] = key;
        et[p] = e;
      }
    }
  }
}

// Recipes 6-7 for ns sample positions of every pixel of the tile at (px0, py0) at once (position q
// at (ox[q], oy[q]) in the pixel; the pixel centre alone without anti-aliasing): the n bin entries
// from `start` in list order; each record's set-up once, then per tile row the edge values of each
// position stepped from the centre's (E_k is affine in the sample: exact int64), coverage and
// depth. Fills zt[q] (depth), kt[q] (key, KEY_EMPTY: uncovered) and et[q] (the winning bin entry, an
// index in the tile's list). FP: b_k = (float)E_k * inv_area, z = (b0*zn0 + b1*zn1) + b2*zn2.
INLINE void raster_tile(const global uint4* vraster, const global uint8* records, const global uint* bins,
                        uint start, uint n, int px0, int py0, const int* ox, const int* oy, int ns,
                        float zt[][TILE * TILE], uint kt[][TILE * TILE], uint et[][TILE * TILE]) {
  for (int s = 0; s < ns; ++s)
    for (int p = 0; p < TILE * TILE; p += CW) {
      PRIV8F(zt[s] + p) = (float8)(INFINITY);
      PRIV8U(kt[s] + p) = (uint8)(KEY_EMPTY);
      PRIV8U(et[s] + p) = (uint8)(0u);
    }
  for (uint e = 0; e < n; ++e) {
    const uint8 rec = records[bins[start + e]];
    const int4 rb = record_box(rec);
    const int4 cb = (int4)(max(rb.x, px0), min(rb.y, px0 + TILE - 1), max(rb.z, py0), min(rb.w, py0 + TILE - 1));
    if (cb.x > cb.y || cb.z > cb.w) continue;
    if (ns == 1 && (cb.y - cb.x + 1) * (cb.w - cb.z + 1) <= SMALL_BOX_PIXELS) {
      raster_record_small(vraster, rec, cb, e, px0, py0, ox[0], oy[0], zt[0], kt[0], et[0]);
      continue;
    }
    float zn[3];
    EdgeSetup s = edge_setup(vraster, rec.s0, rec.s1, rec.s2, record_box(rec), px0, py0, 128, 128, zn);
    if (s.box.x > s.box.y || s.box.z > s.box.w) continue;
    long d[3][MAX_SAMPLE_GRID * MAX_SAMPLE_GRID + 1];  // E_k at position q minus E_k at the centre
    for (int q = 0; q < ns; ++q) {
      const long dx = ox[q] - 128, dy = oy[q] - 128;
      for (int c = 0; c < 3; ++c) d[c][q] = dx * s.gx[c] + dy * s.gy[c];
    }
    if (s.conv == CONV_FAST)
      raster_record_rows(&s, d, ns, rec.s3, e, as_float(rec.s5), zn, px0, py0, zt, kt, et, CONV_FAST);
    else
      raster_record_rows(&s, d, ns, rec.s3, e, as_float(rec.s5), zn, px0, py0, zt, kt, et, CONV_LONG);
  }
}

// The end of a pixel-centre raster (kt, et: raster_tile's): the vis plane (GP_VIS, in `vis`) gets
// each pixel's winning record (REC_EMPTY where uncovered); the tile's n bin entries from `start` are
// compacted to those that won a pixel, counted in tile_winners[tile] (at most TILE * TILE).
INLINE void write_vis_compact(const global FrameParams* fp, const uint* kt, const uint* et, global uint* bins,
                              uint start, uint n, int band_ty0, int tx, int ty, global uint* tile_winners,
                              global uint* gplanes) {
  const uint tile = (uint)(ty * fp->tiles_x + tx);
  // The entries that won a pixel are flagged (bit 31; record indices stay below 2^31) and the list
  // is compacted to them in place, so that the resolve visits nothing else.
  global uint* vis = gplanes + GP_VIS * fp->plane_stride + band_tile_base(fp, band_ty0, tx, ty);
  // A chunk that one entry won whole (or that nothing covers) is written at once; mixed chunks go
  // pixel by pixel. `last` only saves repeated flag stores (flagging is idempotent).
  uint last = 0xFFFFFFFFu;
  for (int c = 0; c < TILE * TILE; c += CW) {
    const int8 empty = as_int8(vload8(0, kt + c) == (uint8)(KEY_EMPTY));
    const uint8 ec = vload8(0, et + c);
    if (!mask_any8(empty | as_int8(ec != (uint8)(ec.s0)))) {
      const uint e = ec.s0, v = bins[start + e] & 0x7FFFFFFFu;
      vstore8((uint8)(v), 0, vis + c);
      if (e != last) bins[start + e] = v | 0x80000000u;
      last = e;
      continue;
    }
    if (!mask_any8(~empty)) {
      vstore8((uint8)(REC_EMPTY), 0, vis + c);
      continue;
    }
    for (int p = c; p < c + CW; ++p) {
      if (kt[p] == KEY_EMPTY) {
        vis[p] = REC_EMPTY;
        continue;
      }
      const uint e = et[p], v = bins[start + e] & 0x7FFFFFFFu;
      vis[p] = v;
      if (e != last) bins[start + e] = v | 0x80000000u;
      last = e;
    }
  }
  uint w = 0;
  for (uint e = 0; e < n; ++e) {
    uint v = bins[start + e];
    if (v & 0x80000000u) bins[start + w++] = v & 0x7FFFFFFFu;
  }
  tile_winners[tile] = w;
}

#ifndef RASTER_HELPERS_ONLY
// NDRange: 2D (tiles_x, band tile rows), local (1, 1): one work-item per tile (raster_tile at the
// pixel centres, fp->sample_x/y = 128). Args: band_ty0 = first tile row of the band. Writes GP_VIS
// of the band, and compacts the tile's bin list to the entries that won a pixel (their count in
// tile_winners, at most TILE * TILE). With anti-aliasing, kernels/samples.cl raster_shade_samples
// runs in its place (and does the same at its end). FP: FP_CONTRACT OFF (raster_tile).
kernel void raster_triangles(const global FrameParams* fp, const global uint4* vraster, const global uint8* records,
                         const global uint* tile_counts, const global uint* tile_offsets,
                         global uint* bins, int band_ty0, global uint* tile_winners, global uint* gplanes) {
  int tx = get_global_id(0), ty = band_ty0 + (int)get_global_id(1);
  if (tx >= fp->tiles_x || ty >= fp->tiles_y) return;
  uint tile = (uint)(ty * fp->tiles_x + tx);
  int px0 = tx * TILE, py0 = ty * TILE;

  float zt[1][TILE * TILE] __attribute__((aligned(64)));  // winning depth, key, and bin entry (index in
  uint kt[1][TILE * TILE] __attribute__((aligned(64)));   // the tile list)
  uint et[1][TILE * TILE] __attribute__((aligned(64)));
  uint start = tile_offsets[tile], n = tile_counts[tile];
  const int ox = fp->sample_x, oy = fp->sample_y;
  raster_tile(vraster, records, bins, start, n, px0, py0, &ox, &oy, 1, zt, kt, et);
  write_vis_compact(fp, kt[0], et[0], bins, start, n, band_ty0, tx, ty, tile_winners, gplanes);
}
#endif  // RASTER_HELPERS_ONLY


INLINE float16 interp16(float16 p0, float16 p1, float16 p2, float a0, float a1, float a2) {
  return (p0 * a0 + p1 * a1) + p2 * a2;
}
INLINE void sel16(float* p, float16 v, int16 m) { *(float16*)p = select(*(float16*)p, v, m); }
INLINE void sel8(float* p, float8 v, int8 m) { PRIV8F(p) = select(PRIV8F(p), v, m); }  // p: aligned

// A tile's G-buffer in private memory (L1-resident), filled by resolve_tile.
typedef struct {
  uint rec[TILE * TILE];    // winning record per pixel (REC_EMPTY: uncovered)
  uint obj[TILE * TILE];    // object index (valid where rec != REC_EMPTY)
  uint mat[TILE * TILE];    // material index (record_material; valid where rec != REC_EMPTY)
  float z[TILE * TILE];     // eye depth
  float n[3][TILE * TILE];  // unit normal used for shading
  float p[3][TILE * TILE];  // world position
  float c[3][TILE * TILE];  // gouraud colour
  float k[3][TILE * TILE];  // kd multiplier: the interpolated vertex colour, 1 for objects without
  float uv[2][TILE * TILE]; // the mesh's uv (the uv output)
  float tc[3][TILE * TILE]; // textured pixels (recipe 11.2-11.3): u', v', the LOD's rho^2
  int tex[TILE * TILE];     // the covered pixel's texture, -1: none (frames with textures)
  int sdx[TILE * TILE];     // with ResolveWants.at_samples: the pixel's shading point, in 1/256 pixel
  int sdy[TILE * TILE];     // from fp->sample_x / sample_y (recipe 10 step 3)
  int tex_lo, tex_hi;       // frames with textures: at most the least, at least the largest texture of a
                            // textured pixel (INT_MAX, -1: none), kept by the resolve for texture_tile
} __attribute__((aligned(64))) TilePlanes;

// Which planes resolve_tile computes; at_samples: each pixel's attributes at its own point
// (TilePlanes.sdx / sdy) instead of at fp->sample_x / sample_y; compiled into kernels/samples.cl's
// program only (RASTER_HELPERS_ONLY): LLVM kept those paths in the raster kernels although their
// resolve_wants sets it to 0, 0.3 of the program's 2.0 MB.
typedef struct {
  int z, n, p, c, k, uv, at_samples;
} ResolveWants;

// The texture inputs of the lanes `m` of the 8 pixels at p (aligned): texture `tex` (w x h texels)
// sampled at the coordinates of record lanes `tl` (recipe 11.1-11.3).
INLINE void store_tex_coords8(const TexLanes* tl, const float* mt, float w, float h, TilePlanes* t, int p, int8 m,
                              int8 tex, float8 p0, float8 p1, float8 p2, float8 sum) {
  if (!mask_any8(m)) return;
  float8 c[3];
  tex_coords8(tl, mt, w, h, p0, p1, p2, sum, c);
  // Written out: LLVM kept a loop over k, with c stored to the stack first (+15 instructions).
  sel8(t->tc[0] + p, c[0], m);
  sel8(t->tc[1] + p, c[1], m);
  sel8(t->tc[2] + p, c[2], m);
  *(int8*)(t->tex + p) = select(*(int8*)(t->tex + p), tex, m);
}

// The kd multiplier of the lanes m of the 8 pixels at p times texture tp's colour (recipe 11.3-11.5).
INLINE void texture_chunk(const TextureParams* tp, const global ushort* texels, TilePlanes* t, int p, int8 m) {
  float8 r, g, b;
  sample_texture8(tp, texels, PRIV8F(t->tc[0] + p), PRIV8F(t->tc[1] + p), PRIV8F(t->tc[2] + p), m, &r, &g, &b);
  sel8(t->k[0] + p, PRIV8F(t->k[0] + p) * r, m);
  sel8(t->k[1] + p, PRIV8F(t->k[1] + p) * g, m);
  sel8(t->k[2] + p, PRIV8F(t->k[2] + p) * b, m);
}

// texture_tile for a tile whose textured pixels have several textures: one call per texture among a
// chunk's pixels. Not inlined: a second inlined copy of the sampling made LLVM keep more of the
// one-texture loop's values on the stack (callgrind: +13 M instructions over the bench's two frames).
__attribute__((noinline)) void texture_tile_mixed(const global TextureParams* textures,
                                                  const global ushort* texels, TilePlanes* t) {
  int cur = -1;  // the texture whose record tp holds: copied again only when a chunk needs another
  TextureParams tp;
  for (int p = 0; p < TILE * TILE; p += CW) {
    const int8 covered = as_int8(PRIV8U(t->rec + p) != (uint8)(REC_EMPTY));
    int8 left = select((int8)(-1), *(int8*)(t->tex + p), covered);
    while (mask_any8(left >= (int8)(0))) {
      int tex = cur;  // usually every textured lane of the chunk has the last chunk's texture
      if (cur < 0 || mask_any8((left >= (int8)(0)) & (left != (int8)(cur)))) {
        int tl[CW];
        vstore8(left, 0, tl);
        tex = -1;
        for (int l = CW - 1; l >= 0; --l) tex = tl[l] >= 0 ? tl[l] : tex;
      }
      const int8 m = left == (int8)(tex);
      if (tex != cur) {
        tp = textures[tex];
        cur = tex;
      }
      texture_chunk(&tp, texels, t, p, m);
      left = select(left, (int8)(-1), m);
    }
  }
}

// Recipe 11.3-11.5 for the tile's textured pixels after the resolve, eight at a time: the kd
// multiplier times the texture colour, C * T. Deferred so that every call samples full chunks,
// whatever the triangles' sizes. When the resolve saw one texture only (t->tex_lo == t->tex_hi, the
// usual case) its record is copied once and every chunk samples it: LLVM then takes the sampler's
// mode tests out of the chunk loop (a record chosen chunk by chunk, as texture_tile_mixed does, kept
// them inside: callgrind -34 M instructions over the bench's two textured frames, ~94 a chunk).
// Either way each pixel is sampled once, with its own texture: the same values.
INLINE void texture_tile(const global TextureParams* textures, const global ushort* texels, TilePlanes* t) {
  if (t->tex_hi < 0) return;  // no textured pixel
  if (t->tex_lo != t->tex_hi) {
    texture_tile_mixed(textures, texels, t);
    return;
  }
  const TextureParams tp = textures[t->tex_hi];
  for (int p = 0; p < TILE * TILE; p += CW) {
    const int8 covered = as_int8(PRIV8U(t->rec + p) != (uint8)(REC_EMPTY));
    const int8 m = covered & (*(int8*)(t->tex + p) >= (int8)(0));
    if (mask_any8(m)) texture_chunk(&tp, texels, t, p, m);
  }
}

// Resolve by record: for every winning record of the tile (raster_triangles left only those in the list),
// the attributes of the pixels it won (recipe section 8): r_k = 1/w_k, pw_k = b_k * r_k,
// s = (pw0 + pw1) + pw2, p_k = pw_k / s, A = (p0*A0 + p1*A1) + p2*A2; normals normalized, negated
// for back faces, 16 lanes (a tile row) at a time. Best for large triangles: the record's data is
// uniform over its rows.
INLINE void resolve_by_record(const global FrameParams* fp, const global uint4* vraster, const global float* vattr,
                         const global float* vcolor, const global uint8* records, const global float4* flat_normals,
                         const uint* list, uint n, int px0, int py0, ResolveWants want,
                         const global ObjectParams* objects, const global float4* vtint, TilePlanes* t,
                         const global MaterialParams* materials, const global float2* vuv, const global TextureParams* textures, const global ushort* texels,
                         const global uint* tri_materials) {
  int flat = fp->shading == SHADE_FLAT;
  for (uint e = 0; e < n; ++e) {
    const uint r = list[e];
    const uint8 rec = records[r];
    const uint a = rec.s0, b = rec.s1, c = rec.s2, info = rec.s4;
    const float inv_area = as_float(rec.s5);
    float zn[3];
    EdgeSetup s = edge_setup(vraster, a, b, c, record_box(rec), px0, py0, fp->sample_x, fp->sample_y, zn);
    if (s.box.x > s.box.y || s.box.z > s.box.w) continue;
    int back = (info & BACK_FACE) != 0u;
    uint obj = info & ~BACK_FACE;
    const uint mat = record_material(objects, tri_materials, obj, rec.s3);
    const float4 fn = flat ? flat_normals[r] : (float4)(0.0f);
    const float fnx = fn.x, fny = fn.y, fnz = fn.z;
    // The three vertices' attributes, loaded once (PoCL cannot hoist global loads past private stores).
    const float8 A0 = vload8(a, vattr), A1 = vload8(b, vattr), A2 = vload8(c, vattr);
    const float r0 = A0.s0, r1 = A1.s0, r2 = A2.s0;
    const float az[3] = {A0.s1, A1.s1, A2.s1};
    const float apx[3] = {A0.s2, A1.s2, A2.s2}, apy[3] = {A0.s3, A1.s3, A2.s3}, apz[3] = {A0.s4, A1.s4, A2.s4};
    const float axn[3] = {A0.s5, A1.s5, A2.s5}, ayn[3] = {A0.s6, A1.s6, A2.s6}, azn[3] = {A0.s7, A1.s7, A2.s7};
    float acr[3] = {0.0f, 0.0f, 0.0f}, acg[3] = {0.0f, 0.0f, 0.0f}, acb[3] = {0.0f, 0.0f, 0.0f};
    if (want.c) {  // front or back vertex colours, per facing
      const float8 C0 = vload8(a, vcolor), C1 = vload8(b, vcolor), C2 = vload8(c, vcolor);
      acr[0] = back ? C0.s3 : C0.s0, acg[0] = back ? C0.s4 : C0.s1, acb[0] = back ? C0.s5 : C0.s2;
      acr[1] = back ? C1.s3 : C1.s0, acg[1] = back ? C1.s4 : C1.s1, acb[1] = back ? C1.s5 : C1.s2;
      acr[2] = back ? C2.s3 : C2.s0, acg[2] = back ? C2.s4 : C2.s1, acb[2] = back ? C2.s5 : C2.s2;
    }
    const int tinted = want.k && objects[obj].has_color != 0u;
    const int textured = want.k && fp->any_texture;
    const int tex = textured ? materials[mat].texture : -1;
    TexLanes tl;
    float mt[6], tw = 0.0f, th = 0.0f;
    if (tex >= 0) {
      t->tex_lo = min(t->tex_lo, tex), t->tex_hi = max(t->tex_hi, tex);  // texture_tile's choice of loop
      const TexRecord tr =
          tex_record(vuv, a, b, c, s.x[0], s.y[0], s.x[1], s.y[1], s.x[2], s.y[2], r0, r1, r2, inv_area, tex);
      tl = tex_lanes_of(&tr);
      for (int k = 0; k < 6; ++k) mt[k] = textures[tex].transform[k];
      tw = (float)textures[tex].width, th = (float)textures[tex].height;
    }
    float au[3] = {0.0f, 0.0f, 0.0f}, av[3] = {0.0f, 0.0f, 0.0f};
    if (want.uv) {  // the uv output: the vertices' uvs as they are
      const float2 U0 = vuv[a], U1 = vuv[b], U2 = vuv[c];
      au[0] = U0.x, au[1] = U1.x, au[2] = U2.x;
      av[0] = U0.y, av[1] = U1.y, av[2] = U2.y;
    }
    float atr[3] = {1.0f, 1.0f, 1.0f}, atg[3] = {1.0f, 1.0f, 1.0f}, atb[3] = {1.0f, 1.0f, 1.0f};
    if (tinted) {  // the vertex colours
      const float4 T0 = vtint[a], T1 = vtint[b], T2 = vtint[c];
      atr[0] = T0.x, atg[0] = T0.y, atb[0] = T0.z;
      atr[1] = T1.x, atg[1] = T1.y, atb[1] = T1.z;
      atr[2] = T2.x, atg[2] = T2.y, atb[2] = T2.z;
    }
    // One 16-lane pass per tile row of the box: a row costs about what an 8-pixel chunk did, and
    // records usually win pixels in both chunks of a row (measured: -5% resolve+shade on the bunny).
    long8 er0, er1, er2;  // edge values at the first chunk of row j (the second: + s.chunk)
    edge_values(&s, px0, s.box.z, &er0, &er1, &er2);
    for (int j = s.box.z; j <= s.box.w; ++j, er0 += s.row[0], er1 += s.row[1], er2 += s.row[2]) {
      const int p = (j - py0) * TILE;
      int16 m = as_int16(*(uint16*)(t->rec + p) == (uint16)(r));
      if (!mask_any16(m)) continue;
      long16 e0 = (long16)(er0, er0 + s.chunk[0]), e1 = (long16)(er1, er1 + s.chunk[1]);
      long16 e2 = (long16)(er2, er2 + s.chunk[2]);
#ifdef RASTER_HELPERS_ONLY  // kernels/samples.cl only (the raster kernels never set at_samples)
      if (want.at_samples) {  // E_k is affine in the sample: step it to each pixel's own point, exactly
        const long16 dx = convert_long16(*(int16*)(t->sdx + p)), dy = convert_long16(*(int16*)(t->sdy + p));
        e0 += dx * s.gx[0] + dy * s.gy[0];
        e1 += dx * s.gx[1] + dy * s.gy[1];
        e2 += dx * s.gx[2] + dy * s.gy[2];
      }
#endif
      float16 b0, b1, b2;  // lanes m are the record's, so covered
      if (s.conv == CONV_FAST) {
        b0 = covered_float16(e0, CONV_FAST) * inv_area;
        b1 = covered_float16(e1, CONV_FAST) * inv_area;
        b2 = covered_float16(e2, CONV_FAST) * inv_area;
      } else {
        b0 = covered_float16(e0, CONV_LONG) * inv_area;
        b1 = covered_float16(e1, CONV_LONG) * inv_area;
        b2 = covered_float16(e2, CONV_LONG) * inv_area;
      }
      float16 pw0 = b0 * r0, pw1 = b1 * r1, pw2 = b2 * r2;
      float16 sum = (pw0 + pw1) + pw2;
      float16 p0 = pw0 / sum, p1 = pw1 / sum, p2 = pw2 / sum;
      *(uint16*)(t->obj + p) = select(*(uint16*)(t->obj + p), (uint16)(obj), m);
      *(uint16*)(t->mat + p) = select(*(uint16*)(t->mat + p), (uint16)(mat), m);
      if (want.z) sel16(t->z + p, interp16(p0, p1, p2, az[0], az[1], az[2]), m);
      if (want.p) {
        sel16(t->p[0] + p, interp16(p0, p1, p2, apx[0], apx[1], apx[2]), m);
        sel16(t->p[1] + p, interp16(p0, p1, p2, apy[0], apy[1], apy[2]), m);
        sel16(t->p[2] + p, interp16(p0, p1, p2, apz[0], apz[1], apz[2]), m);
      }
      if (want.n) {
        float16 nx, ny, nz;
        if (flat) {
          nx = (float16)(fnx);
          ny = (float16)(fny);
          nz = (float16)(fnz);
        } else {
          float16 ix = interp16(p0, p1, p2, axn[0], axn[1], axn[2]);
          float16 iy = interp16(p0, p1, p2, ayn[0], ayn[1], ayn[2]);
          float16 iz = interp16(p0, p1, p2, azn[0], azn[1], azn[2]);
          float16 len = sqrt((ix * ix + iy * iy) + iz * iz);
          int16 zero = len == 0.0f;
          nx = select(ix / len, (float16)(0.0f), zero);
          ny = select(iy / len, (float16)(0.0f), zero);
          nz = select(iz / len, (float16)(0.0f), zero);
          if (back) {
            nx = -nx;
            ny = -ny;
            nz = -nz;
          }
        }
        sel16(t->n[0] + p, nx, m);
        sel16(t->n[1] + p, ny, m);
        sel16(t->n[2] + p, nz, m);
      }
      if (want.c) {
        sel16(t->c[0] + p, interp16(p0, p1, p2, acr[0], acr[1], acr[2]), m);
        sel16(t->c[1] + p, interp16(p0, p1, p2, acg[0], acg[1], acg[2]), m);
        sel16(t->c[2] + p, interp16(p0, p1, p2, acb[0], acb[1], acb[2]), m);
      }
      if (tinted) {
        sel16(t->k[0] + p, interp16(p0, p1, p2, atr[0], atr[1], atr[2]), m);
        sel16(t->k[1] + p, interp16(p0, p1, p2, atg[0], atg[1], atg[2]), m);
        sel16(t->k[2] + p, interp16(p0, p1, p2, atb[0], atb[1], atb[2]), m);
      } else if (want.k) {
        sel16(t->k[0] + p, (float16)(1.0f), m);
        sel16(t->k[1] + p, (float16)(1.0f), m);
        sel16(t->k[2] + p, (float16)(1.0f), m);
      }
      if (want.uv) {
        sel16(t->uv[0] + p, interp16(p0, p1, p2, au[0], au[1], au[2]), m);
        sel16(t->uv[1] + p, interp16(p0, p1, p2, av[0], av[1], av[2]), m);
      }
      if (tex >= 0) {  // sampled by texture_tile once the tile is resolved
        store_tex_coords8(&tl, mt, tw, th, t, p, m.lo, (int8)(tex), p0.lo, p1.lo, p2.lo, sum.lo);
        store_tex_coords8(&tl, mt, tw, th, t, p + 8, m.hi, (int8)(tex), p0.hi, p1.hi, p2.hi, sum.hi);
      } else if (textured) {
        *(int16*)(t->tex + p) = select(*(int16*)(t->tex + p), (int16)(-1), m);
      }
    }
  }
}

// Resolve by pixel: every lane gathers its own record and vertices, then the same arithmetic as
// resolve_by_record on full vectors (same operations in the same order, so identical values). Best
// when a tile has many small winners: resolve_by_record would run whole chunks for a lane or two.
INLINE void resolve_by_pixel(const global FrameParams* fp, const global uint4* vraster, const global float* vattr,
                             const global float* vcolor, const global uint8* records,
                             const global float4* flat_normals, int px0, int py0, ResolveWants want,
                             const global ObjectParams* objects, const global float4* vtint, TilePlanes* t,
                             const global MaterialParams* materials, const global float2* vuv, const global TextureParams* textures, const global ushort* texels,
                         const global uint* tri_materials) {
  const int flat = fp->shading == SHADE_FLAT;
  for (int p = 0; p < TILE * TILE; p += CW) {
    const uint8 rv = PRIV8U(t->rec + p);
    const int8 m = as_int8(rv != (uint8)(REC_EMPTY));
    if (!mask_any8(m)) continue;
    uint rl[CW];
    vstore8(rv, 0, rl);
    uint any_rec = REC_EMPTY;
    for (int l = 0; l < CW; ++l) any_rec = rl[l] != REC_EMPTY ? rl[l] : any_rec;
    int xs[3][CW], ys[3][CW];
    float ia[CW], rw[3][CW], ze[3][CW], pp[3][3][CW], nn[3][3][CW], cc[3][3][CW], fn[3][CW], tt[3][3][CW];
    float uu[3][CW], vv[3][CW];
    uint ob[CW], mb[CW];
    int bk[CW], tn[CW];
    for (int l = 0; l < CW; ++l) {
      const uint r = rl[l] != REC_EMPTY ? rl[l] : any_rec;   // empty lanes compute a valid record, unused
      const uint8 rec = records[r];
      const uint v[3] = {rec.s0, rec.s1, rec.s2};
      ia[l] = as_float(rec.s5);
      ob[l] = rec.s4 & ~BACK_FACE;
      mb[l] = record_material(objects, tri_materials, ob[l], rec.s3);
      bk[l] = (rec.s4 & BACK_FACE) ? -1 : 0;
      tn[l] = want.k && objects[ob[l]].has_color != 0u ? -1 : 0;
      for (int k = 0; k < 3; ++k) {
        const int4 w = as_int4(vraster[v[k]]);
        xs[k][l] = w.x;
        ys[k][l] = w.y;
        const float8 A = vload8(v[k], vattr);
        rw[k][l] = A.s0, ze[k][l] = A.s1;
        pp[k][0][l] = A.s2, pp[k][1][l] = A.s3, pp[k][2][l] = A.s4;
        nn[k][0][l] = A.s5, nn[k][1][l] = A.s6, nn[k][2][l] = A.s7;
        if (want.c) {
          const float8 C = vload8(v[k], vcolor);
          cc[k][0][l] = bk[l] ? C.s3 : C.s0, cc[k][1][l] = bk[l] ? C.s4 : C.s1, cc[k][2][l] = bk[l] ? C.s5 : C.s2;
        }
        const float4 T = tn[l] ? vtint[v[k]] : (float4)(1.0f);
        tt[k][0][l] = T.x, tt[k][1][l] = T.y, tt[k][2][l] = T.z;
        const float2 U = want.uv ? vuv[v[k]] : (float2)(0.0f);
        uu[k][l] = U.x, vv[k][l] = U.y;
      }
      if (flat) {
        const float4 f = flat_normals[r];
        fn[0][l] = f.x, fn[1][l] = f.y, fn[2][l] = f.z;
      }
    }
    // Edge values of the recipe (exact int64) at this chunk's samples, per lane's triangle.
    const int row = p / TILE, cx = p % TILE;
    long8 sy = (long8)((long)(py0 + row) * SUBPIXEL + fp->sample_y);
    long8 sx = ((long8)(px0 + cx) + (long8)(0, 1, 2, 3, 4, 5, 6, 7)) * SUBPIXEL + (long)fp->sample_x;
#ifdef RASTER_HELPERS_ONLY  // kernels/samples.cl only
    if (want.at_samples) {  // each pixel's own shading point (recipe 10 step 3)
      sx += convert_long8(vload8(0, t->sdx + p));
      sy += convert_long8(vload8(0, t->sdy + p));
    }
#endif
    const long8 x0 = convert_long8(vload8(0, xs[0])), x1 = convert_long8(vload8(0, xs[1]));
    const long8 x2 = convert_long8(vload8(0, xs[2]));
    const long8 y0 = convert_long8(vload8(0, ys[0])), y1 = convert_long8(vload8(0, ys[1]));
    const long8 y2 = convert_long8(vload8(0, ys[2]));
    const long8 e0 = (x2 - x1) * (sy - y1) - (y2 - y1) * (sx - x1);
    const long8 e1 = (x0 - x2) * (sy - y2) - (y0 - y2) * (sx - x2);
    const long8 e2 = (x1 - x0) * (sy - y0) - (y1 - y0) * (sx - x0);
    const float8 inv_area = vload8(0, ia);
    const float8 b0 = convert_float8(e0) * inv_area;
    const float8 b1 = convert_float8(e1) * inv_area;
    const float8 b2 = convert_float8(e2) * inv_area;
    const float8 pw0 = b0 * vload8(0, rw[0]), pw1 = b1 * vload8(0, rw[1]), pw2 = b2 * vload8(0, rw[2]);
    const float8 sum = (pw0 + pw1) + pw2;
    const float8 p0 = pw0 / sum, p1 = pw1 / sum, p2 = pw2 / sum;
    PRIV8U(t->obj + p) = select(PRIV8U(t->obj + p), vload8(0, ob), m);
    PRIV8U(t->mat + p) = select(PRIV8U(t->mat + p), vload8(0, mb), m);
    if (want.z) sel8(t->z + p, (p0 * vload8(0, ze[0]) + p1 * vload8(0, ze[1])) + p2 * vload8(0, ze[2]), m);
    if (want.p)
      for (int k = 0; k < 3; ++k)
        sel8(t->p[k] + p, (p0 * vload8(0, pp[0][k]) + p1 * vload8(0, pp[1][k])) + p2 * vload8(0, pp[2][k]), m);
    if (want.n) {
      float8 nx, ny, nz;
      if (flat) {
        nx = vload8(0, fn[0]);
        ny = vload8(0, fn[1]);
        nz = vload8(0, fn[2]);
      } else {
        const float8 ix = (p0 * vload8(0, nn[0][0]) + p1 * vload8(0, nn[1][0])) + p2 * vload8(0, nn[2][0]);
        const float8 iy = (p0 * vload8(0, nn[0][1]) + p1 * vload8(0, nn[1][1])) + p2 * vload8(0, nn[2][1]);
        const float8 iz = (p0 * vload8(0, nn[0][2]) + p1 * vload8(0, nn[1][2])) + p2 * vload8(0, nn[2][2]);
        const float8 len = sqrt((ix * ix + iy * iy) + iz * iz);
        const int8 zero = len == 0.0f;
        nx = select(ix / len, (float8)(0.0f), zero);
        ny = select(iy / len, (float8)(0.0f), zero);
        nz = select(iz / len, (float8)(0.0f), zero);
        const int8 back = vload8(0, bk);
        nx = select(nx, -nx, back);
        ny = select(ny, -ny, back);
        nz = select(nz, -nz, back);
      }
      sel8(t->n[0] + p, nx, m);
      sel8(t->n[1] + p, ny, m);
      sel8(t->n[2] + p, nz, m);
    }
    if (want.c)
      for (int k = 0; k < 3; ++k)
        sel8(t->c[k] + p, (p0 * vload8(0, cc[0][k]) + p1 * vload8(0, cc[1][k])) + p2 * vload8(0, cc[2][k]), m);
    if (want.uv) {
      sel8(t->uv[0] + p, (p0 * vload8(0, uu[0]) + p1 * vload8(0, uu[1])) + p2 * vload8(0, uu[2]), m);
      sel8(t->uv[1] + p, (p0 * vload8(0, vv[0]) + p1 * vload8(0, vv[1])) + p2 * vload8(0, vv[2]), m);
    }
    if (want.k) {
      const int8 tl = vload8(0, tn);
      for (int k = 0; k < 3; ++k) {
        const float8 iv = (p0 * vload8(0, tt[0][k]) + p1 * vload8(0, tt[1][k])) + p2 * vload8(0, tt[2][k]);
        sel8(t->k[k] + p, select((float8)(1.0f), iv, tl), m);
      }
      if (fp->any_texture) {  // each lane its own record (recipe 11.2), set up per lane; texture_tile samples
        int ml[CW], txl[CW];
        vstore8(m, 0, ml);
        float ru[3][CW], rv[3][CW], rsx[CW], rsy[CW], rnux[CW], rnvx[CW], rnuy[CW], rnvy[CW], mt[6][CW];
        float tw[CW], th[CW];  // the lane's texture's size (0 untextured)
        for (int l = 0; l < CW; ++l) {
          txl[l] = ml[l] ? materials[mb[l]].texture : -1;
          TexRecord tr;
          if (txl[l] >= 0) {
            t->tex_lo = min(t->tex_lo, txl[l]), t->tex_hi = max(t->tex_hi, txl[l]);  // texture_tile's loop
            const uint8 rec = records[rl[l]];
            tr = tex_record(vuv, rec.s0, rec.s1, rec.s2, xs[0][l], ys[0][l], xs[1][l], ys[1][l], xs[2][l], ys[2][l],
                            rw[0][l], rw[1][l], rw[2][l], ia[l], txl[l]);
            for (int k = 0; k < 6; ++k) mt[k][l] = textures[txl[l]].transform[k];
            tw[l] = (float)textures[txl[l]].width, th[l] = (float)textures[txl[l]].height;
          } else {
            tw[l] = th[l] = 0.0f;
            tr.u[0] = tr.u[1] = tr.u[2] = tr.v[0] = tr.v[1] = tr.v[2] = 0.0f;
            tr.sx = tr.sy = tr.nux = tr.nvx = tr.nuy = tr.nvy = 0.0f;
            for (int k = 0; k < 6; ++k) mt[k][l] = 0.0f;
          }
          for (int k = 0; k < 3; ++k) ru[k][l] = tr.u[k], rv[k][l] = tr.v[k];
          rsx[l] = tr.sx, rsy[l] = tr.sy, rnux[l] = tr.nux, rnvx[l] = tr.nvx, rnuy[l] = tr.nuy, rnvy[l] = tr.nvy;
        }
        const int8 tex = vload8(0, txl);
        *(int8*)(t->tex + p) = select(*(int8*)(t->tex + p), tex, m);
        const int8 mt8 = m & (tex >= (int8)(0));
        if (mask_any8(mt8)) {
          // tex_coords8 with a per-lane transform: the same products in the same order.
          const float8 u0 = vload8(0, ru[0]), u1 = vload8(0, ru[1]), u2 = vload8(0, ru[2]);
          const float8 v0 = vload8(0, rv[0]), v1 = vload8(0, rv[1]), v2 = vload8(0, rv[2]);
          const float8 u = (p0 * u0 + p1 * u1) + p2 * u2;
          const float8 v = (p0 * v0 + p1 * v1) + p2 * v2;
          const float8 sx = vload8(0, rsx), sy = vload8(0, rsy);
          const float8 nux = vload8(0, rnux) - u * sx, nvx = vload8(0, rnvx) - v * sx;
          const float8 nuy = vload8(0, rnuy) - u * sy, nvy = vload8(0, rnvy) - v * sy;
          const float8 m0 = vload8(0, mt[0]), m1 = vload8(0, mt[1]), m2 = vload8(0, mt[2]);
          const float8 m3 = vload8(0, mt[3]), m4 = vload8(0, mt[4]), m5 = vload8(0, mt[5]);
          sel8(t->tc[0] + p, (m0 * u + m1 * v) + m2, mt8);
          sel8(t->tc[1] + p, (m3 * u + m4 * v) + m5, mt8);
          sel8(t->tc[2] + p,
               texture_rho2_8(m0 * nux + m1 * nvx, m3 * nux + m4 * nvx, m0 * nuy + m1 * nvy, m3 * nuy + m4 * nvy,
                              sum, vload8(0, tw), vload8(0, th)),
               mt8);
        }
      }
    }
  }
}

// Tiles with more winners than this resolve by pixel (a winner then averages under 8 pixels).
#define RESOLVE_BY_PIXEL_WINNERS 32

// Loads the tile's winning records from the vis plane.
INLINE void load_tile_keys(const global FrameParams* fp, const global uint* gpu, int band_ty0, int tx, int ty,
                           TilePlanes* t) {
  const global uint* vis = gpu + GP_VIS * fp->plane_stride;
  for (int row = 0; row < TILE; ++row) {
    uint at = band_tile_base(fp, band_ty0, tx, ty) + (uint)(row * TILE);
    for (int cx = 0; cx < TILE; cx += CW) PRIV8U(t->rec + row * TILE + cx) = vload8(0, vis + at + cx);
  }
}

// The planes a tile's resolve must compute for the frame's outputs: those asked for, plus what
// shading reads (N and P; the interpolated vertex colour for gouraud).
INLINE ResolveWants resolve_wants(const global FrameParams* fp) {
  const int gouraud = fp->shading == SHADE_GOURAUD;
  const int rgba = (fp->want & WANT_RGBA) != 0u;
  ResolveWants want;
  want.z = (fp->want & WANT_Z) != 0u;
  want.n = (fp->want & WANT_N) != 0u || (rgba && !gouraud);
  want.p = (fp->want & WANT_P) != 0u || (rgba && !gouraud);
  want.c = rgba && gouraud;
  want.k = fp->any_color != 0u && (fp->want & (WANT_RGBA | WANT_ALBEDO)) != 0u;
  want.uv = (fp->want & WANT_UV) != 0u;
  want.at_samples = 0;
  return want;
}

// Resolves the pixels of *t whose t->rec is set (REC_EMPTY: none) given the n distinct records
// among them (`list`, private), by record or by pixel (chosen by their count unless a test forces
// one), then samples their textures.
INLINE void resolve_listed(const global FrameParams* fp, const global uint4* vraster, const global float* vattr,
                           const global float* vcolor, const global uint8* records, const global float4* flat_normals,
                           const uint* list, uint n, int px0, int py0, ResolveWants want,
                           const global ObjectParams* objects, const global float4* vtint, TilePlanes* t,
                           const global MaterialParams* materials, const global float2* vuv,
                           const global TextureParams* textures, const global ushort* texels,
                           const global uint* tri_materials) {
  const int by_pixel = fp->resolve_mode == 0 ? n > RESOLVE_BY_PIXEL_WINNERS : fp->resolve_mode == 2;
  t->tex_lo = INT_MAX, t->tex_hi = -1;  // none yet: the resolve widens them per textured record
  if (by_pixel)
    resolve_by_pixel(fp, vraster, vattr, vcolor, records, flat_normals, px0, py0, want, objects, vtint, t, materials,
                     vuv, textures, texels, tri_materials);
  else
    resolve_by_record(fp, vraster, vattr, vcolor, records, flat_normals, list, n, px0, py0, want, objects, vtint, t,
                      materials, vuv, textures, texels, tri_materials);
  if (want.k && fp->any_texture) texture_tile(textures, texels, t);
}

// Resolves tile (tx, ty) of the band into *t: its winning records from the vis plane (in `gpu`, the
// G-buffer planes as uint) and the tile's compacted list of winners (raster_triangles: at most
// TILE * TILE entries).
INLINE void resolve_tile(const global FrameParams* fp, const global uint4* vraster, const global float* vattr,
                         const global float* vcolor, const global uint8* records, const global float4* flat_normals,
                         const global uint* tile_winners, const global uint* tile_offsets, const global uint* bins,
                         const global uint* gpu, int band_ty0, int tx, int ty, ResolveWants want,
                         const global ObjectParams* objects, const global float4* vtint, TilePlanes* t,
                         const global MaterialParams* materials, const global float2* vuv, const global TextureParams* textures, const global ushort* texels,
                         const global uint* tri_materials) {
  load_tile_keys(fp, gpu, band_ty0, tx, ty, t);
  const uint tile = (uint)(ty * fp->tiles_x + tx);
  const uint n = min(tile_winners[tile], (uint)(TILE * TILE)), start = tile_offsets[tile];
  uint list[TILE * TILE];
  for (uint e = 0; e < n; ++e) list[e] = bins[start + e];
  resolve_listed(fp, vraster, vattr, vcolor, records, flat_normals, list, n, tx * TILE, ty * TILE, want, objects, vtint,
                 t, materials, vuv, textures, texels, tri_materials);
}

// Writes one private tile plane to a band plane (1 KiB contiguous, tile-major), `empty` where the
// pixel is uncovered.
INLINE void write_tile_plane(const global FrameParams* fp, const TilePlanes* t, const float* src, float empty,
                             global float* dst, int band_ty0, int tx, int ty) {
  for (int row = 0; row < TILE; ++row) {
    uint at = band_tile_base(fp, band_ty0, tx, ty) + (uint)(row * TILE);
    for (int cx = 0; cx < TILE; cx += CW) {
      int p = row * TILE + cx;
      int8 none = as_int8(vload8(0, t->rec + p) == (uint8)(REC_EMPTY));
      vstore8(select(vload8(0, src + p), (float8)(empty), none), 0, dst + at + cx);
    }
  }
}

INLINE void write_tile_ids(const global FrameParams* fp, const TilePlanes* t, global uint* dst, int band_ty0, int tx,
                           int ty) {
  for (int row = 0; row < TILE; ++row) {
    uint at = band_tile_base(fp, band_ty0, tx, ty) + (uint)(row * TILE);
    for (int cx = 0; cx < TILE; cx += CW) {
      int p = row * TILE + cx;
      int8 none = as_int8(vload8(0, t->rec + p) == (uint8)(REC_EMPTY));
      vstore8(select(vload8(0, t->obj + p), (uint8)(ID_EMPTY), none), 0, dst + at + cx);
    }
  }
}

#ifndef RASTER_HELPERS_ONLY
// NDRange: same as raster_triangles. Split path (CLSHADE_CL_SPLIT_PHASES=1): resolve only, writing the
// G-buffer planes the outputs and shade_gbuffer need.
kernel void resolve_gbuffer(const global FrameParams* fp, const global uint4* vraster, const global float* vattr,
                          const global float* vcolor, const global uint8* records,
                          const global float4* flat_normals, const global uint* tile_winners,
                          const global uint* tile_offsets, const global uint* bins, int band_ty0,
                          global float* gplanes, const global ObjectParams* objects, const global float4* vtint,
                          const global MaterialParams* materials, const global float2* vuv, const global TextureParams* textures, const global ushort* texels,
                         const global uint* tri_materials) {
  int tx = get_global_id(0), ty = band_ty0 + (int)get_global_id(1);
  if (tx >= fp->tiles_x || ty >= fp->tiles_y) return;
  uint ps = fp->plane_stride;
  global uint* gpu = (global uint*)gplanes;
  const ResolveWants want = resolve_wants(fp);
  TilePlanes t;
  resolve_tile(fp, vraster, vattr, vcolor, records, flat_normals, tile_winners, tile_offsets, bins, gpu, band_ty0, tx,
               ty, want, objects, vtint, &t, materials, vuv, textures, texels, tri_materials);
  write_tile_ids(fp, &t, gpu + GP_OBJ * ps, band_ty0, tx, ty);
  if (want.z) write_tile_plane(fp, &t, t.z, INFINITY, gplanes + GP_ZE * ps, band_ty0, tx, ty);
  for (int k = 0; k < 3; ++k) {
    if (want.n) write_tile_plane(fp, &t, t.n[k], 0.0f, gplanes + (GP_NX + k) * ps, band_ty0, tx, ty);
    if (want.p) write_tile_plane(fp, &t, t.p[k], 0.0f, gplanes + (GP_PX + k) * ps, band_ty0, tx, ty);
    if (want.c) write_tile_plane(fp, &t, t.c[k], 0.0f, gplanes + (GP_CR + k) * ps, band_ty0, tx, ty);
    if (want.k) write_tile_plane(fp, &t, t.k[k], 1.0f, gplanes + (GP_KR + k) * ps, band_ty0, tx, ty);
  }
  for (int k = 0; k < 2 && want.uv; ++k)
    write_tile_plane(fp, &t, t.uv[k], 0.0f, gplanes + (GP_U + k) * ps, band_ty0, tx, ty);
}
#endif  // RASTER_HELPERS_ONLY

// Recipe 9 for the tile rows of *t (SW == TILE pixels a row): colour (background where uncovered)
// and albedo into out[OP_R..OP_ALBEDO+2]. skip_empty: rows without a covered pixel are left
// unwritten (their values are never read).
INLINE void shade_tile(const global FrameParams* fp, const global MaterialParams* materials,
                       const global LightParams* lights, const TilePlanes* t, ResolveWants want, int skip_empty,
                       float out[OP_COUNT][TILE * TILE]) {
  for (int row = 0; row < TILE; ++row) {
    int p0 = row * TILE;
    const vint empty = VLOAD(0, t->rec + p0) == (vuint)(REC_EMPTY);
    if (skip_empty && !mask_any16(~empty)) continue;
    vuint obj = select(VLOAD(0, t->obj + p0), (vuint)(ID_EMPTY), empty);
    const vuint mat = VLOAD(0, t->mat + p0);
    V3 n, p, gc;
    n.x = VLOAD(0, t->n[0] + p0);
    n.y = VLOAD(0, t->n[1] + p0);
    n.z = VLOAD(0, t->n[2] + p0);
    p.x = VLOAD(0, t->p[0] + p0);
    p.y = VLOAD(0, t->p[1] + p0);
    p.z = VLOAD(0, t->p[2] + p0);
    gc.x = VLOAD(0, t->c[0] + p0);
    gc.y = VLOAD(0, t->c[1] + p0);
    gc.z = VLOAD(0, t->c[2] + p0);
    V3 tint;
    tint.x = tint.y = tint.z = (vfloat)(1.0f);
    if (want.k) {
      tint.x = VLOAD(0, t->k[0] + p0);
      tint.y = VLOAD(0, t->k[1] + p0);
      tint.z = VLOAD(0, t->k[2] + p0);
    }
    V3 rgb, alb;
    vfloat alpha;
    shade_chunk(fp, materials, lights, obj, mat, n, p, gc, tint, want.k, &rgb, &alpha, &alb);
    *(vfloat*)(out[OP_R + 0] + p0) = rgb.x;  // aligned (PRIV8F)
    *(vfloat*)(out[OP_R + 1] + p0) = rgb.y;
    *(vfloat*)(out[OP_R + 2] + p0) = rgb.z;
    *(vfloat*)(out[OP_A] + p0) = alpha;
    *(vfloat*)(out[OP_ALBEDO + 0] + p0) = alb.x;
    *(vfloat*)(out[OP_ALBEDO + 1] + p0) = alb.y;
    *(vfloat*)(out[OP_ALBEDO + 2] + p0) = alb.z;
  }
}

// shade_tile for sparse tiles: the covered pixels of *t gathered SW at a time (in pixel order),
// shaded (a lane's colour does not depend on the other lanes) and scattered into out; uncovered
// pixels are left unwritten. For a layer of recipe 10 that covers a few pixels of many rows.
INLINE void shade_tile_sparse(const global FrameParams* fp, const global MaterialParams* materials,
                              const global LightParams* lights, const TilePlanes* t, ResolveWants want,
                              float out[OP_COUNT][TILE * TILE]) {
  ushort idx[TILE * TILE];
  int m = 0;
  for (int q = 0; q < TILE * TILE; ++q) {
    idx[m] = (ushort)q;
    m += t->rec[q] != REC_EMPTY;
  }
  for (int g = 0; g < m; g += SW) {
    uint go[SW] __attribute__((aligned(64))), gm[SW] __attribute__((aligned(64)));
    float gv[12][SW] __attribute__((aligned(64)));  // n, p, gouraud colour, kd multiplier
    for (int l = 0; l < SW; ++l) {
      const int q = idx[min(g + l, m - 1)];
      go[l] = g + l < m ? t->obj[q] : ID_EMPTY;
      gm[l] = t->mat[q];
      for (int c = 0; c < 3; ++c) {
        gv[c][l] = t->n[c][q];
        gv[3 + c][l] = t->p[c][q];
        gv[6 + c][l] = t->c[c][q];
        gv[9 + c][l] = want.k ? t->k[c][q] : 1.0f;
      }
    }
    V3 n, p, gc, tint;
    n.x = *(vfloat*)gv[0], n.y = *(vfloat*)gv[1], n.z = *(vfloat*)gv[2];
    p.x = *(vfloat*)gv[3], p.y = *(vfloat*)gv[4], p.z = *(vfloat*)gv[5];
    gc.x = *(vfloat*)gv[6], gc.y = *(vfloat*)gv[7], gc.z = *(vfloat*)gv[8];
    tint.x = *(vfloat*)gv[9], tint.y = *(vfloat*)gv[10], tint.z = *(vfloat*)gv[11];
    V3 rgb, alb;
    vfloat alpha;
    shade_chunk(fp, materials, lights, *(vuint*)go, *(vuint*)gm, n, p, gc, tint, want.k, &rgb, &alpha, &alb);
    float res[OP_COUNT][SW] __attribute__((aligned(64)));
    *(vfloat*)res[OP_R + 0] = rgb.x;
    *(vfloat*)res[OP_R + 1] = rgb.y;
    *(vfloat*)res[OP_R + 2] = rgb.z;
    *(vfloat*)res[OP_A] = alpha;
    *(vfloat*)res[OP_ALBEDO + 0] = alb.x;
    *(vfloat*)res[OP_ALBEDO + 1] = alb.y;
    *(vfloat*)res[OP_ALBEDO + 2] = alb.z;
    for (int l = 0; l < SW && g + l < m; ++l)
      for (int pl = 0; pl < OP_COUNT; ++pl) out[pl][idx[g + l]] = res[pl][l];
  }
}

// Recipe 10's layer shading: by rows (shade_tile) when the covered pixels fill most of the rows
// they touch, else gathered (shade_tile_sparse); the same values either way.
INLINE void shade_layer(const global FrameParams* fp, const global MaterialParams* materials,
                        const global LightParams* lights, const TilePlanes* t, ResolveWants want,
                        float out[OP_COUNT][TILE * TILE]) {
  int covered = 0, rows = 0;
  for (int row = 0; row < TILE; ++row) {
    int c = 0;
    for (int q = row * TILE; q < row * TILE + TILE; ++q) c += t->rec[q] != REC_EMPTY;
    covered += c;
    rows += c > 0;
  }
  if ((covered + SW - 1) / SW < rows)
    shade_tile_sparse(fp, materials, lights, t, want, out);
  else
    shade_tile(fp, materials, lights, t, want, 1, out);
}

// Is colour plane pl (OP_*) among the outputs?
INLINE int plane_wanted(const global FrameParams* fp, int pl) {
  return pl < OP_ALBEDO ? (fp->want & WANT_RGBA) != 0u : (fp->want & WANT_ALBEDO) != 0u;
}

#ifndef RASTER_HELPERS_ONLY
// NDRange: same as raster_triangles. The production path: resolve the tile into private planes, shade
// each tile row (SW == TILE pixels) from them, and write only the planes the outputs ask for
// (rgba / albedo to oplanes, as float or packed to half per WANT_HALF; Z / N / P / id to gplanes).
// The G-buffer never leaves the cache.
kernel void resolve_shade_gbuffer(const global FrameParams* fp, const global uint4* vraster,
                                const global float* vattr, const global float* vcolor,
                                const global uint8* records, const global float4* flat_normals,
                                const global uint* tile_winners, const global uint* tile_offsets,
                                const global uint* bins, int band_ty0,
                                const global ObjectParams* objects, const global MaterialParams* materials,
                                const global LightParams* lights, global float* gplanes, global float* oplanes,
                                const global float4* vtint, const global float2* vuv,
                                const global TextureParams* textures, const global ushort* texels,
                                const global uint* tri_materials) {
  int tx = get_global_id(0), ty = band_ty0 + (int)get_global_id(1);
  if (tx >= fp->tiles_x || ty >= fp->tiles_y) return;
  uint ps = fp->plane_stride;
  global uint* gpu = (global uint*)gplanes;
  const int shaded = (fp->want & (WANT_RGBA | WANT_ALBEDO)) != 0u;
  TilePlanes t;
  const ResolveWants want = resolve_wants(fp);
  resolve_tile(fp, vraster, vattr, vcolor, records, flat_normals, tile_winners, tile_offsets, bins, gpu, band_ty0, tx,
               ty, want, objects, vtint, &t, materials, vuv, textures, texels, tri_materials);

  if (shaded) {
    float out[OP_COUNT][TILE * TILE] __attribute__((aligned(64)));
    shade_tile(fp, materials, lights, &t, want, 0, out);
    // Covered and uncovered pixels already carry their final values: copy the planes out.
    for (int pl = 0; pl < OP_COUNT; ++pl) {
      if (!plane_wanted(fp, pl)) continue;
      for (int row = 0; row < TILE; ++row) {
        uint at = band_tile_base(fp, band_ty0, tx, ty) + (uint)(row * TILE);
        store_output(fp, oplanes, pl, at, VLOAD(0, out[pl] + row * TILE));
      }
    }
  }
  if (fp->want & WANT_ID) write_tile_ids(fp, &t, gpu + GP_OBJ * ps, band_ty0, tx, ty);
  if (fp->want & WANT_Z) write_tile_plane(fp, &t, t.z, INFINITY, gplanes + GP_ZE * ps, band_ty0, tx, ty);
  for (int k = 0; k < 3; ++k) {
    if (fp->want & WANT_N) write_tile_plane(fp, &t, t.n[k], 0.0f, gplanes + (GP_NX + k) * ps, band_ty0, tx, ty);
    if (fp->want & WANT_P) write_tile_plane(fp, &t, t.p[k], 0.0f, gplanes + (GP_PX + k) * ps, band_ty0, tx, ty);
  }
  for (int k = 0; k < 2 && (fp->want & WANT_UV); ++k)
    write_tile_plane(fp, &t, t.uv[k], 0.0f, gplanes + (GP_U + k) * ps, band_ty0, tx, ty);
}
#endif  // RASTER_HELPERS_ONLY
