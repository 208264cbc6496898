// What a render writes out: the channels, their pixel type and the EXR compression (the contract's
// "outputs", docs/scene.md). The scene model holds one; the image module needs nothing else of it.
#pragma once
#include <string>
#include <vector>

namespace clshade {

enum class OutputChannel { rgba, z, n, p, albedo, id };
enum class PixelType { half, float32 };

struct Outputs {
  std::vector<OutputChannel> channels{OutputChannel::rgba, OutputChannel::z};
  PixelType pixel_type = PixelType::half;
  std::string compression = "zip";  // an OpenEXR compression name, lower case
  bool has(OutputChannel c) const {
    for (auto x : channels) if (x == c) return true;
    return false;
  }
};

}  // namespace clshade
