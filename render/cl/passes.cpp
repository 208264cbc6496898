// Kernel launches of the OpenCL pipeline (render/cl/passes.h): local sizes and argument lists.
#include "render/cl/passes.h"

#include "render/cl/layouts.h"

namespace clshade {
namespace {

using namespace cl_layout;

// Production local sizes (the warm-up compiles exactly these).
constexpr std::size_t kLocalVertex = 8;  // work-items of kShadeWidth vertices each
constexpr std::size_t kLocalTriangle = 64;
constexpr std::size_t kLocalBin = 64;
constexpr std::size_t kLocalClip = 16;
constexpr std::size_t kLocalShade = 16;
constexpr std::size_t kLocalPack = 16;

std::size_t round_up(std::size_t n, std::size_t m) { return (n + m - 1) / m * m; }

}  // namespace

void ClPasses::layout_probe(const char* phase) {
  c_.launch("layout_probe", phase, cl::NDRange(1), cl::NDRange(1), b_.probe.buffer);
}

void ClPasses::transform_vertices(std::size_t obj, std::size_t vertices, const char* phase) {
  c_.launch("transform_vertices", phase,
            cl::NDRange(round_up((vertices + kShadeWidth - 1) / kShadeWidth, kLocalVertex)), cl::NDRange(kLocalVertex),
            b_.params.buffer, b_.objects.buffer, cl_uint(obj), b_.positions.buffer, b_.normals.buffer,
            b_.vraster.buffer, b_.vattr.buffer, b_.vclip.buffer, b_.colors.buffer, b_.vtint.buffer, b_.uvs.buffer,
            b_.vuv.buffer);
}

void ClPasses::shade_vertices(std::size_t obj, std::size_t vertices, const char* phase) {
  c_.launch("shade_vertices", phase, cl::NDRange(round_up((vertices + kShadeWidth - 1) / kShadeWidth, kLocalShade)),
            cl::NDRange(kLocalShade), b_.params.buffer, b_.objects.buffer, cl_uint(obj), b_.materials.buffer,
            b_.lights.buffer, b_.vattr.buffer, b_.vcolor.buffer, b_.vtint.buffer);
}

void ClPasses::setup_triangles(std::size_t obj, std::size_t triangles, const char* phase) {
  c_.launch("setup_triangles", phase, cl::NDRange(round_up(triangles, kLocalTriangle)), cl::NDRange(kLocalTriangle),
            b_.params.buffer, b_.objects.buffer, cl_uint(obj), b_.indices.buffer, b_.vraster.buffer, b_.vattr.buffer,
            b_.records.buffer, b_.flat_normals.buffer, b_.clip_list.buffer, b_.counters.buffer,
            b_.tile_counts.buffer);
}

void ClPasses::clip_triangles(std::size_t items, const char* phase) {
  c_.launch("clip_triangles", phase, cl::NDRange(round_up(items, kLocalClip)), cl::NDRange(kLocalClip),
            b_.params.buffer, b_.objects.buffer, b_.vraster.buffer, b_.vattr.buffer, b_.vcolor.buffer,
            b_.vclip.buffer, b_.records.buffer, b_.flat_normals.buffer, b_.clip_list.buffer, b_.counters.buffer,
            b_.tile_counts.buffer, b_.vtint.buffer, b_.vuv.buffer);
}

void ClPasses::bin_scan(const char* phase) {
  c_.launch("bin_scan", phase, cl::NDRange(1), cl::NDRange(1), b_.params.buffer, b_.counters.buffer,
            b_.tile_counts.buffer, b_.tile_offsets.buffer, b_.tile_cursors.buffer);
}

void ClPasses::bin_fill(std::size_t items, const char* phase) {
  c_.launch("bin_fill", phase, cl::NDRange(round_up(items, kLocalBin)), cl::NDRange(kLocalBin), b_.params.buffer,
            b_.vraster.buffer, b_.records.buffer, b_.counters.buffer, b_.tile_cursors.buffer, b_.bins.buffer);
}

// raster_triangles compacts each tile's list to its winners and counts them in tile_cursors (the
// fill cursors are spent by then); the resolve kernels read those counts.
void ClPasses::raster_triangles(const cl::NDRange& tiles, int band_ty0, const char* phase) {
  c_.launch("raster_triangles", phase, tiles, cl::NDRange(1, 1), b_.params.buffer, b_.vraster.buffer,
            b_.records.buffer, b_.tile_counts.buffer, b_.tile_offsets.buffer, b_.bins.buffer, cl_int(band_ty0),
            b_.tile_cursors.buffer, b_.gplanes.buffer);
}

void ClPasses::resolve_gbuffer(const cl::NDRange& tiles, int band_ty0, const char* phase) {
  c_.launch("resolve_gbuffer", phase, tiles, cl::NDRange(1, 1), b_.params.buffer, b_.vraster.buffer,
            b_.vattr.buffer, b_.vcolor.buffer, b_.records.buffer, b_.flat_normals.buffer, b_.tile_cursors.buffer,
            b_.tile_offsets.buffer, b_.bins.buffer, cl_int(band_ty0), b_.gplanes.buffer, b_.objects.buffer,
            b_.vtint.buffer, b_.materials.buffer, b_.vuv.buffer, b_.textures.buffer, b_.texels.buffer,
            b_.tri_materials.buffer);
}

void ClPasses::resolve_shade_gbuffer(const cl::NDRange& tiles, int band_ty0, const char* phase) {
  c_.launch("resolve_shade_gbuffer", phase, tiles, cl::NDRange(1, 1), b_.params.buffer, b_.vraster.buffer,
            b_.vattr.buffer, b_.vcolor.buffer, b_.records.buffer, b_.flat_normals.buffer, b_.tile_cursors.buffer,
            b_.tile_offsets.buffer, b_.bins.buffer, cl_int(band_ty0), b_.objects.buffer, b_.materials.buffer,
            b_.lights.buffer, b_.gplanes.buffer, b_.oplanes.buffer, b_.vtint.buffer, b_.vuv.buffer,
            b_.textures.buffer, b_.texels.buffer, b_.tri_materials.buffer);
}

// Anti-aliasing: in place of the band's raster_triangles (it also writes the centre's vis plane and
// compacts the bin lists to their winners, counted in tile_cursors as raster_triangles does).
void ClPasses::raster_shade_samples(const cl::NDRange& tiles, int band_ty0, const char* phase) {
  c_.launch("raster_shade_samples", phase, tiles, cl::NDRange(1, 1), b_.params.buffer, b_.vraster.buffer,
            b_.vattr.buffer, b_.vcolor.buffer, b_.records.buffer, b_.flat_normals.buffer, b_.tile_counts.buffer,
            b_.tile_offsets.buffer, b_.bins.buffer, cl_int(band_ty0), b_.objects.buffer, b_.materials.buffer,
            b_.lights.buffer, b_.oplanes.buffer, b_.vtint.buffer, b_.vuv.buffer, b_.textures.buffer,
            b_.texels.buffer, b_.tri_materials.buffer, b_.tile_cursors.buffer, b_.gplanes.buffer);
}

void ClPasses::shade_gbuffer(std::size_t chunks, std::size_t items, const char* phase, const cl::Buffer* out) {
  c_.launch("shade_gbuffer", phase, cl::NDRange(round_up(items, kLocalShade)), cl::NDRange(kLocalShade),
            b_.params.buffer, b_.objects.buffer, b_.materials.buffer, b_.lights.buffer, b_.gplanes.buffer,
            cl_uint(chunks), out ? *out : b_.oplanes.buffer, b_.records.buffer, b_.tri_materials.buffer);
}

void ClPasses::pack_planes(const DeviceBuffer& src, std::size_t elem_bytes, int first_plane, int planes, int y0,
                           int rows, int band_ty0, const char* phase) {
  c_.launch("pack_planes", phase, cl::NDRange(round_up(std::size_t(planes) * std::size_t(rows), kLocalPack)),
            cl::NDRange(kLocalPack), b_.params.buffer, src.buffer, cl_uint(elem_bytes / 2), cl_uint(first_plane),
            cl_uint(planes), cl_int(y0), cl_int(rows), cl_int(band_ty0), b_.staging.buffer);
}

}  // namespace clshade
