// Mesh basics shared by every importer: bounds, format names and sniffing, the import dispatch,
// file loading, invariant checks (validate_mesh) and area-weighted smooth normals.
#include "render/mesh/mesh.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>

#include "render/error.h"
#include "render/mesh/mesh_resources.h"

namespace clshade {

namespace {

char ascii_lower(char c) { return (c >= 'A' && c <= 'Z') ? static_cast<char>(c - 'A' + 'a') : c; }

bool iequals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (ascii_lower(a[i]) != ascii_lower(b[i])) return false;
  return true;
}

bool starts_with(std::span<const std::uint8_t> bytes, std::string_view prefix) {
  return bytes.size() >= prefix.size() && std::memcmp(bytes.data(), prefix.data(), prefix.size()) == 0;
}

// Tolerance on |n| - 1 for normals that claim to be unit length (float rounding of a normalize).
constexpr double kUnitTolerance = 1e-3;

}  // namespace

Bounds mesh_bounds(const Mesh& mesh) {
  Bounds b;
  const std::size_t n = mesh.vertex_count();
  if (n == 0) return b;
  for (int k = 0; k < 3; ++k) b.min[k] = b.max[k] = mesh.positions[static_cast<std::size_t>(k)];
  for (std::size_t v = 1; v < n; ++v)
    for (int k = 0; k < 3; ++k) {
      const float x = mesh.positions[3 * v + static_cast<std::size_t>(k)];
      b.min[k] = std::min(b.min[k], x);
      b.max[k] = std::max(b.max[k], x);
    }
  return b;
}

bool mesh_format_from_name(std::string_view name, MeshFormat* out) {
  static constexpr MeshFormat kAll[] = {MeshFormat::obj, MeshFormat::ply, MeshFormat::stl, MeshFormat::gltf,
                                        MeshFormat::glb};
  for (MeshFormat f : kAll)
    if (iequals(name, mesh_format_name(f))) {
      *out = f;
      return true;
    }
  return false;
}

const char* mesh_format_name(MeshFormat format) {
  switch (format) {
    case MeshFormat::obj: return "obj";
    case MeshFormat::ply: return "ply";
    case MeshFormat::stl: return "stl";
    case MeshFormat::gltf: return "gltf";
    case MeshFormat::glb: return "glb";
  }
  return "unknown";
}

bool mesh_format_from_path(std::string_view path, MeshFormat* out) {
  const std::size_t slash = path.find_last_of("/\\");
  const std::string_view base = slash == std::string_view::npos ? path : path.substr(slash + 1);
  const std::size_t dot = base.rfind('.');
  if (dot == std::string_view::npos || dot + 1 >= base.size()) return false;
  return mesh_format_from_name(base.substr(dot + 1), out);
}

MeshFormat mesh_format_sniff(std::span<const std::uint8_t> bytes) {
  if (starts_with(bytes, "glTF")) return MeshFormat::glb;
  if (starts_with(bytes, "ply\n") || starts_with(bytes, "ply\r\n")) return MeshFormat::ply;
  if (bytes.size() >= 84) {  // binary STL: 80-byte header, uint32 count, 50 bytes per triangle
    const std::uint64_t n = std::uint64_t{bytes[80]} | (std::uint64_t{bytes[81]} << 8) |
                            (std::uint64_t{bytes[82]} << 16) | (std::uint64_t{bytes[83]} << 24);
    if (84 + 50 * n == bytes.size()) return MeshFormat::stl;
  }
  std::size_t i = 0;
  while (i < bytes.size() && (bytes[i] == ' ' || bytes[i] == '\t' || bytes[i] == '\r' || bytes[i] == '\n')) ++i;
  const auto rest = bytes.subspan(i);
  if (starts_with(rest, "solid")) return MeshFormat::stl;
  if (starts_with(rest, "{")) return MeshFormat::gltf;
  if (i == 0 && bytes.size() >= 3 && bytes[0] == 0xEF && bytes[1] == 0xBB && bytes[2] == 0xBF &&
      bytes.size() > 3 && bytes[3] == '{')
    return MeshFormat::gltf;  // JSON with a UTF-8 byte order mark
  return MeshFormat::obj;
}

Mesh import_mesh(std::span<const std::uint8_t> bytes, MeshFormat format, const Limits& limits) {
  return import_mesh(bytes, format, limits, MeshResources{});
}

