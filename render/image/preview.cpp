// Previews a person looks at: exposure + sRGB colour over a checker, depth / normal / id views,
// contact sheets, and PNG encoding in memory: the rows filtered here (PNG filter "sub"), one zlib
// stream from libdeflate, the chunks and their CRCs written here (PNG spec, ISO/IEC 15948).
#include "render/image/preview.h"

#include <libdeflate.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <functional>
#include <stdexcept>
#include <string>
#include <thread>

#include "render/bands.h"
#include "render/image/half.h"

namespace clshade {
namespace {

constexpr int kCheckerSize = 8;                      // checker squares, pixels
constexpr float kCheckerDark = 0.15f, kCheckerLight = 0.30f;  // linear greys behind transparent pixels
constexpr float kDepthFar = 0.2f;                    // grey of the farthest finite depth
constexpr std::uint8_t kSheetBackground = 24;        // gaps and empty cells of a contact sheet
constexpr std::uint64_t kMaxPreviewBytes = std::uint64_t(1) << 31;

std::uint8_t to_byte(float v) {  // v in [0, 1] (NaN -> 0)
  if (!(v > 0.0f)) return 0;
  if (v >= 1.0f) return 255;
  return std::uint8_t(std::lround(v * 255.0f));
}

float clamp01(float v) { return v > 0.0f ? std::min(v, 1.0f) : 0.0f; }  // NaN -> 0

// fn(y0, y1) over bands of [0, rows) on every core (for_each_band); images under kParallelPixels
// stay on one thread. fn must not throw.
constexpr std::size_t kParallelPixels = std::size_t(1) << 16;
template <class F>
void parallel_rows(int rows, std::size_t pixels, const F& fn) {
  const int threads = pixels < kParallelPixels ? 1 : std::max(1, std::min(rows, int(std::thread::hardware_concurrency())));
  for_each_band(std::size_t(rows), std::size_t(threads),
                [&fn](std::size_t y0, std::size_t y1) { fn(int(y0), int(y1)); });
}

std::uint32_t float_bits(float v) {
  std::uint32_t u;
  std::memcpy(&u, &v, 4);
  return u;
}

// srgb_byte's tables. thresholds[b]: the bit pattern of the smallest float v in [0, 1] whose
// to_byte(linear_to_srgb(v)) is >= b (bisection over float bit patterns: exact, the function being
// monotonic; positive floats order as their bit patterns). start[k]: the byte at bit pattern
// k << 16, so a lookup starts at most a step or two below its answer (kBuckets covers [0, 1)).
constexpr std::size_t kBuckets = 0x3F80;  // 1.0f >> 16
struct SrgbTables {
  std::array<std::uint32_t, 256> thresholds{};
  std::array<std::uint8_t, kBuckets> start{};
};
const SrgbTables& srgb_tables() {
  static const SrgbTables t = [] {
    SrgbTables out;
    for (int b = 1; b < 256; ++b) {
      std::uint32_t lo = 0, hi = 0x3F800000u;  // bit patterns of 0.0f and 1.0f
      while (lo < hi) {
        const std::uint32_t mid = lo + (hi - lo) / 2;
        float v;
        std::memcpy(&v, &mid, sizeof v);
        if (to_byte(linear_to_srgb(v)) >= b) hi = mid;
        else lo = mid + 1;
      }
      out.thresholds[std::size_t(b)] = lo;
    }
    int byte = 0;
    for (std::size_t k = 0; k < kBuckets; ++k) {
      while (byte < 255 && out.thresholds[std::size_t(byte) + 1] <= std::uint32_t(k << 16)) ++byte;
      out.start[k] = std::uint8_t(byte);
    }
    return out;
  }();
  return t;
}

std::string channels_of(const Frame& f) {
  std::string s;
  auto add = [&](bool has, const char* name) {
    if (has) s += (s.empty() ? "" : ", ") + std::string(name);
  };
  add(!f.rgba.empty() || !f.rgba_half.empty(), "rgba");
  add(!f.z.empty(), "z");
  add(!f.normal.empty(), "n");
  add(!f.position.empty(), "p");
  add(!f.albedo.empty() || !f.albedo_half.empty(), "albedo");
  add(!f.id.empty(), "id");
  add(!f.uv.empty(), "uv");
  return s.empty() ? "none" : s;
}

// Throws unless `plane` holds `planes` planes of the frame's size.
void need(const Frame& f, std::size_t index, std::size_t have, std::size_t planes, const char* channel) {
  if (have == planes * f.pixel_count()) return;
  throw std::invalid_argument("preview: part " + std::to_string(index) + " has no \"" + channel +
                              "\" channel (it has: " + channels_of(f) + ")");
}

Rgba8Image blank(int w, int h) {
  Rgba8Image img;
  img.width = w;
  img.height = h;
  img.pixels.assign(std::size_t(w) * std::size_t(h) * 4, 0);
  for (std::size_t i = 3; i < img.pixels.size(); i += 4) img.pixels[i] = 255;
  return img;
}

void put(Rgba8Image& img, std::size_t i, std::uint8_t r, std::uint8_t g, std::uint8_t b) {
  img.pixels[4 * i] = r;
  img.pixels[4 * i + 1] = g;
  img.pixels[4 * i + 2] = b;
}

// The colour view from float planes or device-packed halves (`Plane` reads sample i of a plane),
// on every core; per value one threshold lookup (srgb_byte) instead of a pow.
template <class Plane>
Rgba8Image color_view(int width, int height, const Plane& sample, double exposure) {
  Rgba8Image img;
  img.width = width;
  img.height = height;
  const std::size_t n = std::size_t(width) * std::size_t(height);
  img.pixels.resize(4 * n);
  const float scale = float(std::exp2(exposure));
  parallel_rows(height, n, [&](int y0, int y1) {
    for (int y = y0; y < y1; ++y)
      for (int x = 0; x < width; ++x) {
        const std::size_t i = std::size_t(y) * std::size_t(width) + std::size_t(x);
        const bool light = ((x / kCheckerSize) + (y / kCheckerSize)) % 2 == 0;
        const float behind = (1.0f - clamp01(sample(3 * n + i))) * (light ? kCheckerLight : kCheckerDark);
        std::uint8_t* out = &img.pixels[4 * i];
        for (std::size_t k = 0; k < 3; ++k) {
          float v = sample(k * n + i) * scale;  // exposure
          if (std::isnan(v)) v = 0.0f;
          out[k] = srgb_byte(v + behind);  // "over" with premultiplied colour, then encode
        }
        out[3] = 255;
      }
  });
  return img;
}

// Device-packed halves. Where A >= 1 nothing shows through (`behind` is +0) and where A <= 0 (or
// NaN) all of the checker does, so there a colour byte is a function of the half's 16 bits and the
// checker square alone: three tables of all 65536 (built per call, 3 x 65536 srgb_byte) serve those
// pixels, bit for bit what the general path gives; the edges (0 < A < 1) take the general path.
Rgba8Image color_view_half(int width, int height, const std::uint16_t* h, double exposure) {
  const auto sample = [h](std::size_t i) { return half_to_float(h[i]); };
  const std::size_t n = std::size_t(width) * std::size_t(height);
  if (n < kParallelPixels) return color_view(width, height, sample, exposure);  // the tables would cost more
  const float scale = float(std::exp2(exposure));
  // table[0]: A >= 1; table[1] / [2]: A <= 0 over a dark / light square.
  std::vector<std::uint8_t> table(3 * 65536);
  const float behind_of[3] = {0.0f, (1.0f - 0.0f) * kCheckerDark, (1.0f - 0.0f) * kCheckerLight};
  for (std::size_t u = 0; u < 65536; ++u) {
    float v = half_to_float(std::uint16_t(u)) * scale;
    if (std::isnan(v)) v = 0.0f;
    for (std::size_t t = 0; t < 3; ++t) table[t * 65536 + u] = srgb_byte(v + behind_of[t]);
  }
  Rgba8Image img;
  img.width = width;
  img.height = height;
  img.pixels.resize(4 * n);
  parallel_rows(height, n, [&](int y0, int y1) {
    for (int y = y0; y < y1; ++y)
      for (int x = 0; x < width; ++x) {
        const std::size_t i = std::size_t(y) * std::size_t(width) + std::size_t(x);
        const bool light = ((x / kCheckerSize) + (y / kCheckerSize)) % 2 == 0;
        std::uint8_t* out = &img.pixels[4 * i];
        out[3] = 255;
        const float a = sample(3 * n + i);
        if (a >= 1.0f || !(a > 0.0f)) {
          const std::uint8_t* t = &table[(a >= 1.0f ? 0 : light ? 2 : 1) * std::size_t(65536)];
          for (std::size_t k = 0; k < 3; ++k) out[k] = t[h[k * n + i]];
          continue;
        }
        const float behind = (1.0f - clamp01(a)) * (light ? kCheckerLight : kCheckerDark);
        for (std::size_t k = 0; k < 3; ++k) {
          float v = sample(k * n + i) * scale;
          if (std::isnan(v)) v = 0.0f;
          out[k] = srgb_byte(v + behind);
        }
      }
  });
  return img;
}

Rgba8Image depth_view(const Frame& f) {
  Rgba8Image img = blank(f.width, f.height);
  float zmin = std::numeric_limits<float>::infinity(), zmax = -zmin;
  for (float z : f.z) {
    if (!std::isfinite(z)) continue;
    zmin = std::min(zmin, z);
    zmax = std::max(zmax, z);
  }
  for (std::size_t i = 0; i < f.z.size(); ++i) {
    const float z = f.z[i];
    if (!std::isfinite(z)) continue;  // empty: black
    const float t = zmax > zmin ? (z - zmin) / (zmax - zmin) : 0.0f;  // 0 nearest, 1 farthest
    const std::uint8_t g = to_byte(1.0f - (1.0f - kDepthFar) * t);
    put(img, i, g, g, g);
  }
  return img;
}

Rgba8Image normal_view(const Frame& f) {
  Rgba8Image img = blank(f.width, f.height);
  const std::size_t n = f.pixel_count();
  for (std::size_t i = 0; i < n; ++i) {
    const float nx = f.normal[i], ny = f.normal[n + i], nz = f.normal[2 * n + i];
    if (nx == 0.0f && ny == 0.0f && nz == 0.0f) continue;  // empty: black
    put(img, i, to_byte(clamp01(nx * 0.5f + 0.5f)), to_byte(clamp01(ny * 0.5f + 0.5f)),
        to_byte(clamp01(nz * 0.5f + 0.5f)));
  }
  return img;
}

std::uint32_t mix(std::uint32_t h) {  // murmur3 finalizer: neighbouring ids get unrelated colours
  h ^= h >> 16;
  h *= 0x85ebca6bu;
  h ^= h >> 13;
  h *= 0xc2b2ae35u;
  h ^= h >> 16;
  return h;
}

Rgba8Image id_view(const Frame& f) {
  Rgba8Image img = blank(f.width, f.height);
  for (std::size_t i = 0; i < f.id.size(); ++i) {
    if (f.id[i] == kEmptyId) continue;  // empty: black
    const std::uint32_t h = mix(f.id[i] + 1);
    auto channel = [&](int shift) { return std::uint8_t(64 + ((h >> shift) & 0xffu) * 191u / 255u); };  // never dark
    put(img, i, channel(0), channel(8), channel(16));
  }
  return img;
}

Rgba8Image view_of(const Frame& f, std::size_t index, const PreviewOptions& o) {
  if (f.width <= 0 || f.height <= 0)
    throw std::invalid_argument("preview: part " + std::to_string(index) + " is empty");
  switch (o.view) {
    case PreviewView::color:
      if (!f.rgba.empty() || f.rgba_half.empty()) {  // float colour (device-packed halves read as they are)
        need(f, index, f.rgba.size(), 4, "rgba");
        const float* c = f.rgba.data();
        return color_view(f.width, f.height, [c](std::size_t i) { return c[i]; }, o.exposure);
      } else {
        need(f, index, f.rgba_half.size(), 4, "rgba");
        return color_view_half(f.width, f.height, f.rgba_half.data(), o.exposure);
      }
    case PreviewView::depth:
      need(f, index, f.z.size(), 1, "z");
      return depth_view(f);
    case PreviewView::normal:
      need(f, index, f.normal.size(), 3, "n");
      return normal_view(f);
    case PreviewView::id:
      need(f, index, f.id.size(), 1, "id");
      return id_view(f);
  }
  throw std::invalid_argument("preview: unknown view");
}

// ---- PNG ----

constexpr int kPngLevel = 1;  // libdeflate level: the size of libpng's defaults at a seventh of the time (docs/opencl.md)

void put_u32(std::vector<std::uint8_t>& out, std::uint32_t v) {  // PNG integers are big-endian
  for (int s = 24; s >= 0; s -= 8) out.push_back(std::uint8_t((v >> s) & 0xffu));
}

// One chunk: length, type, data, CRC-32 of type and data.
void put_chunk(std::vector<std::uint8_t>& out, const char* type, const std::uint8_t* data, std::size_t n) {
  put_u32(out, std::uint32_t(n));
  const std::size_t at = out.size();
  out.insert(out.end(), type, type + 4);
  if (n) out.insert(out.end(), data, data + n);
  put_u32(out, std::uint32_t(libdeflate_crc32(0, out.data() + at, 4 + n)));
}

// One image for encode_rows: `channels` samples of `bit_depth` 8 or 16 per pixel; row(y, dst)
// writes row y's bytes as the PNG stores them (16-bit samples big-endian).
struct PngRows {
  int width = 0, height = 0, bit_depth = 8, channels = 4;
  std::function<void(int, std::uint8_t*)> row;
  bool srgb = true;  // write the sRGB chunk (colour); not for data images (depth, labels)
};

std::vector<std::uint8_t> encode_rows(const PngRows& img) {
  const std::size_t bpp = std::size_t(img.channels) * std::size_t(img.bit_depth / 8);  // filter distance
  const std::size_t row_bytes = bpp * std::size_t(img.width), stride = row_bytes + 1;
  // Filter "sub" on every row (each byte minus the same byte of the pixel to its left), in
  // parallel: of the filters measured on rendered previews it gave the smallest files at level 1.
  std::vector<std::uint8_t> filtered(stride * std::size_t(img.height));
  parallel_rows(img.height, std::size_t(img.width) * std::size_t(img.height), [&](int y0, int y1) {
    std::vector<std::uint8_t> raw(row_bytes);
    for (int y = y0; y < y1; ++y) {
      img.row(y, raw.data());
      std::uint8_t* d = &filtered[std::size_t(y) * stride];
      d[0] = 1;  // sub
      for (std::size_t x = 0; x < row_bytes; ++x) d[1 + x] = std::uint8_t(raw[x] - (x >= bpp ? raw[x - bpp] : 0));
    }
  });
  struct Compressor {
    libdeflate_compressor* c = libdeflate_alloc_compressor(kPngLevel);
    ~Compressor() { libdeflate_free_compressor(c); }
  } z;
  if (!z.c) throw std::bad_alloc();
  std::vector<std::uint8_t> idat(libdeflate_zlib_compress_bound(z.c, filtered.size()));
  idat.resize(libdeflate_zlib_compress(z.c, filtered.data(), filtered.size(), idat.data(), idat.size()));
  if (idat.empty()) throw std::runtime_error("PNG: libdeflate could not compress the image");

  std::vector<std::uint8_t> out;
  out.reserve(idat.size() + 128);
  const std::uint8_t signature[8] = {0x89, 'P', 'N', 'G', 0x0d, 0x0a, 0x1a, 0x0a};
  out.insert(out.end(), signature, signature + 8);
  std::vector<std::uint8_t> ihdr;
  put_u32(ihdr, std::uint32_t(img.width));
  put_u32(ihdr, std::uint32_t(img.height));
  const std::uint8_t colour_type = img.channels == 4 ? 6 : img.channels == 3 ? 2 : 0;  // RGBA, RGB, grey
  ihdr.insert(ihdr.end(), {std::uint8_t(img.bit_depth), colour_type, 0, 0, 0});  // deflate, adaptive filters, no interlace
  put_chunk(out, "IHDR", ihdr.data(), ihdr.size());
  if (img.srgb) {
    const std::uint8_t perceptual = 0;
    put_chunk(out, "sRGB", &perceptual, 1);
  }
  constexpr std::size_t kMaxChunk = std::size_t(1) << 30;  // a chunk's length is below 2^31
  for (std::size_t at = 0; at < idat.size(); at += kMaxChunk)
    put_chunk(out, "IDAT", idat.data() + at, std::min(kMaxChunk, idat.size() - at));
  put_chunk(out, "IEND", nullptr, 0);
  return out;
}

void check_size(int width, int height, std::size_t have, std::size_t per_pixel) {
  if (width <= 0 || height <= 0)
    throw std::invalid_argument("PNG: image size " + std::to_string(width) + "x" + std::to_string(height) +
                                " is not positive");
  if (have != std::size_t(width) * std::size_t(height) * per_pixel)
    throw std::invalid_argument("PNG: pixel buffer holds " + std::to_string(have) + " values, expected width*height*" +
                                std::to_string(per_pixel));
}

}  // namespace

float linear_to_srgb(float linear) {
  if (!(linear > 0.0f)) return 0.0f;  // also NaN
  if (linear >= 1.0f) return 1.0f;
  const double l = linear;
  // IEC 61966-2-1: 12.92 L for L <= 0.0031308, else 1.055 L^(1/2.4) - 0.055.
  return float(l <= 0.0031308 ? 12.92 * l : 1.055 * std::pow(l, 1.0 / 2.4) - 0.055);
}

std::uint8_t srgb_byte(float v) {
  if (!(v > 0.0f)) return 0;  // also NaN
  if (v >= 1.0f) return 255;
  const SrgbTables& t = srgb_tables();
  const std::uint32_t u = float_bits(v);
  int b = t.start[u >> 16];
  while (b < 255 && u >= t.thresholds[std::size_t(b) + 1]) ++b;
  return std::uint8_t(b);
}

PreviewView preview_view_from_name(const std::string& name) {
  if (name == "color") return PreviewView::color;
  if (name == "depth") return PreviewView::depth;
  if (name == "normal") return PreviewView::normal;
  if (name == "id") return PreviewView::id;
  throw std::invalid_argument("preview: unknown view \"" + name + "\" (expected color, depth, normal or id)");
}

Rgba8Image make_preview(const std::vector<Frame>& frames, const PreviewOptions& o) {
  if (frames.empty()) throw std::invalid_argument("preview: the file has no parts");
  if (!std::isfinite(o.exposure) || std::abs(o.exposure) > 64)
    throw std::invalid_argument("preview: exposure must be finite and within [-64, 64]");
  if (o.sheet_columns < 0) throw std::invalid_argument("preview: sheet columns must be >= 0");
  if (o.sheet_columns == 0) {
    if (o.part < 0 || std::size_t(o.part) >= frames.size())
      throw std::invalid_argument("preview: part " + std::to_string(o.part) + " out of range (the file has " +
                                  std::to_string(frames.size()) + " part" + (frames.size() == 1 ? ")" : "s)"));
    return view_of(frames[std::size_t(o.part)], std::size_t(o.part), o);
  }

  // Contact sheet: every frame, row by row.
  const std::size_t count = frames.size();
  const std::size_t cols = std::min(std::size_t(o.sheet_columns), count);
  const std::size_t rows = (count + cols - 1) / cols;
  std::uint64_t cell_w = 0, cell_h = 0;
  for (const Frame& f : frames) {
    cell_w = std::max<std::uint64_t>(cell_w, std::uint64_t(std::max(f.width, 0)));
    cell_h = std::max<std::uint64_t>(cell_h, std::uint64_t(std::max(f.height, 0)));
  }
  const std::uint64_t sheet_w = cols * cell_w + (cols - 1) * kSheetGap;
  const std::uint64_t sheet_h = rows * cell_h + (rows - 1) * kSheetGap;
  if (sheet_w > std::uint64_t(std::numeric_limits<int>::max()) ||
      sheet_h > std::uint64_t(std::numeric_limits<int>::max()) || sheet_w * sheet_h * 4 > kMaxPreviewBytes)
    throw std::invalid_argument("preview: contact sheet of " + std::to_string(sheet_w) + "x" + std::to_string(sheet_h) +
                                " pixels is too large");
  Rgba8Image sheet = blank(int(sheet_w), int(sheet_h));
  for (std::size_t i = 0; i < sheet.pixels.size(); i += 4)
    sheet.pixels[i] = sheet.pixels[i + 1] = sheet.pixels[i + 2] = kSheetBackground;
  for (std::size_t k = 0; k < count; ++k) {
    const Rgba8Image cell = view_of(frames[k], k, o);
    const std::size_t x0 = (k % cols) * std::size_t(cell_w + kSheetGap);
    const std::size_t y0 = (k / cols) * std::size_t(cell_h + kSheetGap);
    for (int y = 0; y < cell.height; ++y)
      std::memcpy(&sheet.pixels[((y0 + std::size_t(y)) * std::size_t(sheet_w) + x0) * 4],
                  &cell.pixels[std::size_t(y) * std::size_t(cell.width) * 4], std::size_t(cell.width) * 4);
  }
  return sheet;
}

namespace {

std::vector<std::uint8_t> encode_rgba8(const Rgba8Image& image, bool srgb_chunk, bool alpha) {
  check_size(image.width, image.height, image.pixels.size(), 4);
  PngRows rows;
  rows.width = image.width;
  rows.height = image.height;
  rows.srgb = srgb_chunk;
  rows.channels = alpha ? 4 : 3;
  const std::size_t w = std::size_t(image.width);
  const std::uint8_t* px = image.pixels.data();
  if (alpha)
    rows.row = [px, w](int y, std::uint8_t* dst) { std::memcpy(dst, px + std::size_t(y) * w * 4, 4 * w); };
  else
    rows.row = [px, w](int y, std::uint8_t* dst) {
      const std::uint8_t* src = px + std::size_t(y) * w * 4;
      for (std::size_t x = 0; x < w; ++x) std::memcpy(dst + 3 * x, src + 4 * x, 3);
    };
  return encode_rows(rows);
}

}  // namespace

std::vector<std::uint8_t> encode_png(const Rgba8Image& image, bool srgb_chunk) {
  return encode_rgba8(image, srgb_chunk, true);
}

std::vector<std::uint8_t> encode_preview_png(const Rgba8Image& image) { return encode_rgba8(image, true, false); }

std::vector<std::uint8_t> encode_png_gray16(int width, int height, const std::vector<std::uint16_t>& pixels) {
  check_size(width, height, pixels.size(), 1);
  PngRows rows;
  rows.width = width;
  rows.height = height;
  rows.bit_depth = 16;
  rows.channels = 1;
  rows.srgb = false;
  const std::size_t w = std::size_t(width);
  const std::uint16_t* px = pixels.data();
  rows.row = [px, w](int y, std::uint8_t* dst) {
    for (std::size_t x = 0; x < w; ++x) {
      const std::uint16_t v = px[std::size_t(y) * w + x];
      dst[2 * x] = std::uint8_t(v >> 8);
      dst[2 * x + 1] = std::uint8_t(v & 0xffu);
    }
  };
  return encode_rows(rows);
}

void write_png_file(const std::string& path, const Rgba8Image& image) {
  const std::vector<std::uint8_t> bytes = encode_png(image);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw std::runtime_error("PNG: cannot create " + path + ": " + std::strerror(errno));
  out.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
  out.close();
  if (!out) throw std::runtime_error("PNG: writing " + path + " failed");
}

}  // namespace clshade
