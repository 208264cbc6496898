// OpenEXR encode/decode of rendered frames: single-part for one camera, multi-part for a batch.
// The only translation unit family that includes OpenEXR headers.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "render/frame.h"
#include "render/scene.h"

namespace clshade {

// Channel names and types follow docs/scene.md ("Outputs"). Part names "frame0000", ... when
// `multipart` (a batch), even for one frame. Uses OpenEXR's global thread pool.
std::vector<std::uint8_t> encode_exr(const std::vector<Frame>& frames, const Outputs& outputs, bool multipart);
void write_exr_file(const std::string& path, const std::vector<Frame>& frames, const Outputs& outputs,
                    bool multipart);

// Reads every part of an EXR written by encode_exr back into frames (channels present are filled;
// half channels widened to float). For tests, the CLI preview and (with a strict policy) the
// G-buffer upload. Throws std::runtime_error with a clear message.
struct ExrReadPolicy {
  int max_width = 16384, max_height = 16384;
  bool untrusted = false;  // only flat scanline/tiled, NONE/RLE/ZIPS/ZIP, single part, finite values
};
std::vector<Frame> decode_exr(const std::vector<std::uint8_t>& bytes, const ExrReadPolicy& policy);
std::vector<Frame> read_exr_file(const std::string& path, const ExrReadPolicy& policy);

// Sets OpenEXR's global thread count (0 = hardware concurrency).
void set_exr_threads(int threads);

}  // namespace clshade
