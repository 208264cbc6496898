// Output packing for devices whose buffers the host cannot map cheaply (GPUs): tile-major band
// planes -> the Frame's row-major layout, so that one contiguous read per plane group finishes the
// frame. (On a CPU device the host copies straight out of the mapped band planes instead.) The
// half conversion itself happens where colour is written (store_output); this moves its bits.
#pragma OPENCL FP_CONTRACT OFF

// NDRange: 1D, one work-item per (plane, image row of the band): planes * rows items rounded up to
// kLocalPack. Copies planes [first, first + planes) of `src` (band, tile-major) for image rows
// [y0, y0 + rows) into `dst` as [plane][row][width]. Elements are `elem_shorts` 16-bit words
// (2: float / uint planes, 1: binary16 colour), so one kernel moves both.
kernel void pack_planes(const global FrameParams* fp, const global ushort* src, uint elem_shorts, uint first,
                        uint planes, int y0, int rows, int band_ty0, global ushort* dst) {
  uint item = get_global_id(0);
  uint rr = (uint)max(rows, 1);
  if (item >= planes * rr || rows <= 0 || elem_shorts == 0u || elem_shorts > 2u) return;
  uint pl = item / rr, row = item % rr;
  int y = y0 + (int)row;
  int ty = y / TILE, r = y % TILE;
  size_t es = elem_shorts;
  const global ushort* s = src + (size_t)(first + pl) * fp->plane_stride * es;
  global ushort* d = dst + ((size_t)pl * (size_t)rr + row) * (size_t)fp->width * es;
  for (int tx = 0; tx < fp->tiles_x; ++tx) {
    size_t at = (band_tile_base(fp, band_ty0, tx, ty) + (uint)(r * TILE)) * es;
    size_t to = (size_t)(tx * TILE) * es;
    int n = min(TILE, fp->width - tx * TILE) * (int)es;
    if (n == TILE * (int)es) {
      for (size_t k = 0; k < es; ++k) vstore16(vload16(k, s + at), k, d + to);
    } else {
      for (int k = 0; k < n; ++k) d[to + k] = s[at + k];
    }
  }
}
