// PNG and JPEG decoding from memory (libpng, libjpeg-turbo) into DecodedImage.
// Both libraries report errors through a callback that must not return; it longjmps back to a setjmp
// in png_run / jpeg_run. Those two functions hold no C++ object with a destructor (every vector lives
// in the caller's frame and is reached through a pointer), so the jump skips no destructor, and the
// caller frees the library's structs on every path. libjpeg warnings (a corrupt or short stream, which
// libjpeg would fill with grey) are made fatal the same way, as djpeg -strict does.
#include "render/image/image_decode.h"

#include <jpeglib.h>
#include <png.h>

#include <bit>
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <vector>

namespace clshade {
namespace {

constexpr int kMaxJpegScans = 500;  // progressive scans per JPEG (a "scan bomb" decodes forever)
constexpr std::size_t kPngChunkMax = 8u << 20;  // largest ancillary chunk libpng may allocate

// Refuses a size over the limits, before anything of that size is allocated.
void check_limits(const ImageInfo& info, const Limits& limits) {
  const char* fmt = image_format_name(info.format);
  if (info.width <= 0 || info.height <= 0)
    throw ImageError(fmt, "image size " + std::to_string(info.width) + "x" + std::to_string(info.height) +
                              " is empty");
  if (info.width > limits.max_texture_side || info.height > limits.max_texture_side)
    throw ImageError(fmt,
                     "image is " + std::to_string(info.width) + "x" + std::to_string(info.height) +
                         ", over the texture side limit of " + std::to_string(limits.max_texture_side),
                     true);
  const std::uint64_t bytes = std::uint64_t(info.width) * std::uint64_t(info.height) *
                              std::uint64_t(info.channels) * sizeof(std::uint16_t);
  if (bytes > limits.max_texture_decoded_bytes)
    throw ImageError(fmt,
                     "image is " + std::to_string(info.width) + "x" + std::to_string(info.height) + "x" +
                         std::to_string(info.channels) + " (" + std::to_string(bytes) +
                         " decoded bytes), over the limit of " + std::to_string(limits.max_texture_decoded_bytes),
                     true);
}

// ---- PNG ----------------------------------------------------------------------------------------

struct PngCtx {
  const std::uint8_t* data = nullptr;
  std::size_t size = 0, pos = 0;
  char error[256] = {};
};

void png_on_error(png_structp png, png_const_charp msg) {
  auto* c = static_cast<PngCtx*>(png_get_error_ptr(png));
  std::snprintf(c->error, sizeof c->error, "%s", msg ? msg : "unknown libpng error");
  png_longjmp(png, 1);
}

void png_on_warning(png_structp, png_const_charp) {}  // ancillary trouble (gAMA, iCCP, ...) is not fatal

void png_read_bytes(png_structp png, png_bytep out, png_size_t n) {
  auto* c = static_cast<PngCtx*>(png_get_io_ptr(png));
  if (n > c->size - c->pos) png_error(png, "file is truncated");
  std::memcpy(out, c->data + c->pos, n);
  c->pos += n;
}

struct PngJob {
  const Limits* limits = nullptr;
  bool header_only = false;
  ImageInfo info;
  DecodedImage* out = nullptr;
  std::vector<std::uint8_t>* buffer = nullptr;  // 8-bit samples (the whole image when interlaced, else one row)
  std::vector<png_bytep>* rows = nullptr;
};

// 0: done; 1: libpng error (message in the PngCtx). Header over the limits: throws (no libpng frame is
// on the stack then). Holds no object with a destructor (see the file comment).
int png_run(png_structp png, png_infop info, PngJob* job) {
  if (setjmp(png_jmpbuf(png))) return 1;
  png_read_info(png, info);
  const int bit_depth = png_get_bit_depth(png, info);
  const int color_type = png_get_color_type(png, info);
  const bool trns = png_get_valid(png, info, PNG_INFO_tRNS) != 0;
  int channels = 0;
  switch (color_type) {
    case PNG_COLOR_TYPE_GRAY: channels = trns ? 2 : 1; break;
    case PNG_COLOR_TYPE_GRAY_ALPHA: channels = 2; break;
    case PNG_COLOR_TYPE_RGB: channels = trns ? 4 : 3; break;
    case PNG_COLOR_TYPE_RGB_ALPHA: channels = 4; break;
    case PNG_COLOR_TYPE_PALETTE: channels = trns ? 4 : 3; break;
    default: png_error(png, "unknown colour type");
  }
  job->info.width = static_cast<int>(png_get_image_width(png, info));
  job->info.height = static_cast<int>(png_get_image_height(png, info));
  job->info.channels = channels;
  job->info.bits = bit_depth == 16 ? 16 : 8;
  check_limits(job->info, *job->limits);
  if (job->header_only) return 0;

  if (color_type == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(png);
  if (color_type == PNG_COLOR_TYPE_GRAY && bit_depth < 8) png_set_expand_gray_1_2_4_to_8(png);
  if (trns) png_set_tRNS_to_alpha(png);
  if (bit_depth == 16 && std::endian::native == std::endian::little) png_set_swap(png);
  const int passes = png_set_interlace_handling(png);
  png_read_update_info(png, info);
  const std::size_t w = std::size_t(job->info.width), h = std::size_t(job->info.height);
  const std::size_t row_samples = w * std::size_t(channels);
  const std::size_t sample_bytes = job->info.bits / 8;
  if (png_get_channels(png, info) != channels || png_get_rowbytes(png, info) != row_samples * sample_bytes)
    png_error(png, "unexpected row layout after expansion");

  DecodedImage& out = *job->out;
  out.width = job->info.width;
  out.height = job->info.height;
  out.channels = channels;
  out.bits = job->info.bits;
  out.samples.resize(row_samples * h);
  if (job->info.bits == 16) {  // rows straight into the samples (host byte order after png_set_swap)
    job->rows->resize(h);
    for (std::size_t y = 0; y < h; ++y)
      (*job->rows)[y] = reinterpret_cast<png_bytep>(out.samples.data() + y * row_samples);
    png_read_image(png, job->rows->data());
  } else if (passes > 1) {  // Adam7: every pass revisits every row, so the whole 8-bit image is held
    job->buffer->resize(row_samples * h);
    job->rows->resize(h);
    for (std::size_t y = 0; y < h; ++y) (*job->rows)[y] = job->buffer->data() + y * row_samples;
    png_read_image(png, job->rows->data());
    for (std::size_t i = 0; i < out.samples.size(); ++i) out.samples[i] = (*job->buffer)[i];
  } else {  // one 8-bit row at a time, widened into the samples
    job->buffer->resize(row_samples);
    for (std::size_t y = 0; y < h; ++y) {
      png_read_row(png, job->buffer->data(), nullptr);
      std::uint16_t* dst = out.samples.data() + y * row_samples;
      for (std::size_t i = 0; i < row_samples; ++i) dst[i] = (*job->buffer)[i];
    }
  }
  png_read_end(png, nullptr);  // the rest of the file: CRCs, a truncated tail
  return 0;
}

DecodedImage png_decode(std::span<const std::uint8_t> bytes, const Limits& limits, bool header_only,
                        ImageInfo* info) {
  PngCtx ctx;
  ctx.data = bytes.data();
  ctx.size = bytes.size();
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &ctx, png_on_error, png_on_warning);
  if (!png) throw std::bad_alloc();
  png_infop pinfo = png_create_info_struct(png);
  if (!pinfo) {
    png_destroy_read_struct(&png, nullptr, nullptr);
    throw std::bad_alloc();
  }
  struct Free {
    png_structp* png;
    png_infop* info;
    ~Free() { png_destroy_read_struct(png, info, nullptr); }
  } free_png{&png, &pinfo};
  png_set_read_fn(png, &ctx, png_read_bytes);
  // Our own side limits apply (check_limits); libpng's only stop what ours cannot see (huge chunks).
  png_set_user_limits(png, 0x7fffffffu, 0x7fffffffu);
  png_set_chunk_malloc_max(png, kPngChunkMax);
  png_set_crc_action(png, PNG_CRC_ERROR_QUIT, PNG_CRC_ERROR_QUIT);  // a damaged chunk of any kind is fatal

  DecodedImage out;
  std::vector<std::uint8_t> buffer;
  std::vector<png_bytep> rows;
  PngJob job;
  job.limits = &limits;
  job.header_only = header_only;
  job.info.format = ImageFormat::png;
  job.out = &out;
  job.buffer = &buffer;
  job.rows = &rows;
  if (png_run(png, pinfo, &job) != 0) throw ImageError("png", ctx.error);
  if (info) *info = job.info;
  return out;
}

// ---- JPEG ---------------------------------------------------------------------------------------

struct JpegErr {
  jpeg_error_mgr mgr;  // first member: libjpeg hands back a pointer to it
  std::jmp_buf jmp;
  char message[JMSG_LENGTH_MAX + 64];
};

[[noreturn]] void jpeg_on_error(j_common_ptr cinfo) {
  auto* e = reinterpret_cast<JpegErr*>(cinfo->err);
  (*cinfo->err->format_message)(cinfo, e->message);
  std::longjmp(e->jmp, 1);
}

void jpeg_on_message(j_common_ptr cinfo, int level) {
  if (level >= 0) return;  // trace messages
  auto* e = reinterpret_cast<JpegErr*>(cinfo->err);  // a warning: corrupt data, premature end of file
  (*cinfo->err->format_message)(cinfo, e->message);
  std::longjmp(e->jmp, 1);
}

struct JpegProgress {
  jpeg_progress_mgr mgr;  // first member
  JpegErr* err = nullptr;
};

void jpeg_on_progress(j_common_ptr cinfo) {
  auto* p = reinterpret_cast<JpegProgress*>(cinfo->progress);
  const auto* d = reinterpret_cast<j_decompress_ptr>(cinfo);
  if (d->input_scan_number > kMaxJpegScans) {
    std::snprintf(p->err->message, sizeof p->err->message, "more than %d progressive scans (the limit)",
                  kMaxJpegScans);
    std::longjmp(p->err->jmp, 1);
  }
}

struct JpegJob {
  std::span<const std::uint8_t> bytes;
  const Limits* limits = nullptr;
  bool header_only = false;
  bool created = false;
  bool cmyk = false;  // refused after the jump-free return
  ImageInfo info;
  DecodedImage* out = nullptr;
  std::vector<std::uint8_t>* row = nullptr;
};

// 0: done; 1: libjpeg error (message in the JpegErr); 2: CMYK/YCCK (refused by the caller). Header over
// the limits: throws before the decompressor is started. Holds no object with a destructor.
int jpeg_run(jpeg_decompress_struct* d, JpegErr* err, JpegProgress* progress, JpegJob* job) {
  if (setjmp(err->jmp)) return 1;
  jpeg_create_decompress(d);
  job->created = true;
  d->progress = &progress->mgr;
  jpeg_mem_src(d, job->bytes.data(), static_cast<unsigned long>(job->bytes.size()));
  jpeg_read_header(d, TRUE);
  int channels = 0;
  switch (d->jpeg_color_space) {
    case JCS_GRAYSCALE: channels = 1; d->out_color_space = JCS_GRAYSCALE; break;
    case JCS_YCbCr:
    case JCS_RGB: channels = 3; d->out_color_space = JCS_RGB; break;
    case JCS_CMYK:
    case JCS_YCCK: return 2;
    default:
      std::snprintf(err->message, sizeof err->message, "unsupported colour space with %d components",
                    d->num_components);
      return 1;
  }
  job->info.width = static_cast<int>(d->image_width);
  job->info.height = static_cast<int>(d->image_height);
  job->info.channels = channels;
  job->info.bits = 8;
  check_limits(job->info, *job->limits);
  if (job->header_only) return 0;
  // The coefficient buffer of a progressive file is about as large as the samples: bound it too.
  d->mem->max_memory_to_use = static_cast<long>(2 * job->limits->max_texture_decoded_bytes + (64u << 20));
  jpeg_start_decompress(d);
  if (d->output_components != channels || int(d->output_width) != job->info.width ||
      int(d->output_height) != job->info.height) {
    std::snprintf(err->message, sizeof err->message, "unexpected output layout");
    return 1;
  }
  DecodedImage& out = *job->out;
  out.width = job->info.width;
  out.height = job->info.height;
  out.channels = channels;
  out.bits = 8;
  const std::size_t row_samples = std::size_t(out.width) * std::size_t(channels);
  out.samples.resize(row_samples * std::size_t(out.height));
  job->row->resize(row_samples);
  while (d->output_scanline < d->output_height) {
    const std::size_t y = d->output_scanline;
    JSAMPROW row = job->row->data();
    if (jpeg_read_scanlines(d, &row, 1) != 1) {
      std::snprintf(err->message, sizeof err->message, "no data for row %zu", y);
      return 1;
    }
    std::uint16_t* dst = out.samples.data() + y * row_samples;
    for (std::size_t i = 0; i < row_samples; ++i) dst[i] = (*job->row)[i];
  }
  jpeg_finish_decompress(d);
  return 0;
}

DecodedImage jpeg_decode(std::span<const std::uint8_t> bytes, const Limits& limits, bool header_only,
                         ImageInfo* info) {
  jpeg_decompress_struct d{};
  JpegErr err{};
  d.err = jpeg_std_error(&err.mgr);
  err.mgr.error_exit = jpeg_on_error;
  err.mgr.emit_message = jpeg_on_message;
  JpegProgress progress{};
  progress.mgr.progress_monitor = jpeg_on_progress;
  progress.err = &err;
  DecodedImage out;
  std::vector<std::uint8_t> row;
  JpegJob job;
  job.bytes = bytes;
  job.limits = &limits;
  job.header_only = header_only;
  job.info.format = ImageFormat::jpeg;
  job.out = &out;
  job.row = &row;
  struct Free {
    jpeg_decompress_struct* d;
    const bool* created;
    ~Free() {
      if (*created) jpeg_destroy_decompress(d);
    }
  } free_jpeg{&d, &job.created};
  const int rc = jpeg_run(&d, &err, &progress, &job);
  if (rc == 2) throw ImageError("jpeg", "CMYK JPEGs are not supported (use RGB or greyscale)");
  if (rc != 0) throw ImageError("jpeg", err.message);
  if (info) *info = job.info;
  return out;
}

DecodedImage decode(std::span<const std::uint8_t> bytes, const Limits& limits, bool header_only, ImageInfo* info) {
  ImageFormat format;
  if (!image_format_sniff(bytes, &format)) {
    std::string head;
    for (std::size_t i = 0; i < bytes.size() && i < 8; ++i) {
      char hex[4];
      std::snprintf(hex, sizeof hex, "%02x", bytes[i]);
      head += (i ? " " : "") + std::string(hex);
    }
    throw ImageError("image", bytes.empty() ? "no bytes (expected a PNG or JPEG file)"
                                            : "not a PNG or JPEG file (starts with " + head + ")");
  }
  return format == ImageFormat::png ? png_decode(bytes, limits, header_only, info)
                                    : jpeg_decode(bytes, limits, header_only, info);
}

}  // namespace

const char* image_format_name(ImageFormat format) { return format == ImageFormat::png ? "png" : "jpeg"; }

bool image_format_sniff(std::span<const std::uint8_t> bytes, ImageFormat* out) {
  static constexpr std::uint8_t kPng[8] = {0x89, 'P', 'N', 'G', 0x0d, 0x0a, 0x1a, 0x0a};
  if (bytes.size() >= 8 && std::memcmp(bytes.data(), kPng, 8) == 0) {
    *out = ImageFormat::png;
    return true;
  }
  if (bytes.size() >= 3 && bytes[0] == 0xff && bytes[1] == 0xd8 && bytes[2] == 0xff) {
    *out = ImageFormat::jpeg;
    return true;
  }
  return false;
}

ImageInfo probe_image(std::span<const std::uint8_t> bytes, const Limits& limits) {
  ImageInfo info;
  decode(bytes, limits, true, &info);
  return info;
}

DecodedImage decode_image(std::span<const std::uint8_t> bytes, const Limits& limits) {
  return decode(bytes, limits, false, nullptr);
}

}  // namespace clshade
