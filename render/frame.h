// What both backends consume and produce for one camera: FrameSetup (the scene reduced to the float
// inputs of the numeric recipe in docs/recipe.md) and Frame (the rendered planes, row 0 at the top).
#pragma once
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <glm/glm.hpp>

#include "render/scene.h"

namespace clshade {

constexpr int kSubpixelBits = 8;            // vertex snap: 1/256 pixel (GL_SUBPIXEL_BITS)
constexpr float kGuardBand = 128.0f;        // clip planes |x|,|y| <= kGuardBand * w (docs/recipe.md)
constexpr std::uint32_t kEmptyId = 0xFFFFFFFFu;  // id of uncovered pixels
constexpr int kMaxAreaSamples = 8;          // k of an area light (k*k point samples)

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

// One rendered frame: planes stored one after another (plane c starts at c * width * height).
// Only the planes of the requested channels are filled; the others stay empty.
struct Frame {
  int width = 0, height = 0;
  std::vector<float> rgba;       // 4 planes R, G, B, A (A = coverage); background where empty
  std::vector<float> z;          // eye-space depth (positive), +inf where empty
  std::vector<float> normal;     // 3 planes: world-space unit normal used for shading, 0 where empty
  std::vector<float> position;   // 3 planes: world position, 0 where empty
  std::vector<float> albedo;     // 3 planes: kd, 0 where empty
  std::vector<std::uint32_t> id; // object index, kEmptyId where empty
  // rgba and albedo as binary16 bit patterns (same plane layout), for Outputs::pixel_type half when
  // the backend packs them itself: the OpenCL pipeline converts on the device and reads back only
  // these, so its rgba / albedo float planes stay empty. widen_halves (half.h) gives the floats back.
  std::vector<std::uint16_t> rgba_half;
  std::vector<std::uint16_t> albedo_half;
  glm::mat4 world_to_camera{1.0f};
  glm::mat4 world_to_ndc{1.0f};
  std::map<std::string, std::string> attributes;  // string header attributes (backend, device, ...)

  std::size_t pixel_count() const { return std::size_t(width) * std::size_t(height); }
};

// Sets the frame's size and header matrices from the setup (no planes).
void set_frame_header(Frame& frame, const FrameSetup& setup);

// set_frame_header, then allocates the planes `outputs` asks for and fills them with the "empty"
// values above.
void init_frame(Frame& frame, const FrameSetup& setup, const Outputs& outputs);

}  // namespace clshade
