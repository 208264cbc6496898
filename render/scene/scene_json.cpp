// The scene contract (docs/scene.md): a strict SAX pass (size, depth, duplicate keys, syntax) builds
// a nlohmann::json DOM, then a validator walks it key by key into a Scene. Every error is a
// RequestError "<JSON pointer>: <rule>"; cost limits are CostError.
#include "render/scene/scene_json.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/quaternion.hpp>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "render/error.h"
#include "render/recipe.h"
#include "render/scene/projection.h"

namespace clshade {
namespace {

using json = nlohmann::json;

constexpr double kFloatMax = static_cast<double>(std::numeric_limits<float>::max());
// sin of the smallest accepted angle between two directions that must not be parallel.
constexpr double kParallelSin = 1e-6;
// |det| of a 3x3 below this times the product of its column lengths counts as singular.
constexpr double kSingularRatio = 1e-12;
constexpr std::size_t kMaxTokenEcho = 64;    // bytes of a user's key echoed in an error path
constexpr std::size_t kMaxDetailEcho = 200;  // bytes of the JSON library's syntax message kept

[[noreturn]] void fail(const std::string& path, std::string rule) { throw RequestError(path, std::move(rule)); }

std::string fmt_num(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", x);
  return buf;
}

// Cuts `s` to at most `n` bytes without splitting a UTF-8 sequence.
std::string utf8_prefix(std::string_view s, std::size_t n) {
  if (s.size() <= n) return std::string(s);
  while (n > 0 && (static_cast<unsigned char>(s[n]) & 0xC0) == 0x80) --n;
  return std::string(s.substr(0, n)) + "...";
}

// Length of the well-formed UTF-8 sequence at s[i] (RFC 3629: no overlongs, no surrogates, at most
// U+10FFFF), or 0 if the bytes there are not one.
std::size_t utf8_sequence(std::string_view s, std::size_t i) {
  const auto b = [&](std::size_t k) { return static_cast<unsigned char>(s[k]); };
  const unsigned char c = b(i);
  if (c < 0x80) return 1;
  std::size_t n = 0;
  unsigned char lo = 0x80, hi = 0xBF;  // the allowed range of the second byte
  if (c >= 0xC2 && c <= 0xDF) n = 2;
  else if (c == 0xE0) n = 3, lo = 0xA0;
  else if (c == 0xED) n = 3, hi = 0x9F;
  else if (c >= 0xE1 && c <= 0xEF) n = 3;
  else if (c == 0xF0) n = 4, lo = 0x90;
  else if (c >= 0xF1 && c <= 0xF3) n = 4;
  else if (c == 0xF4) n = 4, hi = 0x8F;
  else return 0;
  if (i + n > s.size() || b(i + 1) < lo || b(i + 1) > hi) return 0;
  for (std::size_t k = 2; k < n; ++k)
    if ((b(i + k) & 0xC0) != 0x80) return 0;
  return n;
}

// `s` shortened, with control characters written as \u00XX and bytes that are not UTF-8 as \xHH,
// so that an echo of user text in an error message stays printable, small and valid UTF-8 (the
// message travels in JSON, which must be UTF-8).
std::string printable(std::string_view s, std::size_t max_bytes = kMaxTokenEcho) {
  std::string out;
  const std::string cut = utf8_prefix(s, max_bytes);
  for (std::size_t i = 0; i < cut.size();) {
    const auto u = static_cast<unsigned char>(cut[i]);
    const std::size_t n = utf8_sequence(cut, i);
    char buf[8];
    if (n == 0) {
      std::snprintf(buf, sizeof buf, "\\x%02X", u);
      out += buf;
      ++i;
    } else if (u < 0x20 || u == 0x7F) {
      std::snprintf(buf, sizeof buf, "\\u%04X", u);
      out += buf;
      ++i;
    } else {
      out.append(cut, i, n);
      i += n;
    }
  }
  return out;
}

// A JSON pointer reference token (RFC 6901: "~" -> "~0", "/" -> "~1"), made printable.
std::string pointer_token(std::string_view key) {
  std::string out;
  for (char c : printable(key)) {
    if (c == '~')
      out += "~0";
    else if (c == '/')
      out += "~1";
    else
      out += c;
  }
  return out;
}

std::string child(const std::string& path, std::string_view key) { return path + "/" + pointer_token(key); }
std::string child(const std::string& path, std::size_t index) { return path + "/" + std::to_string(index); }

// ---------------------------------------------------------------------------------------------
// Pass 1: SAX. Builds the DOM (as nlohmann's own json_sax_dom_parser does) while enforcing what the
// DOM cannot show afterwards: duplicate keys (nlohmann keeps the last one silently) and nesting depth
// (checked before anything deeper is built). Tracks the JSON pointer of the value being read.

class StrictSax final : public nlohmann::json_sax<json> {
 public:
  StrictSax(std::string_view text, int max_depth) : text_(text), max_depth_(max_depth) {}

  json& root() { return root_; }

  bool null() override { return value(nullptr); }
  bool boolean(bool v) override { return value(v); }
  bool number_integer(number_integer_t v) override { return value(v); }
  bool number_unsigned(number_unsigned_t v) override { return value(v); }
  bool number_float(number_float_t v, const string_t&) override { return value(v); }
  bool string(string_t& v) override { return value(std::move(v)); }
  bool binary(binary_t&) override { fail(path(), "binary values are not JSON"); }

  bool start_object(std::size_t) override { return open(json::value_t::object); }
  bool start_array(std::size_t) override { return open(json::value_t::array); }
  bool end_object() override { return close(); }
  bool end_array() override { return close(); }

  bool key(string_t& k) override {
    json& obj = *stack_.back();
    if (obj.contains(k)) fail(child(path_of(frames_.size() - 1), k), "duplicate key");
    frames_.back().key = k;
    frames_.back().has_key = true;
    member_ = &obj[k];
    return true;
  }

  bool parse_error(std::size_t position, const std::string&, const nlohmann::detail::exception& ex) override {
    // nlohmann reports the count of bytes read, the offending byte included: its offset is one less.
    const std::size_t byte = std::min(position > 0 ? position - 1 : 0, text_.size());
    std::size_t line = 1, line_start = 0;
    for (std::size_t i = 0; i < byte; ++i)
      if (text_[i] == '\n') {
        ++line;
        line_start = i + 1;
      }
    // Keep the library's description, without its "[json.exception...] parse error at line L, column C: ".
    std::string detail = ex.what();
    if (auto p = detail.find("] "); p != std::string::npos) detail.erase(0, p + 2);
    if (detail.rfind("parse error", 0) == 0)
      if (auto p = detail.find(": "); p != std::string::npos) detail.erase(0, p + 2);
    fail(path(), "invalid JSON at byte " + std::to_string(byte) + " (line " + std::to_string(line) + ", column " +
                     std::to_string(byte - line_start + 1) + "): " + printable(detail, kMaxDetailEcho));
  }

 private:
  struct Frame {
    bool array = false;
    std::size_t index = 0;  // array: index of the element being read
    bool has_key = false;   // object: a key has been read
    std::string key;        // object: the key of the member being read
  };

  // Pointer of the value being read, using the first `n` frames.
  std::string path_of(std::size_t n) const {
    std::string p;
    for (std::size_t i = 0; i < n; ++i) {
      const Frame& f = frames_[i];
      if (f.array)
        p = child(p, f.index);
      else if (f.has_key)
        p = child(p, f.key);
    }
    return p;
  }
  std::string path() const { return path_of(frames_.size()); }

  // Places a value where the parser is: the root, the next array element, or the last key's member.
  template <class V>
  json* place(V&& v) {
    if (stack_.empty()) {
      root_ = json(std::forward<V>(v));
      return &root_;
    }
    json& top = *stack_.back();
    if (top.is_array()) {
      auto& arr = top.get_ref<json::array_t&>();
      arr.emplace_back(std::forward<V>(v));
      return &arr.back();
    }
    *member_ = json(std::forward<V>(v));
    return member_;
  }

  template <class V>
  bool value(V&& v) {
    place(std::forward<V>(v));
    if (!frames_.empty() && frames_.back().array) ++frames_.back().index;
    return true;
  }

  bool open(json::value_t type) {
    if (static_cast<long long>(frames_.size()) >= max_depth_)
      fail(path(), "nesting deeper than " + std::to_string(max_depth_) + " levels");
    stack_.push_back(place(type));
    frames_.push_back(Frame{type == json::value_t::array, 0, false, {}});
    return true;
  }

  bool close() {
    stack_.pop_back();
    frames_.pop_back();
    if (!frames_.empty() && frames_.back().array) ++frames_.back().index;
    return true;
  }

