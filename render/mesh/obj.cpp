// Wavefront OBJ importer, a small reader of our own (v [w | r g b [a]], vn, vt, f; n-gons fanned; negative relative
// indices). Texture coordinates: OBJ's v grows upwards, Mesh::uvs has v = 0 at the image's top, so v
// is stored as 1 - v. Materials: with a MeshResources reader (the CLI's, confined to the OBJ's folder),
// mtllib files are read (newmtl, Kd, Ka, Ks, Ns, Ke, map_Kd and its -o/-s/-clamp; a small MTL reader of our own, for
// the reasons below) and usemtl groups become Mesh::materials; without one (the server, which never
// reads a path from a request) mtllib and usemtl are ignored and no file is ever opened.
// Why not tinyobjloader 2.0.0rc10: it parses numbers with atoi (int overflow) and maps "nan" or junk to
// 0 silently, drops bad faces with only a warning, splits quads by the shorter diagonal instead of a
// fan, and reports no line numbers for faces; every one of those would need re-parsing here anyway.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>
#include <limits>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "render/error.h"
#include "render/image/image_decode.h"
#include "render/image/texture.h"
#include "render/mesh/mesh.h"
#include "render/mesh/mesh_resources.h"

namespace clshade {

namespace {

const char* const kFormat = "obj";

[[noreturn]] void fail(std::size_t line, const std::string& problem) {
  throw MeshError(kFormat, "line " + std::to_string(line), problem);
}

std::string quote(std::string_view s) {
  std::string out = "'";
  for (char c : s.substr(0, 40)) out += (c >= 32 && c < 127) ? c : '?';
  return out + "'";
}

bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v'; }

// Splits a line into whitespace-separated words (at most `max` kept, the count is still exact).
std::size_t split(std::string_view l, std::string_view* words, std::size_t max) {
  std::size_t n = 0, i = 0;
  while (i < l.size()) {
    while (i < l.size() && is_space(l[i])) ++i;
    const std::size_t start = i;
    while (i < l.size() && !is_space(l[i])) ++i;
    if (i > start) {
      if (n < max) words[n] = l.substr(start, i - start);
      ++n;
    }
  }
  return n;
}

double parse_real(std::string_view s, std::size_t line, const Limits& limits) {
  if (s.size() > 1 && s[0] == '+' && s[1] != '-') s.remove_prefix(1);
  double v = 0;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec == std::errc::result_out_of_range) fail(line, "number " + quote(s) + " is out of range");
  if (ec != std::errc() || ptr != s.data() + s.size()) fail(line, "expected a number, got " + quote(s));
  if (!std::isfinite(v)) fail(line, "coordinate " + quote(s) + " is not finite");
  if (std::fabs(v) > limits.max_abs_coordinate || std::fabs(v) > std::numeric_limits<float>::max())
    fail(line, "coordinate " + quote(s) + " magnitude over the limit");
  return v;
}

// Resolves one OBJ index (1-based, or negative = relative to the `count` defined so far) to 0-based.
// Positive indices may refer forward; they are range-checked once the whole file is read.
std::uint64_t resolve_index(std::string_view s, std::uint64_t count, std::uint64_t max, const char* what,
                            std::size_t line) {
  long long v = 0;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec == std::errc::result_out_of_range) fail(line, std::string(what) + " index " + quote(s) + " out of range");
  if (ec != std::errc() || ptr != s.data() + s.size() || s.empty())
    fail(line, std::string("bad ") + what + " index " + quote(s));
  if (v == 0) fail(line, std::string(what) + " index 0 is invalid (OBJ indices start at 1)");
  if (v < 0) {
    const std::uint64_t back = static_cast<std::uint64_t>(-(v + 1)) + 1;  // |v| without overflow
    if (back > count)
      fail(line, std::string("relative ") + what + " index " + std::to_string(v) + " out of range (" +
                     std::to_string(count) + " defined so far)");
    return count - back;
  }
  const auto idx = static_cast<std::uint64_t>(v) - 1;
  if (idx >= max) fail(line, std::string(what) + " index " + std::to_string(v) + " out of range (over the limit)");
  return idx;
}

