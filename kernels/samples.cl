// Anti-aliasing (recipe 10): raster_shade_samples, visibility per sample and shading once per pixel and
// distinct triangle. CPU twin: average_samples in render/ref/raster.cpp. Its own program (deferred to
// the first render with outputs.samples > 1 by ClOptions::defer_programs), built after
// kernels/raster.cl's helpers (raster_tile, resolve_listed, shade_tile, write_vis_compact).
#pragma OPENCL FP_CONTRACT OFF

#define AA_LAYERS 4            // distinct triangles of a pixel whose values a tile keeps (recipe 10)
#define AA_NONE 0xFFFFFFFFu    // no bin entry: an uncovered sample, or no such layer

// Sets t->rec (REC_EMPTY where `ent` is AA_NONE) and each pixel's shading point (t->sdx / sdy, from
// sample first[p]) from the bin entries ent[p], and collects the distinct records among them in
// `list` (bit 31 of the tile's bin entries flags them meanwhile). Returns their count.
INLINE uint aa_layer(constant int* sample_offsets, global uint* bins, uint start, int k, const uint* ent,
                     const uchar* first, TilePlanes* t, uint* list) {
  uint count = 0;
  uint used[TILE * TILE];
  for (int p = 0; p < TILE * TILE; ++p) {
    const uint e = ent[p];
    if (e == AA_NONE) {
      t->rec[p] = REC_EMPTY;
      continue;
    }
    const uint v = bins[start + e];
    t->rec[p] = v & 0x7FFFFFFFu;
    t->sdx[p] = sample_offsets[first[p] % k] - 128;  // from the centre (fp->sample_x, sample_y: 128)
    t->sdy[p] = sample_offsets[first[p] / k] - 128;
    if (v & 0x80000000u) continue;
    bins[start + e] = v | 0x80000000u;
    used[count] = e;
    list[count++] = v;
  }
  for (uint i = 0; i < count; ++i) bins[start + used[i]] = list[i];
  return count;
}

