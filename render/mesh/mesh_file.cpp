// The stored mesh format (mesh_file.h): a fixed header, then each array as raw host-order floats, then
// (versions 4 and 5) the materials section: per-triangle material indices, the materials, the images.
#include "render/mesh/mesh_file.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <map>
#include <span>
#include <stdexcept>
#include <tuple>

#include "render/error.h"
#include "render/image/image_decode.h"
#include "render/image/texture.h"

namespace clshade {
namespace {

constexpr char kMeshMagic[4] = {'C', 'L', 'S', 'M'};
constexpr std::uint32_t kMeshVersion = 5;
constexpr std::uint32_t kMeshHasColors = 1u;     // flags bit 0 (version >= 2)
constexpr std::uint32_t kMeshHasUvs = 2u;        // flags bit 1 (version >= 3)
constexpr std::uint32_t kMeshHasMaterials = 4u;  // flags bit 2 (version >= 4)
// Version 5's per-material "given" bits: which of ka, ks, emission, shininess, double_sided the file
// gave, and double_sided's value.
constexpr std::uint32_t kGivenKa = 1u, kGivenKs = 2u, kGivenEmission = 4u, kGivenShininess = 8u;
constexpr std::uint32_t kGivenDoubleSided = 16u, kDoubleSided = 32u;
constexpr std::uint32_t kGivenKnown = kGivenKa | kGivenKs | kGivenEmission | kGivenShininess | kGivenDoubleSided | kDoubleSided;
constexpr std::uint32_t kMaxNameBytes = 1024;    // a longer material name is cut when stored
constexpr std::int32_t kNoImage = -1;
// One material record without its name: kd (3 f32), image (i32), wrap_s, wrap_t, filter, colour
// space (u8 each), offset, scale (2 f64 each), rotation (f64), [version 5: given bits (u32: ka 1, ks 2,
// emission 4, shininess 8, double_sided given 16 and its value 32), ka, ks, emission (3 f32 each, 0
// where not given), shininess (f32)], name length (u32).
constexpr std::uint64_t kMaterialFixedBytes = 12 + 4 + 4 + 40 + 4 + 40 + 4;

template <class T>
void append_array(std::string& out, const std::vector<T>& v) {
  if (!v.empty()) out.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
}
template <class T>
void append(std::string& out, T v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof v);
}
void pad4(std::string& out) {
  while (out.size() % 4) out.push_back('\0');
}

// The materials section of version 5.
void append_materials(std::string& out, const Mesh& mesh) {
  std::vector<const std::vector<std::uint8_t>*> images;  // distinct image files, in first-use order
  std::map<const std::vector<std::uint8_t>*, std::int32_t> image_index;
  for (std::size_t i = 0; i < mesh.materials.size(); ++i) {
    const MeshMaterial& m = mesh.materials[i];
    if (m.kd_texture && !m.kd_texture_file)
      throw std::invalid_argument("serialize_mesh: material " + std::to_string(i) +
                                  " has a texture but not the image file it was made from");
    if (m.kd_texture && image_index.emplace(m.kd_texture_file.get(), static_cast<std::int32_t>(images.size())).second)
      images.push_back(m.kd_texture_file.get());
  }
  append(out, static_cast<std::uint32_t>(mesh.materials.size()));
  append(out, static_cast<std::uint32_t>(images.size()));
  append_array(out, mesh.triangle_materials);
  for (const MeshMaterial& m : mesh.materials) {
    for (float k : m.kd) append(out, k);
    append(out, m.kd_texture ? image_index.at(m.kd_texture_file.get()) : kNoImage);
    const Sampler s = m.kd_texture ? m.kd_texture->sampler : Sampler{};
    const ColorSpace cs = m.kd_texture ? m.kd_texture->color_space : ColorSpace::srgb;
    for (int e : {static_cast<int>(s.wrap_s), static_cast<int>(s.wrap_t), static_cast<int>(s.filter), static_cast<int>(cs)})
      out.push_back(static_cast<char>(e));
    for (double d : {m.transform.offset[0], m.transform.offset[1], m.transform.scale[0], m.transform.scale[1],
                     m.transform.rotation})
      append(out, d);
    append(out, (m.ka ? kGivenKa : 0u) | (m.ks ? kGivenKs : 0u) | (m.emission ? kGivenEmission : 0u) |
                    (m.shininess ? kGivenShininess : 0u) | (m.double_sided ? kGivenDoubleSided : 0u) |
                    (m.double_sided.value_or(false) ? kDoubleSided : 0u));
    for (const auto* rgb : {&m.ka, &m.ks, &m.emission})
      for (int k = 0; k < 3; ++k) append(out, *rgb ? (**rgb)[std::size_t(k)] : 0.0f);
    append(out, m.shininess.value_or(0.0f));
    const std::size_t n = std::min<std::size_t>(m.name.size(), kMaxNameBytes);
    append(out, static_cast<std::uint32_t>(n));
    out.append(m.name, 0, n);
    pad4(out);
  }
  for (const auto* image : images) {
    append(out, static_cast<std::uint64_t>(image->size()));
    out.append(reinterpret_cast<const char*>(image->data()), image->size());
    pad4(out);
  }
}

// A bounds-checked reader over the bytes after the fixed arrays.
class Cursor {
 public:
  Cursor(std::string_view bytes, std::size_t at) : bytes_(bytes), at_(at) {}
  void take(void* dst, std::size_t n) {
    if (n > bytes_.size() - at_) throw MeshError("stored mesh", "byte " + std::to_string(at_), "truncated materials section");
    if (n) std::memcpy(dst, bytes_.data() + at_, n);
    at_ += n;
  }
  template <class T>
  T get() {
    T v;
    take(&v, sizeof v);
    return v;
  }
  std::string_view view(std::uint64_t n) {
    if (n > bytes_.size() - at_) throw MeshError("stored mesh", "byte " + std::to_string(at_), "truncated materials section");
    const std::string_view v = bytes_.substr(at_, static_cast<std::size_t>(n));
    at_ += static_cast<std::size_t>(n);
    return v;
  }
  void pad4() {
    const std::size_t n = (4 - at_ % 4) % 4;
    for (char c : view(n))
      if (c != '\0') throw MeshError("stored mesh", "byte " + std::to_string(at_), "padding is not zero");
  }
  std::size_t at() const { return at_; }
  bool done() const { return at_ == bytes_.size(); }

