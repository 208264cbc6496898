// PLY importer (ascii, binary_little_endian, binary_big_endian), a small reader of our own: vertex
// x,y,z (+ optional nx,ny,nz) of any scalar type, optional red,green,blue (uchar or ushort: scaled
// to [0, 1]; float or double: as given, >= 0; alpha is read and ignored; only all three make vertex
// colours), texture coordinates as the pairs u,v / s,t / texture_u,texture_v / texture_s,texture_t
// (float or double as given, uchar or ushort scaled to [0, 1]; v grows upwards in PLY, so Mesh::uvs
// holds 1 - v), face lists "vertex_indices"/"vertex_index" fanned
// into triangles; every other element and property is skipped. Sizes are checked before allocating.
#include <charconv>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "render/error.h"
#include "render/mesh/mesh.h"

namespace clshade {

namespace {

const char* const kFormat = "ply";

enum class Scalar { i8, u8, i16, u16, i32, u32, f32, f64 };
enum class Encoding { ascii, little, big };

struct Property {
  std::string name;
  bool is_list = false;
  Scalar count_type = Scalar::u8;  // lists only
  Scalar type = Scalar::f32;       // the value (or list entry) type
};

struct Element {
  std::string name;
  std::uint64_t count = 0;
  std::vector<Property> props;
  std::size_t line = 0;  // header line that declared it
};

[[noreturn]] void fail(const std::string& where, const std::string& problem) {
  throw MeshError(kFormat, where, problem);
}

std::string line_at(std::size_t line) { return "line " + std::to_string(line); }

bool parse_scalar_name(std::string_view s, Scalar* out) {
  struct Name { const char* name; Scalar type; };
  static constexpr Name kNames[] = {
      {"char", Scalar::i8},    {"int8", Scalar::i8},     {"uchar", Scalar::u8},   {"uint8", Scalar::u8},
      {"short", Scalar::i16},  {"int16", Scalar::i16},   {"ushort", Scalar::u16}, {"uint16", Scalar::u16},
      {"int", Scalar::i32},    {"int32", Scalar::i32},   {"uint", Scalar::u32},   {"uint32", Scalar::u32},
      {"float", Scalar::f32},  {"float32", Scalar::f32}, {"double", Scalar::f64}, {"float64", Scalar::f64}};
  for (const Name& n : kNames)
    if (s == n.name) {
      *out = n.type;
      return true;
    }
  return false;
}

std::size_t scalar_size(Scalar t) {
  switch (t) {
    case Scalar::i8: case Scalar::u8: return 1;
    case Scalar::i16: case Scalar::u16: return 2;
    case Scalar::i32: case Scalar::u32: case Scalar::f32: return 4;
    case Scalar::f64: return 8;
  }
  return 1;
}

bool is_integer(Scalar t) { return t != Scalar::f32 && t != Scalar::f64; }

void integer_range(Scalar t, double* lo, double* hi) {
  switch (t) {
    case Scalar::i8: *lo = -128; *hi = 127; return;
    case Scalar::u8: *lo = 0; *hi = 255; return;
    case Scalar::i16: *lo = -32768; *hi = 32767; return;
    case Scalar::u16: *lo = 0; *hi = 65535; return;
    case Scalar::i32: *lo = -2147483648.0; *hi = 2147483647.0; return;
    case Scalar::u32: *lo = 0; *hi = 4294967295.0; return;
    default: *lo = -std::numeric_limits<double>::max(); *hi = std::numeric_limits<double>::max(); return;
  }
}

// A coordinate or normal component the importers accept: finite, within the limit and a float's range.
bool value_ok(double v, const Limits& limits) {
  return std::isfinite(v) && std::fabs(v) <= limits.max_abs_coordinate &&
         std::fabs(v) <= static_cast<double>(std::numeric_limits<float>::max());
}

std::vector<std::string_view> split_words(std::string_view line) {
  std::vector<std::string_view> words;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
    const std::size_t start = i;
    while (i < line.size() && line[i] != ' ' && line[i] != '\t') ++i;
    if (i > start) words.push_back(line.substr(start, i - start));
  }
  return words;
}

bool parse_u64(std::string_view s, std::uint64_t* out) {
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), *out);
  return ec == std::errc() && ptr == s.data() + s.size();
}

