// Tiered comparison of two Frames (a backend under test against the reference): per channel the
// pixels that differ, max absolute / relative differences, a normalised error and the first
// mismatches with coordinates. Used by tests/cl/cl_vs_ref_test.cpp and the CLI's --verify.
#pragma once
#include <cstddef>
#include <string>
#include <vector>

#include "render/image/frame.h"

namespace clshade {

// A value passes when |a - b| <= abs or |a - b| <= rel * max(|a|, |b|). Equal infinities pass,
// NaN passes only against NaN.
struct Tolerance {
  double abs = 0, rel = 0;
};

// The tiers. Coverage (A) and id must be identical. G-buffer planes (Z, N, P, albedo) pass per value.
// Shaded colour (R, G, B) passes per value within color, and the whole channel within
// color_normalized (||a - b||_2 / ||b||_2).
struct CompareTolerances {
  Tolerance z{1e-6, 2e-6};
  Tolerance normal{2e-6, 0};
  Tolerance position{1e-6, 2e-6};
  // UV: the same weights and products as P on both sides (recipe 8), so the same tier.
  Tolerance uv{1e-6, 2e-6};
  Tolerance albedo{0, 0};
  Tolerance color{1e-4, 1e-4};
  double color_normalized = 1e-5;
  // When either frame holds colour packed to half (Frame::rgba_half), both sides are compared as
  // halves (the float side rounded to nearest even): floats a few ulp apart can round to adjacent
  // halves, so one half ulp (2^-10 relative, 2^-24 absolute for subnormals) passes. Albedo stays exact.
  Tolerance color_half{0x1p-24, 0x1p-10};
  double color_half_normalized = 1e-4;
};

// The default tolerances, as stated in the README (pow on the device vs libm covers the colour).
CompareTolerances default_tolerances();

struct ChannelDiff {
  std::string name;              // "R", "G", "B", "A", "Z", "N.X", ..., "albedo.B", "id"
  std::size_t compared = 0;      // pixels compared
  std::size_t differing = 0;     // pixels whose values are not identical
  std::size_t failing = 0;       // pixels beyond the tolerance
  double max_abs = 0, max_rel = 0;  // over finite pairs
  double normalized = 0;         // ||a - b||_2 / ||b||_2 over finite pairs (0 when ||b|| = 0 and equal)
  struct Mismatch {
    int x, y;
    double a, b;
  };
  std::vector<Mismatch> first;   // the first failing pixels (row-major), at most max_mismatches
  bool ok = true;                // within this channel's tier
};

struct FrameDiff {
  std::vector<ChannelDiff> channels;
  std::string size_error;        // non-empty when the frames cannot be compared (sizes, missing planes)
  bool colour_as_half = false;   // R, G, B, A (and albedo) compared as halves (a side was packed)
  bool ok() const;
  // One line per channel: name, differing/compared, max abs, max rel, normalised error, verdict;
  // then the first mismatches of each failing channel.
  std::string report() const;
};

// Compares every plane present in both frames (a = under test, b = reference).
FrameDiff compare_frames(const Frame& a, const Frame& b, const CompareTolerances& tol = default_tolerances(),
                         std::size_t max_mismatches = 8);

}  // namespace clshade
