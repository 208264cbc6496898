// The texture model: a base-colour image as both backends sample it (docs/recipe.md section 11):
// linear RGBA texels as unsigned 16-bit (8 bytes a texel), the mip chain of trilinear filtering, and
// the sampler state. make_texture turns a DecodedImage into one; the reference (render/ref/texture.cpp)
// and the kernels (kernels/texture.cl) sample it; render/cl/pack.cpp uploads it.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "render/image/decoded_image.h"
#include "render/limits.h"

namespace clshade {

// How the image's colour samples are encoded: sRGB (glTF baseColorTexture, OBJ map_Kd, PNG/JPEG by
// default) is decoded to linear by the sRGB EOTF before anything is filtered; linear is taken as is.
// Alpha is always linear.
enum class ColorSpace { srgb, linear };
enum class WrapMode { repeat, clamp, mirrored_repeat };  // glTF REPEAT, CLAMP_TO_EDGE, MIRRORED_REPEAT
enum class TextureFilter { nearest, bilinear, trilinear };  // trilinear: bilinear on two mip levels

// Values as the kernels see them (kernels/common.cl TEX_*): the enum order.
struct Sampler {
  WrapMode wrap_s = WrapMode::repeat;  // along u (texel x)
  WrapMode wrap_t = WrapMode::repeat;  // along v (texel y, row 0 = top of the image)
  TextureFilter filter = TextureFilter::trilinear;
};

// KHR_texture_transform: uv' = T(offset) * R(rotation) * S(scale) * uv, i.e.
// u' = cos(r) sx u - sin(r) sy v + ox, v' = sin(r) sx u + cos(r) sy v + oy (rotation in radians).
struct TextureTransform {
  double offset[2] = {0.0, 0.0};
  double scale[2] = {1.0, 1.0};
  double rotation = 0.0;
  bool identity() const { return offset[0] == 0 && offset[1] == 0 && scale[0] == 1 && scale[1] == 1 && rotation == 0; }
};

// One mip level: its size and where its texels start in Texture::texels (in texels, 4 values each).
struct TextureLevel {
  int width = 0, height = 0;
  std::size_t offset = 0;
};

// Linear RGBA, 16-bit unsigned normalized (value = t / 65535), rows top to bottom, levels one after
// the other. Level 0 is the image; level l is max(1, w >> l) x max(1, h >> l), made from level l-1 by
// the box filter of recipe 11.3; a texture filtered without mips (nearest, bilinear) has level 0 only.
// Made by make_texture only; immutable afterwards (shared between scenes and frames).
struct Texture {
  int width = 0, height = 0;  // level 0
  Sampler sampler;
  ColorSpace color_space = ColorSpace::srgb;  // what the source was (texels are linear either way)
  std::vector<TextureLevel> levels;            // at least one
  std::vector<std::uint16_t> texels;           // 4 per texel, every level

  std::size_t texel_count() const { return texels.size() / 4; }
  std::size_t bytes() const { return texels.size() * sizeof(std::uint16_t); }
};

// Linear value of an encoded sample c in [0, 1]: the sRGB EOTF (IEC 61966-2-1),
// c <= 0.04045 ? c / 12.92 : ((c + 0.055) / 1.055)^2.4, in double.
double srgb_to_linear(double c);

// Number of mip levels of a w x h image: 1 + floor(log2(max(w, h))).
int mip_level_count(int width, int height);

// Builds the texture: channels expanded to RGBA (grey g -> (g, g, g, 1), grey+alpha, RGB -> A = 1),
// colour decoded to linear (color_space), rounded to 16 bits, then the mip chain when the sampler
// filters trilinearly. Throws CostError (render/error.h) for a side over limits.max_texture_side or
// more texels than limits.max_scene_texels, std::invalid_argument for an image that breaks
// DecodedImage's invariants (size, channels, bits, sample count, a sample over 2^bits - 1).
Texture make_texture(const DecodedImage& image, ColorSpace color_space, const Sampler& sampler, const Limits& limits);

// Names used by the scene contract and error messages ("repeat", "clamp", "mirrored_repeat";
// "nearest", "bilinear", "trilinear"; "srgb", "linear").
const char* wrap_mode_name(WrapMode w);
const char* texture_filter_name(TextureFilter f);
const char* color_space_name(ColorSpace c);

}  // namespace clshade
