// EXR ZIP / ZIPS chunks compressed on a few threads with libdeflate and ISA-L (see exr_zip.h). The
// transform is the one the OpenEXR file layout specifies for ZIP: split the packed bytes into those
// at even and at odd offsets (even first), replace each byte after the first by (byte - previous +
// 128) mod 256, then compress as a zlib stream (RFC 1950: header, deflate data, Adler-32); for
// Deflater::halves, one stream written by two coders (the section "Two coders in one zlib stream").
#include "render/image/exr_zip.h"

#include "render/cpu_time.h"
#include "render/image/deflate_writer.h"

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
#include <cassert>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <iterator>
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

// The byte work below: on a little-endian host (the planes' memory is the file's byte order),
// 16-byte vectors of GCC's vector extensions, which the compiler lowers to what the target has
// (SSE2 on every x86-64, NEON on AArch64, plain words elsewhere): one portable source, no
// intrinsics, no code per ISA. A big-endian host takes the byte loops, as before.
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
constexpr bool kLittleEndian = true;
#else
constexpr bool kLittleEndian = false;
#endif

using U8x16 = std::uint8_t __attribute__((vector_size(16)));
using U16x8 = std::uint16_t __attribute__((vector_size(16)));

template <class V>
V load_vec(const void* p) {
  V v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

template <class V>
void store_vec(void* p, V v) {
  std::memcpy(p, &v, sizeof v);
}

std::uint64_t load64(const std::uint8_t* p) {
  std::uint64_t v;
  std::memcpy(&v, p, 8);
  return v;
}

// The split and the predictor of src[0, n) (n even, n >= 2) in one pass: the bytes at even offsets
// to even[0, n/2), at odd offsets to odd[0, n/2), each as (byte - the previous byte of its stream +
// 128) mod 256. `prev_even` / `prev_odd` hold the byte before src[0] / src[1] in its stream (128
// leaves the first byte as it is, as the spec's t[0]) and get src[n - 2] / src[n - 1]. A byte's
// predecessor in its stream is the byte two before it in src, so a vector step is one byte-wise
// subtraction of src shifted by two, then the even and the odd lanes picked out.
void split_predict(const std::uint8_t* __restrict src, std::size_t n, std::uint8_t* __restrict even,
                   std::uint8_t* __restrict odd, std::uint8_t& prev_even, std::uint8_t& prev_odd) {
  even[0] = std::uint8_t(src[0] - prev_even + 128u);
  odd[0] = std::uint8_t(src[1] - prev_odd + 128u);
  prev_even = src[n - 2];
  prev_odd = src[n - 1];
  if (!kLittleEndian || n < 34) {
    for (std::size_t i = 2; i < n; i += 2) {
      even[i / 2] = std::uint8_t(src[i] - src[i - 2] + 128u);
      odd[i / 2] = std::uint8_t(src[i + 1] - src[i - 1] + 128u);
    }
    return;
  }
  const auto step = [&](std::size_t i) {  // src[i, i + 32) -> even / odd [i / 2, i / 2 + 16)
    const U8x16 a = (load_vec<U8x16>(src + i) - load_vec<U8x16>(src + i - 2)) ^ std::uint8_t(0x80);
    const U8x16 b = (load_vec<U8x16>(src + i + 16) - load_vec<U8x16>(src + i + 14)) ^ std::uint8_t(0x80);
    store_vec(even + i / 2, __builtin_shufflevector(a, b, 0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30));
    store_vec(odd + i / 2, __builtin_shufflevector(a, b, 1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31));
  };
  std::size_t i = 2;
  for (; i + 32 <= n; i += 32) step(i);
  if (i < n) step(n - 32);  // the tail as one more step that overlaps the last: same bytes, same values
}

// Imath::half(f).bits() for 8 floats at once: the same integer rounding as Imath's software path
// (the one OpenEXR's writer uses without F16C: normal halves by a biased shift with ties to even,
// overflow to inf, NaN keeps its top fraction bits and stays a NaN), halves below 2^-14 by adding
// 0.5 as a float: the sum's ulp is 2^-24, so it rounds |f| to a multiple of 2^-24, to nearest even
// (the default rounding mode, which nothing in the process changes). Exact against Imath over
// every class of float (exr_zip_test).
using I32x8 = std::int32_t __attribute__((vector_size(32)));
using F32x8 = float __attribute__((vector_size(32)));

__attribute__((always_inline)) inline void half_bits8(const float* src, std::uint16_t* dst) {
  I32x8 x;  // 32-byte vectors stay inside this inlined body (no 32-byte argument or return: psABI)
  std::memcpy(&x, src, sizeof x);
  const I32x8 ui = x & 0x7fffffff;  // |f|'s bits: the signed compares below are unsigned ones
  const I32x8 t = ui - 0x38000000;  // rebiased by (127 - 15) << 23
  const I32x8 normal = (t + 0xfff + ((t >> 13) & 1)) >> 13;
  F32x8 tiny;
  std::memcpy(&tiny, &ui, sizeof tiny);
  tiny += 0.5f;
  I32x8 subnormal;
  std::memcpy(&subnormal, &tiny, sizeof subnormal);
  subnormal -= 0x3f000000;  // the multiple of 2^-24 it holds
  const I32x8 m = (ui & 0x7fffff) >> 13;
  const I32x8 nan = (m | ((m == 0) & 1)) & (ui > 0x7f800000);  // infinity and overflow: 0
  I32x8 r = ui < 0x38800000 ? subnormal : normal;
  r = ui > 0x477fefff ? nan | 0x7c00 : r;
  store_vec(dst, __builtin_convertvector(r | ((x >> 16) & 0x8000), U16x8));
}

// Imath::half(src[x]).bits() for x in [0, w): 8 at a time on a little-endian host, Imath itself for
// the rest and elsewhere. Cloned for AVX2 (one 8-lane instruction per step where SSE2 takes two),
// picked at load time by the CPU: the same source, the same bits.
__attribute__((target_clones("avx2", "default"))) void halves_from_floats(const float* __restrict src, std::size_t w,
                                                                        std::uint16_t* __restrict dst) {
  std::size_t x = 0;
  if (kLittleEndian)
    for (; x + 8 <= w; x += 8) half_bits8(src + x, dst + x);
  for (; x < w; ++x) dst[x] = Imath::half(src[x]).bits();
}

// Big-endian hosts: one line of one channel as the file's little-endian bytes, split, the low byte
// of each 16-bit sample (bytes 0 and 2 of a 32-bit one) to `even`, the high byte (1 and 3) to `odd`.
// Returns how many bytes each side got.
std::size_t split_line_bytes(const ChannelSource& c, std::size_t row, std::size_t w, std::uint8_t* __restrict even,
                             std::uint8_t* __restrict odd) {
  if (sample_bytes(c.sample) == 2) {
    for (std::size_t x = 0; x < w; ++x) {
      const std::uint16_t h = half_sample(c, row + x);
      even[x] = std::uint8_t(h & 0xffu);
      odd[x] = std::uint8_t(h >> 8);
    }
    return w;
  }
  for (std::size_t x = 0; x < w; ++x) {
    const std::uint32_t v = word_sample(c, row + x);
    even[2 * x] = std::uint8_t(v & 0xffu);
    odd[2 * x] = std::uint8_t((v >> 8) & 0xffu);
    even[2 * x + 1] = std::uint8_t((v >> 16) & 0xffu);
    odd[2 * x + 1] = std::uint8_t(v >> 24);
  }
  return 2 * w;
}

// Lines [y0, y1) packed as the file stores them (little-endian), split and predicted as the ZIP
// transform asks: bytes at even offsets to even[0, n/2), at odd offsets to odd[0, n/2) (odd must be
// even + n/2: the predictor runs over both as one buffer; every sample is 2 or 4 bytes, so each
// starts at an even offset). Little-endian hosts: one pass over each source line (split_predict),
// half_from_float lines through `halves` (one line of scratch, in L1). Elsewhere: the split by
// bytes, then the predictor over the buffer.
void pack_split_predict(const PartSource& part, int y0, int y1, std::uint8_t* even, std::uint8_t* odd,
                        std::vector<std::uint16_t>& halves) {
  const std::size_t w = std::size_t(part.width);
  std::uint8_t* const t = even;
  std::uint8_t* const odd_start = odd;
  if (!kLittleEndian) {
    for (int y = y0; y < y1; ++y)
      for (const auto& c : part.channels) {
        const std::size_t k = split_line_bytes(c, std::size_t(y) * w, w, even, odd);
        even += k;
        odd += k;
      }
    const std::size_t n = std::size_t(odd - t);
    for (std::size_t i = n; i > 1; --i) t[i - 1] = std::uint8_t(t[i - 1] - t[i - 2] + 128u);  // back to front
    return;
  }
  if (w == 0 || y1 <= y0) return;
  std::uint8_t prev_even = 128, prev_odd = 128;  // 128: t[0] stays as it is; odd[0] is mended below
  for (int y = y0; y < y1; ++y)
    for (const auto& c : part.channels) {
      const std::size_t row = std::size_t(y) * w;
      const std::uint8_t* bytes = nullptr;
      std::size_t n = 0;  // bytes of the line as the file stores it
      switch (c.sample) {
        case Sample::half_bits:
          bytes = reinterpret_cast<const std::uint8_t*>(static_cast<const std::uint16_t*>(c.plane) + row);
          n = 2 * w;
          break;
        case Sample::half_from_float:
          halves.resize(w);
          halves_from_floats(static_cast<const float*>(c.plane) + row, w, halves.data());
          bytes = reinterpret_cast<const std::uint8_t*>(halves.data());
          n = 2 * w;
          break;
        default:
          bytes = static_cast<const std::uint8_t*>(c.plane) + 4 * row;
          n = 4 * w;
          break;
      }
      split_predict(bytes, n, even, odd, prev_even, prev_odd);
      even += n / 2;
      odd += n / 2;
    }
  // The odd half's first byte follows the even half's last in the predictor's one buffer.
  odd_start[0] = std::uint8_t(odd_start[0] - prev_even + 128u);
}

// Lines [y0, y1) of `part` packed, split and predicted into even[0, n/2) and odd = even + n/2.
void prepare_lines(const PartSource& part, int y0, int y1, std::uint8_t* even, std::uint8_t* odd,
                   std::vector<std::uint16_t>& halves) {
  pack_split_predict(part, y0, y1, even, odd, halves);
}

struct Compressor {
  explicit Compressor(int l) : c(alloc(l)), level(l) {}
  ~Compressor() { libdeflate_free_compressor(c); }
  Compressor(const Compressor&) = delete;
  Compressor& operator=(const Compressor&) = delete;
  void set_level(int l) {  // a new compressor only when the level changes
    if (l == level) return;
    libdeflate_compressor* fresh = alloc(l);
    libdeflate_free_compressor(c);
    c = fresh;
    level = l;
  }
  libdeflate_compressor* c;
  int level;

 private:
  static libdeflate_compressor* alloc(int l) {
    libdeflate_compressor* c = libdeflate_alloc_compressor(l);
    if (!c) throw std::runtime_error("EXR: libdeflate_alloc_compressor(" + std::to_string(l) + ") failed");
    return c;
  }
};

// Scratch of one thread for one call, reused across the chunks it takes and kept for later calls
// (ScratchLease): a call allocates and page-faults none of it once the process has encoded a frame.
struct Scratch {
  explicit Scratch(int level) : compressor(level) {}
  Compressor compressor;
  std::vector<std::uint8_t> split, out;  // split: the chunk's bytes split, then predicted in place
  std::vector<std::uint16_t> halves;  // one line of half_from_float samples
  std::vector<std::uint8_t> isal_level_buf;  // ISA-L's match-finder state, allocated on first use
  DeflateWriter writer;  // Deflater::greedy and greedy_halves
};

// The process's idle Scratch, one per thread that ran at once in some call (at most the thread
// count of the busiest moment): a lease takes one (or makes one) and puts it back when the thread
// is done with its call. Buffers that grew past kKeptBytes for a large frame are let go then.
class ScratchLease {
 public:
  explicit ScratchLease(int level) {
    {
      std::lock_guard<std::mutex> lock(mutex());
      if (!idle().empty()) {
        s_ = std::move(idle().back());
        idle().pop_back();
      }
    }
    if (s_) {
      s_->compressor.set_level(level);
      return;
    }
    s_ = std::make_unique<Scratch>(level);
    std::lock_guard<std::mutex> lock(mutex());
    idle().reserve(++made());  // room for every Scratch made, so that the destructor's push_back never allocates
  }
  ~ScratchLease() {
    constexpr std::size_t kKeptBytes = std::size_t(8) << 20;
    for (auto* v : {&s_->split, &s_->out})
      if (v->capacity() > kKeptBytes) std::vector<std::uint8_t>().swap(*v);
    std::lock_guard<std::mutex> lock(mutex());
    idle().push_back(std::move(s_));
  }
  ScratchLease(const ScratchLease&) = delete;
  ScratchLease& operator=(const ScratchLease&) = delete;
  Scratch& operator*() const { return *s_; }

 private:
  static std::mutex& mutex() {
    static std::mutex m;
    return m;
  }
  static std::vector<std::unique_ptr<Scratch>>& idle() {
    static std::vector<std::unique_ptr<Scratch>> v;
    return v;
  }
  static std::size_t& made() {
    static std::size_t n = 0;
    return n;
  }
  std::unique_ptr<Scratch> s_;
};

// The zlib frame (RFC 1950) around the deflate data that compose_halves and compose_greedy write:
// the 2-byte header, and the Adler-32 of the stream's uncompressed bytes p[0, n) behind the data.
void zlib_header(std::uint8_t* out) {
  out[0] = 0x78;  // CMF: deflate, 32 KiB window
  out[1] = 0x01;  // FLG: no dictionary, "fastest" level; (0x78 * 256 + 0x01) % 31 == 0 as RFC 1950 asks
}

void zlib_trailer(std::uint8_t* t, const std::uint8_t* p, std::size_t n) {
  const std::uint32_t adler = std::uint32_t(libdeflate_adler32(1, p, n));
  t[0] = std::uint8_t(adler >> 24), t[1] = std::uint8_t(adler >> 16), t[2] = std::uint8_t(adler >> 8),
  t[3] = std::uint8_t(adler);
}

// ---- Two coders in one zlib stream (Deflater::halves) -----------------------------------------
// libdeflate writes whole streams only: its last block is final. To let a second coder go on after
// it, we find that block by reading the stream (RFC 1951, section 3.2), clear its BFINAL bit, and
// end it with an empty stored block, which leaves the stream byte-aligned (zlib's "sync flush").

// LSB-first bit reader over s[0, n); reads past the end give zero bits (overran() tells).
class BitReader {
 public:
  BitReader(const std::uint8_t* s, std::size_t n) : s_(s), n_(n) {}
  // At least 56 bits in the buffer afterwards (the most one deflate symbol with its extras needs is 48).
  // False once the bits read so far run past the end (the zero bits there could decode forever).
  bool refill() {
    if (pos_ + 8 <= n_) {
      buf_ |= load64(s_ + pos_) << count_;  // the bits above count_ are zero or these same bits
      pos_ += (63 - count_) >> 3;
      count_ |= 56;
      return true;
    }
    for (; count_ <= 56; count_ += 8, ++pos_) buf_ |= std::uint64_t(pos_ < n_ ? s_[pos_] : 0) << count_;
    return !overran();
  }
  std::uint32_t peek(int k) const { return std::uint32_t(buf_ & ((std::uint64_t(1) << k) - 1)); }
  void skip(int k) {
    assert(k <= count_ && "more bits than the last refill gave");  // Debug (the asan preset) checks it
    buf_ >>= k;
    count_ -= k;
  }
  std::uint32_t take(int k) {  // k <= 32, after a refill
    const std::uint32_t v = peek(k);
    skip(k);
    return v;
  }
  std::size_t bit_pos() const { return 8 * pos_ - std::size_t(count_); }
  void seek_byte(std::size_t byte) {  // drops the buffer; the next read starts at `byte`
    pos_ = byte;
    buf_ = 0;
    count_ = 0;
  }
  bool overran() const { return bit_pos() > 8 * n_; }

 private:
  const std::uint8_t* s_;
  std::size_t n_, pos_ = 0;
  std::uint64_t buf_ = 0;
  int count_ = 0;
};

// RFC 1951's extra bits of length symbols 257..285 and distance symbols 0..29.
constexpr std::uint8_t kLengthExtra[29] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0};
constexpr std::uint8_t kDistExtra[30] = {0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13, 13};

