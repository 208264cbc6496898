// Per-tile rasterization (coverage with the top-left rule, depth test) into the visibility plane, and
// the attribute resolve of the winning triangle per pixel into the G-buffer (recipe sections 6-8).
// CPU twin: the pixel loops of render/ref_renderer.cpp.
//
// Determinism: every pixel keeps the minimum of (z, key) over the fragments covering it, with
// key = (triangle << 3) | fan index and z compared as a value (-0 == +0). That is exactly what the
// recipe's sequential "z < stored, or equal and lower index" produces, independent of list order.
#pragma OPENCL FP_CONTRACT OFF

// Edge set-up of one record: vertices, fixed-point edge coefficients, top-left thresholds.
typedef struct {
  long x[3], y[3];
  long t[3];        // 0 where edge k is top-left (E == 0 counts as inside), else 1
  long8 lane[3];    // E_k change along a chunk: -(b.y - a.y) * 256 * lane
  int4 box;         // candidate pixels clamped to the tile
} EdgeSetup;

INLINE EdgeSetup edge_setup(const global FrameParams* fp, const global int* vpi, uint a, uint b, uint c,
                            int px0, int py0) {
  uint vs = fp->vertex_stride;
  EdgeSetup s;
  uint v[3] = {a, b, c};
  for (int k = 0; k < 3; ++k) {
    s.x[k] = vpi[VP_X * vs + v[k]];
    s.y[k] = vpi[VP_Y * vs + v[k]];
  }
  const long8 lanes = (long8)(0, 1, 2, 3, 4, 5, 6, 7);
  for (int k = 0; k < 3; ++k) {
    int ka = k == 0 ? 1 : (k == 1 ? 2 : 0);   // edge 0: v1 -> v2, edge 1: v2 -> v0, edge 2: v0 -> v1
    int kb = k == 0 ? 2 : (k == 1 ? 0 : 1);
    s.t[k] = is_top_left((int)s.x[ka], (int)s.y[ka], (int)s.x[kb], (int)s.y[kb]) ? 0 : 1;
    s.lane[k] = lanes * (-(s.y[kb] - s.y[ka]) * SUBPIXEL);
  }
  long xmin = min(min(s.x[0], s.x[1]), s.x[2]), xmax = max(max(s.x[0], s.x[1]), s.x[2]);
  long ymin = min(min(s.y[0], s.y[1]), s.y[2]), ymax = max(max(s.y[0], s.y[1]), s.y[2]);
  int2 xr = sample_range((int)xmin, (int)xmax, fp->width);
  int2 yr = sample_range((int)ymin, (int)ymax, fp->height);
  s.box = (int4)(max(xr.x, px0), min(xr.y, px0 + TILE - 1), max(yr.x, py0), min(yr.y, py0 + TILE - 1));
  return s;
}

// Edge values E0, E1, E2 (recipe section 6, exact int64) for the CW samples starting at pixel (i, j).
INLINE void edge_values(const EdgeSetup* s, int i, int j, long8* e0, long8* e1, long8* e2) {
  long sx = (long)i * SUBPIXEL + SUBPIXEL / 2, sy = (long)j * SUBPIXEL + SUBPIXEL / 2;
  long v0 = (s->x[2] - s->x[1]) * (sy - s->y[1]) - (s->y[2] - s->y[1]) * (sx - s->x[1]);
  long v1 = (s->x[0] - s->x[2]) * (sy - s->y[2]) - (s->y[0] - s->y[2]) * (sx - s->x[2]);
  long v2 = (s->x[1] - s->x[0]) * (sy - s->y[0]) - (s->y[1] - s->y[0]) * (sx - s->x[0]);
  *e0 = (long8)(v0) + s->lane[0];
  *e1 = (long8)(v1) + s->lane[1];
  *e2 = (long8)(v2) + s->lane[2];
}

INLINE int8 covered(const EdgeSetup* s, long8 e0, long8 e1, long8 e2) {
  return convert_int8((e0 >= s->t[0]) & (e1 >= s->t[1]) & (e2 >= s->t[2]));
}

