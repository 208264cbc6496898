// Colour, depth and label images for sensor clients (sensor_images.h). Each pixel is computed on
// its own from the Frame's planes; nothing here depends on the scene model.
#include "render/image/sensor_images.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <optional>
#include <stdexcept>
#include <string>

#include "render/image/half.h"

namespace clshade {
namespace {

std::uint8_t to_byte(float v) {  // v in [0, 1] (NaN -> 0), rounded to nearest
  if (!(v > 0.0f)) return 0;
  if (v >= 1.0f) return 255;
  return std::uint8_t(std::lround(v * 255.0f));
}

void need_z(const Frame& f) {
  if (f.z.size() != f.pixel_count()) throw std::invalid_argument("depth image: the frame has no z channel");
}

}  // namespace

Rgba8Image color_image(const Frame& packed, double exposure, bool srgb) {
  std::optional<Frame> widened;  // device-packed halves: widened on a copy
  const Frame& f = float_rgba_of(packed, widened);
  const std::size_t n = f.pixel_count();
  if (f.rgba.size() != 4 * n) throw std::invalid_argument("colour image: the frame has no rgba channel");
  const float scale = float(std::exp2(exposure));
  Rgba8Image img;
  img.width = f.width;
  img.height = f.height;
  img.pixels.resize(4 * n);
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t k = 0; k < 3; ++k) {
      const float v = f.rgba[k * n + i] * scale;
      img.pixels[4 * i + k] = srgb ? srgb_byte(v) : to_byte(v);
    }
    img.pixels[4 * i + 3] = to_byte(f.rgba[3 * n + i]);
  }
  return img;
}

std::vector<float> depth_image_m(const Frame& f, double min_depth, double max_depth) {
  need_z(f);
  std::vector<float> out(f.z.size());
  const float too_far = std::numeric_limits<float>::infinity();
  for (std::size_t i = 0; i < out.size(); ++i) {
    const double z = f.z[i];
    out[i] = !(z <= max_depth) ? too_far : z < min_depth ? 0.0f : f.z[i];  // inf and NaN are too far
  }
  return out;
}

std::vector<std::uint16_t> depth_image_mm(const Frame& f, double min_depth, double max_depth) {
  need_z(f);
  std::vector<std::uint16_t> out(f.z.size());
  for (std::size_t i = 0; i < out.size(); ++i) {
    const double z = f.z[i];
    if (!(z <= max_depth)) out[i] = 65535;
    else if (z < min_depth) out[i] = 0;
    else out[i] = std::uint16_t(std::min(65535.0, std::round(1000.0 * z)));
  }
  return out;
}

Rgba8Image label_image(const Frame& f, const std::vector<std::array<std::uint8_t, 3>>& colours,
                       std::array<std::uint8_t, 3> empty) {
  const std::size_t n = f.pixel_count();
  if (f.id.size() != n) throw std::invalid_argument("label image: the frame has no id channel");
  Rgba8Image img;
  img.width = f.width;
  img.height = f.height;
  img.pixels.resize(4 * n);
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint32_t id = f.id[i];
    std::array<std::uint8_t, 3> c = empty;
    if (id != kEmptyId) {
      if (id >= colours.size()) throw std::invalid_argument("label image: object " + std::to_string(id) + " has no colour");
      c = colours[id];
    }
    img.pixels[4 * i] = c[0];
    img.pixels[4 * i + 1] = c[1];
    img.pixels[4 * i + 2] = c[2];
    img.pixels[4 * i + 3] = 255;
  }
  return img;
}

}  // namespace clshade