// A canonical Huffman code, read only to be skipped over: finding a block's end needs each code's
// length and kind, never the symbol. Codes of up to kFastBits bits take one table lookup, whose
// entry also counts the extra bits of a length or distance; longer codes (rare) are walked length by
// length as in zlib's puff.c.
class HuffmanSkipper {
 public:
  static constexpr int kFastBits = 10;
  enum Kind : std::uint8_t { kNone = 0, kLiteral = 1, kLength = 2, kEnd = 3, kDistance = 4 };
  // Code lengths of symbols [0, n) (0 = unused); `distances`: the symbols are distance codes.
  // False when the lengths over-subscribe the code.
  bool build(const std::uint8_t* lengths, int n, bool distances) {
    distances_ = distances;
    std::fill(std::begin(count_), std::end(count_), std::uint16_t(0));
    for (int i = 0; i < n; ++i) ++count_[lengths[i]];
    count_[0] = 0;
    int left = 1;
    for (int len = 1; len <= 15; ++len) {
      left = 2 * left - count_[len];
      if (left < 0) return false;
    }
    std::uint16_t offset[16] = {};
    for (int len = 1; len < 15; ++len) offset[len + 1] = std::uint16_t(offset[len] + count_[len]);
    for (int i = 0; i < n; ++i)
      if (lengths[i]) symbols_[offset[lengths[i]]++] = std::uint16_t(i);
    std::fill(std::begin(fast_), std::end(fast_), Entry{});
    std::uint32_t code = 0;  // canonical codes in order of (length, symbol)
    int k = 0;
    for (int len = 1; len <= 15; ++len, code <<= 1)
      for (int j = 0; j < count_[len]; ++j, ++code, ++k) {
        if (len > kFastBits) continue;
        std::uint32_t rev = 0;  // the code as the stream holds it: first bit lowest
        for (int b = 0; b < len; ++b) rev |= ((code >> b) & 1u) << (len - 1 - b);
        const Entry e = entry(symbols_[k], len);
        for (std::uint32_t i = rev; i < (1u << kFastBits); i += 1u << len) fast_[i] = e;
      }
    return true;
  }
  // The next code's symbol (consumed), or -1 where none matches; walks the code (for block headers).
  int symbol(BitReader& r) const {
    const std::uint32_t bits = r.peek(15);
    int code = 0, first = 0, index = 0;
    for (int len = 1; len <= 15; ++len) {
      code |= int((bits >> (len - 1)) & 1u);
      if (code - count_[len] < first) {
        r.skip(len);
        return symbols_[index + (code - first)];
      }
      index += count_[len];
      first = (first + count_[len]) << 1;
      code <<= 1;
    }
    return -1;
  }
  // Skips the next code and its extra bits; returns its kind (kNone where no code matches, or a
  // symbol outside RFC 1951's ranges). Needs 15 + 13 bits in `r`.
  Kind skip(BitReader& r) const {
    const Entry e = fast_[r.peek(kFastBits)];
    if (e.kind != kNone) {
      r.skip(e.bits);
      return Kind(e.kind);
    }
    const std::uint32_t bits = r.peek(15);
    int code = 0, first = 0, index = 0;
    for (int len = 1; len <= 15; ++len) {
      code |= int((bits >> (len - 1)) & 1u);
      if (code - count_[len] < first) {
        const Entry slow = entry(symbols_[index + (code - first)], len);
        r.skip(slow.bits);
        return Kind(slow.kind);
      }
      index += count_[len];
      first = (first + count_[len]) << 1;
      code <<= 1;
    }
    return kNone;
  }