// NDRange: 2D (tiles_x, band tile rows), local (1, 1): one work-item per tile, CW-wide vectors over
// the tile's pixels. Args: band_ty0 = first tile row of the band. Writes GP_VIS of the band, and
// compacts the tile's bin list to the entries that won a pixel (their count in tile_winners).
// FP: FP_CONTRACT OFF; b_k = (float)E_k * inv_area, z = (b0*zn0 + b1*zn1) + b2*zn2.
kernel void raster_tiles(const global FrameParams* fp, const global float* vplanes, const global uint* rplanes,
                         const global uint* tile_counts, const global uint* tile_offsets,
                         global uint* bins, int band_ty0, global uint* tile_winners, global uint* gplanes) {
  int tx = get_global_id(0), ty = band_ty0 + (int)get_global_id(1);
  if (tx >= fp->tiles_x || ty >= fp->tiles_y) return;
  uint tile = (uint)(ty * fp->tiles_x + tx);
  uint vs = fp->vertex_stride, rs = fp->record_stride;
  const global int* vpi = (const global int*)vplanes;
  const global float* rpf = (const global float*)rplanes;
  int px0 = tx * TILE, py0 = ty * TILE;

  float zt[TILE * TILE];
  uint kt[TILE * TILE], et[TILE * TILE];  // winning depth, key, and bin entry (index in the tile list)
  for (int p = 0; p < TILE * TILE; p += CW) {
    vstore8((float8)(INFINITY), 0, zt + p);
    vstore8((uint8)(KEY_EMPTY), 0, kt + p);
  }
  uint start = tile_offsets[tile], n = tile_counts[tile];
  for (uint e = 0; e < n; ++e) {
    uint r = bins[start + e];
    uint a = rplanes[RP_V0 * rs + r], b = rplanes[RP_V1 * rs + r], c = rplanes[RP_V2 * rs + r];
    uint key = rplanes[RP_KEY * rs + r];
    float inv_area = rpf[RP_INV_AREA * rs + r];
    EdgeSetup s = edge_setup(fp, vpi, a, b, c, px0, py0);
    if (s.box.x > s.box.y || s.box.z > s.box.w) continue;
    float zn0 = vplanes[VP_ZN * vs + a], zn1 = vplanes[VP_ZN * vs + b], zn2 = vplanes[VP_ZN * vs + c];
    int cx0 = (s.box.x - px0) & ~(CW - 1);
    for (int j = s.box.z; j <= s.box.w; ++j) {
      for (int cx = cx0; px0 + cx <= s.box.y; cx += CW) {
        long8 e0, e1, e2;
        edge_values(&s, px0 + cx, j, &e0, &e1, &e2);
        int8 cov = covered(&s, e0, e1, e2);
        if (!mask_any8(cov)) continue;
        float8 z = ((convert_float8(e0) * inv_area) * zn0 + (convert_float8(e1) * inv_area) * zn1) +
                   (convert_float8(e2) * inv_area) * zn2;
        int p = (j - py0) * TILE + cx;
        float8 zo = vload8(0, zt + p);
        uint8 ko = vload8(0, kt + p);
        int8 win = cov & ((z < zo) | ((z == zo) & ((uint8)(key) < ko)));
        vstore8(select(zo, z, win), 0, zt + p);
        vstore8(select(ko, (uint8)(key), win), 0, kt + p);
        vstore8(select(vload8(0, et + p), (uint8)(e), win), 0, et + p);
      }
    }
  }
  // Keep only the entries that won a pixel, so that resolve_tiles visits nothing else: flag them
  // (bit 31; record indices stay below 2^31), then compact the tile's list in place.
  uint last = 0xFFFFFFFFu;
  for (int p = 0; p < TILE * TILE; ++p) {
    if (kt[p] == KEY_EMPTY || et[p] == last) continue;
    last = et[p];
    bins[start + last] |= 0x80000000u;
  }
  uint w = 0;
  for (uint e = 0; e < n; ++e) {
    uint v = bins[start + e];
    if (v & 0x80000000u) bins[start + w++] = v & 0x7FFFFFFFu;
  }
  tile_winners[tile] = w;
  global uint* vis = gplanes + GP_VIS * fp->plane_stride;
  for (int row = 0; row < TILE; ++row) {
    uint dst = band_tile_base(fp, band_ty0, tx, ty) + (uint)(row * TILE);
    for (int cx = 0; cx < TILE; cx += CW) vstore8(vload8(0, kt + row * TILE + cx), 0, vis + dst + cx);
  }
}

