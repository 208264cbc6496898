// EXR ZIP / ZIPS chunks compressed on a few threads with libdeflate (see exr_zip.h). The transform
// is the one the OpenEXR file layout specifies for ZIP: split the packed bytes into those at even
// and at odd offsets (even first), replace each byte after the first by (byte - previous + 128)
// mod 256, then compress as a zlib stream (RFC 1950: header, deflate data, Adler-32).
#include "render/image/exr_zip.h"

#include <Imath/half.h>
#include <libdeflate.h>

#include <algorithm>
#include <atomic>
#include <cstring>
#include <exception>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <system_error>
#include <thread>

namespace clshade::exr_zip {
namespace {

std::size_t sample_bytes(Sample s) { return s == Sample::half_from_float || s == Sample::half_bits ? 2 : 4; }

std::size_t line_bytes(const PartSource& part) {
  std::size_t n = 0;
  for (const auto& c : part.channels) n += sample_bytes(c.sample) * std::size_t(part.width);
  return n;
}

std::uint16_t half_sample(const ChannelSource& c, std::size_t i) {
  if (c.sample == Sample::half_bits) return static_cast<const std::uint16_t*>(c.plane)[i];
  return Imath::half(static_cast<const float*>(c.plane)[i]).bits();  // the rounding OpenEXR's own path uses
}

std::uint32_t word_sample(const ChannelSource& c, std::size_t i) {
  std::uint32_t v;
  std::memcpy(&v, static_cast<const std::uint8_t*>(c.plane) + 4 * i, 4);  // float or uint32 bits
  return v;
}

// One line of one channel, split: the low byte of each 16-bit sample (bytes 0 and 2 of a 32-bit
// one) to `even`, the high byte (bytes 1 and 3) to `odd`. Returns how many bytes each side got.
std::size_t split_line(const ChannelSource& c, std::size_t row, std::size_t w, std::uint8_t* __restrict even,
                       std::uint8_t* __restrict odd) {
  switch (c.sample) {
    case Sample::half_bits: {
      const std::uint16_t* __restrict src = static_cast<const std::uint16_t*>(c.plane) + row;
      for (std::size_t x = 0; x < w; ++x) {
        even[x] = std::uint8_t(src[x] & 0xffu);
        odd[x] = std::uint8_t(src[x] >> 8);
      }
      return w;
    }
    case Sample::half_from_float: {
      const float* src = static_cast<const float*>(c.plane) + row;
      for (std::size_t x = 0; x < w; ++x) {
        const std::uint16_t h = Imath::half(src[x]).bits();
        even[x] = std::uint8_t(h & 0xffu);
        odd[x] = std::uint8_t(h >> 8);
      }
      return w;
    }
    default: {
      const std::uint8_t* __restrict src = static_cast<const std::uint8_t*>(c.plane) + 4 * row;
      for (std::size_t x = 0; x < w; ++x) {
        std::uint32_t v;
        std::memcpy(&v, src + 4 * x, 4);
        even[2 * x] = std::uint8_t(v & 0xffu);
        odd[2 * x] = std::uint8_t((v >> 8) & 0xffu);
        even[2 * x + 1] = std::uint8_t((v >> 16) & 0xffu);
        odd[2 * x + 1] = std::uint8_t(v >> 24);
      }
      return 2 * w;
    }
  }
}

// Lines [y0, y1) packed as the file stores them, little-endian, bytes at even offsets to `even`
// and at odd offsets to `odd` (every sample is 2 or 4 bytes, so each starts at an even offset).
void pack_split(const PartSource& part, int y0, int y1, std::uint8_t* even, std::uint8_t* odd) {
  const std::size_t w = std::size_t(part.width);
  for (int y = y0; y < y1; ++y)
    for (const auto& c : part.channels) {
      const std::size_t k = split_line(c, std::size_t(y) * w, w, even, odd);
      even += k;
      odd += k;
    }
}

// The spec's predictor: p[0] = t[0], p[i] = t[i] - t[i-1] + 128 (mod 256).
void predict(const std::uint8_t* __restrict t, std::uint8_t* __restrict p, std::size_t n) {
  if (n == 0) return;
  p[0] = t[0];
  for (std::size_t i = 1; i < n; ++i) p[i] = std::uint8_t(t[i] - t[i - 1] + 128u);
}

struct Compressor {
  explicit Compressor(int level) : c(libdeflate_alloc_compressor(level)) {
    if (!c) throw std::runtime_error("EXR: libdeflate_alloc_compressor(" + std::to_string(level) + ") failed");
  }
  ~Compressor() { libdeflate_free_compressor(c); }
  Compressor(const Compressor&) = delete;
  Compressor& operator=(const Compressor&) = delete;
  libdeflate_compressor* c;
};

// Per-thread scratch, reused across the chunks a thread takes.
struct Scratch {
  explicit Scratch(int level) : compressor(level) {}
  Compressor compressor;
  std::vector<std::uint8_t> split, predicted, out;
};

std::vector<std::uint8_t> compress_chunk(Scratch& s, const PartSource& part, int lines_per_chunk, int chunk) {
  const int y0 = chunk * lines_per_chunk, y1 = std::min(part.height, y0 + lines_per_chunk);
  const std::size_t n = line_bytes(part) * std::size_t(y1 - y0);  // always even
  s.split.resize(n);
  s.predicted.resize(n);
  s.out.resize(n);
  pack_split(part, y0, y1, s.split.data(), s.split.data() + n / 2);
  predict(s.split.data(), s.predicted.data(), n);
  const std::uint8_t* p = s.predicted.data();
  // Room for n - 1 bytes only: a stream that does not come out smaller than the data is not used
  // (libdeflate returns 0), and the chunk holds the packed bytes, which readers take as uncompressed.
  const std::size_t z = n > 1 ? libdeflate_zlib_compress(s.compressor.c, p, n, s.out.data(), n - 1) : 0;
  if (z == 0) return pack_chunk(part, lines_per_chunk, chunk);
  return std::vector<std::uint8_t>(s.out.begin(), s.out.begin() + std::ptrdiff_t(z));
}

}  // namespace

int chunk_count(const PartSource& part, int lines_per_chunk) {
  return (part.height + lines_per_chunk - 1) / lines_per_chunk;
}

std::vector<std::uint8_t> pack_chunk(const PartSource& part, int lines_per_chunk, int chunk) {
  const int y0 = chunk * lines_per_chunk, y1 = std::min(part.height, y0 + lines_per_chunk);
  const std::size_t w = std::size_t(part.width);
  std::vector<std::uint8_t> bytes;
  bytes.reserve(line_bytes(part) * std::size_t(std::max(0, y1 - y0)));
  for (int y = y0; y < y1; ++y)
    for (const auto& c : part.channels)
      for (std::size_t x = 0; x < w; ++x) {
        const std::size_t i = std::size_t(y) * w + x;
        if (sample_bytes(c.sample) == 2) {
          const std::uint16_t h = half_sample(c, i);
          bytes.push_back(std::uint8_t(h & 0xffu));
          bytes.push_back(std::uint8_t(h >> 8));
        } else {
          const std::uint32_t v = word_sample(c, i);
          for (int b = 0; b < 4; ++b) bytes.push_back(std::uint8_t((v >> (8 * b)) & 0xffu));
        }
      }
  return bytes;
}

std::vector<std::vector<std::vector<std::uint8_t>>> compress_parts(const std::vector<PartSource>& parts,
                                                                  int lines_per_chunk, int level, int threads) {
  if (lines_per_chunk != kZipLines && lines_per_chunk != kZipsLines)
    throw std::invalid_argument("EXR: ZIP chunks hold 16 lines and ZIPS chunks 1");
  if (level < 1 || level > 12) throw std::invalid_argument("EXR: zip level must be 1..12");
  std::vector<std::vector<std::vector<std::uint8_t>>> out(parts.size());
  std::vector<std::pair<std::size_t, int>> items;  // (part, chunk), in file order
  for (std::size_t p = 0; p < parts.size(); ++p) {
    out[p].resize(std::size_t(chunk_count(parts[p], lines_per_chunk)));
    for (int c = 0; c < chunk_count(parts[p], lines_per_chunk); ++c) items.emplace_back(p, c);
  }
  std::atomic<std::size_t> next{0};
  std::exception_ptr failure;
  std::mutex failure_mutex;
  auto work = [&] {
    try {
      Scratch scratch(level);
      for (std::size_t i; (i = next.fetch_add(1)) < items.size();) {
        const auto [p, c] = items[i];
        out[p][std::size_t(c)] = compress_chunk(scratch, parts[p], lines_per_chunk, c);
      }
    } catch (...) {
      std::lock_guard<std::mutex> lock(failure_mutex);
      if (!failure) failure = std::current_exception();
      next = items.size();  // the others stop after their current chunk
    }
  };
  const std::size_t helpers = std::min(items.size(), std::size_t(std::max(1, threads))) - (items.empty() ? 0 : 1);
  std::vector<std::thread> pool;
  pool.reserve(helpers);
  for (std::size_t t = 0; t < helpers; ++t) {
    try {
      pool.emplace_back(work);
    } catch (const std::system_error&) {  // no more threads to be had: the ones started do the work
      break;
    }
  }
  work();  // the calling thread takes chunks too
  for (auto& t : pool) t.join();
  if (failure) std::rethrow_exception(failure);
  return out;
}

}  // namespace clshade::exr_zip