Mesh import_mesh(std::span<const std::uint8_t> bytes, MeshFormat format, const Limits& limits,
                 const MeshResources& resources) {
  if (bytes.size() > limits.max_mesh_bytes)
    throw MeshError(mesh_format_name(format), "",
                    "file is " + std::to_string(bytes.size()) + " bytes, over the limit of " +
                        std::to_string(limits.max_mesh_bytes));
  Mesh mesh;
  switch (format) {
    case MeshFormat::obj: mesh = import_obj(bytes, limits, resources); break;
    case MeshFormat::ply: mesh = import_ply(bytes, limits); break;
    case MeshFormat::stl: mesh = import_stl(bytes, limits); break;
    case MeshFormat::gltf: mesh = import_gltf(bytes, false, limits, resources); break;
    case MeshFormat::glb: mesh = import_gltf(bytes, true, limits, resources); break;
    default: throw MeshError("mesh", "", "unknown mesh format");
  }
  // A file that yields nothing to draw is refused here, where files are read (point clouds, line
  // sets, a vertex-only PLY, a glTF without meshes); an inline empty mesh in a scene stays valid.
  if (mesh.triangle_count() == 0)
    throw MeshError(mesh_format_name(format), "",
                    "the file has no triangles to draw (" + std::to_string(mesh.vertex_count()) +
                        " vertices; points and lines are not rendered)");
  return mesh;
}

Mesh load_mesh_file(const std::string& path, const Limits& limits) {
  MeshFormat format{};
  const bool by_name = mesh_format_from_path(path, &format);
  const std::string fname = by_name ? mesh_format_name(format) : "mesh";
  std::ifstream in(path, std::ios::binary);
  if (!in) throw MeshError(fname, "", "cannot open '" + path + "': " + std::strerror(errno));
  in.seekg(0, std::ios::end);
  const std::streamoff end = in.tellg();
  if (end < 0) throw MeshError(fname, "", "cannot determine the size of '" + path + "'");
  const auto size = static_cast<std::uint64_t>(end);
  if (size > limits.max_mesh_bytes)
    throw MeshError(fname, "",
                    "'" + path + "' is " + std::to_string(size) + " bytes, over the limit of " +
                        std::to_string(limits.max_mesh_bytes));
  in.seekg(0, std::ios::beg);
  std::vector<std::uint8_t> bytes(static_cast<std::size_t>(size));
  if (size > 0 && !in.read(reinterpret_cast<char*>(bytes.data()), static_cast<std::streamsize>(size)))
    throw MeshError(fname, "", "cannot read '" + path + "'");
  if (!by_name) format = mesh_format_sniff(bytes);
  // Files the mesh names (OBJ mtllib, MTL map_Kd, glTF image URIs): next to it only.
  const std::uint64_t max_file = std::max(limits.max_mesh_bytes, limits.max_texture_decoded_bytes + (1u << 20));
  return import_mesh(bytes, format, limits, folder_resources(path, max_file));
}

MeshResources folder_resources(const std::string& mesh_path, std::uint64_t max_bytes) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path dir = fs::canonical(fs::absolute(fs::path(mesh_path)).parent_path(), ec);
  return [dir, max_bytes, bad_dir = bool(ec)](const std::string& name) -> std::vector<std::uint8_t> {
    if (bad_dir) throw MeshError("", "", "cannot resolve the mesh file's folder");
    if (name.empty()) throw MeshError("", "", "empty file name");
    const fs::path rel(name);
    if (rel.is_absolute() || rel.has_root_name())
      throw MeshError("", "", "'" + name + "' is an absolute path (only files next to the mesh file are read)");
    const fs::path lexical = (dir / rel).lexically_normal().lexically_relative(dir);
    if (lexical.empty() || *lexical.begin() == "..")
      throw MeshError("", "", "'" + name + "' leaves the mesh file's folder (only files next to it are read)");
    std::error_code e;
    const fs::path full = fs::canonical(dir / rel, e);  // every symlink resolved, then checked again
    if (e) throw MeshError("", "", "cannot open '" + name + "': " + e.message());
    const fs::path inside = full.lexically_relative(dir);
    if (inside.empty() || *inside.begin() == "..")
      throw MeshError("", "", "'" + name + "' leaves the mesh file's folder (only files next to it are read)");
    if (!fs::is_regular_file(full, e)) throw MeshError("", "", "'" + name + "' is not a regular file");
    const std::uint64_t size = fs::file_size(full, e);
    if (e) throw MeshError("", "", "cannot read '" + name + "': " + e.message());
    if (size > max_bytes)
      throw MeshError("", "", "'" + name + "' is " + std::to_string(size) + " bytes, over the limit of " +
                                  std::to_string(max_bytes));
    std::ifstream in(full, std::ios::binary);
    std::vector<std::uint8_t> bytes(static_cast<std::size_t>(size));
    if (!in || (size > 0 && !in.read(reinterpret_cast<char*>(bytes.data()), static_cast<std::streamsize>(size))))
      throw MeshError("", "", "cannot read '" + name + "'");
    return bytes;
  };
}


