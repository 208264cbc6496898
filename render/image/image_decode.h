// Texture images from memory: PNG (libpng) and JPEG (libjpeg-turbo) into DecodedImage, with the size
// limits checked from the file's header before any pixel memory is allocated.
#pragma once
#include <cstdint>
#include <span>
#include <stdexcept>
#include <string>

#include "render/image/decoded_image.h"
#include "render/limits.h"

namespace clshade {

enum class ImageFormat { png, jpeg };
const char* image_format_name(ImageFormat format);  // "png", "jpeg"

// An image that cannot be decoded. what() is "<format>: <problem>" (format "png", "jpeg", or "image"
// when the bytes are neither). over_limit(): the file is well-formed as far as read but its size is
// over a configured limit (the service answers 422; any other ImageError is a bad file, 400/422).
class ImageError : public std::runtime_error {
 public:
  ImageError(std::string format, std::string problem, bool over_limit = false)
      : std::runtime_error(format + ": " + problem), format_(std::move(format)), problem_(std::move(problem)),
        over_limit_(over_limit) {}
  const std::string& format() const { return format_; }
  const std::string& problem() const { return problem_; }
  bool over_limit() const { return over_limit_; }

 private:
  std::string format_;
  std::string problem_;
  bool over_limit_;
};

// What a file's header says, and what decode_image would return (channels and bits after expansion:
// palette -> RGB or RGBA, grey below 8 bits -> 8, tRNS -> an alpha channel; JPEG -> grey or RGB).
struct ImageInfo {
  ImageFormat format = ImageFormat::png;
  int width = 0, height = 0;
  int channels = 0;
  int bits = 8;
};

// PNG by its 8-byte signature, JPEG by FF D8 FF; false for anything else.
bool image_format_sniff(std::span<const std::uint8_t> bytes, ImageFormat* out);

// Reads only the header (PNG: up to IHDR/PLTE/tRNS; JPEG: up to the first SOF) and checks the limits:
// width and height in [1, max_texture_side], width*height*channels*2 <= max_texture_decoded_bytes.
// Throws ImageError.
ImageInfo probe_image(std::span<const std::uint8_t> bytes, const Limits& limits);

// Decodes a whole PNG (1/2/4/8/16-bit grey, grey+alpha, RGB, RGBA, palette with tRNS, Adam7 interlaced)
// or baseline/progressive JPEG (grey, YCbCr/RGB; CMYK refused). Strict: a CRC error, a truncated file,
// trailing garbage inside the image data or any libjpeg warning (a corrupt or short stream, which
// libjpeg would otherwise fill with grey) is an ImageError naming the problem. Limits are checked
// from the header first (probe_image's rule). Never touches the file system.
DecodedImage decode_image(std::span<const std::uint8_t> bytes, const Limits& limits);

}  // namespace clshade