struct Corner {
  std::uint32_t v;
  std::uint32_t vn;  // kNone when the corner has no normal
  std::uint32_t vt;  // kNone when the corner has no texture coordinate
};
constexpr std::uint32_t kNone = 0xFFFFFFFFu;

// One mesh vertex per distinct (v, vt, vn) corner.
struct CornerHash {
  std::size_t operator()(const Corner& c) const {
    return std::hash<std::uint64_t>()((std::uint64_t{c.v} << 32) ^ (std::uint64_t{c.vn} << 16) ^ c.vt);
  }
};
struct CornerEq {
  bool operator()(const Corner& a, const Corner& b) const { return a.v == b.v && a.vn == b.vn && a.vt == b.vt; }
};

// ---- MTL (materials of mtllib): newmtl, Kd, Ka, Ks, Ke (r g b, or one number for all three; each
// >= 0), Ns (>= 0), map_Kd with its -o / -s / -clamp options; the rest of the statements (d, Tr,
// illum, Ni, Tf, other maps) are not used by the contract and are skipped (docs/scene.md).

struct MtlEntry {
  std::string name;
  float kd[3] = {1.0f, 1.0f, 1.0f};
  std::optional<MeshMaterial::Rgb> ka, ks, ke;  // absent: the scene's "default" supplies them
  std::optional<float> ns;
  std::string map_kd;  // file name as written, empty for none
  bool clamp = false;  // -clamp on
  double offset[2] = {0, 0}, scale[2] = {1, 1};  // -o u v, -s u v (OBJ's v-up texture space)
  std::string where;   // "FILE line N" of its newmtl
};

[[noreturn]] void fail_at(const std::string& where, const std::string& problem) {
  throw MeshError(kFormat, where, problem);
}

double mtl_real(std::string_view s, const std::string& where, const Limits& limits) {
  if (s.size() > 1 && s[0] == '+' && s[1] != '-') s.remove_prefix(1);
  double v = 0;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || ptr != s.data() + s.size()) fail_at(where, "expected a number, got " + quote(s));
  if (!std::isfinite(v) || std::fabs(v) > limits.max_abs_coordinate) fail_at(where, "number " + quote(s) + " is not finite or over the limit");
  return v;
}

// The line of text[0, size) that starts at p, without its '\n' or any '#' comment; p moves past it.
// Shared by the OBJ and MTL readers.
std::string_view next_line(const char* text, std::size_t size, std::size_t& p) {
  const void* nl = std::memchr(text + p, '\n', size - p);
  const std::size_t end = nl ? static_cast<std::size_t>(static_cast<const char*>(nl) - text) : size;
  std::string_view l(text + p, end - p);
  p = nl ? end + 1 : end;
  if (const std::size_t hash = l.find('#'); hash != std::string_view::npos) l = l.substr(0, hash);
  return l;
}

