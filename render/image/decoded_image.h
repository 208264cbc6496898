// A decoded raster image as the image decoders (PNG, JPEG) return it, before it becomes a Texture
// (render/image/texture.h).
#pragma once
#include <cstdint>
#include <vector>

namespace clshade {

struct DecodedImage {
  int width = 0, height = 0;
  int channels = 0;  // 1 grey, 2 grey+alpha, 3 RGB, 4 RGBA
  int bits = 8;      // 8 | 16
  std::vector<std::uint16_t> samples;  // width*height*channels, row 0 = top
};

}  // namespace clshade
