// Constants of the numeric recipe both backends implement (docs/recipe.md); kernels/common.cl
// mirrors them and the layout probe checks that it does.
#pragma once

namespace clshade {

constexpr int kSubpixelBits = 8;      // vertex snap: 1/256 pixel (GL_SUBPIXEL_BITS)
constexpr float kGuardBand = 128.0f;  // clip planes |x|,|y| <= kGuardBand * w (docs/recipe.md)
constexpr int kMaxAreaSamples = 8;    // k of an area light (k*k point samples)

// Anti-aliasing (outputs.samples = k*k, k in 1..4): an ordered k x k grid per pixel. Offset a of k
// per axis, in 1/256 pixel from the pixel's left (top) edge: round(256 * (2a + 1) / (2k)). Sample
// s = b*k + a sits at (256*i + offset(a), 256*j + offset(b)); k = 1 is the pixel centre (128).
constexpr int kMaxSampleGrid = 4;
constexpr int kSampleOffsets[kMaxSampleGrid][kMaxSampleGrid] = {
    {128, 0, 0, 0}, {64, 192, 0, 0}, {43, 128, 213, 0}, {32, 96, 160, 224}};
inline int sample_grid(int samples) { return samples == 16 ? 4 : samples == 9 ? 3 : samples == 4 ? 2 : 1; }

}  // namespace clshade