void parse_mtl(std::span<const std::uint8_t> bytes, const std::string& file, const Limits& limits,
               std::vector<MtlEntry>& out) {
  const char* text = reinterpret_cast<const char*>(bytes.data());
  std::size_t p = 0, line = 0;
  std::vector<std::string_view> w;
  while (p < bytes.size()) {
    ++line;
    std::string_view l = next_line(text, bytes.size(), p);
    w.clear();
    std::size_t i = 0;
    while (i < l.size()) {
      while (i < l.size() && is_space(l[i])) ++i;
      const std::size_t s0 = i;
      while (i < l.size() && !is_space(l[i])) ++i;
      if (i > s0) w.push_back(l.substr(s0, i - s0));
    }
    if (w.empty()) continue;
    const std::string where = file + " line " + std::to_string(line);
    if (w[0] == "newmtl") {
      if (w.size() < 2) fail_at(where, "'newmtl' needs a name");
      if (out.size() >= static_cast<std::size_t>(limits.max_materials))
        fail_at(where, "more than " + std::to_string(limits.max_materials) + " materials (the limit)");
      MtlEntry m;
      m.name = std::string(l.substr(static_cast<std::size_t>(w[1].data() - l.data())));
      while (!m.name.empty() && is_space(m.name.back())) m.name.pop_back();
      m.where = where;
      out.push_back(std::move(m));
      continue;
    }
    const bool colour = w[0] == "Kd" || w[0] == "Ka" || w[0] == "Ks" || w[0] == "Ke";
    if (!colour && w[0] != "Ns" && w[0] != "map_Kd") continue;  // other statements: not used
    if (out.empty()) fail_at(where, "'" + std::string(w[0]) + "' before any 'newmtl'");
    MtlEntry& m = out.back();
    if (colour) {
      const std::string key(w[0]);
      if (w.size() >= 2 && (w[1] == "spectral" || w[1] == "xyz"))
        fail_at(where, "'" + key + " " + std::string(w[1]) + "' is not supported (give r g b)");
      if (w.size() != 2 && w.size() != 4) fail_at(where, "'" + key + "' needs 1 or 3 numbers");
      MeshMaterial::Rgb rgb{};
      for (int k = 0; k < 3; ++k) {
        const std::string_view word = w[w.size() == 2 ? 1 : std::size_t(k) + 1];
        const double v = mtl_real(word, where, limits);
        if (v < 0) fail_at(where, key + " " + quote(word) + " is negative");
        rgb[std::size_t(k)] = static_cast<float>(v);
      }
      if (key == "Kd") std::copy(rgb.begin(), rgb.end(), m.kd);
      else (key == "Ka" ? m.ka : key == "Ks" ? m.ks : m.ke) = rgb;
      continue;
    }
    if (w[0] == "Ns") {
      if (w.size() != 2) fail_at(where, "'Ns' needs 1 number");
      const double v = mtl_real(w[1], where, limits);
      if (v < 0) fail_at(where, "Ns " + quote(w[1]) + " is negative (the specular exponent is >= 0)");
      m.ns = static_cast<float>(v);
      continue;
    }
    // map_Kd [-option values...] FILE (the file name may hold spaces: the rest of the line).
    std::size_t k = 1;
    while (k < w.size() && w[k].size() > 1 && w[k][0] == '-') {
      const std::string_view opt = w[k++];
      auto numbers = [&](double* dst, std::size_t max) {
        std::size_t n = 0;
        while (k < w.size() && n < 3) {
          double v = 0;
          const auto [ptr, ec] = std::from_chars(w[k].data(), w[k].data() + w[k].size(), v);
          if (ec != std::errc() || ptr != w[k].data() + w[k].size()) break;
          if (!std::isfinite(v) || std::fabs(v) > limits.max_abs_coordinate)
            fail_at(where, "map_Kd " + std::string(opt) + " value " + quote(w[k]) + " is not finite");
          if (n < max) dst[n] = v;
          ++n;
          ++k;
        }
        if (n == 0) fail_at(where, "map_Kd option " + quote(opt) + " needs a number");
      };
      double scratch[3];
      if (opt == "-o") numbers(m.offset, 2);
      else if (opt == "-s") numbers(m.scale, 2);
      else if (opt == "-clamp") {
        if (k >= w.size() || (w[k] != "on" && w[k] != "off")) fail_at(where, "map_Kd -clamp needs on or off");
        m.clamp = w[k++] == "on";
      } else if (opt == "-blendu" || opt == "-blendv" || opt == "-cc") {
        if (k < w.size()) ++k;  // on | off
      } else if (opt == "-imfchan" || opt == "-type") {
        if (k < w.size()) ++k;
      } else if (opt == "-t" || opt == "-mm" || opt == "-boost" || opt == "-texres" || opt == "-bm") {
        numbers(scratch, 3);
      } else {
        fail_at(where, "unknown map_Kd option " + quote(opt));
      }
    }
    if (k >= w.size()) fail_at(where, "'map_Kd' needs a file name");
    std::string name(l.substr(static_cast<std::size_t>(w[k].data() - l.data())));
    while (!name.empty() && is_space(name.back())) name.pop_back();
    m.map_kd = name;
  }
}

