// Binning: which screen tiles each rasterizable record may cover (its candidate pixel box), as
// per-tile lists built by count (in setup_triangles / clip_triangles) -> exclusive scan -> fill.
// Entry order inside a list depends on thread timing; the raster does not (it keeps the minimum of
// (depth, key), see raster.cl).
#pragma OPENCL FP_CONTRACT OFF

// NDRange: 1D, a single work-item (global 1, local 1). Exclusive scan of the tile counts into
// offsets and cursors; the total goes to counters[CT_BIN_TOTAL].
kernel void bin_scan(const global FrameParams* fp, global uint* counters, const global uint* tile_counts,
                     global uint* tile_offsets, global uint* tile_cursors) {
  if (get_global_id(0) != 0) return;
  uint n = (uint)(fp->tiles_x * fp->tiles_y);
  uint sum = 0;
  for (uint t = 0; t < n; ++t) {
    tile_offsets[t] = sum;
    tile_cursors[t] = sum;
    sum += tile_counts[t];
  }
  counters[CT_BIN_TOTAL] = sum;
}

// NDRange: 1D, one work-item per record in [0, triangle_count + counters[CT_CLIP_RECS]), local
// size kLocalBin. Appends the record index to the list of every tile of its pixel box the triangle may
// cover (the tiles the triangle stage counted). Atomics: tile_cursors.
kernel void bin_fill(const global FrameParams* fp, const global uint4* vraster, const global uint8* records,
                     const global uint* counters, global uint* tile_cursors, global uint* bins) {
  uint r = get_global_id(0);
  if (r >= fp->triangle_count + counters[CT_CLIP_RECS]) return;
  const uint8 rec = records[r];
  if (rec.s3 >= KEY_CLIP) return;
  const int4 box = record_box(rec);
  const int tx0 = box.x / TILE, tx1 = box.y / TILE, ty0 = box.z / TILE, ty1 = box.w / TILE;
  if (tx0 == tx1 && ty0 == ty1) {
    uint pos = atomic_inc(&tile_cursors[ty0 * fp->tiles_x + tx0]);
    if (pos < fp->bin_capacity) bins[pos] = r;
    return;
  }
  const int4 v0 = as_int4(vraster[rec.s0]), v1 = as_int4(vraster[rec.s1]), v2 = as_int4(vraster[rec.s2]);
  for (int ty = ty0; ty <= ty1; ++ty)
    for (int tx = tx0; tx <= tx1; ++tx) {
      if (!tile_overlaps(fp, v0, v1, v2, box, tx, ty)) continue;   // the same test as count_tiles
      uint pos = atomic_inc(&tile_cursors[ty * fp->tiles_x + tx]);
      if (pos < fp->bin_capacity) bins[pos] = r;
    }
}
