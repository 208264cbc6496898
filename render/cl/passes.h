// One host call per kernel of kernels/*.cl, named as the kernel (and as its CPU twin in
// render/ref/, where it has one): its production local size and its argument list, shared by the
// renderer's frames and its start-up warm-up. `items` counts work before rounding up to the local
// size. Internal header.
#pragma once
#include <cstddef>

#include "render/cl/commands.h"

namespace clshade {

class ClPasses {
 public:
  ClPasses(ClCommands& commands, BufferArena& arena) : c_(commands), b_(arena) {}

  void layout_probe(const char* phase);
  void transform_vertices(std::size_t obj, std::size_t vertices, const char* phase);
  void shade_vertices(std::size_t obj, std::size_t vertices, const char* phase);
  void setup_triangles(std::size_t obj, std::size_t triangles, const char* phase);
  void clip_triangles(std::size_t items, const char* phase);
  void bin_scan(const char* phase);
  void bin_fill(std::size_t items, const char* phase);
  // The band's tile rows [band_ty0, band_ty0 + tiles[1]) over tiles[0] tile columns.
  void raster_triangles(const cl::NDRange& tiles, int band_ty0, const char* phase);
  void resolve_gbuffer(const cl::NDRange& tiles, int band_ty0, const char* phase);
  void resolve_shade_gbuffer(const cl::NDRange& tiles, int band_ty0, const char* phase);
  // Anti-aliasing (recipe 10): the band's colour planes from N samples per pixel, each triangle
  // shaded once per pixel, and the centre raster (in place of raster_triangles).
  void raster_shade_samples(const cl::NDRange& tiles, int band_ty0, const char* phase);
  // The band's first `chunks` * kShadeWidth G-buffer elements (`items` work-items, >= chunks).
  // `out`: the output planes (default the arena's oplanes; a relit frame's own memory, see
  // ClRendererImpl::shade_gbuffer_each).
  void shade_gbuffer(std::size_t chunks, std::size_t items, const char* phase, const cl::Buffer* out = nullptr);
  // De-tiles image rows [y0, y0 + rows) of planes [first_plane, first_plane + planes) of band buffer
  // `src` (elements of elem_bytes) into the staging buffer as [plane][row][width].
  void pack_planes(const DeviceBuffer& src, std::size_t elem_bytes, int first_plane, int planes, int y0, int rows,
                   int band_ty0, const char* phase);

 private:
  ClCommands& c_;
  BufferArena& b_;
};

}  // namespace clshade