INLINE float8 interp3(float8 p0, float8 p1, float8 p2, float a0, float a1, float a2) {
  return (p0 * a0 + p1 * a1) + p2 * a2;
}

INLINE void sel8(float* p, float8 v, int8 m) { vstore8(select(vload8(0, p), v, m), 0, p); }

// A tile's G-buffer in private memory (L1-resident), filled by resolve_tile.
typedef struct {
  uint key[TILE * TILE];    // winning key per pixel (KEY_EMPTY: uncovered)
  uint obj[TILE * TILE];    // object index (valid where key != KEY_EMPTY)
  float z[TILE * TILE];     // eye depth
  float n[3][TILE * TILE];  // unit normal used for shading
  float p[3][TILE * TILE];  // world position
  float c[3][TILE * TILE];  // gouraud colour
} TilePlanes;

// Which planes resolve_tile computes.
typedef struct {
  int z, n, p, c;
} ResolveWants;

// For every winning record of the tile (raster_tiles left only those in the list), the attributes
// of the pixels it won (recipe section 8): r_k = 1/w_k, pw_k = b_k * r_k, s = (pw0 + pw1) + pw2,
// p_k = pw_k / s, A = (p0*A0 + p1*A1) + p2*A2; normals normalized, negated for back faces.
INLINE void resolve_tile(const global FrameParams* fp, const global float* vplanes, const global uint* rplanes,
                         const global uint* bins, uint start, uint n, int px0, int py0, ResolveWants want,
                         TilePlanes* t) {
  uint vs = fp->vertex_stride, rs = fp->record_stride;
  const global int* vpi = (const global int*)vplanes;
  const global float* rpf = (const global float*)rplanes;
  int flat = fp->shading == SHADE_FLAT;
  for (uint e = 0; e < n; ++e) {
    uint r = bins[start + e];
    uint a = rplanes[RP_V0 * rs + r], b = rplanes[RP_V1 * rs + r], c = rplanes[RP_V2 * rs + r];
    uint key = rplanes[RP_KEY * rs + r];
    uint info = rplanes[RP_INFO * rs + r];
    float inv_area = rpf[RP_INV_AREA * rs + r];
    EdgeSetup s = edge_setup(fp, vpi, a, b, c, px0, py0);
    if (s.box.x > s.box.y || s.box.z > s.box.w) continue;
    int back = (info & BACK_FACE) != 0u;
    uint obj = info & ~BACK_FACE;
    float r0 = vplanes[VP_RW * vs + a], r1 = vplanes[VP_RW * vs + b], r2 = vplanes[VP_RW * vs + c];
    float fnx = 0.0f, fny = 0.0f, fnz = 0.0f;
    if (flat) {
      fnx = rpf[RP_FNX * rs + r];
      fny = rpf[RP_FNY * rs + r];
      fnz = rpf[RP_FNZ * rs + r];
    }
    int cbase = back ? VP_CBR : VP_CFR;
    // The three vertices' attributes, loaded once (PoCL cannot hoist global loads past private stores).
    float az[3], apx[3], apy[3], apz[3], axn[3], ayn[3], azn[3], acr[3], acg[3], acb[3];
    uint vv[3] = {a, b, c};
    for (int k = 0; k < 3; ++k) {
      uint v = vv[k];
      az[k] = want.z ? vplanes[VP_ZE * vs + v] : 0.0f;
      apx[k] = want.p ? vplanes[VP_PX * vs + v] : 0.0f;
      apy[k] = want.p ? vplanes[VP_PY * vs + v] : 0.0f;
      apz[k] = want.p ? vplanes[VP_PZ * vs + v] : 0.0f;
      axn[k] = want.n ? vplanes[VP_NX * vs + v] : 0.0f;
      ayn[k] = want.n ? vplanes[VP_NY * vs + v] : 0.0f;
      azn[k] = want.n ? vplanes[VP_NZ * vs + v] : 0.0f;
      acr[k] = want.c ? vplanes[(cbase + 0) * vs + v] : 0.0f;
      acg[k] = want.c ? vplanes[(cbase + 1) * vs + v] : 0.0f;
      acb[k] = want.c ? vplanes[(cbase + 2) * vs + v] : 0.0f;
    }
    int cx0 = (s.box.x - px0) & ~(CW - 1);
    for (int j = s.box.z; j <= s.box.w; ++j) {
      for (int cx = cx0; px0 + cx <= s.box.y; cx += CW) {
        int p = (j - py0) * TILE + cx;
        int8 m = as_int8(vload8(0, t->key + p) == (uint8)(key));
        if (!mask_any8(m)) continue;
        long8 e0, e1, e2;
        edge_values(&s, px0 + cx, j, &e0, &e1, &e2);
        float8 b0 = convert_float8(e0) * inv_area;
        float8 b1 = convert_float8(e1) * inv_area;
        float8 b2 = convert_float8(e2) * inv_area;
        float8 pw0 = b0 * r0, pw1 = b1 * r1, pw2 = b2 * r2;
        float8 sum = (pw0 + pw1) + pw2;
        float8 p0 = pw0 / sum, p1 = pw1 / sum, p2 = pw2 / sum;
        vstore8(select(vload8(0, t->obj + p), (uint8)(obj), m), 0, t->obj + p);
        if (want.z) sel8(t->z + p, interp3(p0, p1, p2, az[0], az[1], az[2]), m);
        if (want.p) {
          sel8(t->p[0] + p, interp3(p0, p1, p2, apx[0], apx[1], apx[2]), m);
          sel8(t->p[1] + p, interp3(p0, p1, p2, apy[0], apy[1], apy[2]), m);
          sel8(t->p[2] + p, interp3(p0, p1, p2, apz[0], apz[1], apz[2]), m);
        }
        if (want.n) {
          float8 nx, ny, nz;
          if (flat) {
            nx = (float8)(fnx);
            ny = (float8)(fny);
            nz = (float8)(fnz);
          } else {
            float8 ix = interp3(p0, p1, p2, axn[0], axn[1], axn[2]);
            float8 iy = interp3(p0, p1, p2, ayn[0], ayn[1], ayn[2]);
            float8 iz = interp3(p0, p1, p2, azn[0], azn[1], azn[2]);
            float8 len = sqrt((ix * ix + iy * iy) + iz * iz);
            int8 zero = len == 0.0f;
            nx = select(ix / len, (float8)(0.0f), zero);
            ny = select(iy / len, (float8)(0.0f), zero);
            nz = select(iz / len, (float8)(0.0f), zero);
            if (back) {
              nx = -nx;
              ny = -ny;
              nz = -nz;
            }
          }
          sel8(t->n[0] + p, nx, m);
          sel8(t->n[1] + p, ny, m);
          sel8(t->n[2] + p, nz, m);
        }
        if (want.c) {
          sel8(t->c[0] + p, interp3(p0, p1, p2, acr[0], acr[1], acr[2]), m);
          sel8(t->c[1] + p, interp3(p0, p1, p2, acg[0], acg[1], acg[2]), m);
          sel8(t->c[2] + p, interp3(p0, p1, p2, acb[0], acb[1], acb[2]), m);
        }
      }
    }
  }
}

