// Parameter packing for the OpenCL pipeline (render/cl/pack.h): FrameSetup -> device structs.
// Compiled with -ffp-contract=off and SSE floats like the reference, so light_samples rounds each
// step once, as kernels/lighting.cl expects of it.
#include "render/cl/pack.h"

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <string>

#include "render/cl/cl_renderer.h"
#include "render/recipe.h"

namespace clshade::cl_pack {

using namespace cl_layout;

MeshUpload plan_mesh_upload(const Scene& scene) {
  MeshUpload up;
  for (const Object& o : scene.objects) {
    const Mesh* m = o.mesh.mesh.get();
    if (!m) throw std::logic_error("opencl renderer: unresolved mesh reference");
    if (up.slots.count(m)) continue;
    if (m->positions.size() != m->normals.size() || m->positions.size() != 3 * m->vertex_count())
      throw std::logic_error("opencl renderer: mesh without one normal per vertex");
    up.slots[m] = MeshSlot{std::uint32_t(up.vertices), std::uint32_t(up.indices),
                           std::uint32_t(up.colored_vertices), std::uint32_t(up.uv_vertices),
                           std::uint32_t(up.material_triangles)};
    if (m->materials.size() > 1) up.material_triangles += m->triangle_count();
    if (m->has_uvs()) up.uv_vertices += m->vertex_count();
    up.order.push_back(m);
    up.vertices += m->vertex_count();
    up.indices += m->indices.size();
    if (m->has_colors()) up.colored_vertices += m->vertex_count();
    if (up.vertices > 0xFFFFFFF0u || up.indices > 0xFFFFFFF0u || up.material_triangles > 0xFFFFFFF0u)
      throw ClError("clshade: the scene's meshes exceed 2^32 vertices or indices");
  }
  return up;
}

TextureUpload plan_texture_upload(const Scene& scene) {
  TextureUpload up;
  auto add = [&](const std::shared_ptr<const Texture>& owner) {
    const Texture* t = owner.get();
    if (!t || up.offsets.count(t)) return;
    up.offsets[t] = std::uint32_t(up.texels);
    up.order.push_back(t);
    up.owners.push_back(owner);
    up.texels += device_texel_count(*t);
    if (up.texels > 0x55555550u) throw ClError("clshade: the scene's textures exceed 2^32 / 3 texels");
  };
  for (const auto& [name, m] : scene.materials)
    if (m.kd_texture) add(m.kd_texture->image.texture);
  for (const Object& o : scene.objects)
    if (o.mesh.mesh && !o.material_given)
      for (const MeshMaterial& mm : o.mesh.mesh->materials) add(mm.kd_texture);
  return up;
}

std::size_t device_texel_count(const Texture& t) {
  std::size_t n = 0;
  for (const TextureLevel& lv : t.levels) n += std::size_t(lv.width + 2) * std::size_t(lv.height);
  return n;
}

std::uint32_t device_level_offset(const Texture& t, std::size_t level) {
  std::size_t n = 0;
  for (std::size_t l = 0; l < level; ++l) n += std::size_t(t.levels[l].width + 2) * std::size_t(t.levels[l].height);
  return std::uint32_t(n);
}

void pad_texture_rows(const Texture& t, std::uint16_t* out) {
  // The texel index x in [-1, w] of a row under wrap mode `mode` (recipe 11.4's rule).
  auto wrap = [](int x, int w, WrapMode mode) {
    if (mode == WrapMode::repeat) return x < 0 ? x + w : (x >= w ? x - w : x);
    if (mode == WrapMode::clamp) return std::clamp(x, 0, w - 1);
    const int k = x < 0 ? -1 - x : x;  // mirrored: -1 -> 0, w -> w - 1
    return k < w ? k : 2 * w - 1 - k;
  };
  const std::size_t n = device_texel_count(t);
  std::size_t i = 0;
  for (const TextureLevel& lv : t.levels) {
    for (int y = 0; y < lv.height; ++y) {
      const std::uint16_t* row = t.texels.data() + 4 * (lv.offset + std::size_t(y) * std::size_t(lv.width));
      for (int x = -1; x <= lv.width; ++x, ++i) {
        const std::uint16_t* texel = row + 4 * wrap(x, lv.width, t.sampler.wrap_s);
        out[2 * i] = texel[0];  // R and G interleaved
        out[2 * i + 1] = texel[1];
        out[2 * n + i] = texel[2];  // B
      }
    }
  }
}

BandLayout band_layout(int width, int height, std::size_t band_pixels) {
  BandLayout b;
  b.tiles_x = (width + kTile - 1) / kTile;
  b.tiles_y = (height + kTile - 1) / kTile;
  b.padded_width = b.tiles_x * kTile;
  const std::size_t fit = band_pixels / (std::size_t(b.padded_width) * kTile);  // whole tile rows per band
  b.band_tiles = std::clamp(int(std::min<std::size_t>(fit, std::size_t(b.tiles_y))), 1, b.tiles_y);
  b.band_rows = b.band_tiles * kTile;
  b.plane_stride = std::size_t(b.padded_width) * std::size_t(b.band_rows);
  return b;
}

std::uint32_t want_bits(const Outputs& outputs) {
  return (outputs.has(OutputChannel::rgba) ? kWantRgba : 0u) | (outputs.has(OutputChannel::albedo) ? kWantAlbedo : 0u) |
         (outputs.has(OutputChannel::z) ? kWantZ : 0u) | (outputs.has(OutputChannel::n) ? kWantN : 0u) |
         (outputs.has(OutputChannel::p) ? kWantP : 0u) | (outputs.has(OutputChannel::id) ? kWantId : 0u) |
         (outputs.has(OutputChannel::uv) ? kWantUv : 0u) |
         (outputs.pixel_type == PixelType::half ? kWantHalf : 0u);
}

// Computed here once per frame rather than per shaded row in the kernel, where its scalar divisions
// shared the divider with the lighting.
std::vector<float> light_samples(const std::vector<LightSetup>& lights) {
  std::vector<float> out;
  for (const LightSetup& l : lights) {
    if (l.type != LightType::area) continue;
    const int k = std::max(l.samples, 1);
    const float kf = float(k), kk = float(k * k);
    out.insert(out.end(), {l.radiance[0] / kk, l.radiance[1] / kk, l.radiance[2] / kk, 0.0f});
    for (int a = 0; a < k; ++a) {
      const float fu = (float(a) + 0.5f) / kf - 0.5f;
      for (int b = 0; b < k; ++b) {
        const float fv = (float(b) + 0.5f) / kf - 0.5f;
        for (int c = 0; c < 3; ++c) out.push_back((l.position[c] + fu * l.u[c]) + fv * l.v[c]);
        out.push_back(0.0f);
      }
    }
  }
  return out;
}

namespace {

ObjectParams pack_object(const ObjectSetup& os, const MaterialSetup& material, const MeshSlot& slot,
                         std::size_t vertex_base) {
  ObjectParams op;
  std::memset(&op, 0, sizeof(op));
  std::memcpy(op.clip, os.clip_from_model, sizeof(op.clip));
  std::memcpy(op.eye, os.eye_from_model, sizeof(op.eye));
  std::memcpy(op.world, os.world_from_model, sizeof(op.world));
  std::memcpy(op.normal, os.normal_from_model, sizeof(float) * 9);  // 3x3 of the 12 slots
  op.mesh_vertex_base = slot.vertex_base;
  op.mesh_index_base = slot.index_base;
  op.vertex_base = std::uint32_t(vertex_base);
  op.vertex_count = std::uint32_t(os.mesh->vertex_count());
  op.triangle_count = std::uint32_t(os.mesh->triangle_count());
  op.first_triangle = os.first_triangle;
  op.material = os.material;
  op.double_sided = material.double_sided ? 1u : 0u;
  op.has_color = os.mesh->has_colors() ? 1u : 0u;
  op.mesh_color_base = os.mesh->has_colors() ? slot.color_base : 0u;
  op.has_uv = os.mesh->has_uvs() ? 1u : 0u;
  op.mesh_uv_base = os.mesh->has_uvs() ? slot.uv_base : 0u;
  op.material_count = os.material_count;
  if (os.material_count > 1 && os.mesh->materials.size() != os.material_count)
    throw std::logic_error("pack_frame: an object's material table is not its mesh's");
  op.mesh_material_base = os.material_count > 1 ? slot.material_base : 0u;
  return op;
}

MaterialParams pack_material(const MaterialSetup& m) {
  MaterialParams mp;
  std::memset(&mp, 0, sizeof(mp));
  for (int c = 0; c < 3; ++c) {
    mp.ka[c] = m.ka[c];
    mp.kd[c] = m.kd[c];
    mp.ks[c] = m.ks[c];
    mp.emission[c] = m.emission[c];
  }
  mp.shininess = m.shininess;
  mp.double_sided = m.double_sided ? 1u : 0u;
  mp.texture = -1;  // pack_frame sets the textured ones
  return mp;
}

LightParams pack_light(const LightSetup& l) {
  LightParams lp;
  std::memset(&lp, 0, sizeof(lp));
  lp.type = std::int32_t(l.type);
  lp.samples = l.samples;
  lp.exponent = l.exponent;
  lp.cos_cutoff = l.cos_cutoff;
  for (int c = 0; c < 3; ++c) {
    lp.position[c] = l.position[c];
    lp.direction[c] = l.direction[c];
    lp.radiance[c] = l.radiance[c];
    lp.attenuation[c] = l.attenuation[c];
    lp.u[c] = l.u[c];
    lp.v[c] = l.v[c];
    lp.emit_normal[c] = l.emit_normal[c];
  }
  return lp;
}

}  // namespace

namespace {

// Materials and lights (records, then the area samples) of `fs` into `pk`; each table >= 1 record.
void pack_materials_and_lights(const FrameSetup& fs, PackedFrame& pk) {
  pk.materials.resize(std::max<std::size_t>(fs.materials.size(), 1));
  std::memset(pk.materials.data(), 0, sizeof(MaterialParams));
  for (std::size_t k = 0; k < fs.materials.size(); ++k) pk.materials[k] = pack_material(fs.materials[k]);
  const std::size_t records = std::max<std::size_t>(fs.lights.size(), 1);
  const std::vector<float> samples = light_samples(fs.lights);
  pk.lights.assign(records * sizeof(LightParams) + samples.size() * sizeof(float), 0);
  for (std::size_t k = 0; k < fs.lights.size(); ++k) {
    const LightParams lp = pack_light(fs.lights[k]);
    std::memcpy(pk.lights.data() + k * sizeof(LightParams), &lp, sizeof(lp));
  }
  if (!samples.empty())
    std::memcpy(pk.lights.data() + records * sizeof(LightParams), samples.data(), samples.size() * sizeof(float));
}

// The frame fields shading reads: size, mode, lights, eye, ambient, background, outputs.
void pack_shading_fields(const FrameSetup& fs, const Outputs& outputs, FrameParams& fp) {
  fp.width = fs.width;
  fp.height = fs.height;
  fp.shading = std::int32_t(fs.shading);
  fp.light_count = std::uint32_t(fs.lights.size());
  for (int c = 0; c < 3; ++c) {
    fp.eye[c] = fs.eye[c];
    fp.ambient[c] = fs.ambient[c];
  }
  for (int c = 0; c < 4; ++c) fp.background[c] = fs.background[c];
  fp.want = want_bits(outputs);
}

}  // namespace

PackedFrame pack_shade(const FrameSetup& fs, const Outputs& outputs, std::size_t plane_stride, bool kd_planes) {
  if (fs.width < 1 || fs.height < 1 || fs.width > kMaxImageSide || fs.height > kMaxImageSide)
    throw std::invalid_argument("opencl renderer: image size out of range");
  PackedFrame pk;
  pk.objects.resize(std::max<std::size_t>(fs.objects.size(), 1));
  std::memset(pk.objects.data(), 0, pk.objects.size() * sizeof(ObjectParams));
  for (std::size_t k = 0; k < fs.objects.size(); ++k) {
    pk.objects[k].material = fs.objects[k].material;
    pk.objects[k].material_count = 1;  // an uploaded G-buffer: one material per id
    pk.objects[k].double_sided = fs.materials.at(fs.objects[k].material).double_sided ? 1u : 0u;
  }
  pack_materials_and_lights(fs, pk);
  FrameParams& fp = pk.params;
  std::memset(&fp, 0, sizeof(fp));
  pack_shading_fields(fs, outputs, fp);
  fp.plane_stride = std::uint32_t(plane_stride);
  fp.any_color = kd_planes ? 1u : 0u;  // the kd planes GP_KR..GP_KB are read...
  fp.kd_replace = kd_planes ? 1u : 0u;  // ...as kd itself
  return pk;
}

PackedFrame pack_frame(const FrameSetup& fs, const Outputs& outputs, const std::map<const Mesh*, MeshSlot>& slots,
                       const PackOptions& options, const TextureUpload* textures) {
  const int W = fs.width, H = fs.height;
  if (W < 1 || H < 1 || W > kMaxImageSide || H > kMaxImageSide)
    throw std::invalid_argument("opencl renderer: image size out of range");
  if (fs.triangle_count > kMaxTriangles)
    throw ClError("clshade: the OpenCL renderer takes at most " + std::to_string(kMaxTriangles) + " triangles");
  PackedFrame pk;
  pk.objects.resize(std::max<std::size_t>(fs.objects.size(), 1));
  std::memset(pk.objects.data(), 0, sizeof(ObjectParams));
  std::size_t V = 0;
  for (std::size_t k = 0; k < fs.objects.size(); ++k) {
    const ObjectSetup& os = fs.objects[k];
    pk.objects[k] = pack_object(os, fs.materials.at(os.material), slots.at(os.mesh), V);
    V += os.mesh->vertex_count();
  }
  if (V > 0x7FFFFFFFu) throw ClError("clshade: the OpenCL renderer takes at most 2^31 transformed vertices");
  pk.vertex_count = V;
  // The light records, then the area lights' samples (records >= 1 even without lights).
  pack_materials_and_lights(fs, pk);

  pk.bands = band_layout(W, H, options.band_pixels);
  FrameParams& fp = pk.params;
  std::memset(&fp, 0, sizeof(fp));
  pack_shading_fields(fs, outputs, fp);
  fp.padded_width = pk.bands.padded_width;
  fp.band_rows = pk.bands.band_rows;
  fp.tiles_x = pk.bands.tiles_x;
  fp.tiles_y = pk.bands.tiles_y;
  fp.plane_stride = std::uint32_t(pk.bands.plane_stride);
  fp.triangle_count = fs.triangle_count;
  fp.vertex_count = std::uint32_t(V);
  fp.resolve_mode = options.resolve_mode;
  for (const ObjectSetup& os : fs.objects) {
    fp.any_color = fp.any_color | (os.mesh->has_colors() ? 1u : 0u);
    fp.any_table = fp.any_table | (os.material_count > 1 ? 1u : 0u);
  }
  // Textured materials: one TextureParams each; a frame that samples one has kd multiplier planes.
  for (std::size_t k = 0; k < fs.materials.size(); ++k) {
    const MaterialSetup& m = fs.materials[k];
    if (m.texture < 0) continue;
    const Texture& t = *fs.textures.at(std::size_t(m.texture));
    if (!textures) throw std::out_of_range("pack_frame: a textured material without a texture upload");
    const std::uint32_t base = textures->offsets.at(&t);
    TextureParams tp;
    std::memset(&tp, 0, sizeof(tp));
    for (int c = 0; c < 6; ++c) tp.transform[c] = m.uv_transform[c];
    tp.width = std::uint32_t(t.width);
    tp.height = std::uint32_t(t.height);
    tp.levels = std::uint32_t(t.levels.size());
    if (tp.levels > std::uint32_t(kTexMaxLevels)) throw ClError("clshade: a texture has more than 16 mip levels");
    tp.wrap_s = std::uint32_t(t.sampler.wrap_s);
    tp.wrap_t = std::uint32_t(t.sampler.wrap_t);
    tp.filter = std::uint32_t(t.sampler.filter);
    tp.plane = std::uint32_t(textures->texels);
    for (std::size_t l = 0; l < t.levels.size(); ++l) tp.level_offset[l] = base + device_level_offset(t, l);
    pk.materials[k].texture = std::int32_t(pk.textures.size());
    pk.textures.push_back(tp);
  }
  fp.any_texture = pk.textures.empty() ? 0u : 1u;
  if (fp.any_texture) fp.any_color = 1u;
  fp.any_uv = fp.any_texture | ((fp.want & kWantUv) != 0 ? 1u : 0u);
  if (pk.textures.empty()) pk.textures.resize(1);  // a valid (unused, zero) record for the kernel argument
  // The pixel-centre pass; the pattern's extremes make the triangle boxes and binning conservative
  // for every colour sample (recipe 10).
  const int k = sample_grid(outputs.samples);
  fp.samples = std::uint32_t(k * k);
  fp.sample_x = fp.sample_y = 128;
  fp.sample_lo = std::min(128, kSampleOffsets[k - 1][0]);
  fp.sample_hi = std::max(128, kSampleOffsets[k - 1][k - 1]);
  return pk;
}

}  // namespace clshade::cl_pack
