// Host mirrors of the buffer structs and constants in kernels/common.cl. Every field is 4 bytes (no
// float3), so host and device agree on layout; sizes and offsets are asserted here and probed on the
// device at start-up (kernels/layout.cl).
#pragma once
#include <cstddef>
#include <cstdint>

#include "render/limits.h"
#include "render/recipe.h"

namespace clshade::cl_layout {

constexpr int kTile = 16;        // TILE
constexpr int kChunk = 8;        // CW
constexpr int kShadeWidth = 16;  // SW
constexpr std::uint32_t kKeyEmpty = 0xFFFFFFFFu;
constexpr std::uint32_t kMaxTriangles = (1u << 29) - 2;  // key = (triangle << 3) | fan index
constexpr int kMaxImageSide = 16384;  // record boxes pack pixel coordinates in 16 bits (REC_BOX_X/Y)
static_assert(kImageSideBound <= kMaxImageSide, "the contract allows images the device records cannot address");

// Plane counts (GP_COUNT, OP_COUNT) and the planes the host reads back.
constexpr int kGbufferPlanes = 12;
constexpr int kGbufferTintPlanes = 3;  // GP_KR..GP_KB, after the others, frames with vertex colours only
constexpr int kOutputPlanes = 7;
constexpr int kGpZe = 1, kGpNx = 2, kGpPx = 5, kGpObj = 8, kGpKr = 12, kGpU = 15;
constexpr int kGbufferUvPlanes = 17;  // planes allocated for the uv output (GP_U, GP_V after GP_KB)
constexpr int kOpR = 0, kOpAlbedo = 4;
constexpr int kCounterCount = 8;
constexpr int kCtClip = 0, kCtClipVerts = 1, kCtClipRecs = 2, kCtBinTotal = 3;
constexpr std::uint32_t kWantRgba = 1u, kWantAlbedo = 2u, kWantZ = 4u, kWantN = 8u, kWantP = 16u,
                         kWantId = 32u, kWantHalf = 64u, kWantUv = 128u;

struct FrameParams {
  std::int32_t width, height;
  std::int32_t padded_width;
  std::int32_t band_rows;
  std::int32_t tiles_x, tiles_y;
  std::int32_t shading;
  std::uint32_t light_count;
  float eye[4];
  float ambient[4];
  float background[4];
  std::uint32_t want;
  std::uint32_t plane_stride;
  std::uint32_t vertex_capacity;
  std::uint32_t record_capacity;
  std::uint32_t triangle_count;
  std::uint32_t vertex_count;
  std::uint32_t clip_vertex_capacity;
  std::uint32_t clip_record_capacity;
  std::uint32_t bin_capacity;
  std::uint32_t resolve_mode;  // 0: by winner count, 1: by record, 2: by pixel (ClOptions::resolve)
  std::uint32_t any_color;     // some object's mesh has vertex colours or a texture (kd multiplier planes)
  std::uint32_t samples;       // colour samples per pixel
  std::int32_t sample_x, sample_y;   // this pass's sample offset (1/256 pixel)
  std::int32_t sample_lo, sample_hi; // the pattern's smallest and largest offset
  std::uint32_t accumulate;    // reserved, 0
  std::uint32_t kd_replace;    // shade_gbuffer: planes GP_KR..GP_KB are kd itself (a relit G-buffer's albedo)
  std::uint32_t any_texture;  // some object samples a texture (vuv records)
  std::uint32_t any_uv;       // the vuv records are written (a texture, or the uv output)
  std::uint32_t any_table;    // some object has a material table of several entries (triangle materials)
};
static_assert(sizeof(FrameParams) == 164);
static_assert(offsetof(FrameParams, any_table) == 160);
static_assert(offsetof(FrameParams, sample_x) == 128);
static_assert(offsetof(FrameParams, eye) == 32);
static_assert(offsetof(FrameParams, want) == 80);
static_assert(offsetof(FrameParams, bin_capacity) == 112);

struct ObjectParams {
  float clip[16];
  float eye[16];
  float world[16];
  float normal[12];
  std::uint32_t mesh_vertex_base;
  std::uint32_t mesh_index_base;
  std::uint32_t vertex_base;
  std::uint32_t vertex_count;
  std::uint32_t triangle_count;
  std::uint32_t first_triangle;
  std::uint32_t material;
  std::uint32_t double_sided;
  std::uint32_t has_color;
  std::uint32_t mesh_color_base;
  std::uint32_t has_uv;        // the mesh has texture coordinates (vuv records)
  std::uint32_t mesh_uv_base;  // first vertex of the mesh in the uploaded uvs
  std::uint32_t material_count;      // entries of the object's material table (from `material`), >= 1
  std::uint32_t mesh_material_base;  // first triangle of the mesh in the uploaded triangle materials (material_count > 1)
};
static_assert(sizeof(ObjectParams) == 296);
static_assert(offsetof(ObjectParams, material_count) == 288);
static_assert(offsetof(ObjectParams, has_color) == 272);
static_assert(offsetof(FrameParams, any_color) == 120);
static_assert(offsetof(ObjectParams, normal) == 192);
static_assert(offsetof(ObjectParams, mesh_vertex_base) == 240);
static_assert(offsetof(ObjectParams, double_sided) == 268);

struct MaterialParams {
  float ka[4], kd[4], ks[4], emission[4];
  float shininess;
  std::uint32_t double_sided;
  std::int32_t texture;  // index into the TextureParams table, -1: none
  std::uint32_t pad1;
};
static_assert(sizeof(MaterialParams) == 80);
static_assert(offsetof(MaterialParams, shininess) == 64);
static_assert(offsetof(MaterialParams, texture) == 72);

constexpr int kTexMaxLevels = 16;  // TEX_MAX_LEVELS (sides up to 32768)
struct TextureParams {
  float transform[8];
  std::uint32_t width, height;
  std::uint32_t levels;
  std::uint32_t wrap_s, wrap_t;
  std::uint32_t filter;
  std::uint32_t plane;  // the frame's texels (TextureUpload::texels): the B plane starts at ushort 2 * plane
  std::uint32_t pad1;
  std::uint32_t level_offset[kTexMaxLevels];
};
static_assert(sizeof(TextureParams) == 128);
static_assert(offsetof(TextureParams, level_offset) == 64);

struct LightParams {
  std::int32_t type;
  std::int32_t samples;
  float exponent;
  float cos_cutoff;
  float position[4];
  float direction[4];
  float radiance[4];
  float attenuation[4];
  float u[4], v[4];
  float emit_normal[4];
};
static_assert(sizeof(LightParams) == 128);
static_assert(offsetof(LightParams, position) == 16);
static_assert(offsetof(LightParams, emit_normal) == 112);

// What kernels/layout.cl reports, in this order, for the start-up check.
constexpr std::uint32_t kLayoutProbe[] = {
    sizeof(FrameParams),    offsetof(FrameParams, eye),         offsetof(FrameParams, want),
    offsetof(FrameParams, bin_capacity), sizeof(ObjectParams), offsetof(ObjectParams, normal),
    offsetof(ObjectParams, mesh_vertex_base), offsetof(ObjectParams, double_sided),
    offsetof(ObjectParams, has_color), offsetof(FrameParams, any_color), offsetof(FrameParams, sample_x),
    offsetof(FrameParams, accumulate),
    sizeof(MaterialParams), offsetof(MaterialParams, shininess), sizeof(LightParams),
    offsetof(LightParams, position), offsetof(LightParams, emit_normal), sizeof(TextureParams),
    offsetof(TextureParams, level_offset), offsetof(FrameParams, any_table), offsetof(ObjectParams, material_count),
    // recipe 10's sample offsets (render/recipe.h kSampleOffsets, kernels/common.cl SAMPLE_OFFSETS)
    kSampleOffsets[0][0], kSampleOffsets[0][1], kSampleOffsets[0][2], kSampleOffsets[0][3], kSampleOffsets[1][0],
    kSampleOffsets[1][1], kSampleOffsets[1][2], kSampleOffsets[1][3], kSampleOffsets[2][0], kSampleOffsets[2][1],
    kSampleOffsets[2][2], kSampleOffsets[2][3], kSampleOffsets[3][0], kSampleOffsets[3][1], kSampleOffsets[3][2],
    kSampleOffsets[3][3]};

}  // namespace clshade::cl_layout
