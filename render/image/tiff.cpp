// Float TIFF encode/decode in memory through libtiff's client I/O (TIFFClientOpen over a byte vector).
// libtiff reports errors through global handlers: they are silenced here and every failure is a
// return code checked at each call.
#include "render/image/tiff.h"

#include <tiffio.h>

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <string>

namespace clshade {
namespace {

constexpr std::uint32_t kRowsPerStrip = 64;

struct MemFile {
  std::vector<std::uint8_t>* out = nullptr;  // writing
  const std::vector<std::uint8_t>* in = nullptr;  // reading
  std::uint64_t pos = 0;
};

tmsize_t mem_read(thandle_t h, void* buf, tmsize_t size) {
  auto* f = static_cast<MemFile*>(h);
  const std::vector<std::uint8_t>& data = f->in ? *f->in : *f->out;
  if (size <= 0 || f->pos >= data.size()) return 0;
  const std::uint64_t n = std::min<std::uint64_t>(std::uint64_t(size), data.size() - f->pos);
  std::memcpy(buf, data.data() + f->pos, n);
  f->pos += n;
  return tmsize_t(n);
}

tmsize_t mem_write(thandle_t h, void* buf, tmsize_t size) {
  auto* f = static_cast<MemFile*>(h);
  if (!f->out || size < 0) return -1;
  const std::uint64_t end = f->pos + std::uint64_t(size);
  if (end > f->out->size()) f->out->resize(end);
  std::memcpy(f->out->data() + f->pos, buf, std::size_t(size));
  f->pos = end;
  return size;
}

toff_t mem_seek(thandle_t h, toff_t off, int whence) {
  auto* f = static_cast<MemFile*>(h);
  const std::uint64_t size = f->in ? f->in->size() : f->out->size();
  std::uint64_t base = whence == SEEK_CUR ? f->pos : whence == SEEK_END ? size : 0;
  f->pos = base + off;
  return f->pos;
}

int mem_close(thandle_t) { return 0; }
toff_t mem_size(thandle_t h) {
  auto* f = static_cast<MemFile*>(h);
  return f->in ? f->in->size() : f->out->size();
}
int mem_map(thandle_t, void**, toff_t*) { return 0; }
void mem_unmap(thandle_t, void*, toff_t) {}

void quiet(const char*, const char*, va_list) {}

struct Silence {  // libtiff's default handlers print to stderr; a server must not
  TIFFErrorHandler e = TIFFSetErrorHandler(quiet);
  TIFFErrorHandler w = TIFFSetWarningHandler(quiet);
  ~Silence() {
    TIFFSetErrorHandler(e);
    TIFFSetWarningHandler(w);
  }
};

}  // namespace

std::vector<std::uint8_t> encode_tiff_float(int width, int height, const float* pixels) {
  if (width <= 0 || height <= 0) throw std::invalid_argument("TIFF: image size must be positive");
  Silence silence;
  std::vector<std::uint8_t> out;
  MemFile mf;
  mf.out = &out;
  TIFF* tif = TIFFClientOpen("depth.tiff", "w", &mf, mem_read, mem_write, mem_seek, mem_close, mem_size, mem_map,
                             mem_unmap);
  if (!tif) throw std::runtime_error("TIFF: cannot open the libtiff writer");
  bool ok = TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, std::uint32_t(width)) &&
            TIFFSetField(tif, TIFFTAG_IMAGELENGTH, std::uint32_t(height)) &&
            TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, 1) && TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, 32) &&
            TIFFSetField(tif, TIFFTAG_SAMPLEFORMAT, SAMPLEFORMAT_IEEEFP) &&
            TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK) &&
            TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG) &&
            TIFFSetField(tif, TIFFTAG_ORIENTATION, ORIENTATION_TOPLEFT) &&
            TIFFSetField(tif, TIFFTAG_COMPRESSION, COMPRESSION_NONE) &&
            TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, kRowsPerStrip);
  for (int y = 0; ok && y < height; ++y)
    ok = TIFFWriteScanline(tif, const_cast<float*>(pixels + std::size_t(y) * std::size_t(width)), std::uint32_t(y), 0) ==
         1;
  ok = ok && TIFFWriteDirectory(tif);
  TIFFClose(tif);
  if (!ok) throw std::runtime_error("TIFF: encoding failed");
  return out;
}

std::vector<float> decode_tiff_float(const std::vector<std::uint8_t>& bytes, int* width, int* height) {
  Silence silence;
  MemFile mf;
  mf.in = &bytes;
  TIFF* tif = TIFFClientOpen("depth.tiff", "r", &mf, mem_read, mem_write, mem_seek, mem_close, mem_size, mem_map,
                             mem_unmap);
  if (!tif) throw std::runtime_error("TIFF: not a TIFF file");
  std::uint32_t w = 0, h = 0;
  std::uint16_t spp = 0, bps = 0, fmt = 0;
  const bool ok = TIFFGetField(tif, TIFFTAG_IMAGEWIDTH, &w) && TIFFGetField(tif, TIFFTAG_IMAGELENGTH, &h) &&
                  TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLESPERPIXEL, &spp) &&
                  TIFFGetFieldDefaulted(tif, TIFFTAG_BITSPERSAMPLE, &bps) &&
                  TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLEFORMAT, &fmt);
  if (!ok || spp != 1 || bps != 32 || fmt != SAMPLEFORMAT_IEEEFP || w == 0 || h == 0 || w > 65536 || h > 65536) {
    TIFFClose(tif);
    throw std::runtime_error("TIFF: not a single-channel 32-bit float image");
  }
  std::vector<float> px(std::size_t(w) * h);
  for (std::uint32_t y = 0; y < h; ++y)
    if (TIFFReadScanline(tif, px.data() + std::size_t(y) * w, y, 0) != 1) {
      TIFFClose(tif);
      throw std::runtime_error("TIFF: reading row " + std::to_string(y) + " failed");
    }
  TIFFClose(tif);
  *width = int(w);
  *height = int(h);
  return px;
}

}  // namespace clshade