// Loads the tile's winning keys from the vis plane.
INLINE void load_tile_keys(const global FrameParams* fp, const global uint* gpu, int band_ty0, int tx, int ty,
                           TilePlanes* t) {
  const global uint* vis = gpu + GP_VIS * fp->plane_stride;
  for (int row = 0; row < TILE; ++row) {
    uint at = band_tile_base(fp, band_ty0, tx, ty) + (uint)(row * TILE);
    for (int cx = 0; cx < TILE; cx += CW) vstore8(vload8(0, vis + at + cx), 0, t->key + row * TILE + cx);
  }
}

// Writes one private tile plane to a band plane (1 KiB contiguous, tile-major), `empty` where the
// pixel is uncovered.
INLINE void write_tile_plane(const global FrameParams* fp, const TilePlanes* t, const float* src, float empty,
                             global float* dst, int band_ty0, int tx, int ty) {
  for (int row = 0; row < TILE; ++row) {
    uint at = band_tile_base(fp, band_ty0, tx, ty) + (uint)(row * TILE);
    for (int cx = 0; cx < TILE; cx += CW) {
      int p = row * TILE + cx;
      int8 none = as_int8(vload8(0, t->key + p) == (uint8)(KEY_EMPTY));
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
      int8 none = as_int8(vload8(0, t->key + p) == (uint8)(KEY_EMPTY));
      vstore8(select(vload8(0, t->obj + p), (uint8)(ID_EMPTY), none), 0, dst + at + cx);
    }
  }
}

