// DeflateWriter (see deflate_writer.h). The parse is greedy: at each position, hash the next 4
// bytes into a bucket holding the last two positions with that hash (no chains), each with a 16-bit
// tag of its 4 bytes; a candidate whose tag differs is passed over without reading the window (what
// keeps noise cheap), one whose tag agrees is checked and extended 8 bytes at a time, the longer of
// the two taken; else a literal. No lazy evaluation. Runs come out of the same probe. Tokens go into
// a buffer; every kBlockTokens tokens the block is coded by whichever of RFC 1951's three block types
// is smallest for it: dynamic Huffman (3.2.7; codes from the block's histogram, limited to 15 bits,
// the code-length code to 7), fixed (3.2.6) or stored (3.2.4). Tuning (kHashBits, two entries a
// bucket, kInsertBelow, kBlockTokens) was measured on issue 9's frames: docs/opencl.md's encode section.
#include "render/image/deflate_writer.h"

#include <algorithm>
#include <cstring>
#include <stdexcept>

namespace clshade {
namespace {

constexpr int kHashBits = 14;  // 16384 buckets of two entries: 128 KiB
constexpr std::uint32_t kWindow = 32768;  // RFC 1951's largest distance
constexpr std::size_t kMinMatch = 4, kMaxMatch = 258;
constexpr std::size_t kBlockTokens = 16384;  // a block's tokens (8192 and 32768: within 0.5 % in size)
constexpr std::size_t kInsertBelow = 32;     // a match shorter than this has each of its positions hashed

constexpr int kLitSyms = 286, kDistSyms = 30, kClSyms = 19;
constexpr int kMaxBits = 15, kMaxClBits = 7;

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
constexpr bool kLittleEndian = true;  // match extension by 64-bit XOR and count-trailing-zeros
#else
constexpr bool kLittleEndian = false;
#endif

std::uint32_t load32(const std::uint8_t* p) {
  std::uint32_t v;
  std::memcpy(&v, p, 4);
  return v;
}

std::uint64_t load64(const std::uint8_t* p) {
  std::uint64_t v;
  std::memcpy(&v, p, 8);
  return v;
}

// The length of the match of a[] against c[] (4 bytes known equal), up to max.
std::size_t extend(const std::uint8_t* a, const std::uint8_t* c, std::size_t max) {
  std::size_t len = kMinMatch;
  if (kLittleEndian) {
    for (; len + 8 <= max; len += 8) {
      const std::uint64_t x = load64(a + len) ^ load64(c + len);
      if (x) return len + (std::size_t(__builtin_ctzll(x)) >> 3);
    }
  }
  while (len < max && a[len] == c[len]) ++len;
  return len;
}

std::uint32_t hash(std::uint32_t four_bytes) { return (four_bytes * 0x9E3779B1u) >> (32 - kHashBits); }

// A second hash of the 4 bytes, in the high 16 bits of a table entry: most entries that cannot match
// are told apart by it without a read of the window.
std::uint32_t tag_of(std::uint32_t four_bytes) { return (four_bytes * 0x85EBCA77u) & 0xffff0000u; }

// Position i (its low 16 bits, with the tag of the 4 bytes there) becomes the newest of its bucket's two.
void insert(std::uint32_t* table, std::uint32_t four_bytes, std::size_t i) {
  std::uint32_t* const bucket = table + 2 * hash(four_bytes);
  bucket[1] = bucket[0];
  bucket[0] = tag_of(four_bytes) | std::uint32_t(i & 0xffffu);
}

// Tokens: a literal is its byte (< 256); a match is kMatchFlag | (length - 3) << 16 | (distance - 1).
constexpr std::uint32_t kMatchFlag = 0x80000000u;

// RFC 1951 3.2.5's length and distance codes, and the block header's code-length order (3.2.7).
constexpr std::uint16_t kLengthBase[29] = {3,  4,  5,  6,  7,  8,  9,  10, 11,  13,  15,  17,  19,  23, 27,
                                           31, 35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258};
constexpr std::uint8_t kLengthExtra[29] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0};
constexpr std::uint16_t kDistBase[30] = {1,   2,   3,   4,   5,   7,    9,    13,   17,   25,   33,   49,   65,    97,    129,
                                         193, 257, 385, 513, 769, 1025, 1537, 2049, 3073, 4097, 6145, 8193, 12289, 16385, 24577};
constexpr std::uint8_t kDistExtra[30] = {0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13, 13};
constexpr std::uint8_t kClOrder[kClSyms] = {16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15};

struct Codes {  // which code each length - 3 and each distance - 1 falls in
  std::uint8_t length_code[256];  // length - 3 -> 0..28 (symbol 257 + it)
  std::uint8_t dist_code[512];    // distance - 1 below 256 -> [d]; from 256 on -> [256 + (d >> 7)]
  Codes() {
    for (int c = 0; c < 29; ++c)  // in order, so that 258 ends on code 285 (not 284 + 31, which zlib refuses)
      for (int j = 0; j < (1 << kLengthExtra[c]) && kLengthBase[c] + j <= 258; ++j)
        length_code[kLengthBase[c] + j - 3] = std::uint8_t(c);
    for (int c = 0; c < 30; ++c)
      for (int j = 0; j < (1 << kDistExtra[c]); ++j) {
        const int d = kDistBase[c] - 1 + j;
        if (d < 256) dist_code[d] = std::uint8_t(c);
        else dist_code[256 + (d >> 7)] = std::uint8_t(c);
      }
  }
  int dist(std::uint32_t d) const { return d < 256 ? dist_code[d] : dist_code[256 + (d >> 7)]; }
};
const Codes kCodes;

// LSB-first bit writer into out[0, room); the caller has checked that what it writes (plus 8 bytes:
// each flush stores a whole word) fits.
struct BitWriter {
  std::uint8_t* out;
  std::size_t pos = 0;     // bytes complete
  std::uint64_t buf = 0;   // pending bits, LSB first
  unsigned bits = 0;       // how many; <= 7 after a flush
  void put(std::uint64_t v, unsigned n) {  // v < 2^n, bits + n <= 63 (flush() shifts by whole bytes below 64)
    buf |= v << bits;
    bits += n;
  }
  void flush() {
    std::memcpy(out + pos, &buf, 8);
    pos += bits >> 3;
    buf >>= bits & 56u;
    bits &= 7u;
  }
  void align() {  // zero bits to the byte boundary
    put(0, (8u - (bits & 7u)) & 7u);
    flush();
  }
  std::size_t bytes_after(std::uint64_t more_bits) const { return pos + std::size_t((bits + more_bits + 7) / 8); }
};

// Code lengths of a Huffman code for freq[0, nsym) at most `limit` bits, into len[0, nsym) (0 for
// unused symbols). At least two symbols must be used. Lengths by Moffat and Katajainen's in-place
// method on the frequencies sorted ascending, then lengths over the limit are cut to it and the
// Kraft sum restored by lengthening the longest codes under it (as zlib's gen_bitlen does).
void huffman_lengths(const std::uint32_t* freq, int nsym, int limit, std::uint8_t* len) {
  std::uint32_t key[kLitSyms], a[kLitSyms] = {};
  int m = 0;
  for (int s = 0; s < nsym; ++s) {
    len[s] = 0;
    if (freq[s]) key[m++] = (freq[s] << 9) | std::uint32_t(s);  // freq < 2^23: a block has fewer tokens
  }
  std::sort(key, key + m);
  for (int k = 0; k < m; ++k) a[k] = key[k] >> 9;
  // Moffat-Katajainen: a[] becomes the tree's parent links, then the leaves' depths (a[0] deepest).
  a[0] += a[1];
  int root = 0, leaf = 2;
  for (int next = 1; next < m - 1; ++next) {
    if (leaf >= m || a[root] < a[leaf]) {
      a[next] = a[root];
      a[root++] = std::uint32_t(next);
    } else {
      a[next] = a[leaf++];
    }
    if (leaf >= m || (root < next && a[root] < a[leaf])) {
      a[next] += a[root];
      a[root++] = std::uint32_t(next);
    } else {
      a[next] += a[leaf++];
    }
  }
  a[m - 2] = 0;
  for (int next = m - 3; next >= 0; --next) a[next] = a[a[next]] + 1;
  int avail = 1, used = 0, depth = 0, next = m - 1;
  root = m - 2;
  while (avail > 0) {
    while (root >= 0 && int(a[root]) == depth) ++used, --root;
    while (avail > used) a[next--] = std::uint32_t(depth), --avail;
    avail = 2 * used, ++depth, used = 0;
  }
  // a[k] is now the length of the k-th least frequent symbol. Cut to `limit`, then restore Kraft.
  int count[kLitSyms + 1] = {};
  for (int k = 0; k < m; ++k) ++count[std::min(int(a[k]), limit)];
  std::uint64_t kraft = 0;  // in units of 2^-limit
  for (int l = 1; l <= limit; ++l) kraft += std::uint64_t(count[l]) << (limit - l);
  // Each step: a leaf at l < limit takes a leaf from `limit` as its sibling (Kraft sum - 1 unit).
  while (kraft > (std::uint64_t(1) << limit)) {
    int l = limit - 1;
    while (count[l] == 0) --l;
    --count[l];
    count[l + 1] += 2;
    --count[limit];
    --kraft;
  }
  int k = 0;
  for (int l = limit; l >= 1; --l)
    for (int c = 0; c < count[l]; ++c) len[key[k++] & 511u] = std::uint8_t(l);
}

// Canonical codes (RFC 1951 3.2.2) for len[0, nsym), bit-reversed for the LSB-first writer.
void canonical_codes(const std::uint8_t* len, int nsym, std::uint16_t* code) {
  int count[kMaxBits + 1] = {};
  for (int s = 0; s < nsym; ++s) ++count[len[s]];
  count[0] = 0;
  std::uint32_t next[kMaxBits + 2] = {};
  for (int l = 1; l <= kMaxBits; ++l) next[l] = (next[l - 1] + std::uint32_t(count[l - 1])) << 1;
  for (int s = 0; s < nsym; ++s) {
    const int l = len[s];
    if (!l) continue;
    std::uint32_t c = next[l]++, r = 0;
    for (int b = 0; b < l; ++b, c >>= 1) r = (r << 1) | (c & 1u);
    code[s] = std::uint16_t(r);
  }
}

// The histogram must use two symbols at least, so that every code is complete (every inflater takes
// that; a lone symbol or none at all are special cases some refuse). Unused extra symbols cost a
// few header bits.
void two_symbols_at_least(std::uint32_t* freq, int nsym) {
  int used = 0;
  for (int s = 0; s < nsym; ++s) used += freq[s] != 0;
  for (int s = 0; used < 2 && s < nsym; ++s)
    if (!freq[s]) freq[s] = 1, ++used;
}

struct Block {
  const std::uint32_t* tokens;
  std::size_t count;
  const std::uint8_t* bytes;  // the input the tokens cover, for a stored block
  std::size_t size;
  std::uint32_t lit_freq[kLitSyms];  // counted by the parse; [256] (end of block) set here
  std::uint32_t dist_freq[kDistSyms];
};

std::uint64_t extra_bits(const Block& b) {
  std::uint64_t e = 0;
  for (int c = 0; c < 29; ++c) e += std::uint64_t(b.lit_freq[257 + c]) * kLengthExtra[c];
  for (int c = 0; c < kDistSyms; ++c) e += std::uint64_t(b.dist_freq[c]) * kDistExtra[c];
  return e;
}

std::uint64_t coded_bits(const Block& b, const std::uint8_t* lit_len, const std::uint8_t* dist_len) {
  std::uint64_t bits = extra_bits(b);
  for (int s = 0; s < kLitSyms; ++s) bits += std::uint64_t(b.lit_freq[s]) * lit_len[s];
  for (int s = 0; s < kDistSyms; ++s) bits += std::uint64_t(b.dist_freq[s]) * dist_len[s];
  return bits;
}

void write_tokens(BitWriter& w, const Block& b, const std::uint8_t* lit_len, const std::uint16_t* lit_code,
                  const std::uint8_t* dist_len, const std::uint16_t* dist_code) {
  // A length - 3's code and extra bits as one put.
  std::uint32_t len_value[256];
  std::uint8_t len_bits[256];
  for (int l = 0; l < 256; ++l) {
    const int c = kCodes.length_code[l];
    len_value[l] = lit_code[257 + c] | std::uint32_t(l + 3 - kLengthBase[c]) << lit_len[257 + c];
    len_bits[l] = std::uint8_t(lit_len[257 + c] + kLengthExtra[c]);
  }
  std::size_t k = 0;
  for (; k < b.count; ++k) {
    const std::uint32_t t = b.tokens[k];
    if (t < 256) {
      w.put(lit_code[t], lit_len[t]);
    } else {
      const std::uint32_t l = (t >> 16) & 0xffu, d = t & 0xffffu;
      w.put(len_value[l], len_bits[l]);
      const int c = kCodes.dist(d);
      w.put(dist_code[c] | std::uint64_t(d + 1 - kDistBase[c]) << dist_len[c], unsigned(dist_len[c] + kDistExtra[c]));
    }
    w.flush();
  }
  w.put(lit_code[256], lit_len[256]);
  w.flush();
}

// A stored block (or several: 65535 bytes each at most) of bytes[0, n); the last is final if `final`.
void write_stored(BitWriter& w, const std::uint8_t* bytes, std::size_t n, bool final) {
  do {
    const std::size_t k = std::min<std::size_t>(n, 65535);
    n -= k;
    w.put(final && n == 0 ? 1 : 0, 1);
    w.put(0, 2);
    w.align();
    const std::uint8_t head[4] = {std::uint8_t(k), std::uint8_t(k >> 8), std::uint8_t(~k), std::uint8_t(~k >> 8)};
    std::memcpy(w.out + w.pos, head, 4);
    if (k) std::memcpy(w.out + w.pos + 4, bytes, k);
    w.pos += 4 + k;
    bytes += k;
  } while (n > 0);
}

std::uint64_t stored_bits(const BitWriter& w, std::size_t n) {
  const std::uint64_t pieces = n == 0 ? 1 : (n + 65534) / 65535;
  const std::uint64_t first_pad = (8u - ((w.bits + 3u) & 7u)) & 7u;
  return 3 + first_pad + 32 + (pieces - 1) * (8 + 32) + 8 * std::uint64_t(n);
}

// The block as the smallest of the three types; false when it would not fit in `room`.
bool write_block(BitWriter& w, std::size_t room, Block& b, bool final) {
  b.lit_freq[256] = 1;
  std::uint32_t lit_freq[kLitSyms], dist_freq[kDistSyms];  // with the two-symbol rule applied
  std::memcpy(lit_freq, b.lit_freq, sizeof lit_freq);
  std::memcpy(dist_freq, b.dist_freq, sizeof dist_freq);
  two_symbols_at_least(lit_freq, kLitSyms);
  two_symbols_at_least(dist_freq, kDistSyms);
  std::uint8_t len[kLitSyms + kDistSyms];  // literal/length lengths, then distance lengths
  huffman_lengths(lit_freq, kLitSyms, kMaxBits, len);
  huffman_lengths(dist_freq, kDistSyms, kMaxBits, len + kLitSyms);
  int hlit = kLitSyms, hdist = kDistSyms;
  while (hlit > 257 && len[hlit - 1] == 0) --hlit;
  while (hdist > 1 && len[kLitSyms + hdist - 1] == 0) --hdist;
  // The code lengths as one sequence (literal/length then distance), run-length coded with 16/17/18.
  std::uint8_t seq[kLitSyms + kDistSyms];
  std::memcpy(seq, len, std::size_t(hlit));
  std::memcpy(seq + hlit, len + kLitSyms, std::size_t(hdist));
  const int total = hlit + hdist;
  std::uint8_t cl_sym[kLitSyms + kDistSyms], cl_extra[kLitSyms + kDistSyms];
  int ncl = 0;
  std::uint32_t cl_freq[kClSyms] = {};
  for (int i = 0; i < total;) {
    const std::uint8_t v = seq[i];
    int run = 1;
    while (i + run < total && seq[i + run] == v) ++run;
    i += run;
    if (v == 0) {
      while (run >= 11) {
        const int r = std::min(run, 138);
        cl_sym[ncl] = 18, cl_extra[ncl++] = std::uint8_t(r - 11), run -= r;
      }
      if (run >= 3) cl_sym[ncl] = 17, cl_extra[ncl++] = std::uint8_t(run - 3), run = 0;
    } else {
      cl_sym[ncl] = v, cl_extra[ncl++] = 0, --run;
      while (run >= 3) {
        const int r = std::min(run, 6);
        cl_sym[ncl] = 16, cl_extra[ncl++] = std::uint8_t(r - 3), run -= r;
      }
    }
    while (run-- > 0) cl_sym[ncl] = v, cl_extra[ncl++] = 0;
  }
  for (int k = 0; k < ncl; ++k) ++cl_freq[cl_sym[k]];
  two_symbols_at_least(cl_freq, kClSyms);
  std::uint8_t cl_len[kClSyms];
  huffman_lengths(cl_freq, kClSyms, kMaxClBits, cl_len);
  int hclen = kClSyms;
  while (hclen > 4 && cl_len[kClOrder[hclen - 1]] == 0) --hclen;
  std::uint64_t header = 3 + 5 + 5 + 4 + 3 * std::uint64_t(hclen);
  for (int k = 0; k < ncl; ++k) {
    const int s = cl_sym[k];
    header += cl_len[s] + (s == 16 ? 2 : s == 17 ? 3 : s == 18 ? 7 : 0);
  }
  const std::uint64_t dynamic_bits = header + coded_bits(b, len, len + kLitSyms);

  std::uint8_t fixed_len[kLitSyms + 2 + kDistSyms];  // 288 literal/length lengths, then the distances'
  std::fill(fixed_len, fixed_len + 144, std::uint8_t(8));
  std::fill(fixed_len + 144, fixed_len + 256, std::uint8_t(9));
  std::fill(fixed_len + 256, fixed_len + 280, std::uint8_t(7));
  std::fill(fixed_len + 280, fixed_len + 288, std::uint8_t(8));
  std::fill(fixed_len + 288, fixed_len + 288 + kDistSyms, std::uint8_t(5));
  const std::uint64_t fixed_bits = 3 + coded_bits(b, fixed_len, fixed_len + 288);
  const std::uint64_t stored = stored_bits(w, b.size);

  const std::uint64_t best = std::min({dynamic_bits, fixed_bits, stored});
  if (w.bytes_after(best) + 8 > room) return false;
  if (best == stored) {
    write_stored(w, b.bytes, b.size, final);
    return true;
  }
  std::uint16_t code[kLitSyms + 2 + kDistSyms];
  w.put(final ? 1 : 0, 1);
  if (best == dynamic_bits) {
    w.put(2, 2);
    w.put(std::uint64_t(hlit - 257), 5);
    w.put(std::uint64_t(hdist - 1), 5);
    w.put(std::uint64_t(hclen - 4), 4);
    w.flush();
    for (int k = 0; k < hclen; ++k) {
      w.put(cl_len[kClOrder[k]], 3);
      w.flush();
    }
    std::uint16_t cl_code[kClSyms];
    canonical_codes(cl_len, kClSyms, cl_code);
    for (int k = 0; k < ncl; ++k) {
      const int s = cl_sym[k];
      w.put(cl_code[s], cl_len[s]);
      w.put(cl_extra[k], s == 16 ? 2 : s == 17 ? 3 : s == 18 ? 7 : 0);
      w.flush();
    }
    canonical_codes(len, kLitSyms, code);
    canonical_codes(len + kLitSyms, kDistSyms, code + kLitSyms);
    write_tokens(w, b, len, code, len + kLitSyms, code + kLitSyms);
  } else {
    w.put(1, 2);
    canonical_codes(fixed_len, 288, code);
    canonical_codes(fixed_len + 288, kDistSyms, code + 288);
    write_tokens(w, b, fixed_len, code, fixed_len + 288, code + 288);
  }
  return true;
}

}  // namespace

