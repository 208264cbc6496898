// Previews a person looks at: exposure + sRGB colour over a checker, depth / normal / id views,
// contact sheets, and PNG encoding in memory with libpng (png_set_write_fn, setjmp error path).
#include "render/image/preview.h"

#include <png.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>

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

Rgba8Image color_view(const Frame& f, double exposure) {
  Rgba8Image img = blank(f.width, f.height);
  const std::size_t n = f.pixel_count();
  const float scale = float(std::exp2(exposure));
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x) {
      const std::size_t i = std::size_t(y) * std::size_t(f.width) + std::size_t(x);
      const bool light = ((x / kCheckerSize) + (y / kCheckerSize)) % 2 == 0;
      const float behind = (1.0f - clamp01(f.rgba[3 * n + i])) * (light ? kCheckerLight : kCheckerDark);
      std::uint8_t c[3];
      for (int k = 0; k < 3; ++k) {
        float v = f.rgba[std::size_t(k) * n + i] * scale;  // exposure
        if (std::isnan(v)) v = 0.0f;
        c[k] = to_byte(linear_to_srgb(v + behind));  // "over" with premultiplied colour, then encode
      }
      put(img, i, c[0], c[1], c[2]);
    }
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

Rgba8Image view_of(const Frame& packed, std::size_t index, const PreviewOptions& o) {
  // Device-packed half colour is widened on a copy (only for the colour view; the others do not
  // read it).
  std::optional<Frame> widened;
  const Frame& f = o.view == PreviewView::color ? float_rgba_of(packed, widened) : packed;
  if (f.width <= 0 || f.height <= 0)
    throw std::invalid_argument("preview: part " + std::to_string(index) + " is empty");
  switch (o.view) {
    case PreviewView::color:
      need(f, index, f.rgba.size(), 4, "rgba");
      return color_view(f, o.exposure);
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

struct PngState {
  std::vector<std::uint8_t>* out = nullptr;
  bool out_of_memory = false;
  char error[256] = {};
};

void png_write_bytes(png_structp png, png_bytep data, png_size_t length) {
  auto* state = static_cast<PngState*>(png_get_io_ptr(png));
  try {
    state->out->insert(state->out->end(), data, data + length);
  } catch (const std::bad_alloc&) {
    state->out_of_memory = true;
  }
  if (state->out_of_memory) png_error(png, "out of memory");
}

void png_flush_bytes(png_structp) {}

void png_on_error(png_structp png, png_const_charp message) {
  auto* state = static_cast<PngState*>(png_get_error_ptr(png));
  std::snprintf(state->error, sizeof state->error, "%s", message);
  png_longjmp(png, 1);
}

void png_on_warning(png_structp, png_const_charp) {}

// One image for png_write_all: rows of `row_bytes`, `bit_depth` 8 or 16 (16-bit samples in host order).
struct PngRows {
  int width = 0, height = 0, bit_depth = 8, color_type = PNG_COLOR_TYPE_RGBA;
  const std::uint8_t* data = nullptr;
  std::size_t row_bytes = 0;
  bool srgb = true;  // write the sRGB chunk (colour); not for data images (depth, labels)
};

// Every libpng call that may long-jump lives here; no object with a destructor is in scope.
bool png_write_all(png_structp png, png_infop info, const PngRows& img) {
  if (setjmp(png_jmpbuf(png))) return false;
  png_set_IHDR(png, info, png_uint_32(img.width), png_uint_32(img.height), img.bit_depth, img.color_type,
               PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  if (img.srgb) png_set_sRGB(png, info, PNG_sRGB_INTENT_PERCEPTUAL);
  png_write_info(png, info);
  if (img.bit_depth == 16) {
    const std::uint16_t probe = 1;
    std::uint8_t first;
    std::memcpy(&first, &probe, 1);
    if (first == 1) png_set_swap(png);  // PNG stores 16-bit samples big-endian
  }
  for (int y = 0; y < img.height; ++y) png_write_row(png, img.data + std::size_t(y) * img.row_bytes);
  png_write_end(png, info);
  return true;
}

std::vector<std::uint8_t> encode_rows(const PngRows& rows) {
  std::vector<std::uint8_t> out;
  PngState state;
  state.out = &out;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &state, png_on_error, png_on_warning);
  if (!png) throw std::runtime_error("PNG: cannot create the libpng writer");
  png_infop info = png_create_info_struct(png);
  if (!info) {
    png_destroy_write_struct(&png, nullptr);
    throw std::runtime_error("PNG: cannot create the libpng info struct");
  }
  png_set_write_fn(png, &state, png_write_bytes, png_flush_bytes);
  const bool ok = png_write_all(png, info, rows);
  png_destroy_write_struct(&png, &info);
  if (state.out_of_memory) throw std::bad_alloc();
  if (!ok) throw std::runtime_error(std::string("PNG: encoding failed: ") + state.error);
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

std::vector<std::uint8_t> encode_png(const Rgba8Image& image, bool srgb_chunk) {
  check_size(image.width, image.height, image.pixels.size(), 4);
  PngRows rows;
  rows.width = image.width;
  rows.height = image.height;
  rows.data = image.pixels.data();
  rows.row_bytes = std::size_t(image.width) * 4;
  rows.srgb = srgb_chunk;
  return encode_rows(rows);
}

std::vector<std::uint8_t> encode_png_gray16(int width, int height, const std::vector<std::uint16_t>& pixels) {
  check_size(width, height, pixels.size(), 1);
  PngRows rows;
  rows.width = width;
  rows.height = height;
  rows.bit_depth = 16;
  rows.color_type = PNG_COLOR_TYPE_GRAY;
  rows.data = reinterpret_cast<const std::uint8_t*>(pixels.data());
  rows.row_bytes = std::size_t(width) * 2;
  rows.srgb = false;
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
