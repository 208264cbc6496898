// Tests of render/preview.h: the sRGB curve at known values, exposure, the depth/normal/id views,
// contact sheet layout, and PNG output decoded again with libpng's simplified API.
#include "render/image/preview.h"

#include "render/image/half.h"

#include <gtest/gtest.h>

#include <png.h>

#include <algorithm>
#include <cmath>
#include <utility>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <stdexcept>

namespace clshade {
namespace {

// A w x h frame with constant colour c (A = 1) and depth z.
Frame solid(int w, int h, float c, float z = 1.0f) {
  Frame f;
  f.width = w;
  f.height = h;
  const std::size_t n = f.pixel_count();
  f.rgba.assign(4 * n, c);
  std::fill(f.rgba.begin() + std::ptrdiff_t(3 * n), f.rgba.end(), 1.0f);
  f.z.assign(n, z);
  return f;
}

const std::uint8_t* px(const Rgba8Image& img, int x, int y) {
  return &img.pixels[(std::size_t(y) * std::size_t(img.width) + std::size_t(x)) * 4];
}

// Decodes PNG bytes with libpng's simplified reader into RGBA8.
Rgba8Image decode_png(const std::vector<std::uint8_t>& bytes) {
  png_image image;
  std::memset(&image, 0, sizeof image);
  image.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_memory(&image, bytes.data(), bytes.size()))
    throw std::runtime_error(std::string("png decode: ") + image.message);
  image.format = PNG_FORMAT_RGBA;
  Rgba8Image out;
  out.width = int(image.width);
  out.height = int(image.height);
  out.pixels.resize(PNG_IMAGE_SIZE(image));
  if (!png_image_finish_read(&image, nullptr, out.pixels.data(), 0, nullptr))
    throw std::runtime_error(std::string("png decode: ") + image.message);
  return out;
}

TEST(Srgb, KnownValues) {
  EXPECT_EQ(linear_to_srgb(0.0f), 0.0f);
  EXPECT_NEAR(linear_to_srgb(0.0031308f), 12.92f * 0.0031308f, 1e-7);  // end of the linear segment
  EXPECT_NEAR(linear_to_srgb(0.0031308f), 0.0404499f, 1e-6);
  EXPECT_NEAR(linear_to_srgb(0.5f), 0.7354f, 1e-4);
  EXPECT_NEAR(linear_to_srgb(0.18f), 0.4614f, 1e-4);
  EXPECT_EQ(linear_to_srgb(1.0f), 1.0f);
  EXPECT_EQ(linear_to_srgb(-0.5f), 0.0f);  // clamped
  EXPECT_EQ(linear_to_srgb(7.0f), 1.0f);
  EXPECT_EQ(linear_to_srgb(std::numeric_limits<float>::quiet_NaN()), 0.0f);
  // Continuous at the knee and monotonic.
  EXPECT_NEAR(linear_to_srgb(0.0031309f), linear_to_srgb(0.0031308f), 1e-5);
  float prev = -1;
  for (float l = 0; l <= 1.0f; l += 1.0f / 512) {
    EXPECT_GT(linear_to_srgb(l), prev);
    prev = linear_to_srgb(l);
  }
}

// The colour view against the formula it replaced (linear_to_srgb and a rounding per value), bit for
// bit: every half value as device-packed colour (a 256x256 frame, big enough for the parallel
// path), alpha varying so the checker term is exercised, at two exposures; and the float path.
TEST(Preview, ColourViewEqualsTheFormulaForEveryHalf) {
  Frame f;
  f.width = f.height = 256;
  const std::size_t n = f.pixel_count();
  f.rgba_half.resize(4 * n);
  for (std::size_t i = 0; i < n; ++i) {
    f.rgba_half[i] = std::uint16_t(i);                      // R: every half, NaN and inf included
    f.rgba_half[n + i] = std::uint16_t((i * 7919u) & 0xffffu);  // G, B: other orders
    f.rgba_half[2 * n + i] = std::uint16_t(0xffffu - i);
    f.rgba_half[3 * n + i] = float_to_half(float(i % 17) / 16.0f);  // A in [0, 1]
  }
  Frame opaque = f, clear = f;  // A = 1 / A = 0 everywhere: every half through each table
  std::fill(opaque.rgba_half.begin() + std::ptrdiff_t(3 * n), opaque.rgba_half.end(), float_to_half(1.0f));
  std::fill(clear.rgba_half.begin() + std::ptrdiff_t(3 * n), clear.rgba_half.end(), float_to_half(0.0f));
  for (const Frame* packed : {&f, &opaque, &clear}) {
    Frame wide = *packed;
    widen_halves(wide);
    for (const double ev : {0.0, -1.5, 2.0}) {
      PreviewOptions o;
      o.exposure = ev;
      const Rgba8Image from_half = make_preview({*packed}, o), from_float = make_preview({wide}, o);
      const float scale = float(std::exp2(ev));
      std::size_t checked = 0;
      for (int y = 0; y < f.height; ++y)
        for (int x = 0; x < f.width; ++x) {
          const std::size_t i = std::size_t(y) * std::size_t(f.width) + std::size_t(x);
          const bool light = ((x / 8) + (y / 8)) % 2 == 0;
          const float a = wide.rgba[3 * n + i];
          const float behind = (1.0f - (a > 0.0f ? std::min(a, 1.0f) : 0.0f)) * (light ? 0.30f : 0.15f);
          for (std::size_t k = 0; k < 3; ++k) {
            float v = wide.rgba[k * n + i] * scale;
            if (std::isnan(v)) v = 0.0f;
            const float s = linear_to_srgb(v + behind);
            const int want = !(s > 0.0f) ? 0 : s >= 1.0f ? 255 : int(std::lround(s * 255.0f));
            ASSERT_EQ(int(from_half.pixels[4 * i + k]), want) << "half " << wide.rgba[k * n + i] << " ev " << ev;
            ASSERT_EQ(int(from_float.pixels[4 * i + k]), want) << "float " << wide.rgba[k * n + i] << " ev " << ev;
            ++checked;
          }
          ASSERT_EQ(from_half.pixels[4 * i + 3], 255);
        }
      EXPECT_EQ(checked, 3 * n);
    }
  }
}

TEST(Preview, ExposureDoubles) {
  const Frame f = solid(4, 4, 0.1f);
  PreviewOptions o;
  const Rgba8Image base = make_preview({f}, o);
  o.exposure = 1;
  const Rgba8Image brighter = make_preview({f}, o);
  EXPECT_EQ(base.pixels[0], std::lround(linear_to_srgb(0.1f) * 255));
  EXPECT_EQ(brighter.pixels[0], std::lround(linear_to_srgb(0.2f) * 255));  // 2^1 * 0.1
  o.exposure = 4;  // 1.6: clamped to white
  EXPECT_EQ(make_preview({f}, o).pixels[0], 255);
  o.exposure = -1;
  EXPECT_EQ(make_preview({f}, o).pixels[0], std::lround(linear_to_srgb(0.05f) * 255));
  EXPECT_EQ(base.pixels[3], 255);  // opaque output
}

TEST(Preview, TransparentPixelsShowTheChecker) {
  Frame f = solid(16, 16, 0.0f);
  const std::size_t n = f.pixel_count();
  std::fill(f.rgba.begin() + std::ptrdiff_t(3 * n), f.rgba.end(), 0.0f);  // A = 0 everywhere
  const Rgba8Image img = make_preview({f}, {});
  EXPECT_NE(px(img, 0, 0)[0], px(img, 8, 0)[0]);  // neighbouring squares differ
  EXPECT_EQ(px(img, 0, 0)[0], px(img, 8, 8)[0]);
  EXPECT_EQ(px(img, 0, 0)[0], px(img, 0, 0)[1]);  // neutral grey
  EXPECT_GT(px(img, 8, 0)[0], 0);
}

TEST(Preview, DepthView) {
  Frame f = solid(3, 1, 0.5f);
  f.z = {2.0f, 6.0f, std::numeric_limits<float>::infinity()};
  PreviewOptions o;
  o.view = PreviewView::depth;
  const Rgba8Image img = make_preview({f}, o);
  EXPECT_EQ(px(img, 0, 0)[0], 255);                  // nearest: white
  EXPECT_EQ(px(img, 1, 0)[0], std::lround(0.2 * 255));  // farthest: dark grey
  EXPECT_EQ(px(img, 2, 0)[0], 0);                    // empty: black
  EXPECT_GT(px(img, 0, 0)[0], px(img, 1, 0)[0]);
}

TEST(Preview, NormalAndIdViews) {
  Frame f = solid(2, 1, 0.5f);
  f.normal = {1.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};  // planes X, Y, Z: pixel 0 is +x, pixel 1 empty
  f.id = {3u, kEmptyId};
  PreviewOptions o;
  o.view = PreviewView::normal;
  Rgba8Image img = make_preview({f}, o);
  EXPECT_EQ(px(img, 0, 0)[0], 255);  // +x: 1*0.5+0.5
  EXPECT_EQ(px(img, 0, 0)[1], 128);  // 0*0.5+0.5
  EXPECT_EQ(px(img, 0, 0)[2], 128);
  EXPECT_EQ(px(img, 1, 0)[0], 0);
  o.view = PreviewView::id;
  img = make_preview({f}, o);
  EXPECT_GE(px(img, 0, 0)[0], 64);
  EXPECT_EQ(px(img, 1, 0)[0], 0);
  EXPECT_EQ(px(img, 1, 0)[2], 0);
  f.id = {4u, 3u};
  const Rgba8Image other = make_preview({f}, o);
  EXPECT_EQ(std::memcmp(px(other, 1, 0), px(img, 0, 0), 3), 0);  // same id, same colour
  EXPECT_NE(std::memcmp(px(other, 0, 0), px(img, 0, 0), 3), 0);
}

TEST(Preview, MissingChannelAndBadOptions) {
  Frame f = solid(2, 2, 0.5f);
  PreviewOptions o;
  o.view = PreviewView::normal;
  try {
    make_preview({f}, o);
    ADD_FAILURE() << "expected invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("has no \"n\" channel (it has: rgba, z)"), std::string::npos) << e.what();
  }
  o = {};
  o.part = 1;
  EXPECT_THROW(make_preview({f}, o), std::invalid_argument);
  o = {};
  o.exposure = std::numeric_limits<double>::infinity();
  EXPECT_THROW(make_preview({f}, o), std::invalid_argument);
  EXPECT_THROW(make_preview({}, {}), std::invalid_argument);
  EXPECT_EQ(preview_view_from_name("depth"), PreviewView::depth);
  EXPECT_THROW(preview_view_from_name("albedo"), std::invalid_argument);
}

