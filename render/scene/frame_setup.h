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
  std::uint32_t material = 0;  // index into FrameSetup::materials
  std::uint32_t first_triangle = 0;  // global index of this object's triangle 0 (tie-break order)
};

struct MaterialSetup {
  float ka[3], kd[3], ks[3], emission[3];
  float shininess;
  bool double_sided;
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
  std::uint32_t triangle_count = 0;  // sum over objects
  // For EXR headers: the double matrices rounded to float.
  glm::mat4 world_to_camera{1.0f};
  glm::mat4 world_to_ndc{1.0f};
};

// Reduces a scene (meshes resolved) to the setup of camera `camera_index`.
FrameSetup prepare_frame(const Scene& scene, std::size_t camera_index);

// Sets the frame's size and header matrices from the setup (no planes).
void set_frame_header(Frame& frame, const FrameSetup& setup);

// set_frame_header, then allocates the planes `outputs` asks for and fills them with the "empty"
// values above.
void init_frame(Frame& frame, const FrameSetup& setup, const Outputs& outputs);

}  // namespace clshade
