// The images robotics clients consume, made from a rendered Frame: 8-bit sRGB colour with a stated
// tone map, metric depth with a sensor's valid range, and colour-coded labels per object. The rules
// are written in docs/drake.md (Drake's glTF render-server protocol uses all three).
#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include "render/image/frame.h"
#include "render/image/preview.h"

namespace clshade {

// Colour: each of R, G, B (linear, premultiplied by A) is scaled by 2^exposure, clamped to [0, 1],
// sRGB-encoded (IEC 61966-2-1; with srgb false: left linear) and rounded to the nearest of 0..255;
// A is round(255 * clamp(A)). Needs the rgba channel (float or device-packed half).
Rgba8Image color_image(const Frame& frame, double exposure = 0, bool srgb = true);

// srgb_byte (the byte of a linear value, bit for bit as linear_to_srgb + rounding) is in preview.h.

// Depth in metres from the Z channel (eye depth along the optical axis): a pixel nearer than
// min_depth is 0 (too close), one farther than max_depth or with no surface is +inf (too far).
std::vector<float> depth_image_m(const Frame& frame, double min_depth, double max_depth);
// The same in millimetres, 16 bits: round(1000 z); too close 0; too far, no surface, or 65535 mm
// and more: 65535.
std::vector<std::uint16_t> depth_image_mm(const Frame& frame, double min_depth, double max_depth);

// Labels from the id channel: pixel = colours[id] (opaque), `empty` where no object is seen.
// Exact: no shading, no blending, one sample per pixel. Throws std::invalid_argument for an id
// without a colour.
Rgba8Image label_image(const Frame& frame, const std::vector<std::array<std::uint8_t, 3>>& colours,
                       std::array<std::uint8_t, 3> empty);

}  // namespace clshade