  std::string_view text_;
  int max_depth_;
  json root_;
  std::vector<json*> stack_;
  std::vector<Frame> frames_;
  json* member_ = nullptr;
};

// ---------------------------------------------------------------------------------------------
// Pass 2: typed reading. Each reader takes the value and its pointer and throws on the first
// broken rule. Numbers are checked as JSON values (type, range, finiteness) before any narrowing.

// Keys of an object must all be in `allowed`; `context` qualifies the message ("" or " for ...").
void check_keys(const json& obj, const std::string& path, std::initializer_list<std::string_view> allowed,
                const std::string& context = "") {
  for (const auto& [k, v] : obj.items()) {
    (void)v;
    if (std::find(allowed.begin(), allowed.end(), std::string_view(k)) == allowed.end())
      fail(child(path, k), "unknown key" + context);
  }
}

const json* find(const json& obj, const char* key) {
  auto it = obj.find(key);
  return it == obj.end() ? nullptr : &*it;
}

const json& require(const json& obj, const std::string& path, const char* key) {
  const json* j = find(obj, key);
  if (!j) fail(child(path, key), "required");
  return *j;
}

const json& require_object(const json& j, const std::string& path) {
  if (!j.is_object()) fail(path, "must be an object");
  return j;
}

enum class NumCheck { ok, not_number, too_large };

// Reads any JSON number as a double bounded by `max_abs` (which also rules out non-finite values).
NumCheck to_real(const json& j, double max_abs, double* out) {
  if (!j.is_number()) return NumCheck::not_number;
  const double x = j.get<double>();
  if (!(std::fabs(x) <= max_abs)) return NumCheck::too_large;
  *out = x;
  return NumCheck::ok;
}

// Reads an integer in [lo, hi]: a JSON number with an integral value (640 or 640.0, not 3.5), compared
// in its own type before narrowing so that 1e300 or 2^64 is an error, never a wrapped value.
bool to_integer(const json& j, std::int64_t lo, std::int64_t hi, std::int64_t* out) {
  if (j.is_number_unsigned()) {
    const auto u = j.get<std::uint64_t>();
    if (hi < 0 || u > static_cast<std::uint64_t>(hi) || static_cast<std::int64_t>(u) < lo) return false;
    *out = static_cast<std::int64_t>(u);
    return true;
  }
  if (j.is_number_integer()) {
    const auto s = j.get<std::int64_t>();
    if (s < lo || s > hi) return false;
    *out = s;
    return true;
  }
  if (j.is_number_float()) {
    const double x = j.get<double>();
    if (!std::isfinite(x) || std::floor(x) != x || x < static_cast<double>(lo) || x > static_cast<double>(hi))
      return false;
    *out = static_cast<std::int64_t>(x);
    return true;
  }
  return false;
}

std::string integer_rule(std::int64_t lo, std::int64_t hi) {
  return "must be an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
}

// The state of one parse: limits and the messages derived from them.
class Reader {
 public:
  explicit Reader(const Limits& limits)
      : limits_(limits),
        max_abs_(limits.max_abs_coordinate),
        mesh_max_abs_(std::min(limits.max_abs_coordinate, kFloatMax)) {}

  Scene read(const json& root);
  LightRig read_rig(const json& root) const;
  RelightRequest read_relight(const json& root, const GBufferSizeLookup& gbuffer_size) const;
  GltfWrapper read_gltf_wrapper(const json& root) const;
  void check_float_ranges(const Scene& s) const;
  Outputs read_outputs_at_root(const json& root) const { return read_outputs(root, "/outputs"); }

 private:
  [[noreturn]] void fail_real(const std::string& path, NumCheck c, double max_abs) const {
    if (c == NumCheck::not_number) fail(path, "must be a number");
    fail(path, "must be a finite number with magnitude <= " + fmt_num(max_abs));
  }

  double real(const json& j, const std::string& path) const {
    double x = 0;
    if (NumCheck c = to_real(j, max_abs_, &x); c != NumCheck::ok) fail_real(path, c, max_abs_);
    return x;
  }
  double non_negative(const json& j, const std::string& path) const {
    const double x = real(j, path);
    if (!(x >= 0)) fail(path, "must be >= 0");
    return x;
  }
  double positive(const json& j, const std::string& path) const {
    const double x = real(j, path);
    if (!(x > 0)) fail(path, "must be > 0");
    return x;
  }
  double within(const json& j, const std::string& path, double lo, double hi, bool open) const {
    const double x = real(j, path);
    const bool ok = open ? (x > lo && x < hi) : (x >= lo && x <= hi);
    if (!ok)
      fail(path,
           "must be within " + std::string(open ? "(" : "[") + fmt_num(lo) + ", " + fmt_num(hi) + (open ? ")" : "]"));
    return x;
  }
  std::int64_t integer(const json& j, const std::string& path, std::int64_t lo, std::int64_t hi) const {
    std::int64_t v = 0;
    if (!to_integer(j, lo, hi, &v)) fail(path, integer_rule(lo, hi));
    return v;
  }

  // An array of exactly n reals; non_neg: each must be >= 0 (colours, intensities).
  std::vector<double> reals(const json& j, const std::string& path, std::size_t n, bool non_neg) const {
    if (!j.is_array() || j.size() != n) fail(path, "must be an array of " + std::to_string(n) + " numbers");
    std::vector<double> out(n);
    for (std::size_t i = 0; i < n; ++i)
      out[i] = non_neg ? non_negative(j[i], child(path, i)) : real(j[i], child(path, i));
    return out;
  }
  glm::dvec3 vec3(const json& j, const std::string& path, bool non_neg = false) const {
    const auto v = reals(j, path, 3, non_neg);
    return {v[0], v[1], v[2]};
  }
  glm::dvec4 vec4(const json& j, const std::string& path, bool non_neg = false) const {
    const auto v = reals(j, path, 4, non_neg);
    return {v[0], v[1], v[2], v[3]};
  }
  glm::dmat4 mat4(const json& j, const std::string& path) const {
    const auto v = reals(j, path, 16, false);
    glm::dmat4 m(0.0);
    for (int c = 0; c < 4; ++c)
      for (int r = 0; r < 4; ++r) m[c][r] = v[static_cast<std::size_t>(c * 4 + r)];  // column-major
    return m;
  }
  bool boolean(const json& j, const std::string& path) const {
    if (!j.is_boolean()) fail(path, "must be a boolean");
    return j.get<bool>();
  }
  // A direction: a vec3 of non-zero length (its squared length must not underflow either).
  glm::dvec3 direction(const json& j, const std::string& path) const {
    const glm::dvec3 v = vec3(j, path);
    if (!(glm::length(v) > 0)) fail(path, "must not be zero-length");
    return v;
  }
  std::size_t count(const json& j, const std::string& path, int limit, const char* what) const {
    if (j.size() > static_cast<std::size_t>(limit))
      fail(path, "at most " + std::to_string(limit) + " " + what + " allowed, got " + std::to_string(j.size()));
    return j.size();
  }

  void read_image(const json& root, Scene& s) const;
  Camera read_camera(const json& j, const std::string& path, int width, int height) const;
  Light read_light(const json& j, const std::string& path) const;
  // textures: false for a relight's materials (a G-buffer has no UVs to sample with).
  Material read_material(const json& j, const std::string& path, bool textures = true) const;
  TextureBinding read_kd_texture(const json& j, const std::string& path) const;
  TextureRef read_texture_image(const json& j, const std::string& path, const TextureBinding& b) const;
  Object read_object(const json& j, const std::string& path, const Scene& s) const;
  MeshRef read_mesh(const json& j, const std::string& path) const;
  std::shared_ptr<const Mesh> read_inline_mesh(const json& j, const std::string& path) const;
  Outputs read_outputs(const json& j, const std::string& path) const;
  // The rig keys of `j` (lights, materials, object_materials, ambient, shading, background) over `rig`.
  void read_relight_rig(const json& j, const std::string& path, RelightRig& rig) const;

