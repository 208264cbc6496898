// The stored mesh format (mesh_file.h): a fixed header, then each array as raw host-order floats.
#include "render/mesh/mesh_file.h"

#include <cstdint>
#include <cstring>

#include "render/error.h"

namespace clshade {
namespace {

constexpr char kMeshMagic[4] = {'C', 'L', 'S', 'M'};
constexpr std::uint32_t kMeshVersion = 3;
constexpr std::uint32_t kMeshHasColors = 1u;  // flags bit 0 (version >= 2)
constexpr std::uint32_t kMeshHasUvs = 2u;     // flags bit 1 (version >= 3)

template <class T>
void append_array(std::string& out, const std::vector<T>& v) {
  if (!v.empty()) out.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
}

}  // namespace

std::string serialize_mesh(const Mesh& mesh) {
  const std::uint64_t v = mesh.vertex_count(), t = mesh.triangle_count();
  const std::uint32_t flags = (mesh.has_colors() ? kMeshHasColors : 0u) | (mesh.has_uvs() ? kMeshHasUvs : 0u);
  const std::uint32_t reserved = 0;
  std::string out;
  out.reserve(32 + (mesh.positions.size() + mesh.normals.size() + mesh.colors.size() + mesh.uvs.size()) * 4 +
              mesh.indices.size() * 4);
  out.append(kMeshMagic, 4);
  out.append(reinterpret_cast<const char*>(&kMeshVersion), 4);
  out.append(reinterpret_cast<const char*>(&v), 8);
  out.append(reinterpret_cast<const char*>(&t), 8);
  out.append(reinterpret_cast<const char*>(&flags), 4);
  out.append(reinterpret_cast<const char*>(&reserved), 4);
  append_array(out, mesh.positions);
  append_array(out, mesh.normals);
  append_array(out, mesh.colors);
  append_array(out, mesh.uvs);
  append_array(out, mesh.indices);
  return out;
}

Mesh deserialize_mesh(std::string_view bytes, const Limits& limits) {
  const char* kFormat = "stored mesh";
  if (bytes.size() < 24 || std::memcmp(bytes.data(), kMeshMagic, 4) != 0)
    throw MeshError(kFormat, "byte 0", "not a stored mesh");
  std::uint32_t version = 0, flags = 0, reserved = 0;
  std::uint64_t v = 0, t = 0;
  std::memcpy(&version, bytes.data() + 4, 4);
  std::memcpy(&v, bytes.data() + 8, 8);
  std::memcpy(&t, bytes.data() + 16, 8);
  if (version < 1 || version > kMeshVersion) throw MeshError(kFormat, "byte 4", "unsupported version");
  std::size_t header = 24;
  if (version >= 2) {
    if (bytes.size() < 32) throw MeshError(kFormat, "byte 24", "truncated header");
    std::memcpy(&flags, bytes.data() + 24, 4);
    std::memcpy(&reserved, bytes.data() + 28, 4);
    const std::uint32_t known = version >= 3 ? (kMeshHasColors | kMeshHasUvs) : kMeshHasColors;
    if ((flags & ~known) != 0 || reserved != 0) throw MeshError(kFormat, "byte 24", "unknown flags");
    header = 32;
  }
  if (v > limits.max_vertices || t > limits.max_triangles)
    throw MeshError(kFormat, "byte 8", "over the vertex or triangle limit");
  const bool colors = (flags & kMeshHasColors) != 0, uvs = (flags & kMeshHasUvs) != 0;
  // v, t <= 2^40 after the checks above in any sane configuration; the products cannot overflow u64.
  const std::uint64_t floats_per_vertex = 6 + (colors ? 3 : 0) + (uvs ? 2 : 0);
  const std::uint64_t need = header + v * floats_per_vertex * 4 + t * 3 * 4;
  if (bytes.size() != need)
    throw MeshError(kFormat, "byte " + std::to_string(header), "size does not match the counts");
  Mesh m;
  m.positions.resize(static_cast<std::size_t>(v * 3));
  m.normals.resize(static_cast<std::size_t>(v * 3));
  if (colors) m.colors.resize(static_cast<std::size_t>(v * 3));
  if (uvs) m.uvs.resize(static_cast<std::size_t>(v * 2));
  m.indices.resize(static_cast<std::size_t>(t * 3));
  const char* p = bytes.data() + header;
  auto take = [&p](auto& vec) {  // an empty vector's data() may be null, which memcpy must not get
    if (vec.empty()) return;
    std::memcpy(vec.data(), p, vec.size() * sizeof(vec[0]));
    p += vec.size() * sizeof(vec[0]);
  };
  take(m.positions);
  take(m.normals);
  take(m.colors);
  take(m.uvs);
  take(m.indices);
  validate_mesh(m, kFormat, limits);
  return m;
}

}  // namespace clshade
