// A glTF 2.0 file read as a scene description, without tinygltf in the interface: meshes per
// primitive in model space, the node instances with their world transforms, materials, cameras and
// KHR_lights_punctual lights as the file gives them. render/scene/gltf_scene.h maps it onto the
// scene contract; import_gltf (mesh.h) flattens the same file into one mesh.
#pragma once
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include <glm/glm.hpp>

#include "render/limits.h"
#include "render/mesh/mesh.h"
#include "render/mesh/mesh_resources.h"

namespace clshade {

struct GltfAsset {
  struct Primitive {
    std::shared_ptr<const Mesh> mesh;  // model space (the node's transform is not applied)
    int material = -1;                 // index into materials, -1: the glTF default material
    std::string path;                  // "/meshes/M/primitives/P"
  };
  struct MeshInstance {
    int mesh = 0;        // index into meshes
    glm::dmat4 world;    // node -> scene root (parents composed)
    std::string node;    // "/nodes/N"
  };
  struct Material {
    std::string name;
    glm::dvec4 base_color{1.0};   // baseColorFactor (linear)
    double metallic = 1, roughness = 1;
    glm::dvec3 emissive{0.0};     // emissiveFactor, times KHR_materials_emissive_strength
    bool unlit = false;           // KHR_materials_unlit
    bool double_sided = false;
    int base_color_texture = -1;  // texture index, -1: none
    // baseColorTexture as sampled (sRGB, the glTF sampler mapped onto ours; null: none), the encoded
    // image it was made from, and its KHR_texture_transform.
    std::shared_ptr<const Texture> base_color_map;
    std::shared_ptr<const std::vector<std::uint8_t>> base_color_file;
    TextureTransform base_color_transform;
  };
  struct Camera {
    bool perspective = true;
    double yfov = 0.8, aspect = 0;  // radians; aspect 0: not given
    double xmag = 1, ymag = 1;      // orthographic
    double znear = 0.1, zfar = 0;   // zfar 0: not given (infinite perspective)
  };
  struct CameraInstance {
    int camera = 0;
    glm::dmat4 world;  // camera -> scene root: looks down its -z, +y up (glTF)
    std::string node;
  };
  enum class LightType { directional, point, spot };
  struct Light {
    LightType type = LightType::point;
    glm::dvec3 color{1.0};
    double intensity = 1;            // candela (point, spot) or lux (directional)
    double range = 0;                // 0: not given (infinite)
    double inner_cone = 0, outer_cone = 0.7853981633974483;  // radians
  };
  struct LightInstance {
    int light = 0;
    glm::dmat4 world;  // the light shines down its -z
    std::string node;
  };

  std::vector<std::vector<Primitive>> meshes;  // per glTF mesh: its TRIANGLES primitives
  std::vector<MeshInstance> mesh_instances;   // in depth-first order of the scene's nodes
  std::vector<Material> materials;
  std::vector<Camera> cameras;
  std::vector<CameraInstance> camera_instances;
  std::vector<Light> lights;
  std::vector<LightInstance> light_instances;
  std::vector<std::string> skipped;  // primitives of other modes: "/meshes/M/primitives/P: mode LINES skipped"
  std::uint64_t triangles = 0;       // over every mesh instance
};

// The Phong terms a glTF metallic-roughness material maps onto (docs/scene.md, "glTF scenes"): the
// one home of that mapping, used by glTF scenes (material_from_gltf, render/scene/gltf_scene.h) and
// by glTF files imported as one mesh (import_gltf: Mesh::materials).
struct GltfPhong {
  glm::dvec3 ka{0.0}, kd{0.0}, ks{0.0}, emission{0.0};
  double shininess = 1;
};
GltfPhong phong_from_gltf(const GltfAsset::Material& m);

// What that mapping does to a lit material's baseColorTexture when metallicFactor m > 0 (glTF's
// default is 1): the texture is in kd = base (1 - m) alone, so it is scaled by 1 - m and at m = 1
// does not show at all (Khronos' BoxTextured, which gives no metallicFactor, draws black but for
// highlights). The warning for material `path` ("/materials/I"), or empty where none is due.
std::string textured_metal_warning(const GltfAsset::Material& m, const std::string& path);

// Parses a .gltf (embedded data: URIs) or .glb from memory with the checks of import_gltf
// (no file or network access, accessor bounds, limits, node graph); also refuses glTF 1.0.
// Throws MeshError.
// With a reader (the CLI: folder_resources), image and buffer URIs that are not data: URIs are read
// through it.
GltfAsset import_gltf_asset(std::span<const std::uint8_t> bytes, bool binary, const Limits& limits,
                            const MeshResources& resources = {});

}  // namespace clshade
