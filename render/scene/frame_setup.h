// What both backends consume for one camera: FrameSetup, the scene reduced to the float inputs of the
// numeric recipe in docs/recipe.md. The output they produce is render/image/frame.h.
#pragma once
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <glm/glm.hpp>

#include "render/image/frame.h"
#include "render/image/gbuffer.h"
#include "render/recipe.h"
#include "render/scene/scene.h"

namespace clshade {


// Per object, every matrix composed in double and rounded once to float (column-major, m[col*4+row]).
struct ObjectSetup {
  const Mesh* mesh = nullptr;
  float clip_from_model[16];   // P * V * M
  float eye_from_model[16];    // V * M (row 2 gives eye-space z)
  float world_from_model[16];  // M
  float normal_from_model[9];  // inverse-transpose of M's upper 3x3, column-major 3x3
  // The object's material table: FrameSetup::materials[material, material + material_count).
  // Triangle t of the mesh uses entry material + mesh->triangle_materials[t] when material_count > 1
  // (a mesh with several materials of its own, docs/scene.md "Materials of a mesh"), else `material`.
  std::uint32_t material = 0;
  std::uint32_t material_count = 1;
  std::uint32_t first_triangle = 0;  // global index of this object's triangle 0 (tie-break order)
};

struct MaterialSetup {
  float ka[3], kd[3], ks[3], emission[3];
  float shininess;
  bool double_sided;
  // The base-colour texture (recipe 11): an index into FrameSetup::textures, or -1 for none; and
  // the UV transform as a 2x3 matrix rounded once from double, u' = (t0*u + t1*v) + t2,
  // v' = (t3*u + t4*v) + t5 (identity without a texture or transform).
  int texture = -1;
  float uv_transform[6] = {1.0f, 0.0f, 0.0f, 0.0f, 1.0f, 0.0f};
};

// A light with its derived values computed in double and rounded to float once.
struct LightSetup {
  LightType type;
  float position[3];
  float direction[3];    // unit; directional: travel direction, spot: cone axis
  float radiance[3];     // I_l = color * intensity (area: of the whole light, not per sample)
  float attenuation[3];  // a0, a1, a2
  float exponent;        // spot
  float cos_cutoff;      // spot: cos(cutoff); exactly 0 for cutoff 90
  float u[3], v[3];      // area edge vectors
  float emit_normal[3];  // area: normalize(u x v)
  int samples;           // area: k
};

struct FrameSetup {
  int width = 0, height = 0;
  ShadingMode shading = ShadingMode::phong;
  float eye[3];          // camera position in world space (V = normalize(eye - P))
  float ambient[3];      // I_a
  float background[4];
  std::vector<ObjectSetup> objects;
  std::vector<MaterialSetup> materials;
  std::vector<LightSetup> lights;
  std::vector<const Texture*> textures;  // distinct textures of the materials, in first-use order
  std::uint32_t triangle_count = 0;  // sum over objects
  // For EXR headers: the double matrices rounded to float.
  glm::mat4 world_to_camera{1.0f};
  glm::mat4 world_to_ndc{1.0f};
};

// Reduces a scene (meshes and textures resolved) to the setup of camera `camera_index`. An object
// without a "material" whose mesh brings its own gets the mesh's table: one entry per mesh material,
// each the scene's "default" with that material's kd and texture and whichever of ka, ks, shininess
// and emission the file gave (shared by the objects of one mesh).
// Materials are the scene's in name order, then those tables in first-use order.
FrameSetup prepare_frame(const Scene& scene, std::size_t camera_index);

// The setup of a relight (no geometry): camera 0, lights, materials, ambient, shading and
// background of `scene` (whose objects are ignored), and one object per entry of
// `object_materials` (material names of scene.materials; mesh null). Empty: one object, "default".
// Throws std::logic_error for a name scene.materials lacks (the parser has checked them).
FrameSetup prepare_relight(const Scene& scene, const std::vector<std::string>& object_materials);

// The ids facts check_gbuffer_setups tests setups against: one pass over g.id.
struct GBufferIds {
  bool covered = false;     // some id is not kEmptyId
  std::uint32_t max_id = 0; // largest covered id
};
GBufferIds gbuffer_ids(const GBuffer& g);

// Throws std::invalid_argument unless every setup can shade `g` (what Renderer::shade_gbuffer
// expects; it shades id k with objects[k].material alone, whatever material_count says): N, P (3 planes) and id of g's size, albedo and z empty or of that size, every setup of
// g's size and not gouraud, every covered id < each setup's object count, a Z output only with a Z
// plane. `ids` is gbuffer_ids of these planes (e.g. kept with a keyed G-buffer since its last
// check), so there is no pass over the pixels here.
void check_gbuffer_setups(const GBuffer& g, const std::vector<FrameSetup>& setups, const Outputs& outputs,
                          const GBufferIds& ids);

// Sets the frame's size and header matrices from the setup (no planes).
void set_frame_header(Frame& frame, const FrameSetup& setup);

// set_frame_header, then allocates the planes `outputs` asks for and fills them with the "empty"
// values above.
void init_frame(Frame& frame, const FrameSetup& setup, const Outputs& outputs);

}  // namespace clshade