// The data section: one reader for the three encodings, with error locations ("line N" / "byte N").
class DataReader {
 public:
  DataReader(std::span<const std::uint8_t> bytes, std::size_t start, std::size_t line, Encoding enc)
      : bytes_(bytes), pos_(start), line_(line), enc_(enc) {}

  // Location of the value about to be read (or just read, for ascii after next_token()).
  std::string where() const {
    return enc_ == Encoding::ascii ? line_at(token_line_) : "byte " + std::to_string(value_pos_);
  }
  std::uint64_t remaining() const { return bytes_.size() - pos_; }
  bool ascii() const { return enc_ == Encoding::ascii; }

  // Reads one value of type t (exact for every PLY type: all fit a double).
  double read(Scalar t, const char* what) {
    if (enc_ == Encoding::ascii) return read_ascii(t, what);
    const std::size_t n = scalar_size(t);
    value_pos_ = pos_;
    if (remaining() < n) fail(where(), std::string("unexpected end of file reading ") + what);
    std::uint8_t b[8];
    for (std::size_t i = 0; i < n; ++i) b[i] = bytes_[pos_ + (enc_ == Encoding::little ? i : n - 1 - i)];
    pos_ += n;
    std::uint64_t u = 0;
    for (std::size_t i = 0; i < n; ++i) u |= std::uint64_t{b[i]} << (8 * i);
    switch (t) {
      case Scalar::i8: return static_cast<std::int8_t>(static_cast<std::uint8_t>(u));
      case Scalar::u8: return static_cast<double>(u);
      case Scalar::i16: return static_cast<std::int16_t>(static_cast<std::uint16_t>(u));
      case Scalar::u16: return static_cast<double>(u);
      case Scalar::i32: return static_cast<std::int32_t>(static_cast<std::uint32_t>(u));
      case Scalar::u32: return static_cast<double>(u);
      case Scalar::f32: {
        float f;
        const auto u32 = static_cast<std::uint32_t>(u);
        std::memcpy(&f, &u32, sizeof f);
        return f;
      }
      case Scalar::f64: {
        double d;
        std::memcpy(&d, &u, sizeof d);
        return d;
      }
    }
    return 0;
  }

  // Reads a list count or a vertex index: a non-negative integer.
  std::uint64_t read_count(Scalar t, const char* what) {
    const double v = read(t, what);
    if (!is_integer(t)) fail(where(), std::string(what) + " must have an integer type");
    if (!(v >= 0)) fail(where(), std::string(what) + " is negative (" + std::to_string(static_cast<long long>(v)) + ")");
    return static_cast<std::uint64_t>(v);
  }

  // Skips `n` bytes of binary data (fixed-size items).
  void skip_bytes(std::uint64_t n) { pos_ += static_cast<std::size_t>(n); }
  std::size_t pos() const { return pos_; }