void validate_mesh(const Mesh& mesh, const char* format_name, const Limits& limits) {
  const std::string fmt = format_name ? format_name : "mesh";
  auto fail = [&](const std::string& problem) { throw MeshError(fmt, "", problem); };
  if (mesh.positions.size() % 3 != 0) fail("positions length is not a multiple of 3");
  if (mesh.normals.size() != mesh.positions.size()) fail("normals and positions differ in length");
  if (mesh.indices.size() % 3 != 0) fail("indices length is not a multiple of 3");
  const std::size_t nv = mesh.vertex_count();
  if (nv > limits.max_vertices)
    fail(std::to_string(nv) + " vertices, over the limit of " + std::to_string(limits.max_vertices));
  if (mesh.triangle_count() > limits.max_triangles)
    fail(std::to_string(mesh.triangle_count()) + " triangles, over the limit of " +
         std::to_string(limits.max_triangles));
  if (nv > 0xFFFFFFFFull) fail("too many vertices for 32-bit indices");
  for (std::size_t i = 0; i < mesh.positions.size(); ++i) {
    const float x = mesh.positions[i];
    if (!std::isfinite(x)) fail("vertex " + std::to_string(i / 3) + ": coordinate is not finite");
    if (std::fabs(static_cast<double>(x)) > limits.max_abs_coordinate)
      fail("vertex " + std::to_string(i / 3) + ": coordinate magnitude over the limit");
  }
  for (std::size_t v = 0; v < nv; ++v) {
    const double x = mesh.normals[3 * v], y = mesh.normals[3 * v + 1], z = mesh.normals[3 * v + 2];
    if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z))
      fail("normal " + std::to_string(v) + " is not finite");
    const double len = std::sqrt(x * x + y * y + z * z);
    if (len != 0.0 && std::fabs(len - 1.0) > kUnitTolerance)
      fail("normal " + std::to_string(v) + " is not unit length");
  }
  if (!mesh.colors.empty()) {
    if (mesh.colors.size() != mesh.positions.size()) fail("colors and positions differ in length");
    for (std::size_t i = 0; i < mesh.colors.size(); ++i) {
      const float c = mesh.colors[i];
      if (!std::isfinite(c) || c < 0.0f || static_cast<double>(c) > limits.max_abs_coordinate)
        fail("vertex " + std::to_string(i / 3) + ": colour is not finite, negative or over the limit");
    }
  }
  if (!mesh.uvs.empty()) {
    if (mesh.uvs.size() != 2 * nv) fail("uvs do not have two values per vertex");
    for (std::size_t i = 0; i < mesh.uvs.size(); ++i) {
      const float t = mesh.uvs[i];
      if (!std::isfinite(t) || std::fabs(static_cast<double>(t)) > limits.max_abs_coordinate)
        fail("vertex " + std::to_string(i / 2) + ": uv is not finite or over the limit");
    }
  }
  for (std::size_t i = 0; i < mesh.indices.size(); ++i)
    if (mesh.indices[i] >= nv)
      fail("triangle " + std::to_string(i / 3) + ": index " + std::to_string(mesh.indices[i]) +
           " out of range (" + std::to_string(nv) + " vertices)");
  if (mesh.materials.empty() != mesh.triangle_materials.empty())
    fail("materials and triangle_materials must both be empty or both be given");
  if (!mesh.triangle_materials.empty()) {
    if (mesh.triangle_materials.size() != mesh.triangle_count()) fail("triangle_materials needs one entry per triangle");
    for (std::size_t t = 0; t < mesh.triangle_materials.size(); ++t)
      if (mesh.triangle_materials[t] >= mesh.materials.size())
        fail("triangle " + std::to_string(t) + ": material " + std::to_string(mesh.triangle_materials[t]) +
             " out of range (" + std::to_string(mesh.materials.size()) + " materials)");
    for (const MeshMaterial& m : mesh.materials) {
      auto check = [&](const float* v, int n, const char* what) {
        for (int k = 0; k < n; ++k)
          if (!std::isfinite(v[k]) || v[k] < 0.0f) fail("material \"" + m.name + "\": " + what + " is not finite or negative");
      };
      check(m.kd, 3, "kd");
      if (m.ka) check(m.ka->data(), 3, "ka");
      if (m.ks) check(m.ks->data(), 3, "ks");
      if (m.emission) check(m.emission->data(), 3, "emission");
      if (m.shininess) check(&*m.shininess, 1, "shininess");
    }
  }
}