 private:
  std::string_view bytes_;
  std::size_t at_;
};

// The materials section: Mesh::materials with their textures decoded and made again. Version 4's
// records have no given bits: its materials keep kd and the texture only, as when they were stored.
void read_materials(Cursor& c, std::uint32_t version, std::uint64_t triangles, const Limits& limits, Mesh& m) {
  const char* kFormat = "stored mesh";
  const std::uint32_t count = c.get<std::uint32_t>(), image_count = c.get<std::uint32_t>();
  if (count == 0 || count > static_cast<std::uint32_t>(limits.max_materials) || image_count > count)
    throw MeshError(kFormat, "byte " + std::to_string(c.at() - 8), "bad material or image count");
  m.triangle_materials.resize(static_cast<std::size_t>(triangles));
  c.take(m.triangle_materials.data(), m.triangle_materials.size() * 4);
  struct Record {
    std::int32_t image;
    Sampler sampler;
    ColorSpace color_space;
  };
  std::vector<Record> records;
  for (std::uint32_t i = 0; i < count; ++i) {
    const std::string where = "material " + std::to_string(i);
    MeshMaterial mm;
    for (float& k : mm.kd) {
      k = c.get<float>();
      if (!std::isfinite(k) || k < 0 || static_cast<double>(k) > limits.max_abs_coordinate)
        throw MeshError(kFormat, where, "kd is not finite or negative");
    }
    Record r{};
    r.image = c.get<std::int32_t>();
    if (r.image < kNoImage || r.image >= static_cast<std::int32_t>(image_count))
      throw MeshError(kFormat, where, "image index out of range");
    std::uint8_t e[4];
    c.take(e, 4);
    if (e[0] > 2 || e[1] > 2 || e[2] > 2 || e[3] > 1) throw MeshError(kFormat, where, "unknown sampler or colour space");
    r.sampler.wrap_s = static_cast<WrapMode>(e[0]);
    r.sampler.wrap_t = static_cast<WrapMode>(e[1]);
    r.sampler.filter = static_cast<TextureFilter>(e[2]);
    r.color_space = static_cast<ColorSpace>(e[3]);
    double t[5];
    c.take(t, sizeof t);
    for (double d : t)
      if (!std::isfinite(d) || std::fabs(d) > 1e6) throw MeshError(kFormat, where, "texture transform out of range");
    mm.transform.offset[0] = t[0], mm.transform.offset[1] = t[1];
    mm.transform.scale[0] = t[2], mm.transform.scale[1] = t[3];
    mm.transform.rotation = t[4];
    if (version >= 5) {
      const std::uint32_t given = c.get<std::uint32_t>();
      if ((given & ~kGivenKnown) != 0 || ((given & kDoubleSided) && !(given & kGivenDoubleSided)))
        throw MeshError(kFormat, where, "unknown material fields");
      float v[10];
      c.take(v, sizeof v);
      for (float x : v)  // validate_mesh checks the given ones again; the others must be the 0 written
        if (!std::isfinite(x) || x < 0 || static_cast<double>(x) > limits.max_abs_coordinate)
          throw MeshError(kFormat, where, "ka, ks, emission or shininess is not finite or negative");
      if (given & kGivenKa) mm.ka = MeshMaterial::Rgb{v[0], v[1], v[2]};
      if (given & kGivenKs) mm.ks = MeshMaterial::Rgb{v[3], v[4], v[5]};
      if (given & kGivenEmission) mm.emission = MeshMaterial::Rgb{v[6], v[7], v[8]};
      if (given & kGivenShininess) mm.shininess = v[9];
      if (given & kGivenDoubleSided) mm.double_sided = (given & kDoubleSided) != 0;
    }
    const std::uint32_t n = c.get<std::uint32_t>();
    if (n > kMaxNameBytes) throw MeshError(kFormat, where, "name too long");
    mm.name = std::string(c.view(n));
    c.pad4();
    records.push_back(r);
    m.materials.push_back(std::move(mm));
  }
  std::vector<std::shared_ptr<const std::vector<std::uint8_t>>> images;
  for (std::uint32_t i = 0; i < image_count; ++i) {
    const std::uint64_t n = c.get<std::uint64_t>();
    if (n > limits.max_mesh_bytes) throw MeshError(kFormat, "image " + std::to_string(i), "larger than max_mesh_bytes");
    const std::string_view v = c.view(n);
    images.push_back(std::make_shared<const std::vector<std::uint8_t>>(v.begin(), v.end()));
    c.pad4();
  }
  // One Texture per (image, sampler, colour space), as the importer made them.
  std::map<std::tuple<std::int32_t, int, int, int, int>, std::shared_ptr<const Texture>> made;
  for (std::uint32_t i = 0; i < count; ++i) {
    const Record& r = records[i];
    if (r.image == kNoImage) continue;
    const auto key = std::make_tuple(r.image, int(r.sampler.wrap_s), int(r.sampler.wrap_t), int(r.sampler.filter),
                                     int(r.color_space));
    auto it = made.find(key);
    if (it == made.end()) {
      const auto& file = images[static_cast<std::size_t>(r.image)];
      try {
        const DecodedImage img = decode_image(std::span<const std::uint8_t>(file->data(), file->size()), limits);
        it = made.emplace(key, std::make_shared<const Texture>(make_texture(img, r.color_space, r.sampler, limits))).first;
      } catch (const ImageError& e) {
        if (e.over_limit()) throw CostError(std::string("stored mesh: material ") + std::to_string(i) + ": " + e.what());
        throw MeshError(kFormat, "material " + std::to_string(i), e.what());
      }
    }
    m.materials[i].kd_texture = it->second;
    m.materials[i].kd_texture_file = images[static_cast<std::size_t>(r.image)];
  }
}

}  // namespace

