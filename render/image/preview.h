// Tone-mapped previews a person looks at: sRGB PNGs of colour (2^EV, clamped), depth views and
// contact sheets of a batch; PNG written by clshade with libdeflate (libpng decodes, image_decode.cpp).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "render/image/frame.h"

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

// The picture of one frame (`part`) or a contact sheet, fully opaque:
// color: RGB * 2^exposure composited over a neutral grey checker (EXR colour is premultiplied by A:
//        out = C + (1 - A) * checker), clamped to [0, 1], sRGB-encoded;
// depth: finite Z normalized per frame, nearest = white, farthest = dark grey (0.2), empty = black;
// normal: n * 0.5 + 0.5 per component, empty (n = 0) = black; id: a hashed colour per id, empty = black.
// A sheet has min(sheet_columns, frames) columns of cells as large as the largest frame, frames in
// order, row by row, kSheetGap pixels of dark grey between cells. Throws std::invalid_argument
// (bad option, missing channel) naming the part and the channels it has.
Rgba8Image make_preview(const std::vector<Frame>& frames, const PreviewOptions& options);
constexpr int kSheetGap = 4;

// PNG (8-bit RGBA, with the sRGB chunk unless srgb_chunk is false) in memory: rows filtered
// "sub", one zlib stream from libdeflate (level kPngLevel in preview.cpp).
std::vector<std::uint8_t> encode_png(const Rgba8Image& image, bool srgb_chunk = true);
// A preview (make_preview's images are opaque) as an 8-bit RGB PNG with the sRGB chunk: A is not
// stored (readers give 255), a quarter fewer bytes to filter and compress.
// write_png_file writes encode_png(image) to a path.
std::vector<std::uint8_t> encode_preview_png(const Rgba8Image& image);
// 16-bit greyscale PNG (no colour chunk): data images such as depth in millimetres.
std::vector<std::uint8_t> encode_png_gray16(int width, int height, const std::vector<std::uint16_t>& pixels);
void write_png_file(const std::string& path, const Rgba8Image& image);
float linear_to_srgb(float linear);  // IEC 61966-2-1, input clamped to [0, 1]
// The byte of a linear value: round(255 * linear_to_srgb(v)), bit for bit, from a threshold table
// (no pow per value); NaN and v <= 0 give 0, v >= 1 gives 255.
std::uint8_t srgb_byte(float linear);

// "color", "depth", "normal", "id" -> the view; throws std::invalid_argument for other names.
PreviewView preview_view_from_name(const std::string& name);

}  // namespace clshade