void compute_smooth_normals(Mesh& mesh) {
  const std::size_t nv = mesh.vertex_count();
  // Accumulate in double: coordinates up to 1e18 give cross products up to ~1e37 (float would overflow).
  std::vector<double> acc(3 * nv, 0.0);
  for (std::size_t t = 0; t + 2 < mesh.indices.size(); t += 3) {
    const std::uint32_t ia = mesh.indices[t], ib = mesh.indices[t + 1], ic = mesh.indices[t + 2];
    if (ia >= nv || ib >= nv || ic >= nv) continue;  // validate_mesh reports these
    const float* a = &mesh.positions[3 * std::size_t{ia}];
    const float* b = &mesh.positions[3 * std::size_t{ib}];
    const float* c = &mesh.positions[3 * std::size_t{ic}];
    const double e1[3] = {double{b[0]} - a[0], double{b[1]} - a[1], double{b[2]} - a[2]};  // B - A
    const double e2[3] = {double{c[0]} - a[0], double{c[1]} - a[1], double{c[2]} - a[2]};  // C - A
    // (B-A) x (C-A): direction of the CCW front face, length = twice the area (area weighting).
    const double n[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                         e1[0] * e2[1] - e1[1] * e2[0]};
    if (!std::isfinite(n[0]) || !std::isfinite(n[1]) || !std::isfinite(n[2])) continue;
    for (std::uint32_t idx : {ia, ib, ic})
      for (int k = 0; k < 3; ++k) acc[3 * std::size_t{idx} + static_cast<std::size_t>(k)] += n[k];
  }
  mesh.normals.assign(3 * nv, 0.0f);
  for (std::size_t v = 0; v < nv; ++v) {
    const double x = acc[3 * v], y = acc[3 * v + 1], z = acc[3 * v + 2];
    const double len = std::sqrt(x * x + y * y + z * z);
    if (!(len > 0.0) || !std::isfinite(len)) continue;  // only degenerate (or opposite) faces: zero normal
    mesh.normals[3 * v] = static_cast<float>(x / len);
    mesh.normals[3 * v + 1] = static_cast<float>(y / len);
    mesh.normals[3 * v + 2] = static_cast<float>(z / len);
  }
}

void finish_mesh(Mesh& mesh, bool has_normals, const char* format_name, const Limits& limits) {
  const std::size_t nv = mesh.vertex_count();
  if (!has_normals || mesh.normals.size() != mesh.positions.size()) {
    compute_smooth_normals(mesh);
  } else {
    // Normalize the file's normals; a zero or non-finite one takes the computed smooth normal instead.
    std::vector<std::size_t> bad;
    for (std::size_t v = 0; v < nv; ++v) {
      const double x = mesh.normals[3 * v], y = mesh.normals[3 * v + 1], z = mesh.normals[3 * v + 2];
      const double len = std::sqrt(x * x + y * y + z * z);
      if (!(len > 0.0) || !std::isfinite(len)) {
        bad.push_back(v);
        continue;
      }
      mesh.normals[3 * v] = static_cast<float>(x / len);
      mesh.normals[3 * v + 1] = static_cast<float>(y / len);
      mesh.normals[3 * v + 2] = static_cast<float>(z / len);
    }
    if (!bad.empty()) {
      Mesh smooth;
      smooth.positions = mesh.positions;
      smooth.indices = mesh.indices;
      compute_smooth_normals(smooth);
      for (std::size_t v : bad)
        for (std::size_t k = 0; k < 3; ++k) mesh.normals[3 * v + k] = smooth.normals[3 * v + k];
    }
  }
  validate_mesh(mesh, format_name, limits);
}

}  // namespace clshade