// NDRange: same as raster_tiles. Split path (CLSHADE_CL_SPLIT_PHASES=1): resolve only, writing the
// G-buffer planes the outputs and shade_pixels need.
kernel void resolve_tiles(const global FrameParams* fp, const global float* vplanes, const global uint* rplanes,
                          const global uint* tile_winners, const global uint* tile_offsets,
                          const global uint* bins, int band_ty0, global float* gplanes) {
  int tx = get_global_id(0), ty = band_ty0 + (int)get_global_id(1);
  if (tx >= fp->tiles_x || ty >= fp->tiles_y) return;
  uint tile = (uint)(ty * fp->tiles_x + tx);
  uint ps = fp->plane_stride;
  global uint* gpu = (global uint*)gplanes;
  int gouraud = fp->shading == SHADE_GOURAUD;
  int shaded = (fp->want & WANT_RGBA) != 0u;
  ResolveWants want;
  want.z = (fp->want & WANT_Z) != 0u;
  want.n = (fp->want & WANT_N) != 0u || (shaded && !gouraud);
  want.p = (fp->want & WANT_P) != 0u || (shaded && !gouraud);
  want.c = shaded && gouraud;
  TilePlanes t;
  load_tile_keys(fp, gpu, band_ty0, tx, ty, &t);
  resolve_tile(fp, vplanes, rplanes, bins, tile_offsets[tile], tile_winners[tile], tx * TILE, ty * TILE, want, &t);
  write_tile_ids(fp, &t, gpu + GP_OBJ * ps, band_ty0, tx, ty);
  if (want.z) write_tile_plane(fp, &t, t.z, INFINITY, gplanes + GP_ZE * ps, band_ty0, tx, ty);
  for (int k = 0; k < 3; ++k) {
    if (want.n) write_tile_plane(fp, &t, t.n[k], 0.0f, gplanes + (GP_NX + k) * ps, band_ty0, tx, ty);
    if (want.p) write_tile_plane(fp, &t, t.p[k], 0.0f, gplanes + (GP_PX + k) * ps, band_ty0, tx, ty);
    if (want.c) write_tile_plane(fp, &t, t.c[k], 0.0f, gplanes + (GP_CR + k) * ps, band_ty0, tx, ty);
  }
}

