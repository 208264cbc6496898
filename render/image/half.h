// IEEE 754 binary16 ("half", as OpenEXR's HALF channels store it) conversions on the host, written
// here so that the frame tools (comparison, preview, widening device-packed planes) need no OpenEXR.
// The OpenCL pipeline packs half outputs on the device (vstore_half_rte); tests check both against
// each other and against Imath::half.
#pragma once
#include <cstdint>
#include <optional>

#include "render/image/frame.h"

namespace clshade {

// Rounds to the nearest half, ties to even; overflow gives +-inf (from 65520 up), NaN stays a quiet
// NaN (its payload's top bits kept).
std::uint16_t float_to_half(float f);

// Exact (every half is a float).
float half_to_float(std::uint16_t h);

// Moves a frame's packed half planes (Frame::rgba_half, albedo_half) into its float planes, exactly,
// and drops the halves; a no-op for frames without them. For consumers that work on floats.
void widen_halves(Frame& frame);

// The frame's colour as floats without changing it: `frame` itself when it has float rgba (or no
// packed halves), else a copy in `storage` holding only its size and its widened rgba.
const Frame& float_rgba_of(const Frame& frame, std::optional<Frame>& storage);

}  // namespace clshade