// NDRange: same as raster_triangles (2D tiles of the band, local (1, 1)), in its place: with the
// colour parameters (fp->want: RGBA / albedo / half only; fp->samples = N > 1). Per tile, with the
// tile's whole bin list: raster_tile at the N sample offsets and the pixel centre (t_s per
// pixel: the bin entry visible at sample s); layers of distinct entries in
// first-sample order (AA_LAYERS kept; a pixel with more is "deep"); each layer resolved at its
// pixels' first samples and shaded into private value planes; per pixel acc = acc + v_s in sample
// order (v_s: the value of t_s's layer, the background where uncovered); deep pixels summed by a
// second walk over the samples; acc / N to the colour planes (float or half per WANT_HALF); then the
// centre's GP_VIS and compacted list, as raster_triangles writes them.
// Private memory per work-item: about 120 KiB (sized for N = 16), independent of the image.
// FP: FP_CONTRACT OFF; the sum in sample order, then one division.
kernel void raster_shade_samples(const global FrameParams* fp, const global uint4* vraster,
                                 const global float* vattr, const global float* vcolor,
                                 const global uint8* records, const global float4* flat_normals,
                                 const global uint* tile_counts, const global uint* tile_offsets,
                                 global uint* bins, int band_ty0,
                                 const global ObjectParams* objects, const global MaterialParams* materials,
                                 const global LightParams* lights, global float* oplanes,
                                 const global float4* vtint, const global float2* vuv,
                                 const global TextureParams* textures, const global ushort* texels,
                                 const global uint* tri_materials, global uint* tile_winners,
                                 global uint* gplanes) {
  int tx = get_global_id(0), ty = band_ty0 + (int)get_global_id(1);
  if (tx >= fp->tiles_x || ty >= fp->tiles_y) return;
  const uint tile = (uint)(ty * fp->tiles_x + tx);
  const int px0 = tx * TILE, py0 = ty * TILE;
  const int k = fp->samples >= 16u ? 4 : fp->samples >= 9u ? 3 : fp->samples >= 4u ? 2 : 1;
  const int ns = k * k;
  constant int* offs = SAMPLE_OFFSETS[k - 1];  // o_k(0..k-1)
  const uint start = tile_offsets[tile], n = tile_counts[tile];

  // Step 1: the bin entry visible at each sample (AA_NONE: uncovered), and at the pixel centre
  // (position ns: the centre pass's raster, kept for write_vis_compact at the end).
  uint win[MAX_SAMPLE_GRID * MAX_SAMPLE_GRID + 1][TILE * TILE] __attribute__((aligned(64)));
  uint ckt[TILE * TILE] __attribute__((aligned(64)));
  {
    float zt[MAX_SAMPLE_GRID * MAX_SAMPLE_GRID + 1][TILE * TILE] __attribute__((aligned(64)));
    uint kt[MAX_SAMPLE_GRID * MAX_SAMPLE_GRID + 1][TILE * TILE] __attribute__((aligned(64)));
    int ox[MAX_SAMPLE_GRID * MAX_SAMPLE_GRID + 1], oy[MAX_SAMPLE_GRID * MAX_SAMPLE_GRID + 1];
    for (int s = 0; s < ns; ++s) {
      ox[s] = offs[s % k];
      oy[s] = offs[s / k];
    }
    ox[ns] = oy[ns] = 128;
    raster_tile(vraster, records, bins, start, n, px0, py0, ox, oy, ns + 1, zt, kt, win);
    for (int p = 0; p < TILE * TILE; p += CW) PRIV8U(ckt + p) = PRIV8U(kt[ns] + p);
    for (int s = 0; s < ns; ++s)
      for (int p = 0; p < TILE * TILE; p += CW)
        PRIV8U(win[s] + p) = select(PRIV8U(win[s] + p), (uint8)(AA_NONE), PRIV8U(kt[s] + p) == (uint8)(KEY_EMPTY));
  }
  // Step 2: per pixel its distinct entries in first-sample order (layer L: entry lay[L], first sample
  // lfs[L]); a pixel with more than AA_LAYERS is deep (its layers are cleared: the second walk sums
  // it). One tile row (16 pixels) at a time: a sample's entry, if new, takes the first free layer.
  uint lay[AA_LAYERS][TILE * TILE] __attribute__((aligned(64)));
  uchar lfs[AA_LAYERS][TILE * TILE] __attribute__((aligned(64)));
  uchar deep[TILE * TILE] __attribute__((aligned(64)));
  int layers = 0, any_deep = 0;
  for (int row = 0; row < TILE; ++row) {
    const int p0 = row * TILE;
    uint16 l[AA_LAYERS];
    uchar16 f[AA_LAYERS];
    for (int L = 0; L < AA_LAYERS; ++L) {
      l[L] = (uint16)(AA_NONE);
      f[L] = (uchar16)(0);
    }
    int16 dp = (int16)(0);
    for (int s = 0; s < ns; ++s) {
      const uint16 e = *(uint16*)(win[s] + p0);
      int16 fresh = e != (uint16)(AA_NONE);
      for (int L = 0; L < AA_LAYERS; ++L) fresh &= e != l[L];
      for (int L = 0; L < AA_LAYERS; ++L) {
        const int16 put = fresh & (l[L] == (uint16)(AA_NONE));
        l[L] = select(l[L], e, put);
        f[L] = select(f[L], (uchar16)((uchar)s), convert_char16(put));
        fresh &= ~put;
      }
      dp |= fresh;  // no free layer left
    }
    for (int L = 0; L < AA_LAYERS; ++L) {
      l[L] = select(l[L], (uint16)(AA_NONE), dp);
      *(uint16*)(lay[L] + p0) = l[L];
      *(uchar16*)(lfs[L] + p0) = f[L];
      if (mask_any16(as_int16(l[L] != (uint16)(AA_NONE)))) layers = max(layers, L + 1);
    }
    *(uchar16*)(deep + p0) = as_uchar16(convert_char16(dp)) & (uchar16)(1);
    any_deep |= mask_any16(dp);
  }
  // Step 3: resolve and shade each layer at its pixels' first samples.
  ResolveWants want = resolve_wants(fp);
  want.at_samples = 1;
  TilePlanes t;
  uint list[TILE * TILE];
  float vals[AA_LAYERS][OP_COUNT][TILE * TILE] __attribute__((aligned(64)));
  for (int L = 0; L < layers; ++L) {
    const uint cnt = aa_layer(offs, bins, start, k, lay[L], lfs[L], &t, list);
    resolve_listed(fp, vraster, vattr, vcolor, records, flat_normals, list, cnt, px0, py0, want, objects, vtint, &t,
                   materials, vuv, textures, texels, tri_materials);
    shade_layer(fp, materials, lights, &t, want, vals[L]);
  }
  // Step 4: acc = acc + v_s in sample order, per tile row.
  float acc[OP_COUNT][TILE * TILE] __attribute__((aligned(64)));
  for (int pl = 0; pl < OP_COUNT; ++pl) {
    if (!plane_wanted(fp, pl)) continue;
    const float bg = pl < OP_ALBEDO ? fp->background[pl] : 0.0f;
    for (int row = 0; row < TILE; ++row) {
      const int p0 = row * TILE;
      vfloat a = (vfloat)(0.0f);
      for (int s = 0; s < ns; ++s) {
        const vuint e = VLOAD(0, win[s] + p0);
        const vint covered = e != (vuint)(AA_NONE);
        vfloat v = (vfloat)(bg);
        for (int L = 0; L < layers; ++L) v = select(v, VLOAD(0, vals[L][pl] + p0), covered & (e == VLOAD(0, lay[L] + p0)));
        a = a + v;
      }
      *(vfloat*)(acc[pl] + p0) = a;
    }
  }
  // Deep pixels: for each sample in order, t_s resolved and shaded at its own first sample.
  if (any_deep) {
    for (int pl = 0; pl < OP_COUNT; ++pl)
      for (int p = 0; p < TILE * TILE; ++p) acc[pl][p] = deep[p] ? 0.0f : acc[pl][p];
    uint ent[TILE * TILE];
    uchar first[TILE * TILE];
    for (int s = 0; s < ns; ++s) {
      for (int p = 0; p < TILE * TILE; ++p) {
        const uint e = deep[p] ? win[s][p] : AA_NONE;
        int f = s;
        for (int q = s - 1; q >= 0 && e != AA_NONE; --q) f = win[q][p] == e ? q : f;
        ent[p] = e;
        first[p] = (uchar)f;
      }
      const uint cnt = aa_layer(offs, bins, start, k, ent, first, &t, list);
      if (cnt > 0) {
        resolve_listed(fp, vraster, vattr, vcolor, records, flat_normals, list, cnt, px0, py0, want, objects, vtint,
                       &t, materials, vuv, textures, texels, tri_materials);
        shade_layer(fp, materials, lights, &t, want, vals[0]);
      }
      for (int pl = 0; pl < OP_COUNT; ++pl) {
        if (!plane_wanted(fp, pl)) continue;
        const float bg = pl < OP_ALBEDO ? fp->background[pl] : 0.0f;
        for (int p = 0; p < TILE * TILE; ++p)
          if (deep[p]) acc[pl][p] = acc[pl][p] + (ent[p] == AA_NONE ? bg : vals[0][pl][p]);
      }
    }
  }
  const float count = (float)ns;
  for (int pl = 0; pl < OP_COUNT; ++pl) {
    if (!plane_wanted(fp, pl)) continue;
    for (int row = 0; row < TILE; ++row) {
      const uint at = band_tile_base(fp, band_ty0, tx, ty) + (uint)(row * TILE);
      store_output(fp, oplanes, pl, at, VLOAD(0, acc[pl] + row * TILE) / count);
    }
  }
  // The pixel-centre raster's vis plane and compacted list (as raster_triangles), for the band's
  // centre resolve.
  write_vis_compact(fp, ckt, win[ns], bins, start, n, band_ty0, tx, ty, tile_winners, gplanes);
}
