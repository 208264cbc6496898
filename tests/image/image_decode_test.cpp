// decode_image (render/image/image_decode.cpp) against PNG and JPEG fixtures written here with libpng
// and libjpeg: every PNG colour type and depth, palette + tRNS, interlaced; grey/RGB/progressive JPEG;
// truncated files, CRC damage, not-an-image and decompression bombs, each an ImageError naming it.
#include <gtest/gtest.h>
#include <jpeglib.h>
#include <png.h>
#include <zlib.h>

#include <algorithm>
#include <csetjmp>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "render/image/image_decode.h"

namespace clshade {
namespace {

using Bytes = std::vector<std::uint8_t>;

// ---- PNG fixtures ----

struct PngSpec {
  int width = 5, height = 3;
  int color_type = PNG_COLOR_TYPE_RGB;
  int bit_depth = 8;
  bool interlace = false;
  std::vector<png_color> palette;
  std::vector<png_byte> trns_alpha;  // palette alpha
  bool trns_color = false;
  png_color_16 trns{};
  bool text = false;  // a tEXt chunk (ancillary, for CRC damage)
};

int png_channels(int color_type) {
  switch (color_type) {
    case PNG_COLOR_TYPE_GRAY: return 1;
    case PNG_COLOR_TYPE_GRAY_ALPHA: return 2;
    case PNG_COLOR_TYPE_RGB: return 3;
    case PNG_COLOR_TYPE_RGB_ALPHA: return 4;
    default: return 1;  // palette: one index
  }
}

// The value written at (x, y, c) for a file sample of `bits` bits.
unsigned pattern(int x, int y, int c, int bits) {
  const unsigned max = (1u << bits) - 1u;
  const unsigned v = unsigned(x * 7 + y * 13 + c * 51) * (bits == 16 ? 257u : 1u);
  return v & max;
}

struct PngOut {
  Bytes bytes;
  char error[200] = {};
};
void w_error(png_structp png, png_const_charp msg) {
  std::snprintf(static_cast<PngOut*>(png_get_error_ptr(png))->error, 200, "%s", msg);
  png_longjmp(png, 1);
}
void w_bytes(png_structp png, png_bytep data, png_size_t n) {
  auto* o = static_cast<PngOut*>(png_get_io_ptr(png));
  o->bytes.insert(o->bytes.end(), data, data + n);
}
void w_flush(png_structp) {}

// libpng between setjmp and the last call: no object with a destructor here.
bool png_write_run(png_structp png, png_infop info, const PngSpec* s, png_bytepp rows) {
  if (setjmp(png_jmpbuf(png))) return false;
  png_set_IHDR(png, info, png_uint_32(s->width), png_uint_32(s->height), s->bit_depth, s->color_type,
               s->interlace ? PNG_INTERLACE_ADAM7 : PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  if (!s->palette.empty()) png_set_PLTE(png, info, s->palette.data(), int(s->palette.size()));
  if (!s->trns_alpha.empty())
    png_set_tRNS(png, info, s->trns_alpha.data(), int(s->trns_alpha.size()), nullptr);
  if (s->trns_color) png_set_tRNS(png, info, nullptr, 0, const_cast<png_color_16p>(&s->trns));
  png_text text{};
  char key[] = "Comment", value[] = "a fixture";
  if (s->text) {
    text.compression = PNG_TEXT_COMPRESSION_NONE;
    text.key = key;
    text.text = value;
    png_set_text(png, info, &text, 1);
  }
  png_write_info(png, info);
  png_write_image(png, rows);
  png_write_end(png, info);
  return true;
}

// Writes a PNG whose samples follow pattern() (palette indices: pattern mod palette size).
Bytes write_png(const PngSpec& s) {
  const int ch = png_channels(s.color_type);
  const std::size_t row_bytes = (std::size_t(s.width) * std::size_t(ch) * std::size_t(s.bit_depth) + 7) / 8;
  std::vector<Bytes> data(std::size_t(s.height), Bytes(row_bytes, 0));
  for (int y = 0; y < s.height; ++y)
    for (int x = 0; x < s.width; ++x)
      for (int c = 0; c < ch; ++c) {
        unsigned v = pattern(x, y, c, s.bit_depth);
        if (s.color_type == PNG_COLOR_TYPE_PALETTE) v = unsigned(x + y * s.width) % unsigned(s.palette.size());
        const std::size_t i = std::size_t(x) * std::size_t(ch) + std::size_t(c);  // sample index in the row
        Bytes& r = data[std::size_t(y)];
        if (s.bit_depth == 16) {
          r[2 * i] = std::uint8_t(v >> 8);
          r[2 * i + 1] = std::uint8_t(v & 255);
        } else if (s.bit_depth == 8) {
          r[i] = std::uint8_t(v);
        } else {  // packed, most significant bits first
          const std::size_t bit = i * std::size_t(s.bit_depth);
          r[bit / 8] = std::uint8_t(r[bit / 8] | (v << (8 - s.bit_depth - bit % 8)));
        }
      }
  std::vector<png_bytep> rows;
  for (Bytes& r : data) rows.push_back(r.data());
  PngOut out;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &out, w_error, nullptr);
  png_infop info = png_create_info_struct(png);
  png_set_write_fn(png, &out, w_bytes, w_flush);
  const bool ok = png_write_run(png, info, &s, rows.data());
  png_destroy_write_struct(&png, &info);
  EXPECT_TRUE(ok) << out.error;
  return out.bytes;
}

// Expected decoded sample (x, y, c) of write_png(s) after decode_image's expansion.
unsigned expected_png(const PngSpec& s, int x, int y, int c) {
  if (s.color_type == PNG_COLOR_TYPE_PALETTE) {
    const std::size_t idx = std::size_t(x + y * s.width) % s.palette.size();
    if (c == 3) return idx < s.trns_alpha.size() ? s.trns_alpha[idx] : 255u;
    const png_color& p = s.palette[idx];
    return c == 0 ? p.red : c == 1 ? p.green : p.blue;
  }
  const int ch = png_channels(s.color_type);
  if (c >= ch) {  // alpha from a tRNS colour key
    bool key = true;
    for (int k = 0; k < ch; ++k) {
      const unsigned v = pattern(x, y, k, s.bit_depth);
      const unsigned t = ch == 1 ? s.trns.gray : k == 0 ? s.trns.red : k == 1 ? s.trns.green : s.trns.blue;
      key = key && v == t;
    }
    return key ? 0u : (s.bit_depth == 16 ? 65535u : 255u);
  }
  const unsigned v = pattern(x, y, c, s.bit_depth);
  switch (s.bit_depth) {
    case 1: return v * 255u;
    case 2: return v * 85u;
    case 4: return v * 17u;
    default: return v;
  }
}

void expect_png(const PngSpec& s, int channels, int bits) {
  SCOPED_TRACE("colour type " + std::to_string(s.color_type) + ", " + std::to_string(s.bit_depth) + " bits" +
               (s.interlace ? ", interlaced" : ""));
  const Bytes file = write_png(s);
  const DecodedImage img = decode_image(file, Limits{});
  ASSERT_EQ(img.width, s.width);
  ASSERT_EQ(img.height, s.height);
  ASSERT_EQ(img.channels, channels);
  ASSERT_EQ(img.bits, bits);
  ASSERT_EQ(img.samples.size(), std::size_t(s.width * s.height * channels));
  int bad = 0;
  for (int y = 0; y < s.height; ++y)
    for (int x = 0; x < s.width; ++x)
      for (int c = 0; c < channels; ++c) {
        const unsigned got = img.samples[std::size_t((y * s.width + x) * channels + c)];
        const unsigned want = expected_png(s, x, y, c);
        if (got != want && bad++ < 5) ADD_FAILURE() << "(" << x << "," << y << ") c" << c << ": " << got << " != " << want;
      }
  const ImageInfo info = probe_image(file, Limits{});
  EXPECT_EQ(info.format, ImageFormat::png);
  EXPECT_EQ(info.width, s.width);
  EXPECT_EQ(info.height, s.height);
  EXPECT_EQ(info.channels, channels);
  EXPECT_EQ(info.bits, bits);
}

TEST(ImageDecodePng, EveryColourTypeAndDepth) {
  for (int depth : {1, 2, 4, 8, 16}) {
    PngSpec s;
    s.color_type = PNG_COLOR_TYPE_GRAY;
    s.bit_depth = depth;
    s.width = 19;  // rows that end mid-byte at 1, 2 and 4 bits
    expect_png(s, 1, depth == 16 ? 16 : 8);
  }
  for (int depth : {8, 16}) {
    PngSpec s;
    s.bit_depth = depth;
    s.color_type = PNG_COLOR_TYPE_GRAY_ALPHA;
    expect_png(s, 2, depth);
    s.color_type = PNG_COLOR_TYPE_RGB;
    expect_png(s, 3, depth);
    s.color_type = PNG_COLOR_TYPE_RGB_ALPHA;
    expect_png(s, 4, depth);
  }
}

TEST(ImageDecodePng, InterlacedMatchesEveryPixel) {
  for (int depth : {8, 16}) {
    PngSpec s;
    s.width = 13;
    s.height = 11;
    s.bit_depth = depth;
    s.interlace = true;
    s.color_type = PNG_COLOR_TYPE_RGB_ALPHA;
    expect_png(s, 4, depth);
    s.color_type = PNG_COLOR_TYPE_GRAY;
    expect_png(s, 1, depth);
  }
}

TEST(ImageDecodePng, PaletteWithAndWithoutTrns) {
  PngSpec s;
  s.color_type = PNG_COLOR_TYPE_PALETTE;
  s.palette = {{255, 0, 0}, {0, 255, 0}, {0, 0, 255}, {10, 20, 30}, {200, 100, 50}};
  expect_png(s, 3, 8);
  s.trns_alpha = {0, 128};  // entries past the tRNS list are opaque
  expect_png(s, 4, 8);
  s.bit_depth = 4;
  s.interlace = true;
  expect_png(s, 4, 8);
}

TEST(ImageDecodePng, ColourKeyTrnsBecomesAlpha) {
  PngSpec s;
  s.color_type = PNG_COLOR_TYPE_GRAY;
  s.trns_color = true;
  s.trns.gray = png_uint_16(pattern(1, 1, 0, 8));
  expect_png(s, 2, 8);
  s.color_type = PNG_COLOR_TYPE_RGB;
  s.trns.red = png_uint_16(pattern(2, 0, 0, 8));
  s.trns.green = png_uint_16(pattern(2, 0, 1, 8));
  s.trns.blue = png_uint_16(pattern(2, 0, 2, 8));
  expect_png(s, 4, 8);
}

std::string error_of(const Bytes& file, const Limits& limits = Limits{}, bool* over_limit = nullptr) {
  try {
    decode_image(file, limits);
  } catch (const ImageError& e) {
    if (over_limit) *over_limit = e.over_limit();
    return e.what();
  }
  return "";
}

TEST(ImageDecodePng, EveryTruncationIsAnError) {
  PngSpec s;
  s.width = 9;
  s.height = 7;
  s.color_type = PNG_COLOR_TYPE_RGB_ALPHA;
  const Bytes file = write_png(s);
  for (std::size_t n = 0; n < file.size(); ++n) {
    const Bytes cut(file.begin(), file.begin() + std::ptrdiff_t(n));
    const std::string e = error_of(cut);
    EXPECT_FALSE(e.empty()) << "a PNG cut to " << n << " of " << file.size() << " bytes decoded";
  }
  const std::string mid = error_of(Bytes(file.begin(), file.begin() + std::ptrdiff_t(file.size() / 2)));
  EXPECT_NE(mid.find("png: "), std::string::npos) << mid;
  const std::string tail = error_of(Bytes(file.begin(), file.end() - 6));  // inside IEND
  EXPECT_NE(tail.find("truncated"), std::string::npos) << tail;
}

// Offset of the first chunk of `type` (its length field), or 0.
std::size_t find_chunk(const Bytes& file, const char* type) {
  std::size_t p = 8;
  while (p + 8 <= file.size()) {
    const std::uint32_t len = (std::uint32_t(file[p]) << 24) | (std::uint32_t(file[p + 1]) << 16) |
                              (std::uint32_t(file[p + 2]) << 8) | file[p + 3];
    if (std::memcmp(&file[p + 4], type, 4) == 0) return p;
    p += 12 + len;
  }
  return 0;
}

TEST(ImageDecodePng, CrcDamageInImageDataAndAncillaryChunk) {
  PngSpec s;
  s.text = true;
  const Bytes file = write_png(s);
  ASSERT_TRUE(error_of(file).empty());
  const std::size_t idat = find_chunk(file, "IDAT"), text = find_chunk(file, "tEXt");
  ASSERT_GT(idat, 0u);
  ASSERT_GT(text, 0u);
  const std::size_t idat_len = (std::size_t(file[idat + 2]) << 8) | file[idat + 3];
  Bytes bad = file;
  bad[idat + 8 + idat_len] ^= 0x40;  // IDAT's stored CRC
  std::string e = error_of(bad);
  EXPECT_EQ(e, "png: IDAT: CRC error");
  bad = file;
  bad[idat + 9] ^= 0x40;  // a data byte of IDAT: zlib (or the CRC) refuses it first
  e = error_of(bad);
  EXPECT_EQ(e.rfind("png: IDAT: ", 0), 0u) << e;
  bad = file;
  bad[text + 9] ^= 0x01;  // a byte of the comment
  e = error_of(bad);
  EXPECT_NE(e.find("CRC"), std::string::npos) << e;
}

TEST(ImageDecode, NotAnImage) {
  EXPECT_EQ(error_of(Bytes{}), "image: no bytes (expected a PNG or JPEG file)");
  const std::string text = "{\"not\": \"an image\"}";
  const std::string e = error_of(Bytes(text.begin(), text.end()));
  EXPECT_EQ(e, "image: not a PNG or JPEG file (starts with 7b 22 6e 6f 74 22 3a 20)");
  Bytes fake_png = {0x89, 'P', 'N', 'G', 0x0d, 0x0a, 0x1a, 0x0a, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12};
  EXPECT_EQ(error_of(fake_png).rfind("png: ", 0), 0u);
  Bytes fake_jpeg = {0xff, 0xd8, 0xff, 0x00, 1, 2, 3, 4, 5, 6, 7, 8};
  EXPECT_EQ(error_of(fake_jpeg).rfind("jpeg: ", 0), 0u);
}

void put32(Bytes& b, std::uint32_t v) {
  for (int s = 24; s >= 0; s -= 8) b.push_back(std::uint8_t(v >> s));
}
void chunk(Bytes& b, const char* type, const Bytes& data) {
  put32(b, std::uint32_t(data.size()));
  const std::size_t start = b.size();
  b.insert(b.end(), type, type + 4);
  b.insert(b.end(), data.begin(), data.end());
  put32(b, std::uint32_t(crc32(0, &b[start], uInt(b.size() - start))));
}

// A valid-looking PNG header that claims width x height RGBA, with a few bytes of image data.
Bytes png_bomb(std::uint32_t width, std::uint32_t height) {
  Bytes b = {0x89, 'P', 'N', 'G', 0x0d, 0x0a, 0x1a, 0x0a};
  Bytes ihdr;
  put32(ihdr, width);
  put32(ihdr, height);
  ihdr.insert(ihdr.end(), {8, 6, 0, 0, 0});
  chunk(b, "IHDR", ihdr);
  chunk(b, "IDAT", {0x78, 0x9c, 0x63, 0x00, 0x00});
  chunk(b, "IEND", {});
  return b;
}

TEST(ImageDecode, DecompressionBombRefusedFromTheHeader) {
  const Bytes bomb = png_bomb(65535, 65535);
  EXPECT_LT(bomb.size(), 64u);
  bool over = false;
  std::string e = error_of(bomb, Limits{}, &over);
  EXPECT_EQ(e, "png: image is 65535x65535, over the texture side limit of 8192");
  EXPECT_TRUE(over);
  // Within the side limit but over the decoded bytes: refused before a 34 GB allocation (ASan would abort).
  Limits wide;
  wide.max_texture_side = 1 << 20;
  e = error_of(bomb, wide, &over);
  EXPECT_NE(e.find("decoded bytes), over the limit of 268435456"), std::string::npos) << e;
  EXPECT_TRUE(over);
  try {
    probe_image(bomb, wide);
    ADD_FAILURE() << "probe_image accepted the bomb";
  } catch (const ImageError& err) {
    EXPECT_TRUE(err.over_limit());
  }
  // A file claiming a sane size with no data behind it is a bad file, not over a limit.
  e = error_of(png_bomb(64, 64), Limits{}, &over);
  EXPECT_FALSE(e.empty());
  EXPECT_FALSE(over) << e;
}

// ---- JPEG fixtures ----

struct JpegOut {
  jpeg_error_mgr mgr;
  std::jmp_buf jmp;
};
void jw_error(j_common_ptr c) { std::longjmp(reinterpret_cast<JpegOut*>(c->err)->jmp, 1); }

bool jpeg_write_run(jpeg_compress_struct* c, JpegOut* err, const std::uint8_t* pixels, int w, int h, int ch,
                    bool progressive, unsigned char** mem, unsigned long* size) {
  if (setjmp(err->jmp)) return false;
  jpeg_create_compress(c);
  jpeg_mem_dest(c, mem, size);
  c->image_width = JDIMENSION(w);
  c->image_height = JDIMENSION(h);
  c->input_components = ch;
  c->in_color_space = ch == 1 ? JCS_GRAYSCALE : JCS_RGB;
  jpeg_set_defaults(c);
  jpeg_set_quality(c, 98, TRUE);
  if (progressive) jpeg_simple_progression(c);
  jpeg_start_compress(c, TRUE);
  while (c->next_scanline < c->image_height) {
    JSAMPROW row = const_cast<JSAMPROW>(pixels + std::size_t(c->next_scanline) * std::size_t(w * ch));
    jpeg_write_scanlines(c, &row, 1);
  }
  jpeg_finish_compress(c);
  return true;
}

// A smooth gradient (JPEG keeps it within a few levels at quality 98).
std::uint8_t gradient(int x, int y, int c, int w, int h) {
  return std::uint8_t((c == 0 ? x * 255 / (w - 1) : c == 1 ? y * 255 / (h - 1) : 128 + (x - y) / 4) & 255);
}

Bytes write_jpeg(int w, int h, int ch, bool progressive) {
  std::vector<std::uint8_t> px(std::size_t(w * h * ch));
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < ch; ++c) px[std::size_t((y * w + x) * ch + c)] = gradient(x, y, c, w, h);
  jpeg_compress_struct c{};
  JpegOut err{};
  c.err = jpeg_std_error(&err.mgr);
  err.mgr.error_exit = jw_error;
  unsigned char* mem = nullptr;
  unsigned long size = 0;
  const bool ok = jpeg_write_run(&c, &err, px.data(), w, h, ch, progressive, &mem, &size);
  jpeg_destroy_compress(&c);
  EXPECT_TRUE(ok);
  Bytes out(mem, mem + size);
  std::free(mem);
  return out;
}

void expect_jpeg(int w, int h, int ch, bool progressive) {
  SCOPED_TRACE(std::to_string(ch) + " channels" + (progressive ? ", progressive" : ""));
  const Bytes file = write_jpeg(w, h, ch, progressive);
  const DecodedImage img = decode_image(file, Limits{});
  ASSERT_EQ(img.width, w);
  ASSERT_EQ(img.height, h);
  ASSERT_EQ(img.channels, ch);
  ASSERT_EQ(img.bits, 8);
  int worst = 0;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < ch; ++c)
        worst = std::max(worst, std::abs(int(img.samples[std::size_t((y * w + x) * ch + c)]) - gradient(x, y, c, w, h)));
  EXPECT_LE(worst, 6) << "largest difference from the encoded gradient";
  const ImageInfo info = probe_image(file, Limits{});
  EXPECT_EQ(info.format, ImageFormat::jpeg);
  EXPECT_EQ(info.channels, ch);
}

