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
    uint dst = (uint)((ty - band_ty0) * TILE + row) * (uint)fp->padded_width + (uint)px0;
    for (int cx = 0; cx < TILE; cx += CW) vstore8(vload8(0, kt + row * TILE + cx), 0, vis + dst + cx);
  }
}

INLINE float8 interp3(float8 p0, float8 p1, float8 p2, float a0, float a1, float a2) {
  return (p0 * a0 + p1 * a1) + p2 * a2;
}

INLINE void sel8(float* p, float8 v, int8 m) { vstore8(select(vload8(0, p), v, m), 0, p); }

// NDRange: same as raster_tiles. For every pixel of the tile: the G-buffer of the record whose key
// won (or the empty values), built in private tile planes and written once, only the planes the
// outputs or the shading need. Attribute resolve is perspective-correct (recipe section 8):
// r_k = 1/w_k, pw_k = b_k * r_k, s = (pw0 + pw1) + pw2, p_k = pw_k / s, A = (p0*A0 + p1*A1) + p2*A2.
kernel void resolve_tiles(const global FrameParams* fp, const global float* vplanes, const global uint* rplanes,
                          const global uint* tile_winners, const global uint* tile_offsets,
                          const global uint* bins, int band_ty0, global float* gplanes) {
  int tx = get_global_id(0), ty = band_ty0 + (int)get_global_id(1);
  if (tx >= fp->tiles_x || ty >= fp->tiles_y) return;
  uint tile = (uint)(ty * fp->tiles_x + tx);
  uint vs = fp->vertex_stride, rs = fp->record_stride, ps = fp->plane_stride;
  const global int* vpi = (const global int*)vplanes;
  const global float* rpf = (const global float*)rplanes;
  global uint* gpu = (global uint*)gplanes;
  int px0 = tx * TILE, py0 = ty * TILE;
  int gouraud = fp->shading == SHADE_GOURAUD, flat = fp->shading == SHADE_FLAT;
  int shaded = (fp->want & WANT_RGBA) != 0u;
  int want_z = (fp->want & WANT_Z) != 0u;
  int want_n = (fp->want & WANT_N) != 0u || (shaded && !gouraud);
  int want_p = (fp->want & WANT_P) != 0u || (shaded && !gouraud);
  int want_c = shaded && gouraud;

  // Private tile planes (L1-resident): ze, n, p, colour; obj ids; the winning keys.
  float tz[TILE * TILE], tn[3][TILE * TILE], tp[3][TILE * TILE], tc[3][TILE * TILE];
  uint to[TILE * TILE], kt[TILE * TILE];
  for (int row = 0; row < TILE; ++row) {
    uint at = (uint)((ty - band_ty0) * TILE + row) * (uint)fp->padded_width + (uint)px0;
    for (int cx = 0; cx < TILE; cx += CW) vstore8(vload8(0, gpu + GP_VIS * ps + at + cx), 0, kt + row * TILE + cx);
  }

  uint start = tile_offsets[tile], n = tile_winners[tile];  // raster_tiles kept only the winners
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
      az[k] = want_z ? vplanes[VP_ZE * vs + v] : 0.0f;
      apx[k] = want_p ? vplanes[VP_PX * vs + v] : 0.0f;
      apy[k] = want_p ? vplanes[VP_PY * vs + v] : 0.0f;
      apz[k] = want_p ? vplanes[VP_PZ * vs + v] : 0.0f;
      axn[k] = want_n ? vplanes[VP_NX * vs + v] : 0.0f;
      ayn[k] = want_n ? vplanes[VP_NY * vs + v] : 0.0f;
      azn[k] = want_n ? vplanes[VP_NZ * vs + v] : 0.0f;
      acr[k] = want_c ? vplanes[(cbase + 0) * vs + v] : 0.0f;
      acg[k] = want_c ? vplanes[(cbase + 1) * vs + v] : 0.0f;
      acb[k] = want_c ? vplanes[(cbase + 2) * vs + v] : 0.0f;
    }
    int cx0 = (s.box.x - px0) & ~(CW - 1);
    for (int j = s.box.z; j <= s.box.w; ++j) {
      for (int cx = cx0; px0 + cx <= s.box.y; cx += CW) {
        int p = (j - py0) * TILE + cx;
        int8 m = as_int8(vload8(0, kt + p) == (uint8)(key));
        if (!mask_any8(m)) continue;
        long8 e0, e1, e2;
        edge_values(&s, px0 + cx, j, &e0, &e1, &e2);
        float8 b0 = convert_float8(e0) * inv_area;
        float8 b1 = convert_float8(e1) * inv_area;
        float8 b2 = convert_float8(e2) * inv_area;
        float8 pw0 = b0 * r0, pw1 = b1 * r1, pw2 = b2 * r2;
        float8 sum = (pw0 + pw1) + pw2;
        float8 p0 = pw0 / sum, p1 = pw1 / sum, p2 = pw2 / sum;
        vstore8(select(vload8(0, to + p), (uint8)(obj), m), 0, to + p);
        if (want_z) sel8(tz + p, interp3(p0, p1, p2, az[0], az[1], az[2]), m);
        if (want_p) {
          sel8(tp[0] + p, interp3(p0, p1, p2, apx[0], apx[1], apx[2]), m);
          sel8(tp[1] + p, interp3(p0, p1, p2, apy[0], apy[1], apy[2]), m);
          sel8(tp[2] + p, interp3(p0, p1, p2, apz[0], apz[1], apz[2]), m);
        }
        if (want_n) {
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
          sel8(tn[0] + p, nx, m);
          sel8(tn[1] + p, ny, m);
          sel8(tn[2] + p, nz, m);
        }
        if (want_c) {
          sel8(tc[0] + p, interp3(p0, p1, p2, acr[0], acr[1], acr[2]), m);
          sel8(tc[1] + p, interp3(p0, p1, p2, acg[0], acg[1], acg[2]), m);
          sel8(tc[2] + p, interp3(p0, p1, p2, acb[0], acb[1], acb[2]), m);
        }
      }
    }
  }

  // Write the tile once: the winners' values, the empty values elsewhere.
  for (int row = 0; row < TILE; ++row) {
    uint at = (uint)((ty - band_ty0) * TILE + row) * (uint)fp->padded_width + (uint)px0;
    for (int cx = 0; cx < TILE; cx += CW) {
      int p = row * TILE + cx;
      int8 empty = as_int8(vload8(0, kt + p) == (uint8)(KEY_EMPTY));
      vstore8(select(vload8(0, to + p), (uint8)(ID_EMPTY), empty), 0, gpu + GP_OBJ * ps + at + cx);
      if (want_z) vstore8(select(vload8(0, tz + p), (float8)(INFINITY), empty), 0, gplanes + GP_ZE * ps + at + cx);
      if (want_n)
        for (int k = 0; k < 3; ++k)
          vstore8(select(vload8(0, tn[k] + p), (float8)(0.0f), empty), 0, gplanes + (GP_NX + k) * ps + at + cx);
      if (want_p)
        for (int k = 0; k < 3; ++k)
          vstore8(select(vload8(0, tp[k] + p), (float8)(0.0f), empty), 0, gplanes + (GP_PX + k) * ps + at + cx);
      if (want_c)
        for (int k = 0; k < 3; ++k)
          vstore8(select(vload8(0, tc[k] + p), (float8)(0.0f), empty), 0, gplanes + (GP_CR + k) * ps + at + cx);
    }
  }
}
