// EXR ZIP / ZIPS chunk compression done by us, so that it runs on every core with libdeflate and
// ISA-L: the scanlines of a chunk packed as the file stores them, the spec's byte split and delta
// predictor, a zlib stream (from one coder, or from two: Deflater::halves). exr.cpp hands the
// finished chunks to OpenEXRCore, which writes the file.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

namespace clshade::exr_zip {

// Where a channel's samples come from and how the file stores them.
enum class Sample {
  half_from_float,  // float plane, stored as half (rounded to nearest even, as Imath::half)
  half_bits,        // binary16 plane, stored as it is
  float_bits,       // float plane, stored as float
  uint_bits,        // uint32 plane, stored as uint
};

struct ChannelSource {
  Sample sample = Sample::float_bits;
  const void* plane = nullptr;  // width * height samples, row 0 first
};

// Which deflate implementation compresses a part's chunks (each writes one standard zlib stream).
enum class Deflater {
  libdeflate,  // at compress_parts' `level`
  isal,        // Intel ISA-L's igzip at kIsalLevel: ~3x faster, larger output (docs/opencl.md's table)
  halves,      // the split's first half (low bytes) by libdeflate at `level`, the second (high bytes)
               // by ISA-L, in one stream (zlib_by_halves); without ISA-L, libdeflate does both halves
  greedy,      // the split's two halves by our own coder (render/image/deflate_writer.h), one after
               // the other in one stream (zlib_by_greedy)
  greedy_halves,  // the first half by our own coder (ending in a sync flush), the second by ISA-L
                  // (libdeflate without it), in one stream
};
constexpr int kIsalLevel = 2;  // ISA-L levels 0..3: 2 is the smallest of the fast ones (3 is as slow as libdeflate)
bool isal_available();          // built with ISA-L (CLSHADE_HAVE_ISAL); else isal parts use libdeflate

// One scanline part: its size and its channels in the file's order (sorted by name).
struct PartSource {
  int width = 0, height = 0;
  std::vector<ChannelSource> channels;
  Deflater deflater = Deflater::libdeflate;
};

constexpr int kZipLines = 16;  // scanlines per chunk: ZIP 16, ZIPS 1 (the spec's fixed values)
constexpr int kZipsLines = 1;

// The bytes of chunk `chunk` as stored uncompressed: per line, per channel, `width` little-endian samples.
std::vector<std::uint8_t> pack_chunk(const PartSource& part, int lines_per_chunk, int chunk);

// For tests: the bytes of chunk `chunk` after the spec's split and predictor, as the deflater gets them.
std::vector<std::uint8_t> transformed_chunk(const PartSource& part, int lines_per_chunk, int chunk);

// Where compress_parts spends its time: CPU ms of the threads, summed over every chunk (bench/exr_bench.cpp).
struct ZipProfile {
  double prepare_ms = 0;  // packing, half rounding, the byte split and the predictor
  double deflate_ms = 0;  // libdeflate_zlib_compress or isal_deflate_stateless
  double copy_ms = 0;     // the stream (or the packed bytes) copied into the chunk's own vector
  int chunks = 0;
};

// Every chunk of every part, compressed by the part's deflater (libdeflate at `level`, 1..12) on `threads` threads
// (>= 1); result[p][c] is chunk c of part p as it goes into the file: the zlib stream, or the packed
// bytes themselves where compressing would not make them smaller (what OpenEXR's readers expect).
// `profile`, when given, receives the stage times (a few clock reads per chunk).
std::vector<std::vector<std::vector<std::uint8_t>>> compress_parts(const std::vector<PartSource>& parts,
                                                                  int lines_per_chunk, int level, int threads,
                                                                  ZipProfile* profile = nullptr);

int chunk_count(const PartSource& part, int lines_per_chunk);

// Deflater::greedy (isal_second false) or greedy_halves (true) on its own, for tests: p[0, n) as one
// zlib stream, [0, n/2) by our coder and [n/2, n) by our coder or ISA-L; empty where it would not
// fit in n - 1 bytes.
std::vector<std::uint8_t> zlib_by_greedy(const std::uint8_t* p, std::size_t n, bool isal_second);

// Deflater::halves on its own, for tests: p[0, n) (n >= 2) as one zlib stream, [0, n/2) by libdeflate
// at `level` with its final block made non-final, [n/2, n) by ISA-L (libdeflate without it), and the
// Adler-32 of all n bytes. Empty where the stream would not fit in n - 1 bytes.
std::vector<std::uint8_t> zlib_by_halves(const std::uint8_t* p, std::size_t n, int level);

// Walks the raw deflate stream s[0, n) (RFC 1951) to its final block, what Deflater::halves does to
// libdeflate's stream. Sets `header_bit` to the bit offset of that block's first header bit (BFINAL)
// and `end_bit` to the offset just past its end-of-block code; false when s is not valid deflate
// within n bytes.
bool find_final_block(const std::uint8_t* s, std::size_t n, std::size_t& header_bit, std::size_t& end_bit);

// For bench/exr_bench.cpp's table of coder pairs: what one coder makes of each half of every chunk
// of `part` (after the split and predictor), as raw deflate, summed over chunks, with the CPU ms it
// took on this thread. `coder`: libdeflate at `level`, isal (the first half as non-final blocks
// ending in a full flush, as a first coder of one stream would write it; needs isal_available()) or
// greedy (the first half ending in a sync flush).
struct HalvesMeasure {
  std::size_t first_bytes = 0, second_bytes = 0;
  double first_ms = 0, second_ms = 0;
  int chunks = 0;
};
HalvesMeasure measure_halves(const PartSource& part, int lines_per_chunk, Deflater coder, int level);

}  // namespace clshade::exr_zip
