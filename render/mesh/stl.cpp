// STL importer (ASCII and binary), a small reader of our own. Vertices are not welded and facet
// normals are ignored, so the smooth normals of the unwelded mesh are the face normals (flat shading).
#include <charconv>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#include "render/error.h"
#include "render/mesh/mesh.h"

namespace clshade {

namespace {

const char* const kFormat = "stl";

[[noreturn]] void fail_at_byte(std::uint64_t offset, const std::string& problem) {
  throw MeshError(kFormat, "byte " + std::to_string(offset), problem);
}

[[noreturn]] void fail_at_line(std::size_t line, const std::string& problem) {
  throw MeshError(kFormat, "line " + std::to_string(line), problem);
}

// Checks the vertex/triangle limits for `triangles` unwelded triangles before allocating.
bool over_limits(std::uint64_t triangles, const Limits& limits, std::string* why) {
  if (triangles > limits.max_triangles) {
    *why = std::to_string(triangles) + " triangles, over the limit of " + std::to_string(limits.max_triangles);
    return true;
  }
  if (triangles > limits.max_vertices / 3) {
    *why = std::to_string(triangles) + " triangles need " + std::to_string(3 * triangles) +
           " vertices, over the limit of " + std::to_string(limits.max_vertices);
    return true;
  }
  return false;
}

float read_le_float(const std::uint8_t* p) {
  const std::uint32_t u = std::uint32_t{p[0]} | (std::uint32_t{p[1]} << 8) | (std::uint32_t{p[2]} << 16) |
                          (std::uint32_t{p[3]} << 24);
  float f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}

Mesh read_binary(std::span<const std::uint8_t> bytes, const Limits& limits) {
  if (bytes.size() < 84)
    fail_at_byte(bytes.size(), "file too short for a binary STL header (" + std::to_string(bytes.size()) +
                                   " bytes, need 84) and not ASCII STL");
  const std::uint64_t n = std::uint64_t{bytes[80]} | (std::uint64_t{bytes[81]} << 8) |
                          (std::uint64_t{bytes[82]} << 16) | (std::uint64_t{bytes[83]} << 24);
  const std::uint64_t expect = 84 + 50 * n;  // n < 2^32, so no overflow
  if (expect != bytes.size())
    fail_at_byte(80, "triangle count " + std::to_string(n) + " needs " + std::to_string(expect) +
                         " bytes, but the file has " + std::to_string(bytes.size()));
  std::string why;
  if (over_limits(n, limits, &why)) fail_at_byte(80, why);
  Mesh m;
  m.positions.resize(9 * static_cast<std::size_t>(n));
  for (std::uint64_t t = 0; t < n; ++t) {
    const std::uint64_t base = 84 + 50 * t + 12;  // skip the facet normal
    for (std::uint64_t k = 0; k < 9; ++k) {
      const std::uint64_t off = base + 4 * k;
      const float x = read_le_float(&bytes[static_cast<std::size_t>(off)]);
      if (!std::isfinite(x)) fail_at_byte(off, "triangle " + std::to_string(t) + ": coordinate is not finite");
      if (std::fabs(double{x}) > limits.max_abs_coordinate)
        fail_at_byte(off, "triangle " + std::to_string(t) + ": coordinate magnitude over the limit");
      m.positions[static_cast<std::size_t>(9 * t + k)] = x;
    }
  }
  return m;
}

// Whitespace tokenizer over ASCII STL that tracks line numbers.
class Tokens {
 public:
  explicit Tokens(std::span<const std::uint8_t> bytes)
      : p_(reinterpret_cast<const char*>(bytes.data())), end_(p_ + bytes.size()) {}

  // Next token, or empty at end of input; line() is the line the token is on.
  std::string_view next() {
    while (p_ < end_ && is_space(*p_)) {
      if (*p_ == '\n') ++line_;
      ++p_;
    }
    const char* start = p_;
    while (p_ < end_ && !is_space(*p_)) ++p_;
    return {start, static_cast<std::size_t>(p_ - start)};
  }
  // Skips the rest of the current line (solid/endsolid names).
  void skip_line() {
    while (p_ < end_ && *p_ != '\n') ++p_;
  }
  std::size_t line() const { return line_; }