// The mesh material of an MTL entry: Kd, Ka, Ks, Ns, Ke where given, and map_Kd decoded and made a texture (sRGB, trilinear; repeat
// unless -clamp on). MTL's -s/-o act in OBJ's v-up texture space; in Mesh::uvs' v-down space
// v' = s v + o becomes v' = s v + (1 - s - o).
MeshMaterial make_material(const MtlEntry& e, const MeshResources& resources, const Limits& limits,
                           std::vector<std::pair<std::string, std::shared_ptr<const Texture>>>& cache) {
  MeshMaterial m;
  m.name = e.name;
  for (int k = 0; k < 3; ++k) m.kd[k] = e.kd[k];
  m.ka = e.ka;
  m.ks = e.ks;
  m.emission = e.ke;
  m.shininess = e.ns;
  if (e.map_kd.empty()) return m;
  Sampler sampler;
  if (e.clamp) sampler.wrap_s = sampler.wrap_t = WrapMode::clamp;
  const std::string key = e.map_kd + (e.clamp ? "#clamp" : "");
  for (const auto& [name, tex] : cache)
    if (name == key) m.kd_texture = tex;
  if (!m.kd_texture) {
    std::vector<std::uint8_t> bytes;
    try {
      bytes = resources(e.map_kd);
    } catch (const MeshError& err) {  // missing, unreadable or outside the folder
      fail_at(e.where, "map_Kd " + quote(e.map_kd) + ": " + err.problem());
    }
    try {
      const DecodedImage image = decode_image(bytes, limits);
      m.kd_texture = std::make_shared<const Texture>(make_texture(image, ColorSpace::srgb, sampler, limits));
    } catch (const ImageError& err) {
      fail_at(e.where, "map_Kd " + quote(e.map_kd) + ": " + err.what());
    } catch (const CostError& err) {
      fail_at(e.where, "map_Kd " + quote(e.map_kd) + ": " + err.what());
    }
    cache.emplace_back(key, m.kd_texture);
  }
  m.transform.scale[0] = e.scale[0];
  m.transform.scale[1] = e.scale[1];
  m.transform.offset[0] = e.offset[0];
  m.transform.offset[1] = 1.0 - e.scale[1] - e.offset[1];
  return m;
}

bool ignored_statement(std::string_view k) {
  static constexpr const char* kIgnored[] = {
      "o", "g", "s", "l", "p", "vp", "cstype", "deg", "bmat", "step", "curv", "curv2",
      "surf", "parm", "trim", "hole", "scrv", "sp", "end", "con", "mg", "bevel", "c_interp", "d_interp",
      "lod", "maplib", "usemap", "shadow_obj", "trace_obj", "ctech", "stech"};
  for (const char* name : kIgnored)
    if (k == name) return true;
  return false;
}

}  // namespace