  const Limits& limits_;
  double max_abs_;       // bound on every real of the request
  double mesh_max_abs_;  // bound on inline mesh values: also representable as float
};

// Looks a string up in a table of names; fails with "must be one of a, b, c".
template <class E, std::size_t N>
E one_of(const json* j, const std::string& path, const std::pair<const char*, E> (&table)[N]) {
  if (j && j->is_string())
    for (const auto& [name, e] : table)
      if (j->get_ref<const std::string&>() == name) return e;
  std::string rule = "must be one of ";
  for (std::size_t i = 0; i < N; ++i) rule += (i ? ", " : "") + std::string(table[i].first);
  fail(path, rule);
}

constexpr std::pair<const char*, ShadingMode> kShadingNames[] = {{"phong", ShadingMode::phong},
                                                                 {"blinn_phong", ShadingMode::blinn_phong},
                                                                 {"gouraud", ShadingMode::gouraud},
                                                                 {"flat", ShadingMode::flat}};
constexpr std::pair<const char*, ProjectionKind> kProjectionNames[] = {{"perspective", ProjectionKind::perspective},
                                                                       {"frustum", ProjectionKind::frustum},
                                                                       {"orthographic", ProjectionKind::orthographic},
                                                                       {"angles", ProjectionKind::angles},
                                                                       {"intrinsics", ProjectionKind::intrinsics}};
constexpr std::pair<const char*, CameraConvention> kConventionNames[] = {{"opengl", CameraConvention::opengl},
                                                                         {"opencv", CameraConvention::opencv}};
constexpr std::pair<const char*, LightType> kLightNames[] = {{"point", LightType::point},
                                                             {"directional", LightType::directional},
                                                             {"spot", LightType::spot},
                                                             {"area", LightType::area}};
constexpr std::pair<const char*, OutputChannel> kChannelNames[] = {
    {"rgba", OutputChannel::rgba}, {"z", OutputChannel::z},           {"n", OutputChannel::n},
    {"p", OutputChannel::p},       {"albedo", OutputChannel::albedo}, {"id", OutputChannel::id},
    {"uv", OutputChannel::uv}};
constexpr std::pair<const char*, PixelType> kPixelTypeNames[] = {{"half", PixelType::half},
                                                                 {"float", PixelType::float32}};
constexpr std::pair<const char*, int> kCompressionNames[] = {{"none", 0}, {"rle", 0},   {"zips", 0}, {"zip", 0},
                                                             {"piz", 0},  {"pxr24", 0}, {"b44", 0},  {"b44a", 0},
                                                             {"dwaa", 0}, {"dwab", 0}};

// Sine of the angle between two non-zero vectors (0 when parallel).
double sin_between(const glm::dvec3& a, const glm::dvec3& b) {
  return glm::length(glm::cross(a / glm::length(a), b / glm::length(b)));
}

// True when the 3x3 is far from singular relative to its scale (Hadamard: |det| <= product of
// column lengths, with equality for orthogonal columns).
bool well_conditioned(const glm::dmat3& m) {
  const double scale = glm::length(m[0]) * glm::length(m[1]) * glm::length(m[2]);
  const double det = glm::determinant(m);
  return std::isfinite(det) && scale > 0 && std::fabs(det) > kSingularRatio * scale;
}

bool float_finite(const glm::dmat4& m) {
  for (int c = 0; c < 4; ++c)
    for (int r = 0; r < 4; ++r)
      if (!(std::fabs(m[c][r]) <= kFloatMax)) return false;
  return true;
}
bool float_finite(const glm::dmat3& m) {
  for (int c = 0; c < 3; ++c)
    for (int r = 0; r < 3; ++r)
      if (!(std::fabs(m[c][r]) <= kFloatMax)) return false;
  return true;
}
bool float_finite(const glm::dvec3& v) {
  return std::fabs(v.x) <= kFloatMax && std::fabs(v.y) <= kFloatMax && std::fabs(v.z) <= kFloatMax;
}

// The bottom row of a column-major affine matrix is (0, 0, 0, 1).
bool affine(const glm::dmat4& m) { return m[0][3] == 0 && m[1][3] == 0 && m[2][3] == 0 && m[3][3] == 1; }

void Reader::read_image(const json& root, Scene& s) const {
  const int side = limits_.max_image_side;
  s.width = static_cast<int>(integer(require(root, "", "width"), "/width", 1, side));
  s.height = static_cast<int>(integer(require(root, "", "height"), "/height", 1, side));
  if (const json* j = find(root, "background")) s.background = vec4(*j, "/background", true);
  if (const json* j = find(root, "ambient")) s.ambient = vec3(*j, "/ambient", true);
  if (const json* j = find(root, "shading")) s.shading = one_of(j, "/shading", kShadingNames);
}

Camera Reader::read_camera(const json& j, const std::string& path, int width, int height) const {
  require_object(j, path);
  const json* kind_j = find(j, "projection");
  if (!kind_j) {
    check_keys(j, path,
               {"eye", "target", "up", "view", "pose", "convention", "projection", "fovy", "aspect", "left", "right",
                "bottom", "top", "near", "far", "width_angle", "height_angle", "fx", "fy", "cx", "cy"});
    fail(child(path, "projection"), "required");
  }
  const ProjectionKind kind = one_of(kind_j, child(path, "projection"), kProjectionNames);
  const std::string context = std::string(" for projection \"") + projection_kind_name(kind) + "\"";
  switch (kind) {
    case ProjectionKind::perspective:
      check_keys(j, path,
                 {"eye", "target", "up", "view", "pose", "convention", "projection", "fovy", "aspect", "near", "far"},
                 context);
      break;
    case ProjectionKind::frustum:
    case ProjectionKind::orthographic:
      check_keys(j, path,
                 {"eye", "target", "up", "view", "pose", "convention", "projection", "left", "right", "bottom", "top",
                  "near", "far"},
                 context);
      break;
    case ProjectionKind::angles:
      check_keys(j, path,
                 {"eye", "target", "up", "view", "pose", "convention", "projection", "width_angle", "height_angle",
                  "near", "far"},
                 context);
      break;
    case ProjectionKind::intrinsics:
      check_keys(j, path,
                 {"eye", "target", "up", "view", "pose", "convention", "projection", "fx", "fy", "cx", "cy", "near",
                  "far"},
                 context);
      break;
  }

  Camera cam;
  // View: look-at, an explicit world -> camera matrix (view) or camera -> world matrix (pose); one only.
  const json* view = find(j, "view");
  const json* pose = find(j, "pose");
  if (view && pose) fail(child(path, "pose"), "not allowed together with view");
  if (view || pose) {
    for (const char* k : {"eye", "target", "up"})
      if (find(j, k)) fail(child(path, k), std::string("not allowed together with ") + (view ? "view" : "pose"));
    CameraConvention convention = CameraConvention::opengl;
    if (const json* c = find(j, "convention")) convention = one_of(c, child(path, "convention"), kConventionNames);
    const std::string vp = child(path, view ? "view" : "pose");
    const glm::dmat4 m = mat4(view ? *view : *pose, vp);
    if (!affine(m)) fail(vp, "last row must be [0, 0, 0, 1]");
    if (!well_conditioned(glm::dmat3(m))) fail(vp, "must be invertible");
    glm::dmat4 world_to_camera = view ? m : glm::inverse(m);
    // An OpenCV camera (x right, y down, z forward) seen as the OpenGL eye (x right, y up, z backward).
    if (convention == CameraConvention::opencv) world_to_camera = opencv_to_opengl() * world_to_camera;
    cam.view = world_to_camera;
    cam.eye = view ? glm::dvec3(glm::inverse(m)[3]) : glm::dvec3(m[3]);  // the camera origin in world space
    if (!float_finite(cam.eye) || !float_finite(cam.view)) fail(vp, "the eye position it implies overflows float");
  } else {
    if (find(j, "convention")) fail(child(path, "convention"), "only allowed with view or pose");
    if (!find(j, "eye")) fail(child(path, "eye"), "required (or view, or pose)");
    cam.eye = vec3(require(j, path, "eye"), child(path, "eye"));
    const glm::dvec3 target = vec3(require(j, path, "target"), child(path, "target"));
    glm::dvec3 up(0.0, 1.0, 0.0);
    if (const json* u = find(j, "up")) up = direction(*u, child(path, "up"));
    const glm::dvec3 d = target - cam.eye;
    if (!(glm::length(d) > 0)) fail(child(path, "target"), "must differ from eye");
    if (!(sin_between(d, up) > kParallelSin))
      fail(child(path, "up"), "must not be parallel to the view direction (target - eye)");
    cam.view = look_at(cam.eye, target, up / glm::length(up));  // unit up: no underflow in look_at
  }

  Projection& p = cam.projection;
  p.kind = kind;
  p.aspect = static_cast<double>(width) / static_cast<double>(height);
  auto req = [&](const char* key) -> const json& { return require(j, path, key); };
  auto at = [&](const char* key) { return child(path, key); };
  const bool ortho = kind == ProjectionKind::orthographic;
  // near: > 0 for the perspective kinds; any value for orthographic.
  p.near = ortho ? real(req("near"), at("near")) : positive(req("near"), at("near"));
  p.far = real(req("far"), at("far"));
  if (!(p.far > p.near)) fail(at("far"), "must be greater than near");
  switch (kind) {
    case ProjectionKind::perspective:
      p.fovy = within(req("fovy"), at("fovy"), 0, 180, true);
      if (const json* a = find(j, "aspect")) p.aspect = positive(*a, at("aspect"));
      break;
    case ProjectionKind::frustum:
    case ProjectionKind::orthographic:
      p.left = real(req("left"), at("left"));
      p.right = real(req("right"), at("right"));
      if (p.right == p.left) fail(at("right"), "must differ from left");
      p.bottom = real(req("bottom"), at("bottom"));
      p.top = real(req("top"), at("top"));
      if (p.top == p.bottom) fail(at("top"), "must differ from bottom");
      break;
    case ProjectionKind::angles:
      p.width_angle = within(req("width_angle"), at("width_angle"), 0, 180, true);
      p.height_angle = within(req("height_angle"), at("height_angle"), 0, 180, true);
      break;
    case ProjectionKind::intrinsics:
      p.fx = positive(req("fx"), at("fx"));
      p.fy = positive(req("fy"), at("fy"));
      p.cx = real(req("cx"), at("cx"));
      p.cy = real(req("cy"), at("cy"));
      p.image_width = width;
      p.image_height = height;
      break;
  }
  // Extreme but individually valid parameters (fovy 1e-300, right - left tiny) can still overflow.
  if (!float_finite(projection_matrix(p))) fail(path, "the projection matrix overflows float (parameters too extreme)");
  return cam;
}

Light Reader::read_light(const json& j, const std::string& path) const {
  require_object(j, path);
  const json* type_j = find(j, "type");
  if (!type_j) fail(child(path, "type"), "required");
  Light l;
  l.type = one_of(type_j, child(path, "type"), kLightNames);
  const std::string context = std::string(" for light type \"") + light_type_name(l.type) + "\"";
  switch (l.type) {
    case LightType::point:
      check_keys(j, path, {"type", "position", "color", "intensity", "attenuation"}, context);
      break;
    case LightType::directional:
      check_keys(j, path, {"type", "direction", "color", "intensity"}, context);
      break;
    case LightType::spot:
      check_keys(j, path, {"type", "position", "direction", "color", "intensity", "attenuation", "exponent", "cutoff"},
                 context);
      break;
    case LightType::area:
      check_keys(j, path, {"type", "position", "u", "v", "color", "intensity", "attenuation", "samples"}, context);
      break;
  }
  auto at = [&](const char* key) { return child(path, key); };
  if (l.type != LightType::directional) l.position = vec3(require(j, path, "position"), at("position"));
  if (l.type == LightType::directional || l.type == LightType::spot)
    l.direction = direction(require(j, path, "direction"), at("direction"));
  if (const json* c = find(j, "color")) l.color = vec3(*c, at("color"), true);
  if (const json* c = find(j, "intensity")) l.intensity = non_negative(*c, at("intensity"));
  if (const json* a = find(j, "attenuation")) {
    l.attenuation = vec3(*a, at("attenuation"), true);
    // a0 + a1 d + a2 d^2 must stay > 0 for d > 0: no negative term (checked above), not all zero.
    if (l.attenuation == glm::dvec3(0.0)) fail(at("attenuation"), "must not be all zero");
  }
  if (l.type == LightType::spot) {
    if (const json* e = find(j, "exponent")) l.exponent = non_negative(*e, at("exponent"));
    if (const json* c = find(j, "cutoff")) l.cutoff = within(*c, at("cutoff"), 0, 90, false);
  }
  if (l.type == LightType::area) {
    l.u = direction(require(j, path, "u"), at("u"));
    l.v = direction(require(j, path, "v"), at("v"));
    if (!(sin_between(l.u, l.v) > kParallelSin)) fail(at("v"), "must not be parallel to u");
    if (const json* k = find(j, "samples"))
      l.samples = static_cast<int>(integer(*k, at("samples"), 1, kMaxAreaSamples));
  }
  if (!float_finite(l.color * l.intensity)) fail(at("intensity"), "color * intensity overflows float");
  return l;
}

constexpr std::pair<const char*, WrapMode> kWrapNames[] = {
    {"repeat", WrapMode::repeat}, {"clamp", WrapMode::clamp}, {"mirrored_repeat", WrapMode::mirrored_repeat}};
constexpr std::pair<const char*, TextureFilter> kFilterNames[] = {{"nearest", TextureFilter::nearest},
                                                                  {"bilinear", TextureFilter::bilinear},
                                                                  {"trilinear", TextureFilter::trilinear}};
constexpr std::pair<const char*, ColorSpace> kColorSpaceNames[] = {{"srgb", ColorSpace::srgb},
                                                                   {"linear", ColorSpace::linear}};

bool valid_part_name(std::string_view name);
bool valid_sha256(std::string_view hex);

// "sha256:<hex>" / "part:NAME" into ref (kind and key); false for any other string.
bool read_reference(const std::string& s, const std::string& path, TextureRef& ref) {
  if (s.rfind("sha256:", 0) == 0) {
    if (!valid_sha256(std::string_view(s).substr(7))) fail(path, "a sha256 id must be 64 lowercase hex digits");
    ref.kind = TextureRef::Kind::stored;
    ref.key = s;
    return true;
  }
  if (s.rfind("part:", 0) == 0) {
    if (!valid_part_name(std::string_view(s).substr(5))) fail(path, "a part name must be 1 to 64 of A-Z a-z 0-9 _ . -");
    ref.kind = TextureRef::Kind::part;
    ref.key = s.substr(5);
    return true;
  }
  return false;
}

// An inline image {"width", "height", "channels", "bits", "samples"}: made into a texture here.
TextureRef Reader::read_texture_image(const json& j, const std::string& path, const TextureBinding& b) const {
  TextureRef ref;
  if (j.is_string()) {
    if (read_reference(j.get_ref<const std::string&>(), path, ref)) return ref;
  }
  if (!j.is_object()) fail(path, "must be \"sha256:<64 hex digits>\", \"part:<name>\" or an inline image object");
  check_keys(j, path, {"width", "height", "channels", "bits", "samples"});
  DecodedImage img;
  const int side = limits_.max_texture_side;
  img.width = static_cast<int>(integer(require(j, path, "width"), child(path, "width"), 1, side));
  img.height = static_cast<int>(integer(require(j, path, "height"), child(path, "height"), 1, side));
  img.channels = static_cast<int>(integer(require(j, path, "channels"), child(path, "channels"), 1, 4));
  if (const json* x = find(j, "bits")) {
    img.bits = static_cast<int>(integer(*x, child(path, "bits"), 8, 16));
    if (img.bits != 8 && img.bits != 16) fail(child(path, "bits"), "must be 8 or 16");
  }
  const std::string sp = child(path, "samples");
  const json& smp = require(j, path, "samples");
  const std::uint64_t n = std::uint64_t(img.width) * std::uint64_t(img.height) * std::uint64_t(img.channels);
  if (!smp.is_array() || smp.size() != n)
    fail(sp, "must be an array of width*height*channels = " + std::to_string(n) + " integers (row 0 = top)");
  const std::int64_t hi = (std::int64_t(1) << img.bits) - 1;
  img.samples.resize(smp.size());
  for (std::size_t i = 0; i < smp.size(); ++i)
    img.samples[i] = static_cast<std::uint16_t>(integer(smp[i], child(sp, i), 0, hi));
  ref.kind = TextureRef::Kind::inline_texture;
  ref.texture = std::make_shared<const Texture>(make_texture(img, b.color_space, b.sampler, limits_));
  return ref;
}

TextureBinding Reader::read_kd_texture(const json& j, const std::string& path) const {
  TextureBinding b;
  b.path = path;
  if (j.is_string()) {
    if (!read_reference(j.get_ref<const std::string&>(), path, b.image))
      fail(path, "must be \"sha256:<64 hex digits>\", \"part:<name>\" or an object with \"image\"");
    return b;
  }
  if (!j.is_object()) fail(path, "must be \"sha256:<64 hex digits>\", \"part:<name>\" or an object with \"image\"");
  check_keys(j, path, {"image", "wrap_s", "wrap_t", "filter", "color_space", "offset", "scale", "rotation"});
  if (const json* x = find(j, "wrap_s")) b.sampler.wrap_s = one_of(x, child(path, "wrap_s"), kWrapNames);
  if (const json* x = find(j, "wrap_t")) b.sampler.wrap_t = one_of(x, child(path, "wrap_t"), kWrapNames);
  if (const json* x = find(j, "filter")) b.sampler.filter = one_of(x, child(path, "filter"), kFilterNames);
  if (const json* x = find(j, "color_space")) b.color_space = one_of(x, child(path, "color_space"), kColorSpaceNames);
  // The transform's reals stay small enough that u' stays a float for any float uv (|uv| <= 1e18).
  constexpr double kMaxTransform = 1e6;
  auto bounded = [&](const json& x, const std::string& p) {
    const double v = real(x, p);
    if (!(std::fabs(v) <= kMaxTransform)) fail(p, "must be within [-1e6, 1e6]");
    return v;
  };
  if (const json* x = find(j, "offset")) {
    if (!x->is_array() || x->size() != 2) fail(child(path, "offset"), "must be an array of 2 numbers");
    for (std::size_t k = 0; k < 2; ++k) b.transform.offset[k] = bounded((*x)[k], child(child(path, "offset"), k));
  }
  if (const json* x = find(j, "scale")) {
    if (!x->is_array() || x->size() != 2) fail(child(path, "scale"), "must be an array of 2 numbers");
    for (std::size_t k = 0; k < 2; ++k) b.transform.scale[k] = bounded((*x)[k], child(child(path, "scale"), k));
  }
  if (const json* x = find(j, "rotation")) b.transform.rotation = bounded(*x, child(path, "rotation"));
  b.image = read_texture_image(require(j, path, "image"), child(path, "image"), b);
  return b;
}

Material Reader::read_material(const json& j, const std::string& path, bool textures) const {
  require_object(j, path);
  check_keys(j, path, {"ka", "kd", "ks", "shininess", "emission", "double_sided", "kd_texture"});
  Material m;
  if (const json* x = find(j, "ka")) m.ka = vec3(*x, child(path, "ka"), true);
  if (const json* x = find(j, "kd")) m.kd = vec3(*x, child(path, "kd"), true);
  if (const json* x = find(j, "ks")) m.ks = vec3(*x, child(path, "ks"), true);
  if (const json* x = find(j, "shininess")) m.shininess = non_negative(*x, child(path, "shininess"));
  if (const json* x = find(j, "emission")) m.emission = vec3(*x, child(path, "emission"), true);
  if (const json* x = find(j, "double_sided")) m.double_sided = boolean(*x, child(path, "double_sided"));
  if (const json* x = find(j, "kd_texture")) {
    if (!textures) fail(child(path, "kd_texture"), "not allowed in a relight request (a G-buffer has no UVs; its albedo is the base colour)");
    m.kd_texture = read_kd_texture(*x, child(path, "kd_texture"));
  }
  return m;
}

bool valid_part_name(std::string_view name) {
  if (name.empty() || name.size() > 64) return false;
  for (char c : name)
    if (!((c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '.' ||
          c == '-'))
      return false;
  return true;
}

bool valid_sha256(std::string_view hex) {
  if (hex.size() != 64) return false;
  for (char c : hex)
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  return true;
}

MeshRef Reader::read_mesh(const json& j, const std::string& path) const {
  MeshRef ref;
  if (j.is_object()) {
    ref.kind = MeshRef::Kind::inline_mesh;
    ref.mesh = read_inline_mesh(j, path);
    return ref;
  }
  if (!j.is_string()) fail(path, "must be \"sha256:<64 hex digits>\", \"part:<name>\" or an inline mesh object");
  const std::string& s = j.get_ref<const std::string&>();
  if (s.rfind("sha256:", 0) == 0) {
    if (!valid_sha256(std::string_view(s).substr(7))) fail(path, "a sha256 id must be 64 lowercase hex digits");
    ref.kind = MeshRef::Kind::stored;
    ref.key = s;
    return ref;
  }
  if (s.rfind("part:", 0) == 0) {
    if (!valid_part_name(std::string_view(s).substr(5))) fail(path, "a part name must be 1 to 64 of A-Z a-z 0-9 _ . -");
    ref.kind = MeshRef::Kind::part;
    ref.key = s.substr(5);
    return ref;
  }
  fail(path, "must be \"sha256:<64 hex digits>\", \"part:<name>\" or an inline mesh object");
}

std::shared_ptr<const Mesh> Reader::read_inline_mesh(const json& j, const std::string& path) const {
  check_keys(j, path, {"positions", "indices", "normals", "colors", "uvs"});
  auto mesh = std::make_shared<Mesh>();
  const std::string pp = child(path, "positions"), ip = child(path, "indices"), np = child(path, "normals");
  const std::string cp = child(path, "colors");

  const json& pos = require(j, path, "positions");
  if (!pos.is_array()) fail(pp, "must be an array of numbers");
  if (pos.size() % 3 != 0) fail(pp, "length must be a multiple of 3");
  const std::size_t nv = pos.size() / 3;
  if (nv > limits_.max_vertices)
    fail(pp, "at most " + std::to_string(limits_.max_vertices) + " vertices allowed, got " + std::to_string(nv));
  mesh->positions.resize(pos.size());
  for (std::size_t i = 0; i < pos.size(); ++i) {
    double x = 0;
    if (NumCheck c = to_real(pos[i], mesh_max_abs_, &x); c != NumCheck::ok) fail_real(child(pp, i), c, mesh_max_abs_);
    mesh->positions[i] = static_cast<float>(x);
  }

  const json& idx = require(j, path, "indices");
  if (!idx.is_array()) fail(ip, "must be an array of integers");
  if (idx.size() % 3 != 0) fail(ip, "length must be a multiple of 3");
  if (idx.size() / 3 > limits_.max_triangles)
    fail(ip, "at most " + std::to_string(limits_.max_triangles) + " triangles allowed, got " +
                 std::to_string(idx.size() / 3));
  mesh->indices.resize(idx.size());
  const auto hi = static_cast<std::int64_t>(nv) - 1;  // nv <= max_vertices, far below 2^63
  for (std::size_t i = 0; i < idx.size(); ++i) {
    std::int64_t v = 0;
    if (!to_integer(idx[i], 0, hi, &v))
      fail(child(ip, i),
           nv == 0 ? std::string("must be a vertex index, but the mesh has no vertices") : integer_rule(0, hi));
    mesh->indices[i] = static_cast<std::uint32_t>(v);
  }

  if (const json* nrm = find(j, "normals")) {
    if (!nrm->is_array()) fail(np, "must be an array of numbers");
    if (nrm->size() != pos.size()) fail(np, "length must equal that of positions");
    mesh->normals.resize(nrm->size());
    for (std::size_t v = 0; v < nv; ++v) {
      glm::dvec3 n;
      for (std::size_t k = 0; k < 3; ++k) {
        double x = 0;
        if (NumCheck c = to_real((*nrm)[3 * v + k], max_abs_, &x); c != NumCheck::ok)
          fail_real(child(np, 3 * v + k), c, max_abs_);
        n[static_cast<glm::length_t>(k)] = x;
      }
      const double len = glm::length(n);
      if (!(len > 0)) fail(child(np, 3 * v), "the normal of vertex " + std::to_string(v) + " must not be zero-length");
      for (std::size_t k = 0; k < 3; ++k)
        mesh->normals[3 * v + k] = static_cast<float>(n[static_cast<glm::length_t>(k)] / len);
    }
  } else {
    compute_smooth_normals(*mesh);
  }
  if (const json* col = find(j, "colors")) {
    if (!col->is_array()) fail(cp, "must be an array of numbers");
    if (col->size() != pos.size()) fail(cp, "length must equal that of positions (r, g, b per vertex)");
    mesh->colors.resize(col->size());
    for (std::size_t i = 0; i < col->size(); ++i) {
      double x = 0;
      if (NumCheck c = to_real((*col)[i], max_abs_, &x); c != NumCheck::ok) fail_real(child(cp, i), c, max_abs_);
      if (x < 0) fail(child(cp, i), "must be >= 0");
      mesh->colors[i] = static_cast<float>(x);
    }
  }
  if (const json* uv = find(j, "uvs")) {
    const std::string up = child(path, "uvs");
    if (!uv->is_array()) fail(up, "must be an array of numbers");
    if (uv->size() != 2 * nv) fail(up, "length must be 2 per vertex (u, v)");
    mesh->uvs.resize(uv->size());
    for (std::size_t i = 0; i < uv->size(); ++i) {
      double x = 0;
      if (NumCheck c = to_real((*uv)[i], mesh_max_abs_, &x); c != NumCheck::ok) fail_real(child(up, i), c, mesh_max_abs_);
      mesh->uvs[i] = static_cast<float>(x);
    }
  }
  try {
    validate_mesh(*mesh, "inline mesh", limits_);
  } catch (const MeshError& e) {
    fail(path, e.problem());
  }
  return mesh;
}

Object Reader::read_object(const json& j, const std::string& path, const Scene& s) const {
  require_object(j, path);
  check_keys(j, path, {"mesh", "material", "matrix", "translation", "rotation", "scale"});
  Object o;
  o.mesh = read_mesh(require(j, path, "mesh"), child(path, "mesh"));
  if (const json* m = find(j, "material")) {
    const std::string mp = child(path, "material");
    if (!m->is_string()) fail(mp, "must be a string naming a material");
    o.material = m->get<std::string>();
    o.material_given = true;
    if (!s.materials.count(o.material)) fail(mp, "unknown material \"" + printable(o.material) + "\"");
  }
  const json* matrix = find(j, "matrix");
  const json* t = find(j, "translation");
  const json* r = find(j, "rotation");
  const json* sc = find(j, "scale");
  std::string blame;  // where a singular transform is reported
  if (matrix) {
    if (t || r || sc) fail(child(path, "matrix"), "not allowed together with translation, rotation or scale");
    blame = child(path, "matrix");
    o.model = mat4(*matrix, blame);
    if (!affine(o.model)) fail(blame, "last row must be [0, 0, 0, 1]");
    if (!well_conditioned(glm::dmat3(o.model))) fail(blame, "must be invertible (its upper 3x3 is singular)");
  } else if (t || r || sc) {
    glm::dvec3 tv(0.0), sv(1.0);
    glm::dquat q(1.0, 0.0, 0.0, 0.0);
    if (t) tv = vec3(*t, child(path, "translation"));
    if (r) {
      const std::string rp = child(path, "rotation");
      const glm::dvec4 v = vec4(*r, rp);  // [x, y, z, w] as glTF
      const double len = glm::length(v);
      if (!(len > 0)) fail(rp, "must not be zero-length");
      q = glm::dquat(v.w / len, v.x / len, v.y / len, v.z / len);  // normalized: a pure rotation
    }
    if (sc) {
      sv = vec3(*sc, child(path, "scale"));
      if (sv.x == 0 || sv.y == 0 || sv.z == 0) fail(child(path, "scale"), "components must be non-zero");
    }
    blame = child(path, sc ? "scale" : (r ? "rotation" : "translation"));
    // T * R * S (glTF): scale first, then rotate, then translate.
    o.model = glm::translate(glm::dmat4(1.0), tv) * glm::mat4_cast(q) * glm::scale(glm::dmat4(1.0), sv);
    if (!well_conditioned(glm::dmat3(o.model))) fail(blame, "must give an invertible transform");
  }
  if (blame.empty()) blame = path;
  // The normal matrix (inverse-transpose of the upper 3x3) is what shading uses: it must be finite.
  if (!float_finite(glm::transpose(glm::inverse(glm::dmat3(o.model)))) || !float_finite(o.model))
    fail(blame, "its inverse overflows float");
  return o;
}

Outputs Reader::read_outputs(const json& j, const std::string& path) const {
  require_object(j, path);
  check_keys(j, path, {"channels", "pixel_type", "compression", "samples"});
  Outputs out;
  if (const json* ch = find(j, "channels")) {
    const std::string cp = child(path, "channels");
    if (!ch->is_array()) fail(cp, "must be an array of channel names");
    if (ch->empty()) fail(cp, "must not be empty");
    out.channels.clear();
    for (std::size_t i = 0; i < ch->size(); ++i) {
      const OutputChannel c = one_of(&(*ch)[i], child(cp, i), kChannelNames);
      if (out.has(c)) fail(child(cp, i), "duplicate channel");
      out.channels.push_back(c);
    }
  }
  if (const json* pt = find(j, "pixel_type")) out.pixel_type = one_of(pt, child(path, "pixel_type"), kPixelTypeNames);
  if (const json* c = find(j, "compression")) {
    one_of(c, child(path, "compression"), kCompressionNames);
    out.compression = c->get<std::string>();
  }
  if (const json* sm = find(j, "samples")) {
    std::int64_t n = 0;
    if (!to_integer(*sm, 1, 16, &n) || (n != 1 && n != 4 && n != 9 && n != 16))
      fail(child(path, "samples"), "must be 1, 4, 9 or 16");
    out.samples = static_cast<int>(n);
  }
  return out;
}

// Every matrix prepare_frame composes (P*V*M, V*M) must round to finite floats, so that nothing
// non-finite reaches either backend. Cheap: cameras x objects 4x4 products.
void Reader::check_float_ranges(const Scene& s) const {
  for (std::size_t c = 0; c < s.cameras.size(); ++c) {
    const glm::dmat4 pv = projection_matrix(s.cameras[c].projection) * s.cameras[c].view;
    const std::string cam = s.batch ? "/cameras/" + std::to_string(c) : std::string("/camera");
    if (!float_finite(pv)) fail(cam, "projection * view overflows float");
    for (std::size_t i = 0; i < s.objects.size(); ++i) {
      const glm::dmat4& m = s.objects[i].model;
      if (!float_finite(pv * m) || !float_finite(s.cameras[c].view * m))
        fail(child("/objects", i), "its transform combined with " + cam + " overflows float");
    }
  }
}

Scene Reader::read(const json& root) {
  require_object(root, "");
  check_keys(root, "",
             {"width", "height", "background", "ambient", "shading", "camera", "cameras", "lights", "materials",
              "objects", "outputs"});
  Scene s;
  read_image(root, s);

  // Cameras: exactly one of camera / cameras.
  const json* cam = find(root, "camera");
  const json* cams = find(root, "cameras");
  if (cam && cams) fail("/cameras", "not allowed together with camera");
  if (!cam && !cams) fail("/camera", "required (or cameras)");
  if (cam) {
    s.cameras.push_back(read_camera(*cam, "/camera", s.width, s.height));
  } else {
    if (!cams->is_array()) fail("/cameras", "must be an array of cameras");
    if (cams->empty()) fail("/cameras", "must not be empty");
    count(*cams, "/cameras", limits_.max_cameras, "cameras");
    s.batch = true;
    for (std::size_t i = 0; i < cams->size(); ++i)
      s.cameras.push_back(read_camera((*cams)[i], child("/cameras", i), s.width, s.height));
  }

  if (const json* lights = find(root, "lights")) {
    if (!lights->is_array()) fail("/lights", "must be an array of lights");
    count(*lights, "/lights", limits_.max_lights, "lights");
    for (std::size_t i = 0; i < lights->size(); ++i) s.lights.push_back(read_light((*lights)[i], child("/lights", i)));
  }

  s.materials["default"] = Material{};
  if (const json* mats = find(root, "materials")) {
    require_object(*mats, "/materials");
    count(*mats, "/materials", limits_.max_materials, "materials");
    for (const auto& [name, m] : mats->items()) s.materials[name] = read_material(m, child("/materials", name));
  }

  const json& objects = require(root, "", "objects");
  if (!objects.is_array()) fail("/objects", "must be an array of objects");
  if (objects.empty()) fail("/objects", "must not be empty");
  count(objects, "/objects", limits_.max_objects, "objects");
  for (std::size_t i = 0; i < objects.size(); ++i)
    s.objects.push_back(read_object(objects[i], child("/objects", i), s));

  if (const json* o = find(root, "outputs")) s.outputs = read_outputs(*o, "/outputs");

  check_float_ranges(s);
  if (s.shading == ShadingMode::gouraud)
    for (const auto& [name, m] : s.materials)
      if (m.kd_texture) fail(m.kd_texture->path, "not allowed with shading gouraud (vertex lighting has no per-pixel base colour)");
  for (std::size_t i = 0; i < s.objects.size(); ++i) check_texture_coordinates(s, i);

  // Cost (a valid request that is too expensive): checked last, so that 400 wins over 422.
  const std::uint64_t pixels = std::uint64_t(s.width) * std::uint64_t(s.height) * s.cameras.size();
  if (pixels > limits_.max_pixels_per_request)
    throw CostError("width*height*frames = " + std::to_string(pixels) + " pixels, over the limit of " +
                    std::to_string(limits_.max_pixels_per_request));
  std::uint64_t triangles = 0;
  for (const Object& o : s.objects)
    if (o.mesh.mesh) triangles += o.mesh.mesh->triangle_count();
  if (triangles > limits_.max_scene_triangles)
    throw CostError("the scene has " + std::to_string(triangles) + " triangles, over the limit of " +
                    std::to_string(limits_.max_scene_triangles));
  check_scene_texels(s, limits_);
  return s;
}

void Reader::read_relight_rig(const json& j, const std::string& path, RelightRig& rig) const {
  Scene& s = rig.scene;
  if (const json* b = find(j, "background")) s.background = vec4(*b, child(path, "background"), true);
  if (const json* a = find(j, "ambient")) s.ambient = vec3(*a, child(path, "ambient"), true);
  if (const json* sh = find(j, "shading")) {
    s.shading = one_of(sh, child(path, "shading"), kShadingNames);
    if (s.shading == ShadingMode::gouraud)
      fail(child(path, "shading"), "gouraud interpolates vertex colours, which a G-buffer does not have: use phong, "
                                   "blinn_phong or flat");
  }
  if (const json* lights = find(j, "lights")) {
    const std::string lp = child(path, "lights");
    if (!lights->is_array()) fail(lp, "must be an array of lights");
    count(*lights, lp, limits_.max_lights, "lights");
    s.lights.clear();
    for (std::size_t i = 0; i < lights->size(); ++i) s.lights.push_back(read_light((*lights)[i], child(lp, i)));
  }
  if (const json* mats = find(j, "materials")) {
    const std::string mp = child(path, "materials");
    require_object(*mats, mp);
    count(*mats, mp, limits_.max_materials, "materials");
    s.materials.clear();
    s.materials["default"] = Material{};
    for (const auto& [name, m] : mats->items()) s.materials[name] = read_material(m, child(mp, name), false);
  }
  if (const json* om = find(j, "object_materials")) {
    const std::string op = child(path, "object_materials");
    if (!om->is_array() || om->empty()) fail(op, "must be a non-empty array of material names");
    count(*om, op, limits_.max_objects, "entries");
    rig.object_materials.clear();
    rig.object_materials_path = op;
    for (std::size_t i = 0; i < om->size(); ++i) {
      if (!(*om)[i].is_string()) fail(child(op, i), "must be a string naming a material");
      rig.object_materials.push_back((*om)[i].get<std::string>());
    }
  }
  // Names are checked against the materials in force, whichever level gave either.
  for (std::size_t i = 0; i < rig.object_materials.size(); ++i)
    if (!s.materials.count(rig.object_materials[i]))
      fail(child(rig.object_materials_path, i), "unknown material \"" + printable(rig.object_materials[i]) + "\"");
}

RelightRequest Reader::read_relight(const json& root, const GBufferSizeLookup& gbuffer_size) const {
  require_object(root, "");
  check_keys(root, "",
             {"gbuffer", "width", "height", "camera", "lights", "materials", "object_materials", "ambient", "shading",
              "background", "outputs", "rigs"});
  RelightRequest r;
  const json& g = require(root, "", "gbuffer");
  if (!g.is_string() || g.get_ref<const std::string&>().rfind("sha256:", 0) != 0 ||
      !valid_sha256(std::string_view(g.get_ref<const std::string&>()).substr(7)))
    fail("/gbuffer", "must be \"sha256:\" followed by 64 lower-case hex digits (the id of an uploaded G-buffer)");
  r.gbuffer = g.get<std::string>().substr(7);
  const GBufferSize size = gbuffer_size(r.gbuffer);
  // width / height are optional: when given they must be the G-buffer's (the camera is sized by it).
  for (const auto& [key, have] : {std::pair<const char*, int>{"width", size.width}, {"height", size.height}})
    if (const json* v = find(root, key)) {
      const std::string path = std::string("/") + key;
      const std::int64_t want = integer(*v, path, 1, limits_.max_image_side);
      if (want != have)
        fail(path, "the G-buffer is " + std::to_string(size.width) + "x" + std::to_string(size.height) + ", not " +
                       std::to_string(want) + (key[0] == 'w' ? " pixels wide" : " pixels high"));
    }

  RelightRig base;
  Scene& s = base.scene;
  s.width = size.width;
  s.height = size.height;
  s.materials["default"] = Material{};
  s.cameras.push_back(read_camera(require(root, "", "camera"), "/camera", s.width, s.height));
  if (!float_finite(projection_matrix(s.cameras[0].projection) * s.cameras[0].view))
    fail("/camera", "projection * view overflows float");
  s.outputs.channels = {OutputChannel::rgba};
  if (const json* o = find(root, "outputs")) s.outputs = read_outputs(*o, "/outputs");
  read_relight_rig(root, "", base);

  if (const json* rigs = find(root, "rigs")) {
    if (!rigs->is_array()) fail("/rigs", "must be an array of rigs");
    if (rigs->empty()) fail("/rigs", "must not be empty");
    count(*rigs, "/rigs", limits_.max_rigs, "rigs");
    r.batch = true;
    std::set<std::string> names;
    for (std::size_t i = 0; i < rigs->size(); ++i) {
      const std::string path = child("/rigs", i);
      const json& j = (*rigs)[i];
      require_object(j, path);
      check_keys(j, path, {"name", "lights", "materials", "object_materials", "ambient", "shading", "background"});
      RelightRig rig = base;
      rig.name = "rig" + std::to_string(i);
      if (const json* n = find(j, "name")) {
        if (!n->is_string() || !valid_part_name(n->get_ref<const std::string&>()))
          fail(child(path, "name"), "must be 1-64 characters of A-Z a-z 0-9 _ - .");
        rig.name = n->get<std::string>();
      }
      if (!names.insert(rig.name).second) fail(child(path, "name"), "duplicate rig name \"" + rig.name + "\"");
      read_relight_rig(j, path, rig);
      r.rigs.push_back(std::move(rig));
    }
  } else {
    base.name = "rgba";
    r.rigs.push_back(std::move(base));
  }

  const std::uint64_t pixels = std::uint64_t(size.width) * std::uint64_t(size.height) * r.rigs.size();
  if (pixels > limits_.max_pixels_per_request)
    throw CostError("width*height*rigs = " + std::to_string(pixels) + " pixels, over the limit of " +
                    std::to_string(limits_.max_pixels_per_request));
  return r;
}

GltfWrapper Reader::read_gltf_wrapper(const json& root) const {
  require_object(root, "");
  check_keys(root, "",
             {"gltf", "width", "height", "gltf_camera", "camera", "cameras", "lights", "ambient", "background",
              "shading", "outputs"});
  GltfWrapper r;
  const json& g = require(root, "", "gltf");
  if (!g.is_string() || g.get_ref<const std::string&>().rfind("sha256:", 0) != 0 ||
      !valid_sha256(std::string_view(g.get_ref<const std::string&>()).substr(7)))
    fail("/gltf", "must be \"sha256:\" followed by 64 lower-case hex digits (the id of a glTF uploaded to /v1/scenes)");
  r.gltf = g.get<std::string>().substr(7);
  const int side = limits_.max_image_side;
  if (const json* v = find(root, "width")) r.width = static_cast<int>(integer(*v, "/width", 1, side));
  if (const json* v = find(root, "height")) r.height = static_cast<int>(integer(*v, "/height", 1, side));
  const json* pick = find(root, "gltf_camera");
  const json* cam = find(root, "camera");
  const json* cams = find(root, "cameras");
  if (cam && cams) fail("/cameras", "not allowed together with camera");
  if (pick && (cam || cams))
    fail("/gltf_camera", "not allowed together with camera or cameras (they replace the file's cameras)");
  if (pick) r.gltf_camera = static_cast<int>(integer(*pick, "/gltf_camera", 0, limits_.max_cameras - 1));
  if (cam) r.cameras.push_back(read_camera(*cam, "/camera", r.width, r.height));
  if (cams) {
    if (!cams->is_array()) fail("/cameras", "must be an array of cameras");
    if (cams->empty()) fail("/cameras", "must not be empty");
    count(*cams, "/cameras", limits_.max_cameras, "cameras");
    r.batch = true;
    for (std::size_t i = 0; i < cams->size(); ++i)
      r.cameras.push_back(read_camera((*cams)[i], child("/cameras", i), r.width, r.height));
  }
  for (std::size_t i = 0; i < r.cameras.size(); ++i)
    if (!float_finite(projection_matrix(r.cameras[i].projection) * r.cameras[i].view))
      fail(cams ? child("/cameras", i) : std::string("/camera"), "projection * view overflows float");
  if (const json* lights = find(root, "lights")) {
    if (!lights->is_array()) fail("/lights", "must be an array of lights");
    count(*lights, "/lights", limits_.max_lights, "lights");
    r.lights.emplace();
    for (std::size_t i = 0; i < lights->size(); ++i) r.lights->push_back(read_light((*lights)[i], child("/lights", i)));
  }
  if (const json* j = find(root, "ambient")) r.ambient = vec3(*j, "/ambient", true);
  if (const json* j = find(root, "background")) r.background = vec4(*j, "/background", true);
  if (const json* j = find(root, "shading")) r.shading = one_of(j, "/shading", kShadingNames);
  if (const json* o = find(root, "outputs")) r.outputs = read_outputs(*o, "/outputs");
  const std::uint64_t pixels = std::uint64_t(r.width) * std::uint64_t(r.height) * r.cameras.size();
  if (pixels > limits_.max_pixels_per_request)
    throw CostError("width*height*frames = " + std::to_string(pixels) + " pixels, over the limit of " +
                    std::to_string(limits_.max_pixels_per_request));
  return r;
}

LightRig Reader::read_rig(const json& root) const {
  require_object(root, "");
  check_keys(root, "", {"ambient", "background", "exposure", "encoding", "camera_lights", "world_lights"});
  LightRig rig;
  if (const json* j = find(root, "ambient")) rig.ambient = vec3(*j, "/ambient", true);
  if (const json* j = find(root, "background")) rig.background = vec4(*j, "/background", true);
  if (const json* j = find(root, "exposure")) rig.exposure = within(*j, "/exposure", -64, 64, false);
  static constexpr std::pair<const char*, bool> kEncodings[] = {{"srgb", true}, {"linear", false}};
  if (const json* j = find(root, "encoding")) rig.srgb = one_of(j, "/encoding", kEncodings);
  for (const char* key : {"camera_lights", "world_lights"}) {
    const json* list = find(root, key);
    if (!list) continue;
    const std::string path = std::string("/") + key;
    if (!list->is_array()) fail(path, "must be an array of lights");
    std::vector<Light>& out = std::string(key) == "camera_lights" ? rig.camera_lights : rig.world_lights;
    for (std::size_t i = 0; i < list->size(); ++i) out.push_back(read_light((*list)[i], child(path, i)));
  }
  if (rig.camera_lights.size() + rig.world_lights.size() > static_cast<std::size_t>(limits_.max_lights))
    fail("/", "at most " + std::to_string(limits_.max_lights) + " lights allowed");
  return rig;
}

}  // namespace

RelightRequest parse_relight(std::string_view text, const Limits& limits, const GBufferSizeLookup& gbuffer_size) {
  if (text.size() > limits.max_json_bytes)
    throw RequestError("", "the request is " + std::to_string(text.size()) + " bytes, over the limit of " +
                               std::to_string(limits.max_json_bytes));
  StrictSax sax(text, limits.max_json_depth);
  json::sax_parse(text.begin(), text.end(), &sax, json::input_format_t::json, true, false);
  return Reader(limits).read_relight(sax.root(), gbuffer_size);
}

GltfWrapper parse_gltf_wrapper(std::string_view text, const Limits& limits) {
  if (text.size() > limits.max_json_bytes)
    throw RequestError("", "the request is " + std::to_string(text.size()) + " bytes, over the limit of " +
                               std::to_string(limits.max_json_bytes));
  StrictSax sax(text, limits.max_json_depth);
  json::sax_parse(text.begin(), text.end(), &sax, json::input_format_t::json, true, false);
  return Reader(limits).read_gltf_wrapper(sax.root());
}

void check_scene_float_ranges(const Scene& scene, const Limits& limits) { Reader(limits).check_float_ranges(scene); }

LightRig parse_light_rig(std::string_view text, const Limits& limits) {
  if (text.size() > limits.max_json_bytes)
    throw RequestError("", "the light rig is " + std::to_string(text.size()) + " bytes, over the limit of " +
                               std::to_string(limits.max_json_bytes));
  StrictSax sax(text, limits.max_json_depth);
  json::sax_parse(text.begin(), text.end(), &sax, json::input_format_t::json, true, false);
  return Reader(limits).read_rig(sax.root());
}

LightRig headlight_rig() {
  LightRig rig;
  Light l;
  l.type = LightType::directional;
  l.direction = glm::dvec3(0, 0, -1);
  rig.camera_lights.push_back(l);
  return rig;
}

Outputs parse_outputs(std::string_view text, const Limits& limits) {
  StrictSax sax(text, limits.max_json_depth);
  json::sax_parse(text.begin(), text.end(), &sax, json::input_format_t::json, true, false);
  return Reader(limits).read_outputs_at_root(sax.root());
}

std::vector<Light> rig_lights(const LightRig& rig, const glm::dmat4& view) {
  const glm::dmat4 camera_to_world = glm::inverse(view);
  std::vector<Light> out;
  for (Light l : rig.camera_lights) {
    l.position = glm::dvec3(camera_to_world * glm::dvec4(l.position, 1.0));
    l.direction = glm::dmat3(camera_to_world) * l.direction;
    l.u = glm::dmat3(camera_to_world) * l.u;
    l.v = glm::dmat3(camera_to_world) * l.v;
    out.push_back(l);
  }
  out.insert(out.end(), rig.world_lights.begin(), rig.world_lights.end());
  return out;
}

Scene parse_scene(std::string_view text, const Limits& limits) {
  if (text.size() > limits.max_json_bytes)
    throw RequestError("", "the request is " + std::to_string(text.size()) + " bytes, over the limit of " +
                               std::to_string(limits.max_json_bytes));
  StrictSax sax(text, limits.max_json_depth);
  // strict: nothing but whitespace may follow the value; comments are not JSON.
  json::sax_parse(text.begin(), text.end(), &sax, json::input_format_t::json, true, false);
  return Reader(limits).read(sax.root());
}

namespace {
// Whether object `o` samples a texture: its scene material's, or (no "material" given) its mesh's own.
bool object_textured(const Scene& scene, const Object& o) {
  if (o.material_given || !o.mesh.mesh || o.mesh.mesh->materials.empty()) {
    const auto it = scene.materials.find(o.material);
    return it != scene.materials.end() && it->second.kd_texture.has_value();
  }
  for (const MeshMaterial& m : o.mesh.mesh->materials)
    if (m.kd_texture) return true;
  return false;
}
}  // namespace

bool scene_samples_textures(const Scene& scene) {
  for (const Object& o : scene.objects)
    if (object_textured(scene, o)) return true;
  return false;
}

void check_texture_coordinates(const Scene& scene, std::size_t object) {
  const Object& o = scene.objects[object];
  if (!o.mesh.mesh) return;  // not resolved yet: resolve_meshes checks it
  const std::string path = "/objects/" + std::to_string(object);
  // A mesh with several materials of its own draws each triangle in its own (prepare_frame); vertex
  // lighting has one material per vertex, and a vertex may belong to triangles of two.
  if (!o.material_given && o.mesh.mesh->materials.size() > 1 && scene.shading == ShadingMode::gouraud)
    throw RequestError("/shading", "gouraud is not allowed with a mesh of several materials (object " +
                                       std::to_string(object) + ", " + std::to_string(o.mesh.mesh->materials.size()) +
                                       " materials): name one scene material for it, or use phong");
  if (object_textured(scene, o) && scene.shading == ShadingMode::gouraud)
    throw RequestError("/shading", "gouraud is not allowed with textured objects (object " + std::to_string(object) +
                                       "): vertex lighting has no per-pixel base colour");
  if (object_textured(scene, o) && o.mesh.mesh->uvs.empty())
    throw RequestError(path + "/mesh", "the object's material has a kd_texture but the mesh has no texture coordinates (uvs)");
}

void check_scene_texels(const Scene& scene, const Limits& limits) {
  std::set<const Texture*> seen;
  std::uint64_t texels = 0;
  auto add = [&](const Texture* t) {
    if (t && seen.insert(t).second) texels += std::uint64_t(t->width) * std::uint64_t(t->height);
  };
  for (const auto& [name, m] : scene.materials)
    if (m.kd_texture) add(m.kd_texture->image.texture.get());
  for (const Object& o : scene.objects)
    if (o.mesh.mesh && !o.material_given)
      for (const MeshMaterial& m : o.mesh.mesh->materials) add(m.kd_texture.get());
  if (texels > limits.max_scene_texels)
    throw CostError("the scene's textures have " + std::to_string(texels) + " texels, over the limit of " +
                    std::to_string(limits.max_scene_texels));
}

void resolve_textures(Scene& scene, const TextureLookup& lookup, const Limits& limits) {
  // One Texture per (image, colour space, sampler): materials that share all three share it.
  std::map<std::string, std::shared_ptr<const Texture>> made;
  for (auto& [name, m] : scene.materials) {
    if (!m.kd_texture || m.kd_texture->image.texture) continue;
    TextureBinding& b = *m.kd_texture;
    const std::string shown = b.image.kind == TextureRef::Kind::part ? "part:" + b.image.key : b.image.key;
    const std::string key = shown + "|" + color_space_name(b.color_space) + "|" + wrap_mode_name(b.sampler.wrap_s) +
                            "|" + wrap_mode_name(b.sampler.wrap_t) + "|" + texture_filter_name(b.sampler.filter);
    auto it = made.find(key);
    if (it == made.end()) {
      const std::shared_ptr<const DecodedImage> img = lookup(b.image);
      if (!img) throw RequestError(b.path, "unknown texture \"" + shown + "\"");
      it = made.emplace(key, std::make_shared<const Texture>(make_texture(*img, b.color_space, b.sampler, limits))).first;
    }
    b.image.texture = it->second;
  }
  check_scene_texels(scene, limits);
}

void resolve_meshes(Scene& scene, const MeshLookup& lookup, const Limits& limits) {
  std::uint64_t triangles = 0;
  for (std::size_t i = 0; i < scene.objects.size(); ++i) {
    MeshRef& ref = scene.objects[i].mesh;
    if (ref.kind != MeshRef::Kind::inline_mesh && !ref.mesh) {
      ref.mesh = lookup(ref);
      if (!ref.mesh)
        throw RequestError("/objects/" + std::to_string(i) + "/mesh",
                           "unknown mesh \"" + (ref.kind == MeshRef::Kind::part ? "part:" + ref.key : ref.key) + "\"");
    }
    if (ref.mesh) triangles += ref.mesh->triangle_count();
    check_texture_coordinates(scene, i);
  }
  if (triangles > limits.max_scene_triangles)
    throw CostError("the scene has " + std::to_string(triangles) + " triangles, over the limit of " +
                    std::to_string(limits.max_scene_triangles));
}

}  // namespace clshade