TEST(ImageDecodeJpeg, GreyRgbAndProgressive) {
  expect_jpeg(37, 21, 1, false);
  expect_jpeg(37, 21, 3, false);
  expect_jpeg(37, 21, 3, true);
  expect_jpeg(64, 48, 1, true);
}

TEST(ImageDecodeJpeg, EveryTruncationIsAnError) {
  const Bytes file = write_jpeg(16, 16, 3, false);
  ASSERT_TRUE(error_of(file).empty());
  for (std::size_t n = 0; n < file.size(); ++n) {
    const std::string e = error_of(Bytes(file.begin(), file.begin() + std::ptrdiff_t(n)));
    EXPECT_FALSE(e.empty()) << "a JPEG cut to " << n << " of " << file.size() << " bytes decoded";
  }
  const std::string e = error_of(Bytes(file.begin(), file.begin() + std::ptrdiff_t(file.size() * 2 / 3)));
  EXPECT_NE(e.find("Premature end of JPEG file"), std::string::npos) << e;
}

TEST(ImageDecodeJpeg, CorruptEntropyDataIsAnError) {
  Bytes file = write_jpeg(32, 32, 3, false);
  // Past the headers, overwrite scan data with marker-free junk.
  std::size_t sos = 0;
  for (std::size_t i = 0; i + 1 < file.size(); ++i)
    if (file[i] == 0xff && file[i + 1] == 0xda) sos = i;
  ASSERT_GT(sos, 0u);
  for (std::size_t i = sos + 20; i < sos + 60 && i + 2 < file.size(); ++i) file[i] = std::uint8_t(0x5a ^ i);
  EXPECT_FALSE(error_of(file).empty());
}

