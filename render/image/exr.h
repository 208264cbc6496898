// OpenEXR encode/decode of rendered frames: single-part for one camera, multi-part for a batch.
// The only translation unit family that includes OpenEXR headers.
#pragma once
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "render/image/frame.h"
#include "render/limits.h"
#include "render/image/outputs.h"

namespace clshade {
namespace exr_zip {
struct ZipProfile;
}

// How encode_exr compresses. ZIP and ZIPS chunks are compressed by clshade (libdeflate, ISA-L for
// float colour, our own coder for half colour's ZIP, on exr_threads() threads; render/image/exr_zip.h)
// and written by OpenEXRCore; every other compression is OpenEXR's own (its global thread pool, the
// same thread count).
constexpr int kDefaultExrZipLevel = 1;  // libdeflate level 1..12 (docs/opencl.md: the size/time table)
struct ExrEncodeOptions {
  int zip_level = kDefaultExrZipLevel;  // libdeflate's level, for every part `deflater` leaves to it
  // Which deflate makes ZIP/ZIPS chunks: automatic = ISA-L (exr_zip::kIsalLevel) for float colour
  // where the build has ISA-L, exr_zip::Deflater::greedy (our own coder, render/image/deflate_writer.h)
  // for half colour's ZIP, libdeflate at zip_level otherwise; the others force one (tests, bench/;
  // isal and halves fall back to libdeflate in a build without ISA-L, greedy_halves's second half too).
  enum class Deflater { automatic, libdeflate, isal, halves, greedy, greedy_halves } deflater = Deflater::automatic;
  bool openexr_zip = false;  // ZIP/ZIPS through OpenEXR's C++ writer (zlib) instead: the old path, for tests and bench/
  exr_zip::ZipProfile* profile = nullptr;  // clshade's ZIP path adds its stage times here (bench/exr_bench.cpp)
};

// Channel names and types follow docs/scene.md ("Outputs"). Part names "frame0000", ... when
// `multipart` (a batch), even for one frame. worldToCamera and
// worldToNDC are stored in OpenEXR's row-vector convention (p' = p * M), i.e. the transpose of the
// column-vector math, which is the same 16 floats in the same order as glm's column-major storage.
// Throws std::invalid_argument for an unknown compression or planes that do not match `outputs`.
std::vector<std::uint8_t> encode_exr(const std::vector<Frame>& frames, const Outputs& outputs, bool multipart,
                                     const ExrEncodeOptions& options = {});
void write_exr_file(const std::string& path, const std::vector<Frame>& frames, const Outputs& outputs,
                    bool multipart);
// A file built one frame at a time, for a pipelined batch (render/batch_exr.h): add() encodes a
// frame as soon as it is rendered, finish() writes the headers, offset tables and chunks once. The
// bytes are those encode_exr makes of the same frames with the same arguments (tests/image/exr_test).
// ZIP/ZIPS: add() compresses the frame's chunks (exr_threads() threads) and hands the frame back,
// only its compressed chunks stay; other compressions: add() keeps the frame and finish() encodes
// them all with OpenEXR's own writer, as encode_exr does.
class ExrBatchWriter {
 public:
  // Throws std::invalid_argument for what encode_exr refuses before looking at a frame.
  ExrBatchWriter(const Outputs& outputs, bool multipart, std::size_t frame_count, const ExrEncodeOptions& options = {});
  ~ExrBatchWriter();
  ExrBatchWriter(const ExrBatchWriter&) = delete;
  ExrBatchWriter& operator=(const ExrBatchWriter&) = delete;
  // Frame `index` (< frame_count, each once, any order). Returns the frame, planes intact (to recycle),
  // when the writer no longer needs it, or an empty Frame when it keeps it until finish().
  // Throws std::invalid_argument for a frame encode_exr would refuse.
  Frame add(std::size_t index, Frame&& frame);
  // The file; every frame must have been added. Call once (this or finish_to_file).
  std::vector<std::uint8_t> finish();
  // The same bytes as a std::string (a service's reply payload, written there once: no copy).
  std::string finish_text();
  // The same bytes written to `path` (ZIP/ZIPS: straight from the chunks, no copy of the file in
  // memory); throws std::runtime_error naming the path.
  void finish_to_file(const std::string& path);
  // ZIP/ZIPS, two frames or more: creates `path` now (std::runtime_error naming it if it cannot) and
  // writes each frame's chunks into it as add() compresses them, where the headers will put them, so
  // that finish_to_file(path) (the same path) is left with the headers, offset tables and chunk
  // leaders. The bytes are the same. Until finish_to_file succeeds, the writer removes `path` when it
  // is destroyed (a failed batch leaves no file). Otherwise, or for a path that is not a regular
  // file, it does nothing. Call before the first add().
  void write_as_added(const std::string& path);
  double early_write_ms() const;  // time add() spent writing chunks into the file (write_as_added)
  std::size_t parts_written_early() const;  // parts whose chunks add() wrote into the file
  std::uint64_t bytes_written_by_finish() const;  // what finish_to_file wrote itself (ZIP/ZIPS)
  bool keeps_frames() const;  // add() keeps frames (a compression other than ZIP/ZIPS, or options.openexr_zip)

