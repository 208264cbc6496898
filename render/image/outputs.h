// What a render writes out: the channels, their pixel type and the EXR compression (the contract's
// "outputs", docs/scene.md). The scene model holds one; the image module needs nothing else of it.
#pragma once
#include <string>
#include <string_view>
#include <vector>

namespace clshade {

enum class OutputChannel { rgba, z, n, p, albedo, id, uv };
enum class PixelType { half, float32 };

// The contract's names ("rgba", "z", "n", "p", "albedo", "id", "uv"; "half", "float"): listed once, here.
const char* output_channel_name(OutputChannel c);
bool output_channel_from_name(std::string_view name, OutputChannel* out);
const char* pixel_type_name(PixelType t);
bool pixel_type_from_name(std::string_view name, PixelType* out);

struct Outputs {
  std::vector<OutputChannel> channels{OutputChannel::rgba, OutputChannel::z};
  PixelType pixel_type = PixelType::half;
  std::string compression = "zip";  // an OpenEXR compression name, lower case
  int samples = 1;                  // colour samples per pixel: 1, 4, 9 or 16 (docs/recipe.md section 10)
  bool has(OutputChannel c) const {
    for (auto x : channels) if (x == c) return true;
    return false;
  }
};

}  // namespace clshade
