// Our own raw deflate coder (RFC 1951), built for the split and predicted bytes of EXR ZIP chunks: a
// greedy LZ77 parse with one two-entry hash bucket per position, dynamic Huffman blocks with
// length-limited canonical codes, a 64-bit bit writer. It can end its stream non-final and byte-aligned (an empty
// stored block, zlib's "sync flush"), so that a second coder may go on in the same stream.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

namespace clshade {

// How a stream of DeflateWriter::compress ends.
enum class DeflateEnd {
  sync_flush,   // every block non-final, then an empty stored block: the output ends byte-aligned
  final_block,  // the last block is final (BFINAL 1): a complete raw deflate stream
};

// One coder's state (a 128 KiB hash table, a 64 KiB token buffer), reused across calls; one per thread.
class DeflateWriter {
 public:
  DeflateWriter();
  // Raw deflate of p[0, n) into out[0, room), ending as `end` says (n == 0 gives an empty block).
  // Returns the bytes written, or 0 when they (plus 8 bytes the bit writer may touch beyond its
  // end) would not fit in `room`.
  // The output depends on p[0, n) and `end` alone, not on earlier calls.
  std::size_t compress(const std::uint8_t* p, std::size_t n, std::uint8_t* out, std::size_t room, DeflateEnd end);

 private:
  std::size_t compress_blocks(const std::uint8_t* p, std::size_t n, std::uint8_t* out, std::size_t room,
                              DeflateEnd end);
  void forget(const std::uint8_t* p, std::size_t n);

  // Hash of 4 bytes -> their last two positions, newest first, each as tag << 16 | low 16 bits.
  std::vector<std::uint32_t> table_;
  std::vector<std::uint32_t> tokens_;  // one block's literals and matches (deflate_writer.cpp's layout)
};

// The coder's Huffman code lengths, for tests: for freq[0, nsym) (2 to 286 symbols, at least two
// used, each fewer than 2^23 times), lengths of at most `limit` bits (1..15) into len[0, nsym), 0 for
// unused symbols, forming a complete prefix code. Throws std::invalid_argument otherwise.
void huffman_code_lengths(const std::uint32_t* freq, int nsym, int limit, std::uint8_t* len);

}  // namespace clshade
