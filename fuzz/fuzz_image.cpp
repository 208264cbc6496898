// libFuzzer target for decode_image (render/image/image_decode.cpp): PNG and JPEG. A bad file may only
// throw ImageError; anything else escaping (or a sanitizer report) is a bug. Limits are tightened so
// every input runs fast. libpng and libjpeg are the system's (not instrumented): coverage guides the
// fuzzer through our glue, the sanitizers still see every access it makes to our buffers.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <span>

#include "render/image/image_decode.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  clshade::Limits limits;
  limits.max_texture_side = 4096;
  limits.max_texture_decoded_bytes = 16u << 20;
  const std::span<const std::uint8_t> bytes(data, size);
  try {
    const clshade::ImageInfo info = clshade::probe_image(bytes, limits);
    const clshade::DecodedImage img = clshade::decode_image(bytes, limits);
    // What the probe promised is what the decoder returned, and every sample is in range.
    if (img.width != info.width || img.height != info.height || img.channels != info.channels ||
        img.bits != info.bits)
      std::abort();
    if (img.samples.size() != std::size_t(img.width) * std::size_t(img.height) * std::size_t(img.channels))
      std::abort();
    const unsigned max = (1u << img.bits) - 1u;
    for (std::uint16_t s : img.samples)
      if (s > max) std::abort();
  } catch (const clshade::ImageError&) {
  }
  return 0;
}
