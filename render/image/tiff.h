// Single-channel 32-bit float TIFF in memory (libtiff; the only translation unit that includes it):
// the depth image format robotics clients read (Drake's ImageDepth32F, metres).
#pragma once
#include <cstdint>
#include <vector>

namespace clshade {

// Uncompressed, one strip per 64 rows, row 0 at the top (ORIENTATION_TOPLEFT), SAMPLEFORMAT_IEEEFP.
// Throws std::runtime_error when libtiff fails, std::invalid_argument for a bad size.
std::vector<std::uint8_t> encode_tiff_float(int width, int height, const float* pixels);

// Reads back what encode_tiff_float writes (tests); throws std::runtime_error otherwise.
std::vector<float> decode_tiff_float(const std::vector<std::uint8_t>& bytes, int* width, int* height);

}  // namespace clshade
