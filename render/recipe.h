// Constants of the numeric recipe both backends implement (docs/recipe.md); kernels/common.cl
// mirrors them and the layout probe checks that it does.
#pragma once

namespace clshade {

constexpr int kSubpixelBits = 8;      // vertex snap: 1/256 pixel (GL_SUBPIXEL_BITS)
constexpr float kGuardBand = 128.0f;  // clip planes |x|,|y| <= kGuardBand * w (docs/recipe.md)
constexpr int kMaxAreaSamples = 8;    // k of an area light (k*k point samples)

}  // namespace clshade