TEST(Preview, PartSelection) {
  PreviewOptions o;
  o.part = 1;
  const Rgba8Image img = make_preview({solid(2, 2, 0.0f), solid(3, 2, 1.0f)}, o);
  EXPECT_EQ(img.width, 3);
  EXPECT_EQ(img.pixels[0], 255);
}

TEST(Preview, ContactSheetLayout) {
  std::vector<Frame> frames;
  for (int i = 0; i < 5; ++i) frames.push_back(solid(10, 6, 0.2f * float(i)));
  PreviewOptions o;
  o.sheet_columns = 3;
  const Rgba8Image sheet = make_preview(frames, o);
  EXPECT_EQ(sheet.width, 3 * 10 + 2 * kSheetGap);
  EXPECT_EQ(sheet.height, 2 * 6 + 1 * kSheetGap);
  ASSERT_EQ(sheet.pixels.size(), std::size_t(sheet.width * sheet.height * 4));
  // Frame 4 sits in row 1, column 1; frame 1 in row 0, column 1; the gap is dark grey.
  EXPECT_EQ(px(sheet, 10 + kSheetGap, 6 + kSheetGap)[0], std::lround(linear_to_srgb(0.8f) * 255));
  EXPECT_EQ(px(sheet, 10 + kSheetGap, 0)[0], std::lround(linear_to_srgb(0.2f) * 255));
  EXPECT_EQ(px(sheet, 10, 0)[0], 24);
  EXPECT_EQ(px(sheet, sheet.width - 1, sheet.height - 1)[0], 24);  // empty sixth cell
  // More columns than frames: one row of all frames.
  o.sheet_columns = 8;
  const Rgba8Image row = make_preview(frames, o);
  EXPECT_EQ(row.width, 5 * 10 + 4 * kSheetGap);
  EXPECT_EQ(row.height, 6);
  o.sheet_columns = 1;
  EXPECT_EQ(make_preview(frames, o).height, 5 * 6 + 4 * kSheetGap);
}