 private:
  struct Entry {
    std::uint8_t kind = kNone, bits = 0;  // bits: the code's length plus its extra bits
  };
  Entry entry(int symbol, int len) const {
    if (distances_) return symbol < 30 ? Entry{kDistance, std::uint8_t(len + kDistExtra[symbol])} : Entry{};
    if (symbol < 256) return {kLiteral, std::uint8_t(len)};
    if (symbol == 256) return {kEnd, std::uint8_t(len)};
    return symbol <= 285 ? Entry{kLength, std::uint8_t(len + kLengthExtra[symbol - 257])} : Entry{};
  }
  Entry fast_[1 << kFastBits];
  std::uint16_t count_[16];
  std::uint16_t symbols_[288];
  bool distances_ = false;
};

// Reads the codes of a dynamic block's header (RFC 1951 3.2.7) into `lit` and `dist`.
bool read_dynamic_codes(BitReader& r, HuffmanSkipper& lit, HuffmanSkipper& dist) {
  r.refill();
  const int hlit = int(r.take(5)) + 257, hdist = int(r.take(5)) + 1, hclen = int(r.take(4)) + 4;
  if (hlit > 286 || hdist > 30) return false;
  static constexpr std::uint8_t kOrder[19] = {16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15};
  std::uint8_t cl[19] = {};
  for (int i = 0; i < hclen; ++i) {
    if (i % 16 == 0) r.refill();  // 19 lengths are 57 bits, more than one refill promises (56)
    cl[kOrder[i]] = std::uint8_t(r.take(3));
  }
  HuffmanSkipper clc;
  if (!clc.build(cl, 19, false)) return false;
  std::uint8_t lengths[286 + 30] = {};
  for (int i = 0; i < hlit + hdist;) {
    if (!r.refill()) return false;
    const int sym = clc.symbol(r);
    if (sym < 0) return false;
    if (sym < 16) {
      lengths[i++] = std::uint8_t(sym);
      continue;
    }
    int repeat = 0;
    std::uint8_t value = 0;
    if (sym == 16) {
      if (i == 0) return false;
      value = lengths[i - 1];
      repeat = 3 + int(r.take(2));
    } else {
      repeat = sym == 17 ? 3 + int(r.take(3)) : 11 + int(r.take(7));
    }
    if (i + repeat > hlit + hdist) return false;
    while (repeat--) lengths[i++] = value;
  }
  if (lengths[256] == 0) return false;  // no end-of-block code
  return lit.build(lengths, hlit, false) && dist.build(lengths + hlit, hdist, true);
}

}  // namespace

