// Integer command-line values: one rule for the local CLI (client/main.cpp parse_int) and remote
// mode (client/remote.cpp parse_count), each of which words its own error.
#pragma once
#include <optional>
#include <string_view>

namespace clshade {

// `text` as an integer in [lo, hi] (0 <= lo <= hi): decimal digits only (no sign, fraction,
// exponent or spaces), at most 9 of them; nullopt otherwise.
inline std::optional<int> parse_int_arg(std::string_view text, int lo, int hi) {
  if (text.empty() || text.size() > 9) return std::nullopt;
  int v = 0;
  for (const char c : text) {
    if (c < '0' || c > '9') return std::nullopt;
    v = v * 10 + (c - '0');
  }
  if (v < lo || v > hi) return std::nullopt;
  return v;
}

}  // namespace clshade