 private:
  double read_ascii(Scalar t, const char* what) {
    const char* p = reinterpret_cast<const char*>(bytes_.data());
    while (pos_ < bytes_.size() && (p[pos_] == ' ' || p[pos_] == '\t' || p[pos_] == '\r' || p[pos_] == '\n')) {
      if (p[pos_] == '\n') ++line_;
      ++pos_;
    }
    token_line_ = line_;
    const std::size_t start = pos_;
    while (pos_ < bytes_.size() && p[pos_] != ' ' && p[pos_] != '\t' && p[pos_] != '\r' && p[pos_] != '\n') ++pos_;
    std::string_view s(p + start, pos_ - start);
    if (s.empty()) fail(where(), std::string("unexpected end of file reading ") + what);
    if (s.size() > 1 && s[0] == '+' && s[1] != '-') s.remove_prefix(1);
    double v = 0;
    const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec == std::errc::result_out_of_range) fail(where(), std::string(what) + " is out of range");
    if (ec != std::errc() || ptr != s.data() + s.size())
      fail(where(), std::string("expected a number for ") + what + ", got '" + std::string(s.substr(0, 40)) + "'");
    if (is_integer(t)) {
      if (!std::isfinite(v) || v != std::floor(v))
        fail(where(), std::string(what) + " must be an integer, got '" + std::string(s.substr(0, 40)) + "'");
      double lo = 0, hi = 0;
      integer_range(t, &lo, &hi);
      if (v < lo || v > hi)
        fail(where(), std::string(what) + " value '" + std::string(s.substr(0, 40)) + "' is out of range for its type");
    }
    return v;
  }

  std::span<const std::uint8_t> bytes_;
  std::size_t pos_;
  std::size_t line_;
  std::size_t token_line_ = 0;
  std::size_t value_pos_ = 0;
  Encoding enc_;
};

// Smallest number of bytes one item of `e` can take (binary), or tokens (ascii): a size sanity bound.
std::uint64_t min_item_size(const Element& e, bool ascii) {
  std::uint64_t s = 0;
  for (const Property& p : e.props) s += ascii ? 1 : scalar_size(p.is_list ? p.count_type : p.type);
  return s;
}

bool fixed_size(const Element& e, std::uint64_t* size) {
  std::uint64_t s = 0;
  for (const Property& p : e.props) {
    if (p.is_list) return false;
    s += scalar_size(p.type);
  }
  *size = s;
  return true;
}

// Fails fast when the file cannot possibly hold `e` (before any allocation sized by its count).
void check_room(const Element& e, const DataReader& in) {
  const std::uint64_t per = min_item_size(e, in.ascii());
  if (per == 0) return;
  // ascii: each token takes at least one character plus a separator (the last may end the file).
  const std::uint64_t room = in.ascii() ? in.remaining() / 2 + 1 : in.remaining();
  if (e.count > room / per)
    fail(in.ascii() ? line_at(e.line) : "byte " + std::to_string(in.pos()),
         "element '" + e.name + "' declares " + std::to_string(e.count) + " items, more than the " +
             std::to_string(in.remaining()) + " remaining bytes can hold (truncated file or wrong count)");
}

// Reads (and discards) one property value or list.
void skip_property(DataReader& in, const Property& p) {
  if (!p.is_list) {
    in.read(p.type, p.name.c_str());
    return;
  }
  const std::uint64_t n = in.read_count(p.count_type, "a list count");
  if (!in.ascii() && n > in.remaining() / scalar_size(p.type))
    fail(in.where(), "list '" + p.name + "' of " + std::to_string(n) + " entries runs past the end of the file");
  if (!in.ascii()) {
    in.skip_bytes(n * scalar_size(p.type));
    return;
  }
  for (std::uint64_t i = 0; i < n; ++i) in.read(p.type, p.name.c_str());
}

}  // namespace