TEST(Png, SignatureAndRoundTrip) {
  Frame f = solid(13, 7, 0.0f);
  const std::size_t n = f.pixel_count();
  for (std::size_t i = 0; i < n; ++i) f.rgba[i] = float(i) / float(n);  // a ramp in R
  const Rgba8Image img = make_preview({f}, {});
  const std::vector<std::uint8_t> png = encode_png(img);
  const std::uint8_t signature[8] = {0x89, 'P', 'N', 'G', 0x0d, 0x0a, 0x1a, 0x0a};
  ASSERT_GE(png.size(), 8u);
  EXPECT_EQ(std::memcmp(png.data(), signature, 8), 0);
  const Rgba8Image back = decode_png(png);
  EXPECT_EQ(back.width, 13);
  EXPECT_EQ(back.height, 7);
  EXPECT_EQ(back.pixels, img.pixels);
  // Arbitrary alpha survives too (encode_png keeps what it is given).
  Rgba8Image alpha = img;
  for (std::size_t i = 3; i < alpha.pixels.size(); i += 4) alpha.pixels[i] = std::uint8_t(i % 251);
  EXPECT_EQ(decode_png(encode_png(alpha)).pixels, alpha.pixels);
  // IHDR's colour type (byte 25): RGBA from encode_png, RGB from encode_preview_png, which
  // decodes to the same opaque pixels.
  EXPECT_EQ(png[25], 6);
  const std::vector<std::uint8_t> rgb = encode_preview_png(img);
  EXPECT_EQ(rgb[25], 2);
  EXPECT_EQ(decode_png(rgb).pixels, img.pixels);
}

