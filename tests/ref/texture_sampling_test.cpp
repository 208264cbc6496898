// The reference texture sampler (render/ref/texture.cpp, recipe section 11) against values computed by
// hand: bilinear weights, the wrap-mode table, the LOD of known minifications, trilinear blending,
// and a textured quad rendered through the whole reference (albedo = kd * texel at known UVs).
#include <gtest/gtest.h>

#include <cmath>

#include "render/ref/reference.h"
#include "render/scene/frame_setup.h"
#include "render/scene/projection.h"

namespace clshade {
namespace {

// A linear grey texture of w x h whose texel (x, y) is `value(x, y)` / 65535 in R, G, B.
Texture grey_texture(int w, int h, Sampler sampler, std::uint16_t (*value)(int, int)) {
  DecodedImage img;
  img.width = w;
  img.height = h;
  img.channels = 1;
  img.bits = 16;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) img.samples.push_back(value(x, y));
  return make_texture(img, ColorSpace::linear, sampler, Limits{});
}
std::uint16_t ramp(int x, int y) { return std::uint16_t(1000 * x + 7000 * y + 500); }
float at(int x, int y) { return float(ramp(x, y)) / 65535.0f; }

Sampler with(WrapMode s, WrapMode t, TextureFilter f) {
  Sampler x;
  x.wrap_s = s;
  x.wrap_t = t;
  x.filter = f;
  return x;
}

TEST(RefTexture, WrapModeTable) {
  // Texel indices of a 4-texel row: i in [-1, 8].
  struct Row {
    int i, repeat, clamp, mirrored;
  };
  const Row rows[] = {{-1, 3, 0, 0}, {0, 0, 0, 0}, {3, 3, 3, 3}, {4, 0, 3, 3},
                      {5, 1, 3, 2},  {7, 3, 3, 0}};  // repeat never sees i > n: its coordinate is in [0, 1]
  for (const Row& r : rows) {
    EXPECT_EQ(ref::wrap_texel(r.i, 4, WrapMode::repeat), r.repeat) << r.i;
    EXPECT_EQ(ref::wrap_texel(r.i, 4, WrapMode::clamp), r.clamp) << r.i;
    EXPECT_EQ(ref::wrap_texel(r.i, 4, WrapMode::mirrored_repeat), r.mirrored) << r.i;
  }
  // Coordinates reduced to one period.
  EXPECT_EQ(ref::wrap_coordinate(1.25f, WrapMode::repeat), 0.25f);
  EXPECT_EQ(ref::wrap_coordinate(-0.25f, WrapMode::repeat), 0.75f);
  EXPECT_EQ(ref::wrap_coordinate(2.5f, WrapMode::mirrored_repeat), 0.5f);
  EXPECT_EQ(ref::wrap_coordinate(-0.25f, WrapMode::mirrored_repeat), 1.75f);  // mirrored half: texel 0.25 of the image
  EXPECT_EQ(ref::wrap_coordinate(-3.0f, WrapMode::clamp), 0.0f);
  EXPECT_EQ(ref::wrap_coordinate(7.0f, WrapMode::clamp), 1.0f);
  // Far from the origin the fraction is what float keeps: 1e6 + 0.3 is 1000000.3125 in float.
  EXPECT_EQ(ref::wrap_coordinate(1e6f + 0.3f, WrapMode::repeat), 0.3125f);
}

TEST(RefTexture, BilinearWeightsByHand) {
  const Texture t = grey_texture(4, 4, with(WrapMode::repeat, WrapMode::repeat, TextureFilter::bilinear), ramp);
  // u = 0.3125 -> x = 0.3125 * 4 - 0.5 = 0.75: texels 0 and 1, weight 0.75 on 1; v = 0.5625 -> y = 1.75.
  const glm::vec3 c = ref::sample_bilinear(t, 0, 0.3125f, 0.5625f);
  const float expect = 0.25f * 0.25f * at(0, 1) + 0.75f * 0.25f * at(1, 1) + 0.25f * 0.75f * at(0, 2) +
                       0.75f * 0.75f * at(1, 2);
  EXPECT_NEAR(c.x, expect, 1e-6f);
  EXPECT_EQ(c.x, c.y);
  EXPECT_EQ(c.y, c.z);
  // At a texel centre the texel itself.
  EXPECT_NEAR(ref::sample_bilinear(t, 0, 2.5f / 4, 3.5f / 4).x, at(2, 3), 1e-7f);
  // Across the left edge: repeat blends texel 3 into texel 0, clamp does not.
  const float edge_repeat = ref::sample_bilinear(t, 0, 0.0f, 0.125f).x;  // x = -0.5: half 3, half 0; y = 0
  EXPECT_NEAR(edge_repeat, 0.5f * at(3, 0) + 0.5f * at(0, 0), 1e-6f);
  const Texture tc = grey_texture(4, 4, with(WrapMode::clamp, WrapMode::clamp, TextureFilter::bilinear), ramp);
  EXPECT_NEAR(ref::sample_bilinear(tc, 0, 0.0f, 0.125f).x, at(0, 0), 1e-7f);
  const Texture tm =
      grey_texture(4, 4, with(WrapMode::mirrored_repeat, WrapMode::mirrored_repeat, TextureFilter::bilinear), ramp);
  EXPECT_NEAR(ref::sample_bilinear(tm, 0, -0.125f, 0.125f).x, at(0, 0), 1e-7f);  // the mirror of texel 0 is texel 0
  // Nearest: the texel the coordinate falls in.
  Texture tn = grey_texture(4, 4, with(WrapMode::repeat, WrapMode::repeat, TextureFilter::nearest), ramp);
  EXPECT_EQ(ref::sample_texture(tn, 0.49f, 0.76f, {}).x, at(1, 3));
}

// Recipe 11.4's lerps are fused (fma: the product and sum rounded once). At u = 572 / 4093, v = 0.4
// on the ramp the unfused a + f (b - a) ends 1 ulp lower (8259.00293 against 8259.00391 in texel
// units); the exact double of each step, rounded once to float, is the fused value.
TEST(RefTexture, BilinearLerpsAreFused) {
  const Texture t = grey_texture(4, 4, with(WrapMode::repeat, WrapMode::repeat, TextureFilter::bilinear), ramp);
  const float u = 572.0f / 4093.0f, v = 0.4f;
  const float x = u * 4.0f - 0.5f, y = v * 4.0f - 0.5f;  // 0.059, 1.1: texels 0..1, rows 1..2
  const float fx = x - std::floor(x), fy = y - std::floor(y);
  auto fused = [](float a, float b, float f) { return float(double(a) + double(f) * double(b - a)); };  // exact in double
  const float c00 = float(ramp(0, 1)), c10 = float(ramp(1, 1)), c01 = float(ramp(0, 2)), c11 = float(ramp(1, 2));
  const float expect = fused(fused(c00, c10, fx), fused(c01, c11, fx), fy);
  const float unfused_top = c00 + fx * (c10 - c00), unfused_bottom = c01 + fx * (c11 - c01);
  ASSERT_NE(expect, unfused_top + fy * (unfused_bottom - unfused_top));  // the case tells the two apart
  EXPECT_EQ(ref::sample_bilinear(t, 0, u, v).x, expect / 65535.0f);
}

TEST(RefTexture, LodOfKnownMinifications) {
  const Texture t = grey_texture(64, 64, Sampler{}, ramp);  // trilinear: 7 levels
  ASSERT_EQ(t.levels.size(), 7u);
  ref::UvDerivatives d;
  d.nux = 4.0f / 64;  // 4 texels per pixel along x
  EXPECT_FLOAT_EQ(ref::texture_lod(t, d), 2.0f);
  d.nvy = 8.0f / 64;  // the larger axis wins: 8 texels -> 3
  EXPECT_FLOAT_EQ(ref::texture_lod(t, d), 3.0f);
  // The derivatives as numerators over s (recipe 11.2-11.3): 4 texels per pixel again, at s = 4 and
  // at s = 1/3 (rho^2 = 16^2 / 4^2 = 16 exactly; (4/3)^2 / (1/3)^2 is 16 up to the roundings).
  d = {};
  d.nux = 16.0f / 64;
  d.s = 4.0f;
  EXPECT_EQ(ref::texture_lod(t, d), 2.0f);
  d.nux = (4.0f / 64) / 3.0f;
  d.s = 1.0f / 3.0f;
  EXPECT_NEAR(ref::texture_lod(t, d), 2.0f, 2e-7f);
  d = {};
  d.nux = 3.0f / 64;  // along a diagonal: |(3, 4)| = 5 texels -> log2(5)
  d.nvx = 4.0f / 64;
  EXPECT_NEAR(ref::texture_lod(t, d), std::log2(5.0f), 1e-6f);
  // The recipe's log2 (exponent + polynomial of the mantissa) at 1.5625 * 2^k: 25 = 16 * 1.5625, so
  // rho = 5 above; at 2^-3 * 1.5625 by hand: log2 = -3 + 0.6438562 (log2(1.5625) = log2(25) - 4).
  EXPECT_NEAR(ref::lod_log2(0.1953125f), -3.0f + 0.64385619f, 4e-7f);  // fit 1.5e-7, 2.4e-7 with the exponent
  EXPECT_EQ(ref::lod_log2(1.0f), 0.0f);  // powers of 2 exactly
  EXPECT_EQ(ref::lod_log2(0.125f), -3.0f);
  EXPECT_EQ(ref::lod_log2(1024.0f), 10.0f);
  d = {};
  d.nux = std::nanf("");
  EXPECT_EQ(ref::texture_lod(t, d), 0.0f);  // NaN derivatives: level 0
  d = {};
  EXPECT_EQ(ref::texture_lod(t, d), 0.0f);  // no change (a degenerate UV triangle): level 0
  d.nux = 0.25f / 64;
  EXPECT_EQ(ref::texture_lod(t, d), 0.0f);  // magnification
  d.nux = 1e6f;
  EXPECT_EQ(ref::texture_lod(t, d), 6.0f);  // clamped to the last level
  // Trilinear at lambda = 2.5 is the mean of the bilinear samples of levels 2 and 3.
  d = {};
  d.nux = std::sqrt(32.0f) / 64;  // rho = 2^2.5
  const float lambda = ref::texture_lod(t, d);
  EXPECT_NEAR(lambda, 2.5f, 1e-6f);
  const float f = lambda - 2.0f;
  const glm::vec3 a = ref::sample_bilinear(t, 2, 0.3f, 0.6f), b = ref::sample_bilinear(t, 3, 0.3f, 0.6f);
  EXPECT_NEAR(ref::sample_texture(t, 0.3f, 0.6f, d).x, a.x + f * (b.x - a.x), 1e-7f);
}

// An orthographic quad over the whole w x h image, uv = (x / w, 1 - y / h): pixel (i, j)'s centre has
// uv ((i + 0.5) / w, (j + 0.5) / h).
Scene textured_quad(int w, int h, std::shared_ptr<const Texture> tex) {
  Scene s;
  s.width = w;
  s.height = h;
  Camera cam;
  cam.projection.kind = ProjectionKind::orthographic;
  cam.projection.left = 0, cam.projection.right = w, cam.projection.bottom = 0, cam.projection.top = h;
  cam.projection.near = -1, cam.projection.far = 1;
  s.cameras.push_back(cam);
  s.materials["default"] = Material{};
  Material m;
  m.kd = {0.5, 0.25, 1.0};
  TextureBinding b;
  b.sampler = tex->sampler;
  b.image.texture = std::move(tex);
  m.kd_texture = b;
  s.materials["tex"] = m;
  auto mesh = std::make_shared<Mesh>();
  const float W = float(w), H = float(h);
  mesh->positions = {0, 0, 0, W, 0, 0, W, H, 0, 0, H, 0};
  mesh->normals = {0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 1};
  mesh->uvs = {0, 1, 1, 1, 1, 0, 0, 0};
  mesh->indices = {0, 1, 2, 0, 2, 3};
  Object o;
  o.mesh.mesh = mesh;
  o.material = "tex";
  o.material_given = true;
  s.objects.push_back(o);
  s.outputs.channels = {OutputChannel::albedo, OutputChannel::id};
  s.outputs.pixel_type = PixelType::float32;
  return s;
}

TEST(RefTexture, TexturedQuadAlbedoAtKnownUvs) {
  // 8x8 image, 4x4 bilinear repeat texture: pixel i maps to texel x = (i + 0.5) / 8 * 4 - 0.5 = i/2 - 0.25.
  auto tex = std::make_shared<const Texture>(
      grey_texture(4, 4, with(WrapMode::repeat, WrapMode::repeat, TextureFilter::bilinear), ramp));
  const Scene s = textured_quad(8, 8, tex);
  const Frame f = ref::render_frame(prepare_frame(s, 0), s.outputs);
  const std::size_t n = 64;
  auto albedo = [&](int i, int j, int c) { return f.albedo[std::size_t(c) * n + std::size_t(j) * 8 + std::size_t(i)]; };
  // Pixel (3, 5): x = 1.25 (texels 1, 2, weight 0.25 on 2), y = 2.25 (texels 2, 3).
  const float t35 = 0.75f * 0.75f * at(1, 2) + 0.25f * 0.75f * at(2, 2) + 0.75f * 0.25f * at(1, 3) +
                    0.25f * 0.25f * at(2, 3);
  EXPECT_NEAR(albedo(3, 5, 0), 0.5f * t35, 2e-6f);
  EXPECT_NEAR(albedo(3, 5, 1), 0.25f * t35, 2e-6f);
  EXPECT_NEAR(albedo(3, 5, 2), 1.0f * t35, 2e-6f);
  // Pixel (0, 0): x = y = -0.25, repeat: texel 3 with weight 0.25, texel 0 with 0.75.
  const float t00 = 0.25f * 0.25f * at(3, 3) + 0.75f * 0.25f * at(0, 3) + 0.25f * 0.75f * at(3, 0) +
                    0.75f * 0.75f * at(0, 0);
  EXPECT_NEAR(albedo(0, 0, 2), t00, 2e-6f);

  // Minified: a 32x32 trilinear texture on the 8x8 image is 4 texels per pixel, lambda = 2, and
  // level 2 (8x8) is sampled at its texel centres: exactly its texel (i, j).
  auto big = std::make_shared<const Texture>(grey_texture(32, 32, Sampler{}, ramp));
  const Scene m = textured_quad(8, 8, big);
  const Frame g = ref::render_frame(prepare_frame(m, 0), m.outputs);
  const TextureLevel& l2 = big->levels[2];
  ASSERT_EQ(l2.width, 8);
  for (int j = 0; j < 8; j += 3)
    for (int i = 0; i < 8; i += 3) {
      const float texel = float(big->texels[4 * (l2.offset + std::size_t(j) * 8 + std::size_t(i))]) / 65535.0f;
      EXPECT_NEAR(g.albedo[2 * n + std::size_t(j) * 8 + std::size_t(i)], texel, 1e-6f) << i << "," << j;
    }
}

// Ambient light shows the texture (recipe 9: ka * (albedo / kd)): the quad above with ka (0.2, 0.4,
// 0.1), no lights, ambient (0.5, 0.5, 1), so colour = ka * T * ambient per channel (T the texel's
// filtered value: albedo / kd); nearest on level 0, pixel (i, j) is texel (i / 2, j / 2).
TEST(RefTexture, AmbientLightIsTextured) {
  auto tex = std::make_shared<const Texture>(
      grey_texture(4, 4, with(WrapMode::clamp, WrapMode::clamp, TextureFilter::nearest), ramp));
  Scene s = textured_quad(8, 8, tex);
  s.materials["tex"].ka = {0.2, 0.4, 0.1};
  s.ambient = {0.5, 0.5, 1.0};
  s.outputs.channels.push_back(OutputChannel::rgba);
  const Frame f = ref::render_frame(prepare_frame(s, 0), s.outputs);
  const std::size_t n = 64;
  const float ka[3] = {0.2f, 0.4f, 0.1f}, amb[3] = {0.5f, 0.5f, 1.0f};
  for (int j = 0; j < 8; j += 3)
    for (int i = 0; i < 8; i += 3) {
      const float t = at(i / 2, j / 2);
      const std::size_t p = std::size_t(j) * 8 + std::size_t(i);
      for (int c = 0; c < 3; ++c)
        EXPECT_NEAR(f.rgba[std::size_t(c) * n + p], ka[c] * t * amb[c], 1e-6f) << i << "," << j << " channel " << c;
    }
  EXPECT_NE(f.rgba[0], f.rgba[7]) << "texels (0, 0) and (3, 0) differ, so must the ambient colour";
}

// The uv output (recipe 8): the orthographic quad's uv at pixel centres by hand, (0, 0) for the
// background and for a mesh without uvs; in perspective, uvs that are world x / 4 and z / 4 come back
// as exactly P.X / 4 and P.Z / 4 (the same perspective-correct weights; dividing by 4 is exact).
TEST(RefTexture, UvOutputAtPixelCentres) {
  auto tex = std::make_shared<const Texture>(
      grey_texture(4, 4, with(WrapMode::repeat, WrapMode::repeat, TextureFilter::bilinear), ramp));
  Scene s = textured_quad(8, 8, tex);
  s.cameras[0].projection.right = 16;  // the quad (world x in [0, 8]) covers the left half: x_window = x / 2
  s.outputs.channels = {OutputChannel::uv, OutputChannel::id};
  const Frame f = ref::render_frame(prepare_frame(s, 0), s.outputs);
  ASSERT_EQ(f.uv.size(), 2u * 64u);
  for (int j = 0; j < 8; ++j)
    for (int i = 0; i < 8; ++i) {
      const std::size_t px = std::size_t(j) * 8 + std::size_t(i);
      if (i >= 4) {  // background: (0, 0)
        EXPECT_EQ(f.id[px], kEmptyId) << i << "," << j;
        EXPECT_EQ(f.uv[px], 0.0f) << i << "," << j;
        EXPECT_EQ(f.uv[64 + px], 0.0f) << i << "," << j;
        continue;
      }
      // Pixel (i, j)'s centre is world x = 2 (i + 0.5), y = 8 - (j + 0.5): uv = (x / 8, 1 - y / 8).
      EXPECT_NEAR(f.uv[px], (float(i) + 0.5f) / 4.0f, 1e-6f) << i << "," << j;
      EXPECT_NEAR(f.uv[64 + px], (float(j) + 0.5f) / 8.0f, 1e-6f) << i << "," << j;
    }
  // A mesh without uvs, untextured: covered, uv (0, 0).
  Scene u = textured_quad(8, 8, tex);
  auto plain = std::make_shared<Mesh>(*u.objects[0].mesh.mesh);
  plain->uvs.clear();
  u.objects[0].mesh.mesh = plain;
  u.objects[0].material = "default";
  u.outputs.channels = {OutputChannel::uv, OutputChannel::id};
  const Frame h = ref::render_frame(prepare_frame(u, 0), u.outputs);
  for (std::size_t px = 0; px < 64; ++px) {
    EXPECT_NE(h.id[px], kEmptyId);
    EXPECT_EQ(h.uv[px], 0.0f);
    EXPECT_EQ(h.uv[64 + px], 0.0f);
  }
}

TEST(RefTexture, UvOutputIsPerspectiveCorrect) {
  Scene s;
  s.width = 32;
  s.height = 24;
  Camera cam;
  cam.eye = {0, 1, 2};
  cam.view = look_at(cam.eye, glm::dvec3(0, 0, -3), glm::dvec3(0, 1, 0));
  cam.projection.kind = ProjectionKind::perspective;
  cam.projection.aspect = 32.0 / 24.0;
  s.cameras.push_back(cam);
  s.materials["default"] = Material{};
  auto mesh = std::make_shared<Mesh>();
  mesh->positions = {-4, 0, 1, 4, 0, 1, 4, 0, -9, -4, 0, -9};  // a floor receding from the camera
  mesh->normals = {0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0};
  for (std::size_t k = 0; k < 4; ++k) {
    mesh->uvs.push_back(mesh->positions[3 * k] / 4.0f);
    mesh->uvs.push_back(mesh->positions[3 * k + 2] / 4.0f);
  }
  mesh->indices = {0, 1, 2, 0, 2, 3};
  Object o;
  o.mesh.mesh = mesh;
  s.objects.push_back(o);
  s.outputs.channels = {OutputChannel::uv, OutputChannel::p, OutputChannel::id};
  s.outputs.pixel_type = PixelType::float32;
  const Frame f = ref::render_frame(prepare_frame(s, 0), s.outputs);
  const std::size_t n = f.pixel_count();
  std::size_t covered = 0;
  for (std::size_t px = 0; px < n; ++px) {
    if (f.id[px] == kEmptyId) continue;
    ++covered;
    EXPECT_EQ(f.uv[px], f.position[px] / 4.0f) << px;
    EXPECT_EQ(f.uv[n + px], f.position[2 * n + px] / 4.0f) << px;
  }
  EXPECT_GT(covered, n / 4);
}

}  // namespace
}  // namespace clshade