bool find_final_block(const std::uint8_t* s, std::size_t n, std::size_t& header_bit, std::size_t& end_bit) {
  BitReader r(s, n);
  // The two tables (~5 KB each) once per thread, not per chunk: build() rewrites what it reads.
  thread_local HuffmanSkipper lit_table, dist_table;
  HuffmanSkipper* const lit = &lit_table;
  HuffmanSkipper* const dist = &dist_table;
  for (;;) {
    r.refill();
    header_bit = r.bit_pos();
    const bool final = r.take(1) != 0;
    const std::uint32_t type = r.take(2);
    if (type == 0) {  // stored: to the byte boundary, LEN, NLEN, LEN bytes
      const std::size_t byte = (r.bit_pos() + 7) / 8;
      if (byte + 4 > n) return false;
      const std::uint32_t len = s[byte] | (std::uint32_t(s[byte + 1]) << 8);
      const std::uint32_t nlen = s[byte + 2] | (std::uint32_t(s[byte + 3]) << 8);
      if ((len ^ 0xffffu) != nlen || byte + 4 + len > n) return false;
      r.seek_byte(byte + 4 + len);
    } else if (type == 1 || type == 2) {
      if (type == 1) {  // the fixed codes of RFC 1951 3.2.6
        std::uint8_t lengths[288 + 30];
        std::fill(lengths, lengths + 144, std::uint8_t(8));
        std::fill(lengths + 144, lengths + 256, std::uint8_t(9));
        std::fill(lengths + 256, lengths + 280, std::uint8_t(7));
        std::fill(lengths + 280, lengths + 288, std::uint8_t(8));
        std::fill(lengths + 288, lengths + 318, std::uint8_t(5));
        if (!lit->build(lengths, 288, false) || !dist->build(lengths + 288, 30, true)) return false;
      } else if (!read_dynamic_codes(r, *lit, *dist)) {
        return false;
      }
      for (;;) {
        if (!r.refill()) return false;  // 56 bits: a length with its extras (20), a distance with its (28)
        const HuffmanSkipper::Kind k = lit->skip(r);
        if (k == HuffmanSkipper::kLiteral) continue;
        if (k == HuffmanSkipper::kEnd) break;
        if (k != HuffmanSkipper::kLength || dist->skip(r) != HuffmanSkipper::kDistance) return false;
      }
    } else {
      return false;
    }
    if (r.overran()) return false;
    if (final) {
      end_bit = r.bit_pos();
      return true;
    }
  }
}

