// Our own raw deflate coder (RFC 1951), built for the split and predicted bytes of EXR ZIP chunks: a
// greedy LZ77 parse with one two-entry hash bucket per position, dynamic Huffman blocks with
// length-limited canonical codes, a 64-bit bit writer. It can end its stream non-final and byte-aligned (an empty
// stored block, zlib's "sync flush"), so that a second coder may go on in the same stream.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

namespace clshade::deflate {

// How a stream of DeflateWriter::compress ends.
enum class End {
  sync_flush,   // every block non-final, then an empty stored block: the output ends byte-aligned
  final_block,  // the last block is final (BFINAL 1): a complete raw deflate stream
};

// One coder's state (a 128 KiB hash table, a 64 KiB token buffer), reused across calls (nothing is
// cleared between them); one per thread.
class DeflateWriter {
 public:
  DeflateWriter();
  // Raw deflate of p[0, n) into out[0, room), ending as `end` says (n == 0 gives an empty block).
  // Returns the bytes written, or 0 when they (plus 8 bytes the bit writer may touch beyond its
  // end) would not fit in `room`.
  std::size_t compress(const std::uint8_t* p, std::size_t n, std::uint8_t* out, std::size_t room, End end);

 private:
  std::vector<std::uint32_t> table_;   // hash of 4 bytes -> their last two positions (tag << 16 | low 16 bits), newest first
  std::vector<std::uint32_t> tokens_;  // one block's literals and matches (deflate_writer.cpp's layout)
};

}  // namespace clshade::deflate
