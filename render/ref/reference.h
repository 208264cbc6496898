// The CPU reference renderer (namespace clshade::ref): docs/recipe.md written as plainly as possible.
// Single-threaded. CPU twin of kernels/*.cl; the tests compare the two.
#pragma once
#include <cstdint>
#include <vector>

#include "render/image/gbuffer.h"
#include "render/scene/frame_setup.h"

namespace clshade::ref {

// Renders one frame of `setup`, filling the planes `outputs` asks for.
Frame render_frame(const FrameSetup& setup, const Outputs& outputs);

// Recipe 9 for every covered pixel of `gbuffer` (CPU twin of kernels/shade.cl shade_gbuffer): the
// material of the pixel's material plane when the G-buffer has one (a rasterized scene with material
// tables), else setup.objects[id].material, kd replaced by the G-buffer's albedo where it
// has one, the gouraud colour as is where it has one; empty pixels get the background. Fills the
// planes `outputs` asks for (Z, N, P, UV, id from the G-buffer, albedo = the kd used). Throws
// std::invalid_argument for an id without an object, or a Z or UV output without its plane.
Frame shade_gbuffer(const FrameSetup& setup, const GBuffer& gbuffer, const Outputs& outputs);

// Recipe 9's per-pixel material: kd replaced by `albedo` (kd times the texture and vertex colour, or
// a relit G-buffer's albedo), and ka scaled with it, ka * (albedo / kd) per channel (ka as it is
// where kd is 0 or that value is not finite), so that ambient light shows the texture as diffuse
// light does. Used by shade_gbuffer and shade_vertices.
MaterialSetup with_albedo(MaterialSetup m, const float albedo[3]);

// Shading of one sample (recipe section 9), exposed for the hand-computed tests.
// n must be unit length (or zero); returns linear RGB.
glm::vec3 shade_sample(const FrameSetup& setup, const MaterialSetup& material, glm::vec3 n, glm::vec3 p);

// Texture sampling (recipe section 11, render/ref/texture.cpp), exposed for the hand-computed tests.
struct UvDerivatives {
  // The transformed uv's screen derivatives as numerator / s (recipe 11.2-11.3: d(u')/dx = nux / s,
  // d(v')/dx = nvx / s, d(u')/dy = nuy / s, d(v')/dy = nvy / s, s the pw sum; kernels/texture.cl's
  // names), so that the LOD divides once, by s^2. s = 1: the numerators are the derivatives.
  float nux = 0, nvx = 0, nuy = 0, nvy = 0;
  float s = 1;
};
float wrap_coordinate(float u, WrapMode mode);
int wrap_texel(int i, int n, WrapMode mode);
glm::vec3 sample_bilinear(const Texture& t, int level, float u, float v);
float lod_log2(float r);  // recipe 11.3's log2 (exponent plus a polynomial of the mantissa)
float texture_lod(const Texture& t, const UvDerivatives& d);
glm::vec3 sample_texture(const Texture& t, float u, float v, const UvDerivatives& d);

// Coverage helpers (recipe sections 4-6), exposed for the rasterization tests.
struct WindowVertex {
  std::int64_t x, y;  // 1/256 pixel
};
std::int64_t edge_function(WindowVertex a, WindowVertex b, std::int64_t sx, std::int64_t sy);
bool is_top_left(WindowVertex a, WindowVertex b);
WindowVertex snap_to_window(glm::vec4 clip, int width, int height);

}  // namespace clshade::ref
