// A G-buffer: what shading (docs/recipe.md section 9) reads per pixel, wherever it came from (a
// rasterized scene or an uploaded EXR). Planes row 0 at the top; a 3-plane vector holds plane c at
// c * width * height, as in Frame. Knows nothing of the scene model.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "render/image/frame.h"

namespace clshade {

struct GBuffer {
  int width = 0, height = 0;
  std::vector<std::uint32_t> id;  // object index, kEmptyId where empty (decides coverage)
  std::vector<float> normal;      // 3 planes: unit world normal used for shading
  std::vector<float> position;    // 3 planes: world position
  std::vector<float> z;           // eye depth (optional; passed through to a Z output)
  std::vector<float> albedo;      // 3 planes: per-pixel kd replacing the material's (optional)
  std::vector<float> colour;      // 3 planes: gouraud vertex colour, shading's result as is (optional)

  std::size_t pixel_count() const { return std::size_t(width) * std::size_t(height); }
};

}  // namespace clshade
