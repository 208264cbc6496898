// binary16 <-> binary32 by bit manipulation (see half.h). Layout: sign 1, exponent 5 (bias 15),
// fraction 10; float: 1, 8 (bias 127), 23. The normal range is rebiased by 127 - 15 = 112.
#include "render/image/half.h"

#include <cmath>
#include <cstring>

namespace clshade {
namespace {

std::uint32_t bits_of(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, 4);
  return u;
}

float float_of(std::uint32_t u) {
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}

// q rounded by its `dropped` low bits out of `shift`, ties to even.
std::uint32_t round_shift(std::uint32_t q, std::uint32_t dropped, int shift) {
  const std::uint32_t halfway = 1u << (shift - 1);
  if (dropped > halfway || (dropped == halfway && (q & 1u))) ++q;
  return q;
}

}  // namespace

std::uint16_t float_to_half(float f) {
  const std::uint32_t x = bits_of(f);
  const std::uint32_t sign = (x >> 16) & 0x8000u;
  const std::uint32_t ax = x & 0x7FFFFFFFu;
  if (ax > 0x7F800000u) return std::uint16_t(sign | 0x7E00u | ((ax >> 13) & 0x3FFu));  // NaN, quiet
  if (ax >= 0x477FF000u) return std::uint16_t(sign | 0x7C00u);  // >= 65520 (65504 + half an ulp) and inf
  if (ax >= 0x38800000u) {  // normal half: rebias, round the 13 dropped fraction bits (a carry is right)
    const std::uint32_t h = (ax >> 13) - (112u << 10);
    return std::uint16_t(sign | round_shift(h, ax & 0x1FFFu, 13));
  }
  // Below 2^-14: a multiple of 2^-24 (subnormal half, or zero, or the smallest normal by rounding).
  const int e = int(ax >> 23);
  if (e < 102) return std::uint16_t(sign);  // below 2^-25: rounds to zero
  const std::uint32_t m = (ax & 0x7FFFFFu) | 0x800000u;  // value = m * 2^(e - 150)
  const int shift = 126 - e;                              // value / 2^-24 = m >> shift, 14 <= shift <= 24
  return std::uint16_t(sign | round_shift(m >> shift, m & ((1u << shift) - 1u), shift));
}

float half_to_float(std::uint16_t h) {
  const std::uint32_t sign = std::uint32_t(h & 0x8000u) << 16;
  const std::uint32_t e = (h >> 10) & 0x1Fu, m = h & 0x3FFu;
  if (e == 0x1Fu) return float_of(sign | 0x7F800000u | (m << 13));  // inf, NaN
  if (e == 0) {                                                     // zero, subnormal: m * 2^-24
    const float v = std::ldexp(float(m), -24);
    return sign ? -v : v;
  }
  return float_of(sign | ((e + 112u) << 23) | (m << 13));
}

void widen_halves(Frame& f) {
  auto widen = [](std::vector<std::uint16_t>& from, std::vector<float>& to) {
    if (from.empty()) return;
    to.resize(from.size());
    for (std::size_t i = 0; i < from.size(); ++i) to[i] = half_to_float(from[i]);
    from.clear();
    from.shrink_to_fit();
  };
  widen(f.rgba_half, f.rgba);
  widen(f.albedo_half, f.albedo);
}

const Frame& float_rgba_of(const Frame& f, std::optional<Frame>& storage) {
  if (!f.rgba.empty() || f.rgba_half.empty()) return f;
  storage.emplace();
  storage->width = f.width;
  storage->height = f.height;
  storage->rgba_half = f.rgba_half;
  widen_halves(*storage);
  return *storage;
}

}  // namespace clshade