 private:
  static bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v'; }
  const char* p_;
  const char* end_;
  std::size_t line_ = 1;
};

double parse_number(Tokens& tok, const char* what) {
  std::string_view s = tok.next();
  if (s.empty()) fail_at_line(tok.line(), std::string("unexpected end of file, expected ") + what);
  if (s.size() > 1 && s[0] == '+' && s[1] != '-') s.remove_prefix(1);
  double v = 0;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec == std::errc::result_out_of_range) fail_at_line(tok.line(), std::string(what) + " is out of range");
  if (ec != std::errc() || ptr != s.data() + s.size())
    fail_at_line(tok.line(), std::string("expected ") + what + ", got '" + std::string(s.substr(0, 40)) + "'");
  return v;
}

void expect(Tokens& tok, std::string_view word) {
  const std::string_view s = tok.next();
  if (s != word)
    fail_at_line(tok.line(), "expected '" + std::string(word) + "', got " +
                                 (s.empty() ? std::string("end of file") : "'" + std::string(s.substr(0, 40)) + "'"));
}

Mesh read_ascii(std::span<const std::uint8_t> bytes, const Limits& limits) {
  Tokens tok(bytes);
  Mesh m;
  std::uint64_t triangles = 0;
  expect(tok, "solid");
  tok.skip_line();  // the solid's name
  for (;;) {
    const std::string_view s = tok.next();
    if (s == "endsolid") {
      tok.skip_line();
      const std::string_view more = tok.next();
      if (more.empty()) break;
      if (more != "solid") fail_at_line(tok.line(), "expected 'solid' or end of file after 'endsolid'");
      tok.skip_line();  // another solid follows
      continue;
    }
    if (s.empty()) fail_at_line(tok.line(), "unexpected end of file, expected 'facet' or 'endsolid'");
    if (s != "facet") fail_at_line(tok.line(), "expected 'facet' or 'endsolid', got '" + std::string(s.substr(0, 40)) + "'");
    expect(tok, "normal");
    for (int k = 0; k < 3; ++k) parse_number(tok, "a normal component");  // ignored (flat shading from geometry)
    expect(tok, "outer");
    expect(tok, "loop");
    std::string why;
    if (over_limits(triangles + 1, limits, &why)) fail_at_line(tok.line(), why);
    for (int v = 0; v < 3; ++v) {
      const std::string_view w = tok.next();
      if (w == "endloop") fail_at_line(tok.line(), "facet has " + std::to_string(v) + " vertices, expected 3");
      if (w != "vertex")
        fail_at_line(tok.line(), "expected 'vertex', got " +
                                     (w.empty() ? std::string("end of file") : "'" + std::string(w.substr(0, 40)) + "'"));
      for (int k = 0; k < 3; ++k) {
        const double x = parse_number(tok, "a coordinate");
        if (!std::isfinite(x)) fail_at_line(tok.line(), "coordinate is not finite");
        if (std::fabs(x) > limits.max_abs_coordinate || std::fabs(x) > std::numeric_limits<float>::max())
          fail_at_line(tok.line(), "coordinate magnitude over the limit");
        m.positions.push_back(static_cast<float>(x));
      }
    }
    const std::string_view w = tok.next();
    if (w == "vertex") fail_at_line(tok.line(), "facet has more than 3 vertices");
    if (w != "endloop")
      fail_at_line(tok.line(), "expected 'endloop', got " +
                                   (w.empty() ? std::string("end of file") : "'" + std::string(w.substr(0, 40)) + "'"));
    expect(tok, "endfacet");
    ++triangles;
  }
  return m;
}

}  // namespace

Mesh import_stl(std::span<const std::uint8_t> bytes, const Limits& limits) {
  if (bytes.size() > limits.max_mesh_bytes)
    throw MeshError(kFormat, "", "file is " + std::to_string(bytes.size()) + " bytes, over the limit of " +
                                     std::to_string(limits.max_mesh_bytes));
  // Binary when the size matches 84 + 50 n, even if the header starts with "solid" (many exporters
  // do that); a text file cannot match it below ~800 MB, its bytes 80..83 being non-zero. Otherwise
  // ASCII when it starts with "solid" and holds no NUL byte (text never does), else a bad binary file.
  bool binary = true;
  if (bytes.size() >= 84) {
    const std::uint64_t n = std::uint64_t{bytes[80]} | (std::uint64_t{bytes[81]} << 8) |
                            (std::uint64_t{bytes[82]} << 16) | (std::uint64_t{bytes[83]} << 24);
    binary = 84 + 50 * n == bytes.size();
  }
  if (!binary || bytes.size() < 84) {
    std::size_t lead = 0;
    while (lead < bytes.size() && (bytes[lead] == ' ' || bytes[lead] == '\t' || bytes[lead] == '\r' || bytes[lead] == '\n'))
      ++lead;
    const bool solid = bytes.size() - lead >= 5 && std::memcmp(bytes.data() + lead, "solid", 5) == 0;
    binary = !(solid && std::memchr(bytes.data(), 0, bytes.size()) == nullptr);
  }
  Mesh m = binary ? read_binary(bytes, limits) : read_ascii(bytes, limits);
  // Unwelded: vertex i is corner i % 3 of triangle i / 3.
  const std::size_t nv = m.vertex_count();
  m.indices.resize(nv);
  for (std::size_t i = 0; i < nv; ++i) m.indices[i] = static_cast<std::uint32_t>(i);
  finish_mesh(m, false, kFormat, limits);
  return m;
}

}  // namespace clshade
