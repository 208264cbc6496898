// Tone-mapped previews a person looks at: sRGB PNGs of colour (2^EV, clamped), depth views and
// contact sheets of a batch. The only translation unit that includes libpng.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "render/frame.h"

namespace clshade {

enum class PreviewView { color, depth, normal, id };

struct PreviewOptions {
  double exposure = 0;        // colour is scaled by 2^exposure
  PreviewView view = PreviewView::color;
  int sheet_columns = 0;      // 0: one frame (`part`), > 0: a contact sheet of every frame
  int part = 0;
};

// 8-bit RGBA image, row-major, row 0 at the top.
struct Rgba8Image {
  int width = 0, height = 0;
  std::vector<std::uint8_t> pixels;
};

Rgba8Image make_preview(const std::vector<Frame>& frames, const PreviewOptions& options);
std::vector<std::uint8_t> encode_png(const Rgba8Image& image);
float linear_to_srgb(float linear);  // IEC 61966-2-1, input clamped to [0, 1]

}  // namespace clshade
