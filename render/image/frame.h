// The output of a render: one Frame per camera, its planes row 0 at the top. Knows nothing of the
// scene model; backends fill it (render/scene/frame_setup.h sizes it from a FrameSetup).
#pragma once
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <glm/glm.hpp>

namespace clshade {

constexpr std::uint32_t kEmptyId = 0xFFFFFFFFu;  // id of uncovered pixels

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
  std::vector<float> uv;         // 2 planes U, V: the mesh's texture coordinates at the pixel centre,
                                 // 0 where empty or where the mesh has none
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

}  // namespace clshade