void huffman_code_lengths(const std::uint32_t* freq, int nsym, int limit, std::uint8_t* len) {
  if (nsym < 2 || nsym > kLitSyms || limit < 1 || limit > kMaxBits)
    throw std::invalid_argument("deflate: huffman_code_lengths takes 2..286 symbols, limits 1..15");
  int used = 0;
  for (int s = 0; s < nsym; ++s) used += freq[s] != 0 && freq[s] < (1u << 23);
  if (used < 2 || (1 << limit) < used)
    throw std::invalid_argument("deflate: huffman_code_lengths needs 2..2^limit symbols used, each < 2^23 times");
  huffman_lengths(freq, nsym, limit, len);
}

DeflateWriter::DeflateWriter() : table_(std::size_t(2) << kHashBits, 0), tokens_(kBlockTokens) {}

std::size_t DeflateWriter::compress(const std::uint8_t* p, std::size_t n, std::uint8_t* out, std::size_t room,
                                   DeflateEnd end) {
  const std::size_t z = compress_blocks(p, n, out, room, end);
  forget(p, n);
  return z;
}

// Empties the buckets that p[0, n) filled, so that the next call starts from an empty table and the
// output depends on the input alone: the whole table for a large input, else bucket by bucket (a
// 1-line ZIPS chunk's half is 6 KiB beside the table's 128 KiB).
void DeflateWriter::forget(const std::uint8_t* p, std::size_t n) {
  if (n >= table_.size() / 4) {
    std::fill(table_.begin(), table_.end(), 0u);
    return;
  }
  for (std::size_t j = 0; j + kMinMatch <= n; ++j) {
    std::uint32_t* const bucket = table_.data() + 2 * hash(load32(p + j));
    bucket[0] = bucket[1] = 0;
  }
}

