// Parameter packing: a FrameSetup reduced to the device structs of render/cl/layouts.h (FrameParams,
// ObjectParams, MaterialParams, the light records with the area lights' samples), the band geometry
// and the mesh upload plan. Host arithmetic only, no OpenCL: tests/cl/pack_test.cpp checks it
// against hand-computed values without a device.
#pragma once
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <vector>

#include "render/cl/layouts.h"
#include "render/image/outputs.h"
#include "render/scene/frame_setup.h"

namespace clshade::cl_pack {

// Where one mesh lives in the uploaded positions / normals (vertices) and indices.
struct MeshSlot {
  std::uint32_t vertex_base = 0;
  std::uint32_t index_base = 0;
  std::uint32_t color_base = 0;  // first vertex in the uploaded colours (meshes with colours)
  std::uint32_t uv_base = 0;     // first vertex in the uploaded uvs (meshes with uvs)
  std::uint32_t material_base = 0;  // first triangle in the uploaded triangle materials (meshes with several materials)
};

// Every distinct mesh of a scene once, in first-use order. Throws std::logic_error for an unresolved
// mesh or one without a normal per vertex, ClError past 2^32 vertices or indices.
struct MeshUpload {
  std::map<const Mesh*, MeshSlot> slots;
  std::vector<const Mesh*> order;
  std::size_t vertices = 0, indices = 0;
  std::size_t colored_vertices = 0;  // vertices of the meshes with vertex colours
  std::size_t uv_vertices = 0;       // vertices of the meshes with uvs
  std::size_t material_triangles = 0;  // triangles of the meshes with several materials
};
MeshUpload plan_mesh_upload(const Scene& scene);

// Every distinct texture a scene may sample (its materials' kd_texture, and the meshes' own
// materials of objects without a "material"), once, in first-use order: where each one's texels
// start (texel index i: R, G at ushorts 2i, 2i + 1 of the RG plane, B at 2 * texels + i of the B plane,
// every level; `texels` is the B plane's length). ClError where 3 * texels would pass 2^32 (uint indices).
struct TextureUpload {
  std::map<const Texture*, std::uint32_t> offsets;
  std::vector<const Texture*> order;
  std::vector<std::weak_ptr<const Texture>> owners;  // order's textures (the renderer's residency check)
  std::size_t texels = 0;
};
TextureUpload plan_texture_upload(const Scene& scene);

// The device layout of a texture (docs/opencl.md, Textures): every row of every level padded by one
// texel at either end, the row's neighbours under the sampler's wrap_s (texel wrap(-1) first,
// wrap(w) last), so the two texels of a row of a bilinear footprint are adjacent in every wrap mode;
// R and G interleaved in one plane (a footprint row's R0 G0 R1 G1: one 8-byte load), B in a second
// (B0 B1: one 4-byte load); alpha is never sampled (A is coverage) and not stored.
// Level l starts at device_level_offset(t, l) texels; row y of it at + y * (w_l + 2).
std::size_t device_texel_count(const Texture& t);
std::uint32_t device_level_offset(const Texture& t, std::size_t level);
// That layout into `out`, n = device_texel_count(t): 2n values R0 G0 R1 G1 ..., then n values B (the
// renderer writes the first block into the RG plane, the second into the B plane).
void pad_texture_rows(const Texture& t, std::uint16_t* out);

// The image as 16x16 tiles, rendered in bands of whole tile rows of at most `band_pixels` pixels
// (padded width x band rows; at least one tile row per band).
struct BandLayout {
  int tiles_x = 0, tiles_y = 0;
  int padded_width = 0;          // tiles_x * kTile
  int band_tiles = 0;            // tile rows per band
  int band_rows = 0;             // band_tiles * kTile
  std::size_t plane_stride = 0;  // elements per band plane: padded_width * band_rows
  std::size_t tile_count() const { return std::size_t(tiles_x) * std::size_t(tiles_y); }
  int band_count() const { return (tiles_y + band_tiles - 1) / band_tiles; }
};
BandLayout band_layout(int width, int height, std::size_t band_pixels);

// The WANT_* bits (kernels/common.cl) of `outputs`.
std::uint32_t want_bits(const Outputs& outputs);

// The sample table kernels/lighting.cl reads after the light records: per area light (in order)
// {radiance / (k*k), 0}, then its k*k sample positions {x, y, z, 0}, a outer and b inner, with the
// reference's float steps (render/ref/shade.cpp), each rounded once.
std::vector<float> light_samples(const std::vector<LightSetup>& lights);

struct PackOptions {
  std::size_t band_pixels = std::size_t(4) << 20;
  std::uint32_t resolve_mode = 0;  // FrameParams.resolve_mode: 0 by winner count, 1 by record, 2 by pixel
};

// One frame's parameters. The capacity fields of `params` (vertex, record, clip and bin capacity)
// stay 0: the pass driver sets them as it sizes its buffers. Each table holds at least one record,
// so that every kernel argument is a valid buffer even for an empty scene.
struct PackedFrame {
  cl_layout::FrameParams params{};
  std::vector<cl_layout::ObjectParams> objects;
  std::vector<cl_layout::MaterialParams> materials;
  std::vector<cl_layout::TextureParams> textures;  // one per textured material (MaterialParams.texture)
  std::vector<std::uint8_t> lights;  // LightParams records, then light_samples()
  BandLayout bands;
  std::size_t vertex_count = 0;      // transformed vertices of all objects
};

// Throws std::invalid_argument for an image side outside [1, kMaxImageSide], ClError past kMaxTriangles
// triangles or 2^31 transformed vertices, std::out_of_range for a mesh `slots` lacks.
// `textures`: the request's texture upload (plan_texture_upload); needed when a material has one
// (std::out_of_range for a texture it lacks).
PackedFrame pack_frame(const FrameSetup& setup, const Outputs& outputs,
                       const std::map<const Mesh*, MeshSlot>& slots, const PackOptions& options,
                       const TextureUpload* textures = nullptr);

// The parameters of shade_gbuffer over an uploaded G-buffer (relighting: no geometry, planes
// row-major, `plane_stride` elements each): frame fields, one ObjectParams per setup object holding
// only its material, materials, lights. kd_planes: the G-buffer brings per-pixel kd (albedo).
// Throws std::invalid_argument for an image side outside [1, kMaxImageSide].
PackedFrame pack_shade(const FrameSetup& setup, const Outputs& outputs, std::size_t plane_stride, bool kd_planes);

}  // namespace clshade::cl_pack