std::string serialize_mesh(const Mesh& mesh) {
  const std::uint64_t v = mesh.vertex_count(), t = mesh.triangle_count();
  const bool materials = !mesh.materials.empty();
  const std::uint32_t version = materials ? 5 : 3;  // the lowest version that holds the mesh
  const std::uint32_t flags = (mesh.has_colors() ? kMeshHasColors : 0u) | (mesh.has_uvs() ? kMeshHasUvs : 0u) |
                              (materials ? kMeshHasMaterials : 0u);
  const std::uint32_t reserved = 0;
  std::string out;
  out.reserve(32 + (mesh.positions.size() + mesh.normals.size() + mesh.colors.size() + mesh.uvs.size()) * 4 +
              mesh.indices.size() * 4);
  out.append(kMeshMagic, 4);
  append(out, version);
  append(out, v);
  append(out, t);
  append(out, flags);
  append(out, reserved);
  append_array(out, mesh.positions);
  append_array(out, mesh.normals);
  append_array(out, mesh.colors);
  append_array(out, mesh.uvs);
  append_array(out, mesh.indices);
  if (materials) append_materials(out, mesh);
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
    const std::uint32_t known = version >= 4   ? (kMeshHasColors | kMeshHasUvs | kMeshHasMaterials)
                                : version >= 3 ? (kMeshHasColors | kMeshHasUvs)
                                               : kMeshHasColors;
    if ((flags & ~known) != 0 || reserved != 0) throw MeshError(kFormat, "byte 24", "unknown flags");
    header = 32;
  }
  if (v > limits.max_vertices || t > limits.max_triangles)
    throw MeshError(kFormat, "byte 8", "over the vertex or triangle limit");
  const bool colors = (flags & kMeshHasColors) != 0, uvs = (flags & kMeshHasUvs) != 0;
  const bool materials = (flags & kMeshHasMaterials) != 0;
  // v, t <= 2^40 after the checks above in any sane configuration; the products cannot overflow u64.
  const std::uint64_t floats_per_vertex = 6 + (colors ? 3 : 0) + (uvs ? 2 : 0);
  const std::uint64_t need = header + v * floats_per_vertex * 4 + t * 3 * 4;
  if (materials ? bytes.size() < need : bytes.size() != need)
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
  if (materials) {
    Cursor c(bytes, static_cast<std::size_t>(need));
    read_materials(c, version, t, limits, m);
    if (!c.done()) throw MeshError(kFormat, "byte " + std::to_string(c.at()), "trailing bytes");
  }
  validate_mesh(m, kFormat, limits);
  return m;
}

std::uint64_t max_stored_mesh_bytes(const Limits& limits) {
  const std::uint64_t vertex = (3 + 3 + 3 + 2) * 4, triangle = (3 + 1) * 4;
  const std::uint64_t material = kMaterialFixedBytes + kMaxNameBytes + 3;
  // The images come from the uploaded file (at most max_mesh_bytes), each with a length and padding.
  return 32 + limits.max_vertices * vertex + limits.max_triangles * triangle + 8 +
         std::uint64_t(limits.max_materials) * (material + 8 + 3) + limits.max_mesh_bytes;
}

}  // namespace clshade
