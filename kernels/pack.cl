// Output packing for devices whose buffers the host cannot map cheaply (GPUs): tile-major band
// planes -> the Frame's row-major layout, so that one contiguous read per plane group finishes the
// frame. (On a CPU device the host copies straight out of the mapped band planes instead.)
#pragma OPENCL FP_CONTRACT OFF

// NDRange: 1D, one work-item per (plane, image row of the band): planes * rows items rounded up to
// kLocalPack. Copies planes [first, first + planes) of `src` (band, tile-major) for image rows
// [y0, y0 + rows) into `dst` as [plane][row][width].
kernel void pack_planes(const global FrameParams* fp, const global float* src, uint first, uint planes, int y0,
                        int rows, int band_ty0, global float* dst) {
  uint item = get_global_id(0);
  uint rr = (uint)max(rows, 1);
  if (item >= planes * rr || rows <= 0) return;
  uint pl = item / rr, row = item % rr;
  int y = y0 + (int)row;
  int ty = y / TILE, r = y % TILE;
  const global float* s = src + (first + pl) * fp->plane_stride;
  global float* d = dst + ((size_t)pl * (size_t)rr + row) * (size_t)fp->width;
  for (int tx = 0; tx < fp->tiles_x; ++tx) {
    uint at = band_tile_base(fp, band_ty0, tx, ty) + (uint)(r * TILE);
    int n = min(TILE, fp->width - tx * TILE);
    if (n == TILE) {
      vstore16(vload16(0, s + at), 0, d + tx * TILE);
    } else {
      for (int k = 0; k < n; ++k) d[tx * TILE + k] = s[at + k];
    }
  }
}
