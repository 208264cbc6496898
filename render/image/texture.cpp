// make_texture: channel expansion, sRGB decode, 16-bit rounding and the mip chain's box filter
// (docs/recipe.md section 11). Host-only data preparation shared by both backends: neither samples here.
#include "render/image/texture.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "render/error.h"

namespace clshade {
namespace {

std::uint16_t to_unorm16(double v) {
  const double c = std::clamp(v, 0.0, 1.0);
  return static_cast<std::uint16_t>(std::lround(c * 65535.0));  // round half away from zero
}

// The source texels of destination texel i along one axis (n source texels -> m): destination i
// covers [i*n/m, (i+1)*n/m) of the source; each source texel weighs its overlap divided by n/m.
struct Tap {
  int index;
  double weight;
};
std::vector<std::vector<Tap>> box_taps(int n, int m) {
  std::vector<std::vector<Tap>> taps(static_cast<std::size_t>(m));
  const double span = static_cast<double>(n) / m;
  for (int i = 0; i < m; ++i) {
    const double lo = i * span, hi = (i + 1) * span;
    for (int s = static_cast<int>(std::floor(lo)); s < n && s < hi; ++s) {
      const double overlap = std::min(hi, s + 1.0) - std::max(lo, static_cast<double>(s));
      if (overlap > 0) taps[static_cast<std::size_t>(i)].push_back({s, overlap / span});
    }
  }
  return taps;
}

}  // namespace

double srgb_to_linear(double c) { return c <= 0.04045 ? c / 12.92 : std::pow((c + 0.055) / 1.055, 2.4); }

int mip_level_count(int width, int height) {
  int levels = 1;
  for (int s = std::max(width, height); s > 1; s >>= 1) ++levels;
  return levels;
}

Texture make_texture(const DecodedImage& image, ColorSpace color_space, const Sampler& sampler, const Limits& limits) {
  if (image.width < 1 || image.height < 1) throw std::invalid_argument("texture: the image has no pixels");
  if (image.width > limits.max_texture_side || image.height > limits.max_texture_side)
    throw CostError("a texture is " + std::to_string(image.width) + "x" + std::to_string(image.height) +
                    ", over the limit of " + std::to_string(limits.max_texture_side) + " texels a side");
  const std::uint64_t count = std::uint64_t(image.width) * std::uint64_t(image.height);
  if (count > limits.max_scene_texels)
    throw CostError("a texture has " + std::to_string(count) + " texels, over the limit of " +
                    std::to_string(limits.max_scene_texels) + " per scene");
  if (image.channels < 1 || image.channels > 4) throw std::invalid_argument("texture: channels must be 1 to 4");
  if (image.bits != 8 && image.bits != 16) throw std::invalid_argument("texture: bits must be 8 or 16");
  const std::size_t ch = static_cast<std::size_t>(image.channels);
  if (image.samples.size() != count * ch) throw std::invalid_argument("texture: sample count != width*height*channels");
  const std::uint32_t max_sample = image.bits == 8 ? 255u : 65535u;

  Texture t;
  t.width = image.width;
  t.height = image.height;
  t.sampler = sampler;
  t.color_space = color_space;
  const int levels = sampler.filter == TextureFilter::trilinear ? mip_level_count(t.width, t.height) : 1;
  std::size_t total = 0;
  for (int l = 0; l < levels; ++l) {
    const int w = std::max(1, t.width >> l), h = std::max(1, t.height >> l);
    t.levels.push_back({w, h, total});
    total += std::size_t(w) * std::size_t(h);
  }
  t.texels.resize(4 * total);

  // Level 0: a lookup table per encoded value (at most 65536 entries) for colour and for alpha.
  std::vector<std::uint16_t> colour_lut(max_sample + 1), alpha_lut(max_sample + 1);
  for (std::uint32_t v = 0; v <= max_sample; ++v) {
    const double c = static_cast<double>(v) / max_sample;
    colour_lut[v] = to_unorm16(color_space == ColorSpace::srgb ? srgb_to_linear(c) : c);
    alpha_lut[v] = to_unorm16(c);
  }
  for (std::size_t i = 0; i < count; ++i) {
    const std::uint16_t* s = &image.samples[i * ch];
    for (std::size_t k = 0; k < ch; ++k)
      if (s[k] > max_sample) throw std::invalid_argument("texture: a sample exceeds 2^bits - 1");
    std::uint16_t* d = &t.texels[4 * i];
    if (ch <= 2) {
      d[0] = d[1] = d[2] = colour_lut[s[0]];
      d[3] = ch == 2 ? alpha_lut[s[1]] : 65535;
    } else {
      d[0] = colour_lut[s[0]];
      d[1] = colour_lut[s[1]];
      d[2] = colour_lut[s[2]];
      d[3] = ch == 4 ? alpha_lut[s[3]] : 65535;
    }
  }

  // Levels 1..: the box filter of the previous level's (linear, 16-bit) texels, separable weights.
  for (int l = 1; l < levels; ++l) {
    const TextureLevel& src = t.levels[static_cast<std::size_t>(l - 1)];
    const TextureLevel& dst = t.levels[static_cast<std::size_t>(l)];
    const auto tx = box_taps(src.width, dst.width), ty = box_taps(src.height, dst.height);
    for (int y = 0; y < dst.height; ++y)
      for (int x = 0; x < dst.width; ++x) {
        double acc[4] = {0, 0, 0, 0};
        for (const Tap& b : ty[static_cast<std::size_t>(y)])
          for (const Tap& a : tx[static_cast<std::size_t>(x)]) {
            const std::uint16_t* s =
                &t.texels[4 * (src.offset + std::size_t(b.index) * std::size_t(src.width) + std::size_t(a.index))];
            for (int k = 0; k < 4; ++k) acc[k] += a.weight * b.weight * (s[k] / 65535.0);
          }
        std::uint16_t* d = &t.texels[4 * (dst.offset + std::size_t(y) * std::size_t(dst.width) + std::size_t(x))];
        for (int k = 0; k < 4; ++k) d[k] = to_unorm16(acc[k]);
      }
  }
  return t;
}

const char* wrap_mode_name(WrapMode w) {
  switch (w) {
    case WrapMode::repeat: return "repeat";
    case WrapMode::clamp: return "clamp";
    case WrapMode::mirrored_repeat: return "mirrored_repeat";
  }
  return "?";
}
const char* texture_filter_name(TextureFilter f) {
  switch (f) {
    case TextureFilter::nearest: return "nearest";
    case TextureFilter::bilinear: return "bilinear";
    case TextureFilter::trilinear: return "trilinear";
  }
  return "?";
}
const char* color_space_name(ColorSpace c) { return c == ColorSpace::srgb ? "srgb" : "linear"; }

}  // namespace clshade