TEST(ImageDecodeJpeg, BombRefusedFromTheHeader) {
  Bytes file = write_jpeg(16, 16, 3, false);
  std::size_t sof = 0;
  for (std::size_t i = 2; i + 9 < file.size(); ++i)
    if (file[i] == 0xff && (file[i + 1] == 0xc0 || file[i + 1] == 0xc2)) {
      sof = i;
      break;
    }
  ASSERT_GT(sof, 0u);
  file[sof + 5] = 0xff;  // height 65500
  file[sof + 6] = 0xdc;
  file[sof + 7] = 0xff;  // width 65500
  file[sof + 8] = 0xdc;
  bool over = false;
  const std::string e = error_of(file, Limits{}, &over);
  EXPECT_EQ(e, "jpeg: image is 65500x65500, over the texture side limit of 8192");
  EXPECT_TRUE(over);
}

// The fuzz seeds and every input a fuzzer run kept (tests/data/fuzz/image): decode or throw ImageError;
// the valid seeds (names without "bad") decode.
TEST(ImageDecode, StoredFuzzInputs) {
  const std::filesystem::path dir = std::filesystem::path(CLSHADE_TEST_DATA) / "fuzz" / "image";
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    std::ifstream in(entry.path(), std::ios::binary);
    const Bytes file((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::string e = error_of(file);
    if (entry.path().filename().string().find("bad") == std::string::npos) {
      EXPECT_EQ(e, "") << entry.path();
    }
    ++files;
  }
  EXPECT_GE(files, 7);
}

}  // namespace
}  // namespace clshade