namespace {

// Where the second half's coder writes: ISA-L where the build has it, else libdeflate.
std::size_t raw_deflate_final(libdeflate_compressor* c, const std::uint8_t* p, std::size_t n, std::uint8_t* out,
                              std::size_t room, std::vector<std::uint8_t>& isal_level_buf);

// A zlib stream of p[0, n) from two coders: [0, n/2) (the split's first half: low bytes, noisy) by
// libdeflate `c`, its final block made non-final and byte-aligned, then [n/2, n) (high bytes,
// smooth) by ISA-L as the final blocks, then the Adler-32 of all n bytes. Returns the size written
// to out[0, room), or 0 when it does not fit.
std::size_t compose_halves(libdeflate_compressor* c, const std::uint8_t* p, std::size_t n, std::uint8_t* out,
                           std::size_t room, std::vector<std::uint8_t>& isal_level_buf) {
  const std::size_t m = n / 2;
  if (room < 2 + 5 + 4 || m == 0) return 0;
  zlib_header(out);
  const std::size_t a = libdeflate_deflate_compress(c, p, m, out + 2, room - 2);
  if (a == 0) return 0;
  std::size_t header_bit = 0, end_bit = 0;
  if (!find_final_block(out + 2, a, header_bit, end_bit))
    throw std::logic_error("EXR: libdeflate's stream did not read back as deflate");
  std::uint8_t* d = out + 2;
  d[header_bit / 8] = std::uint8_t(d[header_bit / 8] & ~(1u << (header_bit % 8)));  // BFINAL = 0
  // An empty stored block: BFINAL 0, BTYPE 00 (3 zero bits), zero bits to the byte boundary, LEN 0, NLEN 0xffff.
  const std::size_t last = end_bit / 8;
  if (end_bit % 8) d[last] = std::uint8_t(d[last] & ((1u << (end_bit % 8)) - 1));
  const std::size_t aligned = 2 + (end_bit + 3 + 7) / 8;  // bytes of out used, the stored block's header bits included
  if (aligned + 4 + 4 > room) return 0;
  for (std::size_t i = 2 + last + (end_bit % 8 ? 1 : 0); i < aligned; ++i) out[i] = 0;
  out[aligned] = 0x00, out[aligned + 1] = 0x00, out[aligned + 2] = 0xff, out[aligned + 3] = 0xff;
  const std::size_t head = aligned + 4;
  const std::size_t b = raw_deflate_final(c, p + m, n - m, out + head, room - head - 4, isal_level_buf);
  if (b == 0) return 0;
  zlib_trailer(out + head + b, p, n);
  return head + b + 4;
}

#if CLSHADE_HAVE_ISAL
// p[0, n) as one deflate stream by ISA-L at kIsalLevel into out[0, room), framed as `gzip_flag` says
// (IGZIP_DEFLATE: raw, final block last; IGZIP_ZLIB: RFC 1950); returns its size, or 0 when it does not fit.
std::size_t isal_raw_deflate(std::vector<std::uint8_t>& level_buf, const std::uint8_t* p, std::size_t n,
                             std::uint8_t* out, std::size_t room, std::uint16_t gzip_flag) {
  static_assert(kIsalLevel == 2, "the level buffer below is level 2's");
  if (level_buf.empty()) level_buf.resize(ISAL_DEF_LVL2_DEFAULT);
  isal_zstream z{};  // zeroed: isal_deflate_stateless_init leaves hist_bits (the window) as it finds it
  isal_deflate_stateless_init(&z);
  z.level = kIsalLevel;
  z.level_buf = level_buf.data();
  z.level_buf_size = std::uint32_t(level_buf.size());
  z.gzip_flag = gzip_flag;
  z.next_in = const_cast<std::uint8_t*>(p);
  z.avail_in = std::uint32_t(n);
  z.end_of_stream = 1;
  z.flush = NO_FLUSH;
  z.next_out = out;
  z.avail_out = std::uint32_t(room);
  const int rv = isal_deflate_stateless(&z);
  if (rv == STATELESS_OVERFLOW) return 0;
  if (rv != COMP_OK) throw std::runtime_error("EXR: isal_deflate_stateless failed (" + std::to_string(rv) + ")");
  return z.total_out;
}
#endif

std::size_t raw_deflate_final(libdeflate_compressor* c, const std::uint8_t* p, std::size_t n, std::uint8_t* out,
                              std::size_t room, std::vector<std::uint8_t>& isal_level_buf) {
#if CLSHADE_HAVE_ISAL
  (void)c;
  return isal_raw_deflate(isal_level_buf, p, n, out, room, IGZIP_DEFLATE);
#else
  (void)isal_level_buf;
  return libdeflate_deflate_compress(c, p, n, out, room);
#endif
}

// A zlib stream of p[0, n): [0, n/2) (the split's low bytes) by our own coder ending in a sync flush,
// then [n/2, n) (the high bytes) as the final blocks by our coder again (Deflater::greedy: the halves'
// statistics differ, so no block straddles them; 0.5 % smaller on issue 9's frame than one call) or,
// `isal_second` (Deflater::greedy_halves), by ISA-L (libdeflate without it); then the Adler-32 of all
// n bytes. Returns the size written to out[0, room), or 0 when it does not fit.
std::size_t compose_greedy(DeflateWriter& w, libdeflate_compressor* c, const std::uint8_t* p, std::size_t n,
                           std::uint8_t* out, std::size_t room, bool isal_second,
                           std::vector<std::uint8_t>& isal_level_buf) {
  if (room < 2 + 4 + 2) return 0;
  zlib_header(out);
  const std::size_t m = n / 2;
  std::size_t body = w.compress(p, m, out + 2, room - 2 - 4, DeflateEnd::sync_flush);
  if (body == 0) return 0;
  const std::size_t b = isal_second ? raw_deflate_final(c, p + m, n - m, out + 2 + body, room - 2 - 4 - body, isal_level_buf)
                                    : w.compress(p + m, n - m, out + 2 + body, room - 2 - 4 - body, DeflateEnd::final_block);
  if (b == 0) return 0;
  body += b;
  zlib_trailer(out + 2 + body, p, n);
  return 2 + body + 4;
}

// Compresses p[0, n) as a zlib stream into out[0, room); returns its size, or 0 when it does not fit.
std::size_t deflate_chunk(Scratch& s, Deflater deflater, const std::uint8_t* p, std::size_t n, std::size_t room) {
#if CLSHADE_HAVE_ISAL
  if (deflater == Deflater::isal)  // RFC 1950 framing by ISA-L
    return isal_raw_deflate(s.isal_level_buf, p, n, s.out.data(), room, IGZIP_ZLIB);
#endif
  if (deflater == Deflater::halves) return compose_halves(s.compressor.c, p, n, s.out.data(), room, s.isal_level_buf);
  if (deflater == Deflater::greedy || deflater == Deflater::greedy_halves)
    return compose_greedy(s.writer, s.compressor.c, p, n, s.out.data(), room, deflater == Deflater::greedy_halves,
                          s.isal_level_buf);
  return libdeflate_zlib_compress(s.compressor.c, p, n, s.out.data(), room);
}

std::vector<std::uint8_t> compress_chunk(Scratch& s, const PartSource& part, int lines_per_chunk, int chunk,
                                         ZipProfile* profile) {
  const double t0 = profile ? thread_cpu_ms() : 0;
  const int y0 = chunk * lines_per_chunk, y1 = std::min(part.height, y0 + lines_per_chunk);
  const std::size_t n = line_bytes(part) * std::size_t(y1 - y0);  // always even
  s.split.resize(n);
  s.out.resize(n);
  prepare_lines(part, y0, y1, s.split.data(), s.split.data() + n / 2, s.halves);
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


std::vector<std::uint8_t> zlib_by_halves(const std::uint8_t* p, std::size_t n, int level) {
  if (n < 2) throw std::invalid_argument("EXR: zlib_by_halves needs 2 bytes or more");
  Compressor c(level);
  std::vector<std::uint8_t> out(n - 1), isal_level_buf;
  out.resize(compose_halves(c.c, p, n, out.data(), out.size(), isal_level_buf));
  return out;
}

std::vector<std::uint8_t> zlib_by_greedy(const std::uint8_t* p, std::size_t n, bool isal_second) {
  Scratch s(1);
  std::vector<std::uint8_t> out(n > 0 ? n - 1 : 0);
  out.resize(compose_greedy(s.writer, s.compressor.c, p, n, out.data(), out.size(), isal_second, s.isal_level_buf));
  return out;
}

HalvesMeasure measure_halves(const PartSource& part, int lines_per_chunk, Deflater coder, int level) {
  if (coder == Deflater::halves || coder == Deflater::greedy_halves)
    throw std::invalid_argument("EXR: measure_halves takes one coder");
  if (coder == Deflater::isal && !isal_available()) throw std::invalid_argument("EXR: built without ISA-L");
  Scratch s(level);
  HalvesMeasure m;
  for (int chunk = 0; chunk < chunk_count(part, lines_per_chunk); ++chunk) {
    const int y0 = chunk * lines_per_chunk, y1 = std::min(part.height, y0 + lines_per_chunk);
    const std::size_t n = line_bytes(part) * std::size_t(y1 - y0);
    s.split.resize(n);
    s.out.resize(n + 1024);
    prepare_lines(part, y0, y1, s.split.data(), s.split.data() + n / 2, s.halves);
    for (int half = 0; half < 2; ++half) {
      const std::uint8_t* p = s.split.data() + (half ? n / 2 : 0);
      const std::size_t k = half ? n - n / 2 : n / 2;
      const double t0 = thread_cpu_ms();
      std::size_t z = 0;
#if CLSHADE_HAVE_ISAL
      if (coder == Deflater::isal) {
        if (s.isal_level_buf.empty()) s.isal_level_buf.resize(ISAL_DEF_LVL2_DEFAULT);
        isal_zstream zs{};  // zeroed, as in isal_raw_deflate
        isal_deflate_stateless_init(&zs);
        zs.level = kIsalLevel;
        zs.level_buf = s.isal_level_buf.data();
        zs.level_buf_size = std::uint32_t(s.isal_level_buf.size());
        zs.gzip_flag = IGZIP_DEFLATE;
        zs.next_in = const_cast<std::uint8_t*>(p);
        zs.avail_in = std::uint32_t(k);
        zs.end_of_stream = half ? 1 : 0;  // the first half: non-final blocks, byte-aligned by the flush
        zs.flush = half ? NO_FLUSH : FULL_FLUSH;
        zs.next_out = s.out.data();
        zs.avail_out = std::uint32_t(s.out.size());
        if (isal_deflate_stateless(&zs) != COMP_OK) throw std::runtime_error("EXR: isal_deflate_stateless failed");
        z = zs.total_out;
      }
#endif
      if (coder == Deflater::libdeflate) z = libdeflate_deflate_compress(s.compressor.c, p, k, s.out.data(), s.out.size());
      if (coder == Deflater::greedy)
        z = s.writer.compress(p, k, s.out.data(), s.out.size(), half ? DeflateEnd::final_block : DeflateEnd::sync_flush);
      const double ms = thread_cpu_ms() - t0;
      (half ? m.second_bytes : m.first_bytes) += z;
      (half ? m.second_ms : m.first_ms) += ms;
    }
    ++m.chunks;
  }
  return m;
}

std::vector<std::uint8_t> transformed_chunk(const PartSource& part, int lines_per_chunk, int chunk) {
  const int y0 = chunk * lines_per_chunk, y1 = std::min(part.height, y0 + lines_per_chunk);
  std::vector<std::uint8_t> t(line_bytes(part) * std::size_t(std::max(0, y1 - y0)));
  std::vector<std::uint16_t> halves;
  if (!t.empty()) prepare_lines(part, y0, y1, t.data(), t.data() + t.size() / 2, halves);
  return t;
}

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
      const ScratchLease lease(level);
      Scratch& scratch = *lease;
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