Mesh import_obj(std::span<const std::uint8_t> bytes, const Limits& limits, const MeshResources& resources) {
  if (bytes.size() > limits.max_mesh_bytes)
    throw MeshError(kFormat, "", "file is " + std::to_string(bytes.size()) + " bytes, over the limit of " +
                                     std::to_string(limits.max_mesh_bytes));
  const char* text = reinterpret_cast<const char*>(bytes.data());
  std::vector<float> pos, nrm, col, tex;  // tex: u, 1 - v per 'vt'
  std::size_t coloured_v = 0, plain_v = 0, first_plain_line = 0, first_coloured_line = 0;
  std::uint64_t vt_count = 0;
  bool any_uv = false;  // some corner names a texture coordinate
  std::vector<Corner> corners;       // 3 per triangle, after fanning
  std::vector<std::size_t> tri_line;  // source line of each triangle (for late range errors)
  bool all_have_normals = true;
  std::uint64_t max_vt = 0;  // largest positive texture index (+1) and its line: checked at the end
  std::size_t max_vt_line = 0;
  std::vector<Corner> poly;
  // Materials (only with a resources reader): the MTL entries read so far, the usemtl in force
  // (kNone: none yet) and each triangle's.
  std::vector<MtlEntry> mtl;
  std::uint32_t current = kNone;
  std::vector<std::uint32_t> tri_mtl;
  std::size_t p = 0, line = 0;
  std::string_view w[8];
  while (p < bytes.size()) {
    ++line;
    std::string_view l = next_line(text, bytes.size(), p);
    std::string_view key;
    std::size_t start = 0;
    while (start < l.size() && is_space(l[start])) ++start;
    std::size_t kend = start;
    while (kend < l.size() && !is_space(l[kend])) ++kend;
    key = l.substr(start, kend - start);
    if (key.empty()) continue;
    const std::string_view rest = l.substr(kend);
    if (key == "v" || key == "vn") {
      const std::size_t n = split(rest, w, 8);
      const bool is_v = key == "v";
      // v x y z [w], or v x y z r g b [a] (a vertex colour; alpha ignored); vn x y z.
      if (is_v ? (n < 3 || n > 7) : n != 3)
        fail(line, std::string("'") + std::string(key) + "' needs " + (is_v ? "3 to 7" : "3") + " numbers, got " +
                       std::to_string(n));
      std::vector<float>& dst = is_v ? pos : nrm;
      if (dst.size() / 3 >= limits.max_vertices)
        fail(line, "more than " + std::to_string(limits.max_vertices) + (is_v ? " vertices" : " normals") +
                       " (the limit)");
      const bool coloured = is_v && n >= 6;
      for (std::size_t k = 0; k < n; ++k) {
        const double x = parse_real(w[k], line, limits);
        if (k < 3) dst.push_back(static_cast<float>(x));
        if (coloured && k >= 3 && k < 6) {
          if (x < 0) fail(line, "vertex colour " + quote(w[k]) + " is negative");
          col.push_back(static_cast<float>(x));
        }
      }
      if (is_v) {
        (coloured ? coloured_v : plain_v) += 1;
        if (!coloured && first_plain_line == 0) first_plain_line = line;
        if (coloured && first_coloured_line == 0) first_coloured_line = line;
        if (coloured_v > 0 && plain_v > 0)
          fail(line, "vertex colours on some 'v' lines only (line " +
                         std::to_string(coloured ? first_plain_line : first_coloured_line) + " has " +
                         (coloured ? "none" : "one") + ")");
      }
    } else if (key == "vt") {
      const std::size_t n = split(rest, w, 8);
      if (n < 1 || n > 3) fail(line, "'vt' needs 1 to 3 numbers, got " + std::to_string(n));
      if (vt_count >= limits.max_vertices)
        fail(line, "more than " + std::to_string(limits.max_vertices) + " texture coordinates (the limit)");
      const double u = parse_real(w[0], line, limits);  // non-finite ("nan") refused with the line
      const double v = n >= 2 ? parse_real(w[1], line, limits) : 0.0;
      tex.push_back(static_cast<float>(u));
      tex.push_back(static_cast<float>(1.0 - v));
      if (!std::isfinite(tex.back())) fail(line, "texture coordinate " + quote(w[1]) + " magnitude over the limit");
      ++vt_count;
    } else if (key == "f") {
      poly.clear();
      std::size_t i = 0;
      while (i < rest.size()) {
        while (i < rest.size() && is_space(rest[i])) ++i;
        const std::size_t s0 = i;
        while (i < rest.size() && !is_space(rest[i])) ++i;
        if (i == s0) break;
        const std::string_view c = rest.substr(s0, i - s0);
        // v, v/vt, v/vt/vn, v//vn
        const std::size_t s1 = c.find('/');
        const std::string_view sv = c.substr(0, s1);
        std::string_view st, sn;
        if (s1 != std::string_view::npos) {
          const std::size_t s2 = c.find('/', s1 + 1);
          st = c.substr(s1 + 1, s2 == std::string_view::npos ? std::string_view::npos : s2 - s1 - 1);
          if (s2 != std::string_view::npos) {
            sn = c.substr(s2 + 1);
            if (sn.empty()) fail(line, "empty normal index in " + quote(c));
          } else if (st.empty()) {
            fail(line, "empty texture index in " + quote(c));
          }
        }
        Corner k{};
        k.v = static_cast<std::uint32_t>(resolve_index(sv, pos.size() / 3, limits.max_vertices, "vertex", line));
        k.vt = kNone;
        if (!st.empty()) {
          const std::uint64_t t = resolve_index(st, vt_count, limits.max_vertices, "texture", line) + 1;
          if (t > max_vt) {
            max_vt = t;
            max_vt_line = line;
          }
          k.vt = static_cast<std::uint32_t>(t - 1);
          any_uv = true;
        }
        k.vn = sn.empty() ? kNone
                          : static_cast<std::uint32_t>(resolve_index(sn, nrm.size() / 3, limits.max_vertices, "normal", line));
        if (k.vn == kNone) all_have_normals = false;
        poly.push_back(k);
      }
      if (poly.size() < 3) fail(line, "face has " + std::to_string(poly.size()) + " vertices (need 3 or more)");
      if (tri_line.size() + (poly.size() - 2) > limits.max_triangles)
        fail(line, "more than " + std::to_string(limits.max_triangles) + " triangles (the limit)");
      for (std::size_t k = 1; k + 1 < poly.size(); ++k) {  // fan around the first corner
        corners.push_back(poly[0]);
        corners.push_back(poly[k]);
        corners.push_back(poly[k + 1]);
        tri_line.push_back(line);
        tri_mtl.push_back(current);
      }
    } else if (key == "mtllib" || key == "usemtl") {
      if (!resources) continue;  // no file access (the server): materials come from the scene
      std::string_view arg = rest;
      while (!arg.empty() && is_space(arg.front())) arg.remove_prefix(1);
      while (!arg.empty() && is_space(arg.back())) arg.remove_suffix(1);
      if (arg.empty()) fail(line, "'" + std::string(key) + "' needs a name");
      if (key == "mtllib") {
        // Several files may follow; a name with spaces is read as several names (as the format says).
        std::string_view words[16];
        const std::size_t n = split(arg, words, 16);
        for (std::size_t k = 0; k < n && k < 16; ++k) {
          const std::string file(words[k]);
          std::vector<std::uint8_t> mtl_text;
          try {
            mtl_text = resources(file);
          } catch (const MeshError& e) {
            fail(line, "mtllib " + quote(file) + ": " + e.problem());
          }
          parse_mtl(mtl_text, file, limits, mtl);
        }
      } else {
        current = kNone;
        for (std::size_t k = 0; k < mtl.size(); ++k)
          if (mtl[k].name == arg) current = static_cast<std::uint32_t>(k);
        if (current == kNone) fail(line, "usemtl " + quote(arg) + " names no material of the mtllib files read so far");
      }
    } else if (!ignored_statement(key)) {
      fail(line, "unknown statement " + quote(key));
    }
  }
  // Positive indices may point forward: check them all now that the counts are final.
  const std::uint64_t nv = pos.size() / 3, nn = nrm.size() / 3;
  for (std::size_t i = 0; i < corners.size(); ++i) {
    if (corners[i].v >= nv)
      fail(tri_line[i / 3], "vertex index " + std::to_string(std::uint64_t{corners[i].v} + 1) + " out of range (" +
                                std::to_string(nv) + " vertices)");
    if (corners[i].vn != kNone && corners[i].vn >= nn)
      fail(tri_line[i / 3], "normal index " + std::to_string(std::uint64_t{corners[i].vn} + 1) + " out of range (" +
                                std::to_string(nn) + " normals)");
  }
  if (max_vt > vt_count)
    fail(max_vt_line, "texture index " + std::to_string(max_vt) + " out of range (" + std::to_string(vt_count) +
                          " texture coordinates)");
  // Materials of the triangles, when some usemtl was in force (faces before the first one: a plain
  // white material of no name).
  std::vector<MeshMaterial> materials;
  std::vector<std::uint32_t> triangle_materials;
  bool any_material = false;
  for (std::uint32_t t : tri_mtl) any_material = any_material || t != kNone;
  if (any_material) {
    std::vector<std::pair<std::string, std::shared_ptr<const Texture>>> cache;
    std::vector<std::uint32_t> index(mtl.size() + 1, kNone);  // MTL entry (or kNone -> last) -> material
    triangle_materials.reserve(tri_mtl.size());
    for (std::size_t t = 0; t < tri_mtl.size(); ++t) {
      const std::size_t e = tri_mtl[t] == kNone ? mtl.size() : tri_mtl[t];
      if (index[e] == kNone) {
        index[e] = static_cast<std::uint32_t>(materials.size());
        materials.push_back(e == mtl.size() ? MeshMaterial{} : make_material(mtl[e], resources, limits, cache));
      }
      triangle_materials.push_back(index[e]);
    }
  }
  Mesh m;
  const bool use_normals = all_have_normals && !corners.empty();
  const bool use_uvs = any_uv && !corners.empty();
  if (!use_normals && !use_uvs) {
    // One mesh vertex per 'v'; normals computed (area-weighted smooth).
    m.positions = std::move(pos);
    m.colors = std::move(col);
    m.indices.reserve(corners.size());
    for (const Corner& c : corners) m.indices.push_back(c.v);
    m.materials = std::move(materials);
    m.triangle_materials = std::move(triangle_materials);
    finish_mesh(m, false, kFormat, limits);
    return m;
  }
  // Without the file's normals, smooth normals come from the mesh indexed by 'v' alone, so the
  // vertices split at UV seams below still share one normal (no shading seam where the texture has one).
  std::vector<float> smooth;
  if (!use_normals) {
    Mesh by_position;
    by_position.positions = pos;
    by_position.indices.reserve(corners.size());
    for (const Corner& c : corners) by_position.indices.push_back(c.v);
    compute_smooth_normals(by_position);
    smooth = std::move(by_position.normals);
  }
  // One mesh vertex per distinct (v, vt, vn) corner, in order of first use. A corner without 'vt' in a
  // file where others have one gets UV (0, 0) (v = 1 in the file's terms).
  std::unordered_map<Corner, std::uint32_t, CornerHash, CornerEq> ids;
  m.indices.reserve(corners.size());
  for (std::size_t i = 0; i < corners.size(); ++i) {
    Corner c = corners[i];
    if (!use_normals) c.vn = kNone;
    auto [it, fresh] = ids.try_emplace(c, static_cast<std::uint32_t>(m.vertex_count()));
    if (fresh) {
      if (m.vertex_count() >= limits.max_vertices)
        fail(tri_line[i / 3], "more than " + std::to_string(limits.max_vertices) +
                                  " distinct vertex/texture/normal combinations (the vertex limit)");
      for (std::size_t k = 0; k < 3; ++k) {
        m.positions.push_back(pos[3 * std::size_t{c.v} + k]);
        m.normals.push_back(use_normals ? nrm[3 * std::size_t{c.vn} + k] : smooth[3 * std::size_t{c.v} + k]);
        if (!col.empty()) m.colors.push_back(col[3 * std::size_t{c.v} + k]);
      }
      if (use_uvs) {
        m.uvs.push_back(c.vt == kNone ? 0.0f : tex[2 * std::size_t{c.vt}]);
        m.uvs.push_back(c.vt == kNone ? 0.0f : tex[2 * std::size_t{c.vt} + 1]);
      }
    }
    m.indices.push_back(it->second);
  }
  m.materials = std::move(materials);
  m.triangle_materials = std::move(triangle_materials);
  // Smooth normals were normalized already (a zero one stays zero: degenerate triangles only).
  finish_mesh(m, true, kFormat, limits);
  return m;
}

Mesh import_obj(std::span<const std::uint8_t> bytes, const Limits& limits) { return import_obj(bytes, limits, {}); }

}  // namespace clshade
