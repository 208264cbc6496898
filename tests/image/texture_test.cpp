// make_texture against hand-computed values: sRGB decode vs the formula, channel expansion, the
// mip chain's sizes and box filter (power-of-two and odd sizes), limits.
#include "render/image/texture.h"

#include <cmath>
#include <stdexcept>

#include <gtest/gtest.h>

#include "render/error.h"

namespace clshade {
namespace {

DecodedImage image(int w, int h, int channels, int bits, std::vector<std::uint16_t> samples) {
  DecodedImage d;
  d.width = w;
  d.height = h;
  d.channels = channels;
  d.bits = bits;
  d.samples = std::move(samples);
  return d;
}

Sampler bilinear() {
  Sampler s;
  s.filter = TextureFilter::bilinear;
  return s;
}

TEST(Texture, SrgbDecodeMatchesTheFormula) {
  // The two pieces of the EOTF at hand-picked points.
  EXPECT_DOUBLE_EQ(srgb_to_linear(0.0), 0.0);
  EXPECT_DOUBLE_EQ(srgb_to_linear(0.04045), 0.04045 / 12.92);
  EXPECT_NEAR(srgb_to_linear(0.5), 0.21404114048223255, 1e-15);  // ((0.5+0.055)/1.055)^2.4
  EXPECT_DOUBLE_EQ(srgb_to_linear(1.0), 1.0);
  // Through make_texture: 8-bit 128 -> ((128/255 + 0.055)/1.055)^2.4 = 0.2158605..., as 16 bits.
  const Texture t = make_texture(image(1, 1, 3, 8, {128, 0, 255}), ColorSpace::srgb, bilinear(), Limits{});
  ASSERT_EQ(t.texels.size(), 4u);
  EXPECT_EQ(t.texels[0], std::lround(std::pow((128.0 / 255 + 0.055) / 1.055, 2.4) * 65535));
  EXPECT_EQ(t.texels[1], 0);
  EXPECT_EQ(t.texels[2], 65535);
  EXPECT_EQ(t.texels[3], 65535);  // RGB: opaque
  // Linear images are taken as they are; alpha is never decoded.
  const Texture l = make_texture(image(1, 1, 2, 16, {32768, 16384}), ColorSpace::linear, bilinear(), Limits{});
  EXPECT_EQ(l.texels[0], 32768);
  EXPECT_EQ(l.texels[1], 32768);
  EXPECT_EQ(l.texels[2], 32768);
  EXPECT_EQ(l.texels[3], 16384);
  const Texture a = make_texture(image(1, 1, 4, 8, {255, 255, 255, 128}), ColorSpace::srgb, bilinear(), Limits{});
  EXPECT_EQ(a.texels[3], std::lround(128.0 / 255 * 65535));  // alpha linear even for sRGB
}

TEST(Texture, MipChainSizesAndBoxFilter) {
  Sampler tri;  // trilinear by default
  // 4x2 grey linear: level 1 is 2x1 (2x2 blocks), level 2 is 1x1 (the mean).
  const Texture t = make_texture(image(4, 2, 1, 16, {0, 65535, 1000, 3000, 65535, 0, 5000, 7000}),
                                 ColorSpace::linear, tri, Limits{});
  ASSERT_EQ(t.levels.size(), 3u);
  EXPECT_EQ(t.levels[1].width, 2);
  EXPECT_EQ(t.levels[1].height, 1);
  EXPECT_EQ(t.levels[1].offset, 8u);
  EXPECT_EQ(t.levels[2].width, 1);
  EXPECT_EQ(t.levels[2].height, 1);
  EXPECT_EQ(t.texels[4 * 8], 32768);  // (0 + 65535 + 65535 + 0) / 4 = 32767.5 -> 32768
  EXPECT_EQ(t.texels[4 * 9], 4000);   // (1000 + 3000 + 5000 + 7000) / 4
  EXPECT_EQ(t.texels[4 * 10], std::lround((32768 + 4000) / 2.0));
  EXPECT_EQ(mip_level_count(4096, 4096), 13);
  EXPECT_EQ(mip_level_count(5, 3), 3);
}

TEST(Texture, OddSizesUseTheFractionalBoxFilter) {
  // 3x1 -> 1x1: each destination texel covers 3 source texels (weight 1/3 each).
  const Texture t = make_texture(image(3, 1, 1, 16, {3000, 6000, 60000}), ColorSpace::linear, Sampler{}, Limits{});
  ASSERT_EQ(t.levels.size(), 2u);
  EXPECT_EQ(t.levels[1].width, 1);
  EXPECT_EQ(t.texels[4 * 3], 23000);
  // 5x1 -> 2x1: destination 0 covers [0, 2.5): texels 0, 1 whole and half of 2 (weights 0.4, 0.4, 0.2).
  const Texture f = make_texture(image(5, 1, 1, 16, {1000, 2000, 3000, 4000, 5000}), ColorSpace::linear, Sampler{},
                                 Limits{});
  ASSERT_GE(f.levels.size(), 2u);
  EXPECT_EQ(f.levels[1].width, 2);
  EXPECT_EQ(f.texels[4 * 5], std::lround(0.4 * 1000 + 0.4 * 2000 + 0.2 * 3000));
  EXPECT_EQ(f.texels[4 * 6], std::lround(0.2 * 3000 + 0.4 * 4000 + 0.4 * 5000));
}

TEST(Texture, NoMipsWithoutTrilinear) {
  const Texture t = make_texture(image(2, 2, 1, 8, {0, 1, 2, 3}), ColorSpace::linear, bilinear(), Limits{});
  EXPECT_EQ(t.levels.size(), 1u);
  EXPECT_EQ(t.texel_count(), 4u);
}

TEST(Texture, LimitsAndBadImages) {
  Limits l;
  l.max_texture_side = 4;
  EXPECT_THROW(make_texture(image(5, 1, 1, 8, std::vector<std::uint16_t>(5)), ColorSpace::srgb, Sampler{}, l),
               CostError);
  l.max_scene_texels = 3;
  EXPECT_THROW(make_texture(image(2, 2, 1, 8, std::vector<std::uint16_t>(4)), ColorSpace::srgb, Sampler{}, l),
               CostError);
  EXPECT_THROW(make_texture(image(1, 1, 1, 8, {256}), ColorSpace::srgb, Sampler{}, Limits{}), std::invalid_argument);
  EXPECT_THROW(make_texture(image(2, 1, 1, 8, {1}), ColorSpace::srgb, Sampler{}, Limits{}), std::invalid_argument);
  EXPECT_THROW(make_texture(image(1, 1, 5, 8, {1, 1, 1, 1, 1}), ColorSpace::srgb, Sampler{}, Limits{}),
               std::invalid_argument);
}

}  // namespace
}  // namespace clshade