// A preview large enough to be filtered on several threads, with noise (no filter hides a bad row)
// and a 1-pixel-wide image (the filter's left edge everywhere): decoded by libpng, bit for bit.
TEST(Png, LargeAndNarrowImagesRoundTrip) {
  for (const auto& [w, h] : {std::pair<int, int>{301, 263}, std::pair<int, int>{1, 70000}}) {
    Rgba8Image img;
    img.width = w;
    img.height = h;
    img.pixels.resize(std::size_t(w) * std::size_t(h) * 4);
    std::uint32_t r = 12345;
    for (std::size_t i = 0; i < img.pixels.size(); ++i) {
      r = r * 1664525u + 1013904223u;
      img.pixels[i] = (i / 4) % 3 == 0 ? std::uint8_t(r >> 24) : std::uint8_t(i / 97);  // noise and ramps
    }
    EXPECT_EQ(decode_png(encode_png(img)).pixels, img.pixels) << w << "x" << h;
    Rgba8Image opaque = img;
    for (std::size_t i = 3; i < opaque.pixels.size(); i += 4) opaque.pixels[i] = 255;
    EXPECT_EQ(decode_png(encode_preview_png(opaque)).pixels, opaque.pixels) << w << "x" << h;
  }
}

TEST(Png, BadImagesAndFile) {
  Rgba8Image bad;
  EXPECT_THROW(encode_png(bad), std::invalid_argument);
  bad.width = 2;
  bad.height = 2;
  bad.pixels.resize(15);
  EXPECT_THROW(encode_png(bad), std::invalid_argument);
  const char* env = std::getenv("CLSHADE_TEST_OUT");
  std::filesystem::path dir = env ? env : testing::TempDir();
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "preview_test.png").string();
  const Rgba8Image img = make_preview({solid(4, 4, 0.5f)}, {});
  write_png_file(path, img);
  std::ifstream in(path, std::ios::binary);
  const std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(decode_png(bytes).pixels, img.pixels);
  EXPECT_THROW(write_png_file((dir / "no/such/dir/x.png").string(), img), std::runtime_error);
}

}  // namespace
}  // namespace clshade