std::size_t DeflateWriter::compress_blocks(const std::uint8_t* p, std::size_t n, std::uint8_t* out, std::size_t room,
                                          DeflateEnd end) {
  BitWriter w{out};
  std::uint32_t* const table = table_.data();
  std::uint32_t* const tokens = tokens_.data();
  const std::size_t hash_end = n >= kMinMatch ? n - kMinMatch + 1 : 0;  // positions with 4 bytes to hash
  std::size_t i = 0;
  Block b;
  b.tokens = tokens;
  // Blocks of kBlockTokens tokens; none at all for an empty sync-flushed stream, one empty final block
  // for an empty final one.
  for (bool more = n > 0 || end == DeflateEnd::final_block; more; more = i < n) {
    std::fill(b.lit_freq, b.lit_freq + kLitSyms, 0u);
    std::fill(b.dist_freq, b.dist_freq + kDistSyms, 0u);
    const std::size_t start = i;
    std::size_t k = 0;
    while (k < kBlockTokens && i < hash_end) {
      const std::uint32_t cur = load32(p + i);
      std::uint32_t* const bucket = table + 2 * hash(cur);
      const std::uint32_t tag = tag_of(cur);
      const std::uint32_t e0 = bucket[0], e1 = bucket[1];
      bucket[1] = e0;
      bucket[0] = tag | std::uint32_t(i & 0xffffu);
      // Only an entry with the same tag can hold these 4 bytes: the others are passed over without
      // reading their data. An entry may also be empty (0) or 64 KiB back (positions are 16-bit): a
      // match is taken only where the bytes agree, within p and the window.
      const bool t0 = (e0 ^ tag) >> 16 == 0, t1 = (e1 ^ tag) >> 16 == 0;
      if (!(t0 | t1)) {
        tokens[k++] = p[i];
        ++b.lit_freq[p[i]];
        ++i;
        continue;
      }
      const std::size_t reach = std::min<std::size_t>(kWindow, i);
      std::uint32_t dist = std::uint32_t(std::uint16_t(i - e0 - 1)) + 1;  // 1..65536
      const std::uint32_t dist2 = std::uint32_t(std::uint16_t(i - e1 - 1)) + 1;
      const bool ok1 = t0 && dist <= reach && load32(p + i - dist) == cur;
      const bool ok2 = t1 && dist2 <= reach && load32(p + i - dist2) == cur;
      if (!(ok1 | ok2)) {
        tokens[k++] = p[i];
        ++b.lit_freq[p[i]];
        ++i;
        continue;
      }
      const std::size_t max = std::min(kMaxMatch, n - i);
      std::size_t len = ok1 ? extend(p + i, p + i - dist, max) : 0;
      if (ok2 && len < max) {
        const std::size_t len2 = extend(p + i, p + i - dist2, max);
        if (len2 > len) len = len2, dist = dist2;
      }
      tokens[k++] = kMatchFlag | std::uint32_t(len - 3) << 16 | (dist - 1);
      ++b.lit_freq[257 + kCodes.length_code[len - 3]];
      ++b.dist_freq[kCodes.dist(dist - 1)];
      // The positions inside a short match go into the table (they find the repeats that follow); a
      // long one's are skipped (long matches are mostly runs, whose positions all hash alike), but its
      // last, so that the run goes on at distance 1.
      const std::size_t next = i + len;
      for (std::size_t j = len < kInsertBelow ? i + 1 : next - 1; j < next && j < hash_end; ++j)
        insert(table, load32(p + j), j);
      i = next;
    }
    for (; k < kBlockTokens && i < n && i >= hash_end; ++i) {  // the last 3 bytes
      tokens[k++] = p[i];
      ++b.lit_freq[p[i]];
    }
    b.count = k;
    b.bytes = p + start;
    b.size = i - start;
    if (!write_block(w, room, b, end == DeflateEnd::final_block && i >= n)) return 0;
  }
  if (end == DeflateEnd::sync_flush) {  // an empty stored block: BFINAL 0, BTYPE 00, align, LEN 0, NLEN 0xffff
    if (w.bytes_after(3 + 7) + 4 + 8 > room) return 0;
    w.put(0, 3);
    w.align();
    const std::uint8_t tail[4] = {0x00, 0x00, 0xff, 0xff};
    std::memcpy(w.out + w.pos, tail, 4);
    w.pos += 4;
  } else if (w.bits) {
    w.flush();
    if (w.bits) ++w.pos;  // the last partial byte (its upper bits zero)
  }
  return w.pos;
}

}  // namespace clshade
