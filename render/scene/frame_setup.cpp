// prepare_frame: the scene reduced to the float inputs of docs/recipe.md (section 1), composed in
// double and rounded once. Shared input of both backends; no per-vertex or per-pixel work here.
#include "render/scene/frame_setup.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "render/scene/projection.h"

namespace clshade {
namespace {

void store_mat4(const glm::dmat4& m, float out[16]) {
  for (int c = 0; c < 4; ++c)
    for (int r = 0; r < 4; ++r) out[c * 4 + r] = static_cast<float>(m[c][r]);
}

void store_vec3(const glm::dvec3& v, float out[3]) {
  for (int i = 0; i < 3; ++i) out[i] = static_cast<float>(v[i]);
}

}  // namespace

FrameSetup prepare_frame(const Scene& scene, std::size_t camera_index) {
  if (camera_index >= scene.cameras.size()) throw std::out_of_range("prepare_frame: camera index");
  const Camera& cam = scene.cameras[camera_index];
  FrameSetup s;
  s.width = scene.width;
  s.height = scene.height;
  s.shading = scene.shading;
  store_vec3(cam.eye, s.eye);
  store_vec3(scene.ambient, s.ambient);
  for (int i = 0; i < 4; ++i) s.background[i] = static_cast<float>(scene.background[i]);

  const glm::dmat4 proj = projection_matrix(cam.projection);
  const glm::dmat4 pv = proj * cam.view;
  s.world_to_camera = glm::mat4(cam.view);
  s.world_to_ndc = glm::mat4(pv);

  // Materials in name order (std::map), so an index is stable for a given scene.
  std::map<const Texture*, int> texture_index;
  auto bind = [&](MaterialSetup& ms, const Texture* t, const TextureTransform& tr) {
    if (!t) return;
    auto [it, fresh] = texture_index.emplace(t, static_cast<int>(s.textures.size()));
    if (fresh) s.textures.push_back(t);
    ms.texture = it->second;
    const double c = std::cos(tr.rotation), sn = std::sin(tr.rotation);  // KHR_texture_transform: T R S
    const double m[6] = {c * tr.scale[0], -sn * tr.scale[1], tr.offset[0], sn * tr.scale[0], c * tr.scale[1], tr.offset[1]};
    for (int k = 0; k < 6; ++k) ms.uv_transform[k] = static_cast<float>(m[k]);
  };
  std::map<std::string, std::uint32_t> material_index;
  for (const auto& [name, m] : scene.materials) {
    material_index[name] = static_cast<std::uint32_t>(s.materials.size());
    MaterialSetup ms{};
    store_vec3(m.ka, ms.ka);
    store_vec3(m.kd, ms.kd);
    store_vec3(m.ks, ms.ks);
    store_vec3(m.emission, ms.emission);
    ms.shininess = static_cast<float>(m.shininess);
    ms.double_sided = m.double_sided;
    if (m.kd_texture) {
      if (!m.kd_texture->image.texture) throw std::logic_error("prepare_frame: unresolved texture of material " + name);
      bind(ms, m.kd_texture->image.texture.get(), m.kd_texture->transform);
    }
    s.materials.push_back(ms);
  }
  std::map<const Mesh*, std::uint32_t> mesh_tables;  // a mesh's own materials: the first table entry

  std::uint64_t first = 0;
  for (const Object& obj : scene.objects) {
    if (!obj.mesh.mesh) throw std::logic_error("prepare_frame: unresolved mesh reference");
    ObjectSetup os{};
    os.mesh = obj.mesh.mesh.get();
    store_mat4((pv * obj.model), os.clip_from_model);
    store_mat4(cam.view * obj.model, os.eye_from_model);
    store_mat4(obj.model, os.world_from_model);
    const glm::dmat3 nm = glm::transpose(glm::inverse(glm::dmat3(obj.model)));
    for (int c = 0; c < 3; ++c)
      for (int r = 0; r < 3; ++r) os.normal_from_model[c * 3 + r] = static_cast<float>(nm[c][r]);
    auto it = material_index.find(obj.material);
    if (it == material_index.end()) throw std::logic_error("prepare_frame: unknown material " + obj.material);
    os.material = it->second;
    os.material_count = 1;
    // A scene "material" overrides the mesh's own; without one, the mesh's table (docs/scene.md).
    if (!obj.material_given && !os.mesh->materials.empty()) {
      auto [mi, fresh] = mesh_tables.emplace(os.mesh, static_cast<std::uint32_t>(s.materials.size()));
      if (fresh) {
        // Per field (docs/scene.md, "Which material an object uses"): the mesh material's kd and
        // texture, its ka, ks, shininess and emission where the file gave them, else "default"'s.
        // Culling is per object (its first entry's double_sided): every entry gets true when
        // "default" is double-sided or any of the mesh's materials is (glTF doubleSided), so
        // nothing a file or the scene asks to see from behind is culled.
        const MaterialSetup base = s.materials[it->second];
        bool two_sided = base.double_sided;
        for (const MeshMaterial& mm : os.mesh->materials) two_sided = two_sided || mm.double_sided.value_or(false);
        for (const MeshMaterial& mm : os.mesh->materials) {
          MaterialSetup ms = base;
          for (int k = 0; k < 3; ++k) ms.kd[k] = mm.kd[k];
          auto take = [](const std::optional<MeshMaterial::Rgb>& from, float* to) {
            if (from) std::copy(from->begin(), from->end(), to);
          };
          take(mm.ka, ms.ka);
          take(mm.ks, ms.ks);
          take(mm.emission, ms.emission);
          if (mm.shininess) ms.shininess = *mm.shininess;
          ms.double_sided = two_sided;
          ms.texture = -1;
          for (int k = 0; k < 6; ++k) ms.uv_transform[k] = k == 0 || k == 4 ? 1.0f : 0.0f;
          bind(ms, mm.kd_texture.get(), mm.transform);
          s.materials.push_back(ms);
        }
      }
      os.material = mi->second;
      os.material_count = static_cast<std::uint32_t>(os.mesh->materials.size());
    }
    os.first_triangle = static_cast<std::uint32_t>(first);
    first += os.mesh->triangle_count();
    if (first > std::numeric_limits<std::uint32_t>::max() - 1)
      throw std::length_error("prepare_frame: too many triangles");
    s.objects.push_back(os);
  }
  s.triangle_count = static_cast<std::uint32_t>(first);

  for (const Light& l : scene.lights) {
    LightSetup ls{};
    ls.type = l.type;
    store_vec3(l.position, ls.position);
    const double dlen = glm::length(l.direction);
    store_vec3(dlen > 0 ? l.direction / dlen : glm::dvec3(0.0, 0.0, -1.0), ls.direction);
    store_vec3(l.color * l.intensity, ls.radiance);
    store_vec3(l.attenuation, ls.attenuation);
    ls.exponent = static_cast<float>(l.exponent);
    ls.cos_cutoff = l.cutoff >= 90.0 ? 0.0f : static_cast<float>(std::cos(glm::radians(l.cutoff)));
    store_vec3(l.u, ls.u);
    store_vec3(l.v, ls.v);
    const glm::dvec3 ne = glm::cross(l.u, l.v);
    const double nlen = glm::length(ne);
    store_vec3(nlen > 0 ? ne / nlen : glm::dvec3(0.0), ls.emit_normal);
    ls.samples = l.samples;
    s.lights.push_back(ls);
  }
  return s;
}

FrameSetup prepare_relight(const Scene& scene, const std::vector<std::string>& object_materials) {
  Scene lit = scene;
  lit.objects.clear();
  FrameSetup s = prepare_frame(lit, 0);
  std::map<std::string, std::uint32_t> material_index;  // the order prepare_frame gave them
  for (const auto& [name, m] : scene.materials) material_index.emplace(name, std::uint32_t(material_index.size()));
  const std::vector<std::string> names = object_materials.empty() ? std::vector<std::string>{"default"} : object_materials;
  for (const std::string& name : names) {
    const auto it = material_index.find(name);
    if (it == material_index.end()) throw std::logic_error("prepare_relight: unknown material " + name);
    ObjectSetup os{};
    os.material = it->second;
    s.objects.push_back(os);
  }
  return s;
}

GBufferIds gbuffer_ids(const GBuffer& g) {
  GBufferIds r;
  for (const std::uint32_t id : g.id)
    if (id != kEmptyId) {
      r.covered = true;
      r.max_id = std::max(r.max_id, id);
    }
  return r;
}

void check_gbuffer_setups(const GBuffer& g, const std::vector<FrameSetup>& setups, const Outputs& outputs,
                          const GBufferIds& ids) {
  const std::size_t n = g.pixel_count();
  auto fail = [](const std::string& why) { throw std::invalid_argument("shade_gbuffer: " + why); };
  if (g.width < 1 || g.height < 1) fail("empty G-buffer");
  if (g.id.size() != n || g.normal.size() != 3 * n || g.position.size() != 3 * n)
    fail("the G-buffer needs N, P and id planes of its size");
  if (!g.albedo.empty() && g.albedo.size() != 3 * n) fail("the albedo planes are not the G-buffer's size");
  if (!g.z.empty() && g.z.size() != n) fail("the Z plane is not the G-buffer's size");
  if (outputs.has(OutputChannel::z) && g.z.empty()) fail("a Z output needs a Z plane");
  const std::uint32_t max_id = ids.max_id;
  const bool covered = ids.covered;
  for (const FrameSetup& s : setups) {
    if (s.width != g.width || s.height != g.height) fail("a setup is not the G-buffer's size");
    if (s.shading == ShadingMode::gouraud) fail("gouraud needs vertex colours, which a G-buffer does not have");
    if (covered && max_id >= s.objects.size())
      fail("object id " + std::to_string(max_id) + " has no object (" + std::to_string(s.objects.size()) + ")");
    for (const ObjectSetup& o : s.objects)
      if (o.material >= s.materials.size()) fail("an object's material index is out of range");
  }
}

void set_frame_header(Frame& f, const FrameSetup& setup) {
  f.width = setup.width;
  f.height = setup.height;
  f.world_to_camera = setup.world_to_camera;
  f.world_to_ndc = setup.world_to_ndc;
}

void init_frame(Frame& f, const FrameSetup& setup, const Outputs& outputs) {
  set_frame_header(f, setup);
  const std::size_t n = f.pixel_count();
  f.rgba.clear();
  f.z.clear();
  f.normal.clear();
  f.position.clear();
  f.albedo.clear();
  f.id.clear();
  f.uv.clear();
  if (outputs.has(OutputChannel::rgba)) {
    f.rgba.reserve(4 * n);  // one pass over the memory: each plane is written once with its value
    for (int c = 0; c < 4; ++c) f.rgba.insert(f.rgba.end(), n, setup.background[c]);
  }
  if (outputs.has(OutputChannel::z)) f.z.assign(n, std::numeric_limits<float>::infinity());
  if (outputs.has(OutputChannel::n)) f.normal.assign(3 * n, 0.0f);
  if (outputs.has(OutputChannel::p)) f.position.assign(3 * n, 0.0f);
  if (outputs.has(OutputChannel::albedo)) f.albedo.assign(3 * n, 0.0f);
  if (outputs.has(OutputChannel::id)) f.id.assign(n, kEmptyId);
  if (outputs.has(OutputChannel::uv)) f.uv.assign(2 * n, 0.0f);
  f.rgba_half.clear();
  f.albedo_half.clear();
}

}  // namespace clshade
