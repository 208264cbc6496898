// EXR ZIP / ZIPS chunks compressed on a few threads with libdeflate (see exr_zip.h). The transform
// is the one the OpenEXR file layout specifies for ZIP: split the packed bytes into those at even
// and at odd offsets (even first), replace each byte after the first by (byte - previous + 128)
// mod 256, then compress as a zlib stream (RFC 1950: header, deflate data, Adler-32).
#include "render/image/exr_zip.h"

#include "render/cpu_time.h"

#include <Imath/half.h>
#include <libdeflate.h>
#ifndef CLSHADE_HAVE_ISAL
#define CLSHADE_HAVE_ISAL 0  // render/CMakeLists.txt sets it where libisal-dev was found
#endif
#if CLSHADE_HAVE_ISAL
#include <isa-l/igzip_lib.h>
#endif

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

// The byte work below goes 8 bytes at a time through 64-bit words (plain C++, no intrinsics: the
// same code on every ISA), which is what keeps it small beside libdeflate (bench/exr_bench.cpp's
// profile line). Words are read little-endian; a big-endian host takes the byte loops instead.
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
constexpr bool kWordPath = true;
#else
constexpr bool kWordPath = false;
#endif

std::uint64_t load64(const std::uint8_t* p) {
  std::uint64_t v;
  std::memcpy(&v, p, 8);
  return v;
}

// Bytes 0, 2, 4, 6 of x (little-endian lanes), in order, as the low 32 bits.
std::uint32_t even_bytes(std::uint64_t x) {
  x &= 0x00ff00ff00ff00ffull;
  x = (x | (x >> 8)) & 0x0000ffff0000ffffull;
  x = (x | (x >> 16)) & 0x00000000ffffffffull;
  return std::uint32_t(x);
}

// n bytes of little-endian samples (n even): those at even offsets to `even`, at odd offsets to `odd`.
void deinterleave(const std::uint8_t* __restrict src, std::size_t n, std::uint8_t* __restrict even,
                  std::uint8_t* __restrict odd) {
  std::size_t i = 0;
  if (kWordPath)
    for (; i + 8 <= n; i += 8) {
      const std::uint64_t x = load64(src + i);
      const std::uint32_t e = even_bytes(x), o = even_bytes(x >> 8);
      std::memcpy(even + i / 2, &e, 4);
      std::memcpy(odd + i / 2, &o, 4);
    }
  for (; i < n; i += 2) {
    even[i / 2] = src[i];
    odd[i / 2] = src[i + 1];
  }
}

// One line of one channel, split: the low byte of each 16-bit sample (bytes 0 and 2 of a 32-bit
// one) to `even`, the high byte (bytes 1 and 3) to `odd`. `halves` is scratch for `w` samples.
// Returns how many bytes each side got.
std::size_t split_line(const ChannelSource& c, std::size_t row, std::size_t w, std::uint8_t* __restrict even,
                       std::uint8_t* __restrict odd, std::vector<std::uint16_t>& halves) {
  const std::uint8_t* bytes = nullptr;
  std::size_t n = 0;  // bytes of the line as the file stores it
  switch (c.sample) {
    case Sample::half_bits:
      bytes = reinterpret_cast<const std::uint8_t*>(static_cast<const std::uint16_t*>(c.plane) + row);
      n = 2 * w;
      break;
    case Sample::half_from_float: {
      const float* src = static_cast<const float*>(c.plane) + row;
      halves.resize(w);
      for (std::size_t x = 0; x < w; ++x) halves[x] = Imath::half(src[x]).bits();
      bytes = reinterpret_cast<const std::uint8_t*>(halves.data());
      n = 2 * w;
      break;
    }
    default:
      bytes = static_cast<const std::uint8_t*>(c.plane) + 4 * row;
      n = 4 * w;
      break;
  }
  if (kWordPath) {  // the plane's memory is the file's little-endian layout
    deinterleave(bytes, n, even, odd);
    return n / 2;
  }
  if (n == 2 * w) {
    for (std::size_t x = 0; x < w; ++x) {
      const std::uint16_t h = c.sample == Sample::half_bits ? static_cast<const std::uint16_t*>(c.plane)[row + x]
                                                             : halves[x];
      even[x] = std::uint8_t(h & 0xffu);
      odd[x] = std::uint8_t(h >> 8);
    }
    return w;
  }
  for (std::size_t x = 0; x < w; ++x) {
    std::uint32_t v;
    std::memcpy(&v, bytes + 4 * x, 4);
    even[2 * x] = std::uint8_t(v & 0xffu);
    odd[2 * x] = std::uint8_t((v >> 8) & 0xffu);
    even[2 * x + 1] = std::uint8_t((v >> 16) & 0xffu);
    odd[2 * x + 1] = std::uint8_t(v >> 24);
  }
  return 2 * w;
}

// Lines [y0, y1) packed as the file stores them, little-endian, bytes at even offsets to `even`
// and at odd offsets to `odd` (every sample is 2 or 4 bytes, so each starts at an even offset).
void pack_split(const PartSource& part, int y0, int y1, std::uint8_t* even, std::uint8_t* odd,
                std::vector<std::uint16_t>& halves) {
  const std::size_t w = std::size_t(part.width);
  for (int y = y0; y < y1; ++y)
    for (const auto& c : part.channels) {
      const std::size_t k = split_line(c, std::size_t(y) * w, w, even, odd, halves);
      even += k;
      odd += k;
    }
}

