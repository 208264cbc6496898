// Binning: which screen tiles each rasterizable record may cover (its candidate pixel box), as
// per-tile lists built by count -> exclusive scan -> fill. Entry order inside a list depends on thread
// timing; the raster does not (it keeps the minimum of (depth, key), see raster.cl).
#pragma OPENCL FP_CONTRACT OFF

// NDRange: 1D, one work-item per record in [first, first + count), local size kLocalBin; when
// `count_from_clip` the count is counters[CT_CLIP_RECS] (records appended by clip_triangles).
// Records marked KEY_CLIP go to the clip list. Atomics: tile_counts, counters.
kernel void bin_count(const global FrameParams* fp, const global float* vplanes, const global uint* rplanes,
                      uint first, uint count, int count_from_clip, global uint* clip_list,
                      global uint* counters, global uint* tile_counts) {
  uint n = count_from_clip ? counters[CT_CLIP_RECS] : count;
  uint i = get_global_id(0);
  if (i >= n) return;
  uint r = first + i;
  uint key = rplanes[RP_KEY * fp->record_stride + r];
  if (key == KEY_CLIP) {
    uint e = atomic_inc(&counters[CT_CLIP]);
    clip_list[e] = r;  // capacity triangle_count: each triangle is listed at most once
    return;
  }
  if (key == KEY_DEAD) return;
  int4 box = record_pixel_box(fp, (const global int*)vplanes, rplanes, r);
  if (box.x > box.y || box.z > box.w) return;   // covers no pixel centre
  int tx0 = box.x / TILE, tx1 = box.y / TILE, ty0 = box.z / TILE, ty1 = box.w / TILE;
  for (int ty = ty0; ty <= ty1; ++ty)
    for (int tx = tx0; tx <= tx1; ++tx) atomic_inc(&tile_counts[ty * fp->tiles_x + tx]);
}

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
// size kLocalBin. Appends the record index to every tile list of its pixel box (same box as
// bin_count). Atomics: tile_cursors.
kernel void bin_fill(const global FrameParams* fp, const global float* vplanes, const global uint* rplanes,
                     const global uint* counters, global uint* tile_cursors, global uint* bins) {
  uint r = get_global_id(0);
  if (r >= fp->triangle_count + counters[CT_CLIP_RECS]) return;
  uint key = rplanes[RP_KEY * fp->record_stride + r];
  if (key >= KEY_CLIP) return;
  int4 box = record_pixel_box(fp, (const global int*)vplanes, rplanes, r);
  if (box.x > box.y || box.z > box.w) return;
  int tx0 = box.x / TILE, tx1 = box.y / TILE, ty0 = box.z / TILE, ty1 = box.w / TILE;
  for (int ty = ty0; ty <= ty1; ++ty)
    for (int tx = tx0; tx <= tx1; ++tx) {
      uint pos = atomic_inc(&tile_cursors[ty * fp->tiles_x + tx]);
      if (pos < fp->bin_capacity) bins[pos] = r;
    }
}
