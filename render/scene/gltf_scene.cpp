// glTF 2.0 -> the scene model: one Object per (node, TRIANGLES primitive) with the node's world
// transform, one Material per glTF material (its baseColorTexture an inline kd_texture), the glTF
// cameras and KHR_lights_punctual lights.
// The mapping rules are docs/scene.md's "glTF scenes" section; keep the two in step.
#include "render/scene/gltf_scene.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>

#include "render/error.h"
#include "render/scene/projection.h"
#include "render/scene/scene_json.h"

namespace clshade {
namespace {

constexpr double kFloatMax = static_cast<double>(std::numeric_limits<float>::max());

bool float_finite(const glm::dmat4& m) {
  for (int c = 0; c < 4; ++c)
    for (int r = 0; r < 4; ++r)
      if (!(std::fabs(m[c][r]) <= kFloatMax)) return false;
  return true;
}

// The same condition as the contract's objects (docs/scene.md, Object): |det| > 1e-12 * column lengths.
bool well_conditioned(const glm::dmat3& m) {
  const double scale = glm::length(m[0]) * glm::length(m[1]) * glm::length(m[2]);
  const double det = glm::determinant(m);
  return std::isfinite(det) && scale > 0 && std::fabs(det) > 1e-12 * scale;
}

double degrees(double radians) { return radians * 180.0 / std::numbers::pi; }

// A material's kd_texture for glTF material g's baseColorTexture (already made by the importer).
TextureBinding texture_binding(const GltfAsset::Material& g, const std::string& path) {
  TextureBinding b;
  b.image.kind = TextureRef::Kind::inline_texture;
  b.image.key = path;
  b.image.texture = g.base_color_map;
  b.sampler = g.base_color_map->sampler;
  b.color_space = g.base_color_map->color_space;
  b.transform = g.base_color_transform;
  b.path = path;
  return b;
}

}  // namespace

Material material_from_gltf(const GltfAsset::Material& g) {
  const GltfPhong p = phong_from_gltf(g);
  Material m;
  m.ka = p.ka;
  m.kd = p.kd;
  m.ks = p.ks;
  m.shininess = p.shininess;
  m.emission = p.emission;
  m.double_sided = g.double_sided;
  return m;
}

Light light_from_gltf(const GltfAsset::Light& g, const glm::dmat4& world) {
  Light l;
  l.color = g.color;
  l.intensity = g.intensity / std::numbers::pi;  // candela (lux) to the shading of docs/recipe.md: kd/pi Lambert
  l.position = glm::dvec3(world[3]);
  glm::dvec3 dir = glm::dmat3(world) * glm::dvec3(0, 0, -1);  // a glTF light shines down its node's -z
  const double len = glm::length(dir);
  l.direction = len > 0 && std::isfinite(len) ? dir / len : glm::dvec3(0, 0, -1);
  switch (g.type) {
    case GltfAsset::LightType::directional:
      l.type = LightType::directional;
      break;
    case GltfAsset::LightType::point:
      l.type = LightType::point;
      l.attenuation = glm::dvec3(0, 0, 1);  // inverse square
      break;
    case GltfAsset::LightType::spot: {
      l.type = LightType::spot;
      l.attenuation = glm::dvec3(0, 0, 1);
      l.cutoff = degrees(g.outer_cone);
      // cos^n falls to one half half-way between the inner and the outer cone.
      const double mid = 0.5 * (g.inner_cone + g.outer_cone);
      l.exponent = std::log(0.5) / std::log(std::cos(mid));
      break;
    }
  }
  return l;
}

GltfScene gltf_to_scene(const GltfAsset& a, const GltfSceneOptions& o, const Limits& limits) {
  GltfScene out;
  Scene& s = out.scene;
  if (o.width < 1 || o.width > limits.max_image_side)
    throw RequestError("/width", "must be an integer in [1, " + std::to_string(limits.max_image_side) + "]");
  if (o.height < 1 || o.height > limits.max_image_side)
    throw RequestError("/height", "must be an integer in [1, " + std::to_string(limits.max_image_side) + "]");
  s.width = o.width;
  s.height = o.height;
  out.warnings = a.skipped;

  // Materials: "gltf<i>" for material i; primitives without one use the contract's "default".
  s.materials["default"] = Material{};
  if (a.materials.size() > static_cast<std::size_t>(limits.max_materials))
    throw CostError("the glTF has " + std::to_string(a.materials.size()) + " materials, over the limit of " +
                    std::to_string(limits.max_materials));
  for (std::size_t i = 0; i < a.materials.size(); ++i) {
    const GltfAsset::Material& g = a.materials[i];
    Material m = material_from_gltf(g);
    if (g.base_color_map && g.unlit)
      out.warnings.push_back("/materials/" + std::to_string(i) +
                             ": KHR_materials_unlit with a baseColorTexture: the texture is not applied (unlit "
                             "colour is emission, which is untextured)");
    else if (g.base_color_map) {
      m.kd_texture = texture_binding(g, "/materials/" + std::to_string(i) + "/pbrMetallicRoughness/baseColorTexture");
      const std::string w = textured_metal_warning(g, "/materials/" + std::to_string(i));
      if (!w.empty()) out.warnings.push_back(w);
    }
    s.materials["gltf" + std::to_string(i)] = std::move(m);
  }

  // Objects: every TRIANGLES primitive of every mesh instance.
  glm::dvec3 lo(std::numeric_limits<double>::infinity()), hi(-std::numeric_limits<double>::infinity());
  std::uint64_t triangles = 0;
  for (const auto& inst : a.mesh_instances) {
    for (const auto& prim : a.meshes[static_cast<std::size_t>(inst.mesh)]) {
      if (prim.mesh->triangle_count() == 0) continue;
      if (!well_conditioned(glm::dmat3(inst.world)) || !float_finite(inst.world) ||
          !float_finite(glm::dmat4(glm::transpose(glm::inverse(glm::dmat3(inst.world)))))) {
        out.warnings.push_back(inst.node + ": skipped (its transform is singular, e.g. a zero scale)");
        continue;
      }
      Object obj;
      obj.mesh.kind = MeshRef::Kind::inline_mesh;
      obj.mesh.mesh = prim.mesh;
      obj.material = prim.material < 0 ? "default" : "gltf" + std::to_string(prim.material);
      // A textured material on a primitive without TEXCOORD_0 (which glTF requires): the factor alone.
      if (prim.material >= 0 && s.materials.at(obj.material).kd_texture && !prim.mesh->has_uvs()) {
        const std::string plain = obj.material + ":no_uv";
        if (!s.materials.count(plain)) {
          Material m = s.materials.at(obj.material);
          m.kd_texture.reset();
          s.materials[plain] = m;
        }
        obj.material = plain;
        out.warnings.push_back(prim.path + ": no TEXCOORD_0 for its material's baseColorTexture: drawn with "
                               "baseColorFactor alone");
      }
      obj.model = inst.world;
      s.objects.push_back(std::move(obj));
      triangles += prim.mesh->triangle_count();
      const Bounds b = mesh_bounds(*prim.mesh);
      for (int k = 0; k < 8; ++k) {
        const glm::dvec3 c(b.min[0] + (k & 1 ? b.max[0] - b.min[0] : 0), b.min[1] + (k & 2 ? b.max[1] - b.min[1] : 0),
                           b.min[2] + (k & 4 ? b.max[2] - b.min[2] : 0));
        const glm::dvec3 w(inst.world * glm::dvec4(c, 1.0));
        lo = glm::min(lo, w);
        hi = glm::max(hi, w);
      }
    }
  }
  if (s.objects.empty())
    throw MeshError("gltf", "", "the scene has no triangles to draw" +
                                    std::string(a.skipped.empty() ? "" : " (only primitives of other modes, skipped)"));
  if (s.objects.size() > static_cast<std::size_t>(limits.max_objects))
    throw CostError("the glTF scene has " + std::to_string(s.objects.size()) +
                    " primitive instances, over the limit of " + std::to_string(limits.max_objects) + " objects");
  if (triangles > limits.max_scene_triangles)
    throw CostError("the scene has " + std::to_string(triangles) + " triangles, over the limit of " +
                    std::to_string(limits.max_scene_triangles));
  check_scene_texels(s, limits);

  // Lights.
  out.file_has_lights = !a.light_instances.empty();
  if (a.light_instances.size() > static_cast<std::size_t>(limits.max_lights))
    throw CostError("the glTF has " + std::to_string(a.light_instances.size()) + " lights, over the limit of " +
                    std::to_string(limits.max_lights));
  bool range_ignored = false;
  for (const auto& li : a.light_instances) {
    const GltfAsset::Light& g = a.lights[static_cast<std::size_t>(li.light)];
    s.lights.push_back(light_from_gltf(g, li.world));
    range_ignored = range_ignored || (g.range > 0 && g.type != GltfAsset::LightType::directional);
  }
  if (range_ignored) out.warnings.push_back("KHR_lights_punctual range is ignored: lights fall off as 1/d^2 to infinity");

  // Cameras.
  out.camera_instances = a.camera_instances;
  std::vector<GltfAsset::CameraInstance> chosen;
  if (o.camera >= 0) {
    if (o.camera >= static_cast<int>(a.camera_instances.size()))
      throw RequestError("/camera", "camera " + std::to_string(o.camera) + " does not exist (the glTF places " +
                                        std::to_string(a.camera_instances.size()) + " cameras)");
    chosen.push_back(a.camera_instances[static_cast<std::size_t>(o.camera)]);
  } else {
    chosen = a.camera_instances;
  }
  if (chosen.empty() && o.require_camera)
    throw RequestError("/cameras", "the glTF places no camera in its scene (give one, or choose another file)");
  if (chosen.size() > static_cast<std::size_t>(limits.max_cameras))
    throw CostError("the glTF places " + std::to_string(chosen.size()) + " cameras, over the limit of " +
                    std::to_string(limits.max_cameras));
  s.batch = chosen.size() > 1;
  for (const auto& ci : chosen) {
    const GltfAsset::Camera& g = a.cameras[static_cast<std::size_t>(ci.camera)];
    // The node's rotation and translation; a scale on a camera node is dropped.
    glm::dmat4 pose = ci.world;
    for (int c = 0; c < 3; ++c) {
      const double len = glm::length(glm::dvec3(pose[c]));
      if (!(len > 0) || !std::isfinite(len)) throw RequestError(ci.node, "the camera's transform is singular");
      pose[c] /= len;
    }
    Camera cam;
    cam.view = glm::inverse(pose);
    cam.eye = glm::dvec3(pose[3]);
    Projection& p = cam.projection;
    p.near = g.znear;
    if (g.perspective) {
      p.kind = ProjectionKind::perspective;
      p.fovy = degrees(g.yfov);
      p.aspect = g.aspect > 0 ? g.aspect : static_cast<double>(s.width) / s.height;
      // An infinite far plane: twice the distance to the farthest corner of the scene's box.
      double reach = 0;
      for (int k = 0; k < 8; ++k) {
        const glm::dvec3 c(k & 1 ? hi.x : lo.x, k & 2 ? hi.y : lo.y, k & 4 ? hi.z : lo.z);
        reach = std::max(reach, glm::length(c - cam.eye));
      }
      p.far = g.zfar > 0 ? g.zfar : std::max(2.0 * reach, 2.0 * p.near);
    } else {
      p.kind = ProjectionKind::orthographic;
      p.left = -g.xmag;
      p.right = g.xmag;
      p.bottom = -g.ymag;
      p.top = g.ymag;
      p.far = g.zfar;
    }
    if (!float_finite(projection_matrix(p) * cam.view)) throw RequestError(ci.node, "the camera's matrices overflow float");
    s.cameras.push_back(cam);
  }
  return out;
}

GltfScene load_gltf_scene(std::span<const std::uint8_t> bytes, bool binary, const GltfSceneOptions& options,
                          const Limits& limits, const MeshResources& resources) {
  return gltf_to_scene(import_gltf_asset(bytes, binary, limits, resources), options, limits);
}

}  // namespace clshade