// NDRange: same as raster_tiles. The production path: resolve the tile into private planes, shade
// each tile row (SW == TILE pixels) from them, and write only the planes the outputs ask for
// (rgba / albedo to oplanes, Z / N / P / id to gplanes). The G-buffer never leaves the cache.
kernel void resolve_shade_tiles(const global FrameParams* fp, const global float* vplanes,
                                const global uint* rplanes, const global uint* tile_winners,
                                const global uint* tile_offsets, const global uint* bins, int band_ty0,
                                const global ObjectParams* objects, const global MaterialParams* materials,
                                const global LightParams* lights, global float* gplanes, global float* oplanes) {
  int tx = get_global_id(0), ty = band_ty0 + (int)get_global_id(1);
  if (tx >= fp->tiles_x || ty >= fp->tiles_y) return;
  uint tile = (uint)(ty * fp->tiles_x + tx);
  uint ps = fp->plane_stride;
  global uint* gpu = (global uint*)gplanes;
  int gouraud = fp->shading == SHADE_GOURAUD;
  int shaded = (fp->want & (WANT_RGBA | WANT_ALBEDO)) != 0u;
  ResolveWants want;
  want.z = (fp->want & WANT_Z) != 0u;
  want.n = (fp->want & WANT_N) != 0u || ((fp->want & WANT_RGBA) && !gouraud);
  want.p = (fp->want & WANT_P) != 0u || ((fp->want & WANT_RGBA) && !gouraud);
  want.c = (fp->want & WANT_RGBA) && gouraud;
  TilePlanes t;
  load_tile_keys(fp, gpu, band_ty0, tx, ty, &t);
  resolve_tile(fp, vplanes, rplanes, bins, tile_offsets[tile], tile_winners[tile], tx * TILE, ty * TILE, want, &t);

  if (shaded) {
    float out[OP_COUNT][TILE * TILE];
    for (int row = 0; row < TILE; ++row) {
      int p0 = row * TILE;
      vuint obj = select(VLOAD(0, t.obj + p0), (vuint)(ID_EMPTY), VLOAD(0, t.key + p0) == (vuint)(KEY_EMPTY));
      V3 n, p, gc;
      n.x = VLOAD(0, t.n[0] + p0);
      n.y = VLOAD(0, t.n[1] + p0);
      n.z = VLOAD(0, t.n[2] + p0);
      p.x = VLOAD(0, t.p[0] + p0);
      p.y = VLOAD(0, t.p[1] + p0);
      p.z = VLOAD(0, t.p[2] + p0);
      gc.x = VLOAD(0, t.c[0] + p0);
      gc.y = VLOAD(0, t.c[1] + p0);
      gc.z = VLOAD(0, t.c[2] + p0);
      V3 rgb, alb;
      vfloat alpha;
      shade_chunk(fp, objects, materials, lights, obj, n, p, gc, &rgb, &alpha, &alb);
      VSTORE(rgb.x, 0, out[OP_R + 0] + p0);
      VSTORE(rgb.y, 0, out[OP_R + 1] + p0);
      VSTORE(rgb.z, 0, out[OP_R + 2] + p0);
      VSTORE(alpha, 0, out[OP_A] + p0);
      VSTORE(alb.x, 0, out[OP_ALBEDO + 0] + p0);
      VSTORE(alb.y, 0, out[OP_ALBEDO + 1] + p0);
      VSTORE(alb.z, 0, out[OP_ALBEDO + 2] + p0);
    }
    // Covered and uncovered pixels already carry their final values: copy the planes out.
    for (int pl = 0; pl < OP_COUNT; ++pl) {
      if (pl < OP_ALBEDO ? !(fp->want & WANT_RGBA) : !(fp->want & WANT_ALBEDO)) continue;
      for (int row = 0; row < TILE; ++row) {
        uint at = band_tile_base(fp, band_ty0, tx, ty) + (uint)(row * TILE);
        VSTORE(VLOAD(0, out[pl] + row * TILE), 0, oplanes + pl * ps + at);
      }
    }
  }
  if (fp->want & WANT_ID) write_tile_ids(fp, &t, gpu + GP_OBJ * ps, band_ty0, tx, ty);
  if (fp->want & WANT_Z) write_tile_plane(fp, &t, t.z, INFINITY, gplanes + GP_ZE * ps, band_ty0, tx, ty);
  for (int k = 0; k < 3; ++k) {
    if (fp->want & WANT_N) write_tile_plane(fp, &t, t.n[k], 0.0f, gplanes + (GP_NX + k) * ps, band_ty0, tx, ty);
    if (fp->want & WANT_P) write_tile_plane(fp, &t, t.p[k], 0.0f, gplanes + (GP_PX + k) * ps, band_ty0, tx, ty);
  }
}