Mesh import_ply(std::span<const std::uint8_t> bytes, const Limits& limits) {
  if (bytes.size() > limits.max_mesh_bytes)
    fail("", "file is " + std::to_string(bytes.size()) + " bytes, over the limit of " +
                 std::to_string(limits.max_mesh_bytes));
  // ---- Header: text lines up to "end_header".
  const char* text = reinterpret_cast<const char*>(bytes.data());
  std::size_t pos = 0, line = 0;
  Encoding enc = Encoding::ascii;
  bool have_format = false, ended = false;
  std::vector<Element> elements;
  while (pos < bytes.size()) {
    ++line;
    const void* nl = std::memchr(text + pos, '\n', bytes.size() - pos);
    const std::size_t end = nl ? static_cast<std::size_t>(static_cast<const char*>(nl) - text) : bytes.size();
    std::string_view l(text + pos, end - pos);
    pos = nl ? end + 1 : end;
    if (!l.empty() && l.back() == '\r') l.remove_suffix(1);
    const std::string where = line_at(line);
    if (line == 1) {
      if (l != "ply") fail(where, "missing 'ply' magic (not a PLY file)");
      continue;
    }
    const auto w = split_words(l);
    if (w.empty()) continue;
    if (w[0] == "comment" || w[0] == "obj_info") continue;
    if (w[0] == "end_header") {
      ended = true;
      break;
    }
    if (w[0] == "format") {
      if (have_format) fail(where, "duplicate 'format' line");
      if (w.size() != 3) fail(where, "expected 'format <ascii|binary_little_endian|binary_big_endian> 1.0'");
      if (w[1] == "ascii") enc = Encoding::ascii;
      else if (w[1] == "binary_little_endian") enc = Encoding::little;
      else if (w[1] == "binary_big_endian") enc = Encoding::big;
      else fail(where, "unknown format '" + std::string(w[1].substr(0, 40)) + "'");
      if (w[2] != "1.0") fail(where, "unsupported version '" + std::string(w[2].substr(0, 40)) + "' (expected 1.0)");
      have_format = true;
      continue;
    }
    if (w[0] == "element") {
      if (w.size() != 3) fail(where, "expected 'element <name> <count>'");
      Element e;
      e.name = std::string(w[1]);
      e.line = line;
      if (!parse_u64(w[2], &e.count)) fail(where, "bad element count '" + std::string(w[2].substr(0, 40)) + "'");
      for (const Element& other : elements)
        if (other.name == e.name) fail(where, "duplicate element '" + e.name + "'");
      elements.push_back(std::move(e));
      continue;
    }
    if (w[0] == "property") {
      if (elements.empty()) fail(where, "'property' before any 'element'");
      Property p;
      if (w.size() == 5 && w[1] == "list") {
        p.is_list = true;
        if (!parse_scalar_name(w[2], &p.count_type) || !parse_scalar_name(w[3], &p.type))
          fail(where, "unknown list type in '" + std::string(l.substr(0, 80)) + "'");
        if (!is_integer(p.count_type)) fail(where, "list count type must be an integer type");
        p.name = std::string(w[4]);
      } else if (w.size() == 3 && w[1] != "list") {
        if (!parse_scalar_name(w[1], &p.type)) fail(where, "unknown property type '" + std::string(w[1].substr(0, 40)) + "'");
        p.name = std::string(w[2]);
      } else {
        fail(where, "expected 'property <type> <name>' or 'property list <count type> <type> <name>'");
      }
      for (const Property& q : elements.back().props)
        if (q.name == p.name) fail(where, "duplicate property '" + p.name + "'");
      elements.back().props.push_back(std::move(p));
      continue;
    }
    fail(where, "unknown header keyword '" + std::string(w[0].substr(0, 40)) + "'");
  }
  if (!ended) fail(line_at(line), "missing 'end_header' (truncated header)");
  if (!have_format) fail(line_at(line), "missing 'format' line");

  // ---- Which properties we use, checked against the header before reading any data.
  const Element* vertex = nullptr;
  const Element* face = nullptr;
  int ix[11] = {-1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1};  // x y z nx ny nz red green blue u v
  int ilist = -1;
  for (const Element& e : elements) {
    if (e.name == "vertex") {
      vertex = &e;
      static constexpr const char* kNames[9] = {"x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"};
      for (std::size_t i = 0; i < e.props.size(); ++i)
        for (int k = 0; k < 9; ++k)
          if (e.props[i].name == kNames[k]) {
            if (e.props[i].is_list) fail(line_at(e.line), std::string("vertex property '") + kNames[k] + "' is a list");
            ix[k] = static_cast<int>(i);
          }
      if (ix[0] < 0 || ix[1] < 0 || ix[2] < 0) fail(line_at(e.line), "element 'vertex' lacks x, y or z");
      // Texture coordinates: the first pair of names present in full.
      static constexpr const char* kUv[4][2] = {
          {"u", "v"}, {"s", "t"}, {"texture_u", "texture_v"}, {"texture_s", "texture_t"}};
      for (const auto& pair : kUv) {
        int found[2] = {-1, -1};
        for (std::size_t i = 0; i < e.props.size(); ++i)
          for (int k = 0; k < 2; ++k)
            if (e.props[i].name == pair[k]) found[k] = static_cast<int>(i);
        if (found[0] < 0 || found[1] < 0) continue;
        for (int k = 0; k < 2; ++k) {
          const Property& p = e.props[static_cast<std::size_t>(found[k])];
          if (p.is_list) fail(line_at(e.line), "vertex property '" + p.name + "' is a list");
          if (p.type != Scalar::u8 && p.type != Scalar::u16 && p.type != Scalar::f32 && p.type != Scalar::f64)
            fail(line_at(e.line), "vertex property '" + p.name + "' must be uchar, ushort, float or double");
        }
        ix[9] = found[0];
        ix[10] = found[1];
        break;
      }
      const int colours = (ix[6] >= 0) + (ix[7] >= 0) + (ix[8] >= 0);
      if (colours != 3) ix[6] = ix[7] = ix[8] = -1;  // a lone 'red' (say) is an unknown property: skipped
      for (int k = 6; k < 9 && colours == 3; ++k) {
        const Scalar t = e.props[static_cast<std::size_t>(ix[k])].type;
        if (t != Scalar::u8 && t != Scalar::u16 && t != Scalar::f32 && t != Scalar::f64)
          fail(line_at(e.line), std::string("vertex property '") + kNames[k] +
                                    "' must be uchar, ushort, float or double");
      }
      if (e.count > limits.max_vertices)
        fail(line_at(e.line), "element vertex " + std::to_string(e.count) + " is over the vertex limit of " +
                                  std::to_string(limits.max_vertices));
    } else if (e.name == "face") {
      face = &e;
      for (std::size_t i = 0; i < e.props.size(); ++i)
        if (e.props[i].name == "vertex_indices" || e.props[i].name == "vertex_index") {
          if (!e.props[i].is_list) fail(line_at(e.line), "face property '" + e.props[i].name + "' is not a list");
          if (!is_integer(e.props[i].type)) fail(line_at(e.line), "face index type must be an integer type");
          ilist = static_cast<int>(i);
        }
      if (ilist < 0) fail(line_at(e.line), "element 'face' has no 'vertex_indices' list");
      if (e.count > limits.max_triangles)
        fail(line_at(e.line), "element face " + std::to_string(e.count) + " is over the triangle limit of " +
                                  std::to_string(limits.max_triangles));
    }
  }
  const bool has_normals = ix[3] >= 0 && ix[4] >= 0 && ix[5] >= 0;
  const bool has_colors = ix[6] >= 0;
  const bool has_uvs = ix[9] >= 0;
  const std::uint64_t vertex_count = vertex ? vertex->count : 0;

  // ---- Data, element by element in header order.
  DataReader in(bytes, pos, line + 1, enc);
  Mesh m;
  std::vector<std::uint64_t> poly;
  for (const Element& e : elements) {
    if (e.props.empty() || e.count == 0) continue;  // nothing stored
    check_room(e, in);
    std::uint64_t fixed = 0;
    if (&e != vertex && &e != face && !in.ascii() && fixed_size(e, &fixed)) {
      in.skip_bytes(e.count * fixed);  // check_room guarantees the bytes exist
      continue;
    }
    if (&e == vertex) {
      m.positions.resize(3 * static_cast<std::size_t>(e.count));
      if (has_normals) m.normals.resize(3 * static_cast<std::size_t>(e.count));
      if (has_colors) m.colors.resize(3 * static_cast<std::size_t>(e.count));
      if (has_uvs) m.uvs.resize(2 * static_cast<std::size_t>(e.count));
    } else if (&e == face) {
      m.indices.reserve(3 * static_cast<std::size_t>(e.count));
    }
    for (std::uint64_t item = 0; item < e.count; ++item) {
      for (std::size_t pi = 0; pi < e.props.size(); ++pi) {
        const Property& p = e.props[pi];
        if (&e == vertex && !p.is_list) {
          const double v = in.read(p.type, p.name.c_str());
          int k = -1;
          for (int j = 0; j < 11; ++j)
            if (ix[j] == static_cast<int>(pi)) k = j;
          if (k < 0 || (k >= 3 && k < 6 && !has_normals)) continue;
          if (k >= 9) {  // a texture coordinate: integers scaled to [0, 1], reals as given; v flipped
            const double t = p.type == Scalar::u8 ? v / 255.0 : p.type == Scalar::u16 ? v / 65535.0 : v;
            if (!value_ok(t, limits))
              fail(in.where(), "vertex " + std::to_string(item) + ": texture coordinate " + p.name +
                                   " is not finite or over the coordinate limit");
            m.uvs[2 * static_cast<std::size_t>(item) + static_cast<std::size_t>(k - 9)] =
                static_cast<float>(k == 9 ? t : 1.0 - t);
            continue;
          }
          if (k >= 6) {  // a colour: integers scaled to [0, 1], reals as given
            const double c = p.type == Scalar::u8 ? v / 255.0 : p.type == Scalar::u16 ? v / 65535.0 : v;
            if (!std::isfinite(c) || c < 0 || !value_ok(c, limits))
              fail(in.where(), "vertex " + std::to_string(item) + ": " + p.name +
                                   " must be a finite colour value >= 0 (within the coordinate limit)");
            m.colors[3 * static_cast<std::size_t>(item) + static_cast<std::size_t>(k - 6)] = static_cast<float>(c);
            continue;
          }
          if (!std::isfinite(v)) fail(in.where(), "vertex " + std::to_string(item) + ": " + p.name + " is not finite");
          if (!value_ok(v, limits))
            fail(in.where(), "vertex " + std::to_string(item) + ": " + p.name + " magnitude over the limit");
          auto& dst = k < 3 ? m.positions : m.normals;
          dst[3 * static_cast<std::size_t>(item) + static_cast<std::size_t>(k % 3)] = static_cast<float>(v);
        } else if (&e == face && static_cast<int>(pi) == ilist) {
          const std::uint64_t n = in.read_count(p.count_type, "a face vertex count");
          const std::string count_where = in.where();
          if (n < 3) fail(count_where, "face " + std::to_string(item) + " has " + std::to_string(n) + " vertices (need 3 or more)");
          if (!in.ascii() && n > in.remaining() / scalar_size(p.type))
            fail(count_where, "face " + std::to_string(item) + " with " + std::to_string(n) + " vertices runs past the end of the file");
          if (m.triangle_count() + (n - 2) > limits.max_triangles)
            fail(count_where, "more than " + std::to_string(limits.max_triangles) + " triangles (the limit)");
          poly.clear();
          for (std::uint64_t k = 0; k < n; ++k) {
            const std::uint64_t idx = in.read_count(p.type, "a vertex index");
            if (idx >= vertex_count)
              fail(in.where(), "face " + std::to_string(item) + ": vertex index " + std::to_string(idx) +
                                   " out of range (" + std::to_string(vertex_count) + " vertices)");
            poly.push_back(idx);
          }
          for (std::size_t k = 1; k + 1 < poly.size(); ++k)  // fan around the first corner
            for (std::uint64_t idx : {poly[0], poly[k], poly[k + 1]}) m.indices.push_back(static_cast<std::uint32_t>(idx));
        } else {
          skip_property(in, p);
        }
      }
    }
  }
  finish_mesh(m, has_normals, kFormat, limits);
  return m;
}

}  // namespace clshade