// The spec's predictor in place: t[0] stays, t[i] = t[i] - t[i-1] + 128 (mod 256), back to front so
// that each byte's predecessor is still unchanged when it is read (no second buffer: 8.3 -> 4.9 ms
// for issue 9's float frame in isolation). Words: a byte-wise subtraction without borrows between
// bytes (Hacker's Delight 2-18), then + 128 = flip each top bit.
void predict_in_place(std::uint8_t* t, std::size_t n) {
  std::size_t i = n;  // bytes [i, n) are done
  if (kWordPath) {
    constexpr std::uint64_t H = 0x8080808080808080ull;
    while (i >= 9) {  // the word [i - 8, i) reads t[i - 9, i - 1); byte 0 stays as it is
      i -= 8;
      const std::uint64_t a = load64(t + i), b = load64(t + i - 1);
      const std::uint64_t d = ((a | H) - (b & ~H)) ^ ((a ^ ~b) & H);
      const std::uint64_t v = d ^ H;
      std::memcpy(t + i, &v, 8);
    }
  }
  for (; i > 1; --i) t[i - 1] = std::uint8_t(t[i - 1] - t[i - 2] + 128u);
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
  std::vector<std::uint8_t> split, out;  // split: the chunk's bytes split, then predicted in place
  std::vector<std::uint16_t> halves;  // one line of half_from_float samples
  std::vector<std::uint8_t> isal_level_buf;  // ISA-L's match-finder state, allocated on first use
};

// Compresses p[0, n) as a zlib stream into out[0, room); returns its size, or 0 when it does not fit.
std::size_t deflate_chunk(Scratch& s, Deflater deflater, const std::uint8_t* p, std::size_t n, std::size_t room) {
#if CLSHADE_HAVE_ISAL
  if (deflater == Deflater::isal) {
    static_assert(kIsalLevel == 2, "the level buffer below is level 2's");
    if (s.isal_level_buf.empty()) s.isal_level_buf.resize(ISAL_DEF_LVL2_DEFAULT);
    isal_zstream z;
    isal_deflate_stateless_init(&z);
    z.level = kIsalLevel;
    z.level_buf = s.isal_level_buf.data();
    z.level_buf_size = std::uint32_t(s.isal_level_buf.size());
    z.gzip_flag = IGZIP_ZLIB;  // RFC 1950 header and Adler-32 trailer, as EXR's ZIP wants
    z.next_in = const_cast<std::uint8_t*>(p);
    z.avail_in = std::uint32_t(n);
    z.end_of_stream = 1;
    z.flush = NO_FLUSH;
    z.next_out = s.out.data();
    z.avail_out = std::uint32_t(room);
    const int rv = isal_deflate_stateless(&z);
    if (rv == STATELESS_OVERFLOW) return 0;
    if (rv != COMP_OK) throw std::runtime_error("EXR: isal_deflate_stateless failed (" + std::to_string(rv) + ")");
    return z.total_out;
  }
#else
  (void)deflater;
#endif
  return libdeflate_zlib_compress(s.compressor.c, p, n, s.out.data(), room);
}

std::vector<std::uint8_t> compress_chunk(Scratch& s, const PartSource& part, int lines_per_chunk, int chunk,
                                         ZipProfile* profile) {
  const double t0 = profile ? thread_cpu_ms() : 0;
  const int y0 = chunk * lines_per_chunk, y1 = std::min(part.height, y0 + lines_per_chunk);
  const std::size_t n = line_bytes(part) * std::size_t(y1 - y0);  // always even
  s.split.resize(n);
  s.out.resize(n);
  pack_split(part, y0, y1, s.split.data(), s.split.data() + n / 2, s.halves);
  predict_in_place(s.split.data(), n);
  const std::uint8_t* p = s.split.data();
  const double t1 = profile ? thread_cpu_ms() : 0;
  // Room for n - 1 bytes only: a stream that does not come out smaller than the data is not used
  // (deflate_chunk returns 0), and the chunk holds the packed bytes, which readers take as uncompressed.
  const std::size_t z = n > 1 ? deflate_chunk(s, part.deflater, p, n, n - 1) : 0;
  const double t2 = profile ? thread_cpu_ms() : 0;
  std::vector<std::uint8_t> chunk_bytes = z == 0 ? pack_chunk(part, lines_per_chunk, chunk)
                                                 : std::vector<std::uint8_t>(s.out.begin(), s.out.begin() + std::ptrdiff_t(z));
  if (profile) {
    const double t3 = thread_cpu_ms();
    profile->prepare_ms += t1 - t0;
    profile->deflate_ms += t2 - t1;
    profile->copy_ms += t3 - t2;
    ++profile->chunks;
  }
  return chunk_bytes;
}

}  // namespace

bool isal_available() { return CLSHADE_HAVE_ISAL != 0; }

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
                                                                  int lines_per_chunk, int level, int threads,
                                                                  ZipProfile* profile) {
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
    ZipProfile mine;
    try {
      Scratch scratch(level);
      for (std::size_t i; (i = next.fetch_add(1)) < items.size();) {
        const auto [p, c] = items[i];
        out[p][std::size_t(c)] = compress_chunk(scratch, parts[p], lines_per_chunk, c, profile ? &mine : nullptr);
      }
      if (profile) {
        std::lock_guard<std::mutex> lock(failure_mutex);
        profile->prepare_ms += mine.prepare_ms;
        profile->deflate_ms += mine.deflate_ms;
        profile->copy_ms += mine.copy_ms;
        profile->chunks += mine.chunks;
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
