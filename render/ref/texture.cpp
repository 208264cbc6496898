// Reference texture sampling (docs/recipe.md section 11): coordinate wrap, texel fetch, bilinear and
// trilinear filtering and the LOD, written out step by step. CPU twin of kernels/texture.cl (same
// function names); the tests compare the two and check this file against hand-computed values.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>

#include "render/ref/reference.h"

namespace clshade::ref {

// Recipe 11.4: the coordinate reduced to one period, so that texel indices stay small for any float.
float wrap_coordinate(float u, WrapMode mode) {
  if (!std::isfinite(u)) u = 0.0f;  // never from valid input; both sides agree on it anyway
  switch (mode) {
    case WrapMode::repeat: return u - std::floor(u);                           // [0, 1] (1 by rounding)
    case WrapMode::mirrored_repeat: return u - 2.0f * std::floor(u * 0.5f);   // [0, 2]
    case WrapMode::clamp: return std::min(std::max(u, 0.0f), 1.0f);           // [0, 1]
  }
  return u;
}

// Recipe 11.4: a texel index of a level n texels wide, i in [-1, 2n], into [0, n-1].
int wrap_texel(int i, int n, WrapMode mode) {
  switch (mode) {
    case WrapMode::repeat: return i < 0 ? i + n : (i >= n ? i - n : i);
    case WrapMode::clamp: return std::min(std::max(i, 0), n - 1);
    case WrapMode::mirrored_repeat: {
      const int k = i < 0 ? -1 - i : (i >= 2 * n ? i - 2 * n : i);  // into one period [0, 2n)
      return k < n ? k : 2 * n - 1 - k;                              // second half mirrored
    }
  }
  return 0;
}

namespace {

// Texel (x, y) of level l: its three 16-bit values t as floats (exact), the units filters work in.
glm::vec3 fetch_units(const Texture& t, int l, int x, int y) {
  const TextureLevel& lv = t.levels[static_cast<std::size_t>(l)];
  const std::uint16_t* p = &t.texels[4 * (lv.offset + std::size_t(y) * std::size_t(lv.width) + std::size_t(x))];
  return {static_cast<float>(p[0]), static_cast<float>(p[1]), static_cast<float>(p[2])};
}

// Texture units to linear RGB: t / 65535 (a division) per channel.
glm::vec3 linear_of_units(glm::vec3 c) { return {c.x / 65535.0f, c.y / 65535.0f, c.z / 65535.0f}; }

// a + f (b - a) with one rounding of the product and sum (recipe 11.4: fma, correctly rounded on both
// sides, so the kernel's fma gives the same values).
glm::vec3 lerp3(glm::vec3 a, glm::vec3 b, float f) {
  return {std::fma(f, b.x - a.x, a.x), std::fma(f, b.y - a.y, a.y), std::fma(f, b.z - a.z, a.z)};
}

// Recipe 11.4: bilinear filtering on level l at wrapped coordinates, in texel units (t, not t / 65535).
glm::vec3 bilinear_units(const Texture& t, int l, float u, float v) {
  const TextureLevel& lv = t.levels[static_cast<std::size_t>(l)];
  const float x = wrap_coordinate(u, t.sampler.wrap_s) * static_cast<float>(lv.width) - 0.5f;   // texel centres at i + 0.5
  const float y = wrap_coordinate(v, t.sampler.wrap_t) * static_cast<float>(lv.height) - 0.5f;
  const float x0 = std::floor(x), y0 = std::floor(y);
  const float fx = x - x0, fy = y - y0;  // weights of the right / lower texels
  const int i0 = static_cast<int>(x0), j0 = static_cast<int>(y0);
  const int ia = wrap_texel(i0, lv.width, t.sampler.wrap_s), ib = wrap_texel(i0 + 1, lv.width, t.sampler.wrap_s);
  const int ja = wrap_texel(j0, lv.height, t.sampler.wrap_t), jb = wrap_texel(j0 + 1, lv.height, t.sampler.wrap_t);
  const glm::vec3 top = lerp3(fetch_units(t, l, ia, ja), fetch_units(t, l, ib, ja), fx);
  const glm::vec3 bottom = lerp3(fetch_units(t, l, ia, jb), fetch_units(t, l, ib, jb), fx);
  return lerp3(top, bottom, fy);
}

}  // namespace

// Recipe 11.4-11.5: bilinear filtering on level l, then the one division per channel.
glm::vec3 sample_bilinear(const Texture& t, int l, float u, float v) { return linear_of_units(bilinear_units(t, l, u, v)); }

// Recipe 11.3's log2 of r >= 0: the biased exponent e of r's bits minus 127 plus x * q(x), x the
// mantissa as a number in [1, 2) minus 1 and q a fixed degree-8 polynomial (Horner with fma, float; a
// Chebyshev fit of log2(1 + x) / x on [0, 1]: |error| <= 1.5e-7 against log2 for r in [1, 2)).
// Exact at powers of 2.
float lod_log2(float r) {
  std::uint32_t bits;
  std::memcpy(&bits, &r, 4);
  const float e = static_cast<float>(static_cast<int>((bits >> 23) & 0xFFu) - 127);  // the exponent
  const std::uint32_t mbits = (bits & 0x7FFFFFu) | 0x3F800000u;                       // 1.mantissa
  float m;
  std::memcpy(&m, &mbits, 4);
  const float x = m - 1.0f;  // [0, 1)
  float p = 0.0073954020626842976f;
  p = std::fma(p, x, -0.04194501042366028f);
  p = std::fma(p, x, 0.11183207482099533f);
  p = std::fma(p, x, -0.1962389498949051f);
  p = std::fma(p, x, 0.27522119879722595f);
  p = std::fma(p, x, -0.3582990765571594f);
  p = std::fma(p, x, 0.48067888617515564f);
  p = std::fma(p, x, -0.7213395237922668f);
  p = std::fma(p, x, 1.4426950216293335f);
  return std::fma(x, p, e);  // log2(2^e * (1 + x)) = e + log2(1 + x), one rounding
}

// Recipe 11.3: lambda = 0.5 * log2(rho^2), rho^2 = max(|d(uv)/dx|^2, |d(uv)/dy|^2) in level-0 texels,
// clamped to [0, levels - 1] (NaN, 0 and denormals give 0), with the recipe's lod_log2. The
// derivatives come as numerators over d.s: the squares are of the numerators, divided by s^2 once.
float texture_lod(const Texture& t, const UvDerivatives& d) {
  const float w = static_cast<float>(t.width), h = static_cast<float>(t.height);
  const float ax = d.nux * w, bx = d.nvx * h, ay = d.nuy * w, by = d.nvy * h;  // times s
  const float rx = std::fma(ax, ax, bx * bx), ry = std::fma(ay, ay, by * by);  // one rounding of each sum
  const float rho2 = std::max(rx, ry) / (d.s * d.s);                            // rx < ry ? ry : rx, NaN kept
  if (std::isnan(rho2)) return 0.0f;               // NaN derivatives: level 0
  const float lambda = 0.5f * lod_log2(rho2);      // lod_log2, not std::log2: the recipe's own
  const float top = static_cast<float>(t.levels.size() - 1);
  if (!(lambda > 0.0f)) return 0.0f;
  return lambda > top ? top : lambda;
}

// Recipe 11.5: the filter of the texture's sampler at (u, v) with the LOD of `d`.
glm::vec3 sample_texture(const Texture& t, float u, float v, const UvDerivatives& d) {
  switch (t.sampler.filter) {
    case TextureFilter::nearest: {
      const TextureLevel& lv = t.levels[0];
      const int i = static_cast<int>(std::floor(wrap_coordinate(u, t.sampler.wrap_s) * static_cast<float>(lv.width)));
      const int j = static_cast<int>(std::floor(wrap_coordinate(v, t.sampler.wrap_t) * static_cast<float>(lv.height)));
      return linear_of_units(
          fetch_units(t, 0, wrap_texel(i, lv.width, t.sampler.wrap_s), wrap_texel(j, lv.height, t.sampler.wrap_t)));
    }
    case TextureFilter::bilinear: return sample_bilinear(t, 0, u, v);
    case TextureFilter::trilinear: {
      const float lambda = texture_lod(t, d);
      const float l0 = std::floor(lambda);
      const float f = lambda - l0;
      const int a = static_cast<int>(l0), b = std::min(a + 1, static_cast<int>(t.levels.size()) - 1);
      // c_a + f (c_b - c_a) in texel units, then divided once.
      return linear_of_units(lerp3(bilinear_units(t, a, u, v), bilinear_units(t, b, u, v), f));
    }
  }
  return {0.0f, 0.0f, 0.0f};
}

}  // namespace clshade::ref
