// Parses and validates a scene JSON request (the contract, docs/scene.md) into a Scene.
#pragma once
#include <functional>
#include <optional>
#include <string>
#include <vector>
#include <string_view>

#include "render/limits.h"
#include "render/scene/scene.h"

namespace clshade {

// Parses `text` strictly: unknown keys, duplicate keys, wrong types, out-of-range or non-finite
// numbers, and bad derived values (zero up vector, up parallel to the view direction, eye == target,
// near >= far, ...) all throw RequestError naming the JSON pointer and the rule.
// Inline meshes are parsed and validated here (limits apply); stored/part references are left
// for resolve_meshes.
Scene parse_scene(std::string_view text, const Limits& limits);

// Parses a relight request (POST /v1/shade, docs/api.md) with the scene contract's rules and error
// form, applied directly: "gbuffer" is read first and `gbuffer_size` (hex digits -> {width, height};
// it throws what the caller wants for an unknown id) gives the size the camera and the cost limit
// use. Top-level lights, materials, object_materials, ambient, shading and background are one rig,
// or the defaults of each entry of "rigs" (a rig's key replaces the top level's). Gouraud is refused
// (a G-buffer has no vertices). Cost (pixels * rigs) is a CostError, checked last.
struct GBufferSize {
  int width = 0, height = 0;
};
using GBufferSizeLookup = std::function<GBufferSize(const std::string& hex)>;
RelightRequest parse_relight(std::string_view text, const Limits& limits, const GBufferSizeLookup& gbuffer_size);

// A JSON body that names an uploaded glTF scene (POST /v1/scenes) and overrides parts of it (POST
// /v1/render and /v1/jobs with a top-level "gltf"; docs/api.md, "glTF scenes"). Same strict rules
// and error form as parse_scene; camera, cameras, lights, ambient, background, shading and outputs
// are read by the scene contract's own readers. gltf_camera picks one of the file's cameras; camera
// and cameras replace them (so at most one of the three); lights replace the file's lights and the
// default rig. Cost: width x height x cameras when cameras are given (else the worker checks it once
// the file is mapped).
struct GltfWrapper {
  std::string gltf;                        // 64 lower-case hex digits: the uploaded scene's sha256
  int width = 640, height = 480;           // glTF carries no image size
  int gltf_camera = -1;                    // the file's camera n (node order); -1: every camera
  std::vector<Camera> cameras;             // non-empty: replace the file's cameras
  bool batch = false;                      // given as "cameras" (a multi-part EXR even for one)
  std::optional<std::vector<Light>> lights;
  std::optional<glm::dvec3> ambient;
  std::optional<glm::dvec4> background;
  std::optional<ShadingMode> shading;
  std::optional<Outputs> outputs;
};
GltfWrapper parse_gltf_wrapper(std::string_view text, const Limits& limits);
// RequestError at "/camera" ("/cameras/i") or "/objects/i" when a matrix prepare_frame composes
// (P * V, P * V * M, V * M) does not round to finite floats (what parse_scene checks last).
void check_scene_float_ranges(const Scene& scene, const Limits& limits);

// A default light rig for scenes that bring none (glTF files without KHR_lights_punctual, Drake's
// requests): {"ambient": [r,g,b], "background": [r,g,b,a], "exposure": EV, "encoding": "srgb" |
// "linear", "camera_lights": [Light], "world_lights": [Light]}, every key optional, lights as in the
// contract; encoding is how 8-bit colour images are written (linear: the clamped values as bytes,
// as Drake's RenderEngineVtk writes them). camera_lights are given in
// the camera's own frame (x right, y up, looking down -z), world_lights in world space. Same strict
// rules and error form as parse_scene.
struct LightRig {
  glm::dvec3 ambient{0.0};
  glm::dvec4 background{0.0, 0.0, 0.0, 0.0};
  double exposure = 0;
  bool srgb = true;  // "encoding": "srgb" (default) or "linear"
  std::vector<Light> camera_lights, world_lights;
};
LightRig parse_light_rig(std::string_view text, const Limits& limits);
// One camera light along the view (direction (0, 0, -1) in the camera's frame), intensity 1, no
// ambient light, transparent black background: what a glTF file without lights is lit by.
LightRig headlight_rig();
// An "outputs" object alone (docs/scene.md, Outputs), e.g. {"channels": ["rgba", "id"]}.
Outputs parse_outputs(std::string_view text, const Limits& limits);
// The rig's lights for one camera: camera_lights moved by inverse(view), then world_lights.
std::vector<Light> rig_lights(const LightRig& rig, const glm::dmat4& view);

// Looks up each non-inline mesh reference. `lookup` returns nullptr for unknown keys, which throws
// RequestError at "/objects/<i>/mesh". Also enforces limits.max_scene_triangles.
// Also checks each object's texture coordinates (check_texture_coordinates).
using MeshLookup = std::function<std::shared_ptr<const Mesh>(const MeshRef&)>;
void resolve_meshes(Scene& scene, const MeshLookup& lookup, const Limits& limits);

// Looks up each material's stored / part kd_texture image (inline ones were made by parse_scene):
// `lookup` returns the decoded image, or nullptr for an unknown key, which throws RequestError at
// the material's "/materials/<name>/kd_texture". Each image becomes a Texture with the binding's
// colour space and sampler (make_texture: CostError over a texture limit); then
// check_scene_texels. The server and the CLI provide the lookup (the store, files next to the mesh).
using TextureLookup = std::function<std::shared_ptr<const DecodedImage>(const TextureRef&)>;
void resolve_textures(Scene& scene, const TextureLookup& lookup, const Limits& limits);

// RequestError at "/objects/<i>/mesh" when object i (mesh resolved) samples a texture (its scene
// material's, or its mesh's own) and its mesh has no uvs; at "/shading" for gouraud with a textured
// object or with an object that has no "material" and whose mesh brings several. Unresolved: no-op.
void check_texture_coordinates(const Scene& scene, std::size_t object);
// Whether some object samples a texture (its scene material's, or, without "material", its mesh's
// own): the rule check_texture_coordinates applies. Meshes must be resolved.
bool scene_samples_textures(const Scene& scene);
// CostError when the distinct textures the scene samples have more level-0 texels than
// limits.max_scene_texels.
void check_scene_texels(const Scene& scene, const Limits& limits);

}  // namespace clshade