 private:
  template <class Bytes>
  Bytes finish_as();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// A job's result: the single-part files `files` (each written by encode_exr, in frame order) as
// one multi-part file with parts "frame0000", ...: every header copied as it is (plus the part's
// name and type), every compressed chunk copied as it is stored, no decode and no re-encode;
// OpenEXRCore writes the headers and offset tables. Decodes to the frames encode_exr(frames,
// outputs, true) holds. Throws std::runtime_error naming the file that is not one scanline part of
// outputs.compression, or differs in size from the first.
std::vector<std::uint8_t> assemble_exr_files(const std::vector<std::string>& files, const Outputs& outputs);

// Writes bytes encode_exr made to `path` (what write_exr_file does after encoding); throws
// std::runtime_error naming the path.
void write_exr_bytes(const std::string& path, const std::vector<std::uint8_t>& bytes);

// Reads every part of an EXR written by encode_exr back into frames (channels present are filled;
// half channels widened to float). For tests, the CLI preview and (with a strict policy) the
// G-buffer upload. Throws std::runtime_error with a clear message.
// Limits apply in both modes; `untrusted` adds the strict checks for files from outside.
struct ExrReadPolicy {
  int max_width = kImageSideBound, max_height = kImageSideBound;
  bool untrusted = false;  // only flat scanline/tiled, NONE/RLE/ZIPS/ZIP, single part, finite values
  bool allow_infinite_depth = true;  // untrusted: +inf is still accepted in Z (the contract's "empty")
  int max_parts = 1024;              // parts per file
  std::uint64_t max_total_pixels = std::uint64_t(1) << 28;  // summed over parts, checked before allocating
};
std::vector<Frame> decode_exr(const std::vector<std::uint8_t>& bytes, const ExrReadPolicy& policy);
std::vector<Frame> read_exr_file(const std::string& path, const ExrReadPolicy& policy);

// Header-only description of each part (for the CLI and tests); no pixel data is read.
struct ExrChannelInfo {
  std::string name;
  std::string type;  // "half", "float" or "uint"
};
struct ExrPartInfo {
  std::string name;         // part name ("" for a single-part file without one)
  int width = 0, height = 0;
  bool tiled = false;
  std::string compression;  // lower-case OpenEXR name, as in Outputs::compression
  std::vector<ExrChannelInfo> channels;
  std::map<std::string, std::string> string_attributes;  // every string attribute, full key
  bool has_world_to_camera = false, has_world_to_ndc = false;
};
std::vector<ExrPartInfo> inspect_exr(const std::vector<std::uint8_t>& bytes);

// The compression names encode_exr accepts (lower case, as OpenEXR 3.1 spells them).
const std::vector<std::string>& exr_compression_names();

// Sets the encoder's thread count, for clshade's ZIP/ZIPS chunks and OpenEXR's global pool alike
// (0 = hardware concurrency, which is also what a process that never calls this gets).
void set_exr_threads(int threads);
int exr_threads();  // the count in effect (>= 1)

}  // namespace clshade
