// A decoded texture image as a file holds it (PNG or JPEG, before any colour-space decode): the
// boundary between the image decoders (image_decode.h) and the texture model (texture.h).
#pragma once
#include <cstdint>
#include <vector>

namespace clshade {

struct DecodedImage {
  int width = 0, height = 0;
  int channels = 0;                    // 1 grey, 2 grey + alpha, 3 RGB, 4 RGBA
  int bits = 8;                        // 8 or 16 per sample, as in the file
  std::vector<std::uint16_t> samples;  // width * height * channels, row 0 = the image's top, 0 .. 2^bits - 1
};

}  // namespace clshade
