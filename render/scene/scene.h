// The scene model: the validated, typed form of the scene contract (docs/scene.md).
// Produced by parse_scene (scene_json.h); consumed by prepare_frame (frame_setup.h) and both backends.
#pragma once
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <glm/glm.hpp>

#include "render/image/outputs.h"
#include "render/image/texture.h"
#include "render/mesh/mesh.h"

namespace clshade {

enum class ShadingMode { phong, blinn_phong, gouraud, flat };
enum class ProjectionKind { perspective, frustum, orthographic, angles, intrinsics };
// How a camera's explicit `view` / `pose` matrix names the camera axes (docs/scene.md, Camera).
enum class CameraConvention { opengl, opencv };
enum class LightType { point, directional, spot, area };

// Projection parameters exactly as the request gave them (degrees for angles).
struct Projection {
  ProjectionKind kind = ProjectionKind::perspective;
  double fovy = 60, aspect = 1;                         // perspective (aspect defaulted to w/h)
  double left = -1, right = 1, bottom = -1, top = 1;    // frustum, orthographic
  double width_angle = 90, height_angle = 90;           // angles (full field angles)
  double fx = 1, fy = 1, cx = 0, cy = 0;                // intrinsics (pixels; pixel (0,0)'s centre is (0,0))
  int image_width = 1, image_height = 1;                // intrinsics: the image the pixels belong to
  double near = 0.1, far = 100;
};

struct Camera {
  glm::dmat4 view{1.0};  // world -> eye (look-at or the given matrix)
  glm::dvec3 eye{0.0};   // eye position in world space (inverse(view) applied to the origin)
  Projection projection;
};

struct Light {
  LightType type = LightType::point;
  glm::dvec3 position{0.0};
  glm::dvec3 direction{0.0, 0.0, -1.0};  // directional: travel direction; spot: cone axis
  glm::dvec3 color{1.0};
  double intensity = 1;
  glm::dvec3 attenuation{1.0, 0.0, 0.0};  // a0, a1, a2
  double exponent = 0;                    // spot
  double cutoff = 90;                     // spot half-angle, degrees
  glm::dvec3 u{1.0, 0.0, 0.0}, v{0.0, 0.0, 1.0};  // area edge vectors
  int samples = 4;                                // area: k (k*k point samples)
};

// A material's base-colour image: inline (parsed from the request), an uploaded image id, or a CLI
// part name (a texture file the CLI was given). Like MeshRef.
struct TextureRef {
  enum class Kind { inline_texture, stored, part };
  Kind kind = Kind::inline_texture;
  std::string key;                        // "sha256:<hex>" or the part NAME (without "part:")
  std::shared_ptr<const Texture> texture;  // set for inline textures, and by resolve_textures
};

// "kd_texture" of a material (docs/scene.md, Textures): the image, how it is sampled, and the
// KHR_texture_transform-like UV transform uv' = T(offset) R(rotation) S(scale) uv.
struct TextureBinding {
  TextureRef image;
  Sampler sampler;
  ColorSpace color_space = ColorSpace::srgb;
  TextureTransform transform;
  std::string path;  // the JSON pointer of "kd_texture" (resolve_textures' errors name it)
};

struct Material {
  glm::dvec3 ka{0.1}, kd{0.7}, ks{0.2};
  double shininess = 32;
  glm::dvec3 emission{0.0};
  bool double_sided = false;
  std::optional<TextureBinding> kd_texture;  // base colour = kd * texture * vertex colour
};

// An object's mesh: inline (already parsed), an uploaded mesh id, or a CLI part name.
struct MeshRef {
  enum class Kind { inline_mesh, stored, part };
  Kind kind = Kind::inline_mesh;
  std::string key;                    // "sha256:<hex>" or the part NAME (without "part:")
  std::shared_ptr<const Mesh> mesh;   // set for inline meshes, and by resolve_meshes for the others
};

struct Object {
  MeshRef mesh;
  std::string material = "default";
  bool material_given = false;  // "material" was in the request: it overrides the mesh's own materials
  glm::dmat4 model{1.0};  // model -> world
};


struct Scene {
  int width = 0, height = 0;
  glm::dvec4 background{0.0};
  glm::dvec3 ambient{0.0};
  ShadingMode shading = ShadingMode::phong;
  std::vector<Camera> cameras;  // one entry for "camera"
  bool batch = false;           // true when the request used "cameras" (multi-part output)
  std::vector<Light> lights;
  std::map<std::string, Material> materials;  // always holds "default"
  std::vector<Object> objects;
  Outputs outputs;
};

// One light rig of a relight request (POST /v1/shade, docs/api.md): what shading needs besides the
// G-buffer. `scene` holds its size (the G-buffer's), camera, lights, materials, ambient, shading,
// background and outputs; it has no objects: object id k of the G-buffer uses object_materials[k]
// (empty: every id uses "default").
struct RelightRig {
  std::string name;  // the EXR part name of its image
  Scene scene;
  std::vector<std::string> object_materials;
  std::string object_materials_path;  // the JSON pointer that gave object_materials (errors name it)
};

struct RelightRequest {
  std::string gbuffer;  // the 64 hex digits of "gbuffer": "sha256:<hex>"
  bool batch = false;   // "rigs" was given: one EXR part per rig
  std::vector<RelightRig> rigs;  // at least one
};

const char* shading_mode_name(ShadingMode m);
const char* light_type_name(LightType t);
const char* projection_kind_name(ProjectionKind k);

}  // namespace clshade
