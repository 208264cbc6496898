// Tiered frame comparison (see frame_compare.h): exact for coverage and id, abs-or-rel per value for
// the G-buffer planes, max-abs plus normalised error for the shaded colour.
#include "render/image/compare.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "render/image/half.h"

namespace clshade {
namespace {

bool values_pass(double a, double b, const Tolerance& t) {
  if (std::isnan(a) || std::isnan(b)) return std::isnan(a) && std::isnan(b);
  if (std::isinf(a) || std::isinf(b)) return a == b;
  const double d = std::fabs(a - b);
  return d <= t.abs || d <= t.rel * std::max(std::fabs(a), std::fabs(b));
}

bool identical(double a, double b) { return (std::isnan(a) && std::isnan(b)) || a == b; }

template <typename T>
ChannelDiff compare_plane(const std::string& name, const T* a, const T* b, int width, int height,
                          const Tolerance& tol, bool exact, std::size_t max_mismatches) {
  ChannelDiff d;
  d.name = name;
  const std::size_t n = std::size_t(width) * std::size_t(height);
  d.compared = n;
  double err2 = 0, ref2 = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double va = double(a[i]), vb = double(b[i]);
    const bool same = identical(va, vb);
    if (!same) ++d.differing;
    if (std::isfinite(va) && std::isfinite(vb)) {
      const double diff = std::fabs(va - vb);
      d.max_abs = std::max(d.max_abs, diff);
      const double mag = std::max(std::fabs(va), std::fabs(vb));
      if (mag > 0) d.max_rel = std::max(d.max_rel, diff / mag);
      err2 += diff * diff;
      ref2 += vb * vb;
    }
    const bool pass = exact ? same : values_pass(va, vb, tol);
    if (!pass) {
      ++d.failing;
      if (d.first.size() < max_mismatches)
        d.first.push_back({int(i % std::size_t(width)), int(i / std::size_t(width)), va, vb});
    }
  }
  d.normalized = ref2 > 0 ? std::sqrt(err2 / ref2) : (err2 > 0 ? INFINITY : 0.0);
  d.ok = d.failing == 0;
  return d;
}

// A colour group (rgba or albedo) for comparison: the float planes as they are, or (into `scratch`)
// the packed halves widened; in the half domain floats are rounded to half first, as the EXR would
// store them.
const std::vector<float>& colour_planes(const std::vector<float>& floats, const std::vector<std::uint16_t>& halves,
                                        bool half_domain, std::vector<float>& scratch) {
  if (!floats.empty() && !half_domain) return floats;
  if (!floats.empty()) {
    scratch.resize(floats.size());
    for (std::size_t i = 0; i < floats.size(); ++i) scratch[i] = half_to_float(float_to_half(floats[i]));
  } else {
    scratch.resize(halves.size());
    for (std::size_t i = 0; i < halves.size(); ++i) scratch[i] = half_to_float(halves[i]);
  }
  return scratch;
}

bool packed(const std::vector<float>& floats, const std::vector<std::uint16_t>& halves) {
  return floats.empty() && !halves.empty();
}

}  // namespace

CompareTolerances default_tolerances() { return CompareTolerances{}; }

bool FrameDiff::ok() const {
  if (!size_error.empty()) return false;
  for (const auto& c : channels)
    if (!c.ok) return false;
  return true;
}

std::string FrameDiff::report() const {
  std::string out;
  char line[256];
  if (!size_error.empty()) out += "cannot compare: " + size_error + "\n";
  if (colour_as_half) out += "colour compared as half (packed on the device; the other side rounded to nearest even)\n";
  for (const auto& c : channels) {
    std::snprintf(line, sizeof(line),
                  "%-9s differing %zu/%zu, failing %zu, max abs %.3g, max rel %.3g, norm %.3g: %s\n", c.name.c_str(),
                  c.differing, c.compared, c.failing, c.max_abs, c.max_rel, c.normalized, c.ok ? "ok" : "FAIL");
    out += line;
  }
  for (const auto& c : channels) {
    if (c.ok) continue;
    for (const auto& m : c.first) {
      std::snprintf(line, sizeof(line), "  %s at (%d, %d): %.9g vs reference %.9g\n", c.name.c_str(), m.x, m.y, m.a,
                    m.b);
      out += line;
    }
  }
  return out;
}

FrameDiff compare_frames(const Frame& a, const Frame& b, const CompareTolerances& tol, std::size_t max_mismatches) {
  FrameDiff d;
  if (a.width != b.width || a.height != b.height) {
    d.size_error = "sizes differ: " + std::to_string(a.width) + "x" + std::to_string(a.height) + " vs " +
                   std::to_string(b.width) + "x" + std::to_string(b.height);
    return d;
  }
  const int w = a.width, h = a.height;
  const std::size_t n = a.pixel_count();
  auto planes = [&](const std::vector<float>& pa, const std::vector<float>& pb, int count,
                    const std::vector<std::string>& names, const Tolerance& t, bool exact_last) {
    if (pa.empty() && pb.empty()) return;
    if (pa.size() != count * n || pb.size() != count * n) {
      d.size_error += (d.size_error.empty() ? "" : "; ") + names[0] + " planes missing or mis-sized";
      return;
    }
    for (int c = 0; c < count; ++c) {
      const bool exact = exact_last && c == count - 1;
      d.channels.push_back(
          compare_plane(names[c], pa.data() + c * n, pb.data() + c * n, w, h, t, exact, max_mismatches));
    }
  };
  const bool half_rgba = packed(a.rgba, a.rgba_half) || packed(b.rgba, b.rgba_half);
  const bool half_albedo = packed(a.albedo, a.albedo_half) || packed(b.albedo, b.albedo_half);
  d.colour_as_half = half_rgba || half_albedo;
  std::vector<float> scratch_a, scratch_b;
  const auto& ca = colour_planes(a.rgba, a.rgba_half, half_rgba, scratch_a);
  const auto& cb = colour_planes(b.rgba, b.rgba_half, half_rgba, scratch_b);
  if (!ca.empty() || !cb.empty()) {
    const std::size_t first = d.channels.size();
    planes(ca, cb, 4, {"R", "G", "B", "A"}, half_rgba ? tol.color_half : tol.color, true);
    for (std::size_t c = first; c < d.channels.size() && c < first + 3; ++c)
      if (d.channels[c].normalized > (half_rgba ? tol.color_half_normalized : tol.color_normalized))
        d.channels[c].ok = false;
  }
  planes(a.z, b.z, 1, {"Z"}, tol.z, false);
  planes(a.normal, b.normal, 3, {"N.X", "N.Y", "N.Z"}, tol.normal, false);
  planes(a.position, b.position, 3, {"P.X", "P.Y", "P.Z"}, tol.position, false);
  planes(a.uv, b.uv, 2, {"UV.U", "UV.V"}, tol.uv, false);
  planes(colour_planes(a.albedo, a.albedo_half, half_albedo, scratch_a),
         colour_planes(b.albedo, b.albedo_half, half_albedo, scratch_b), 3,
         {"albedo.R", "albedo.G", "albedo.B"}, tol.albedo, false);
  if (!a.id.empty() || !b.id.empty()) {
    if (a.id.size() != n || b.id.size() != n)
      d.size_error += std::string(d.size_error.empty() ? "" : "; ") + "id plane missing or mis-sized";
    else
      d.channels.push_back(compare_plane("id", a.id.data(), b.id.data(), w, h, Tolerance{}, true, max_mismatches));
  }
  return d;
}

}  // namespace clshade
