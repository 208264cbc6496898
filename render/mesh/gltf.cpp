// glTF 2.0 importer (.gltf with embedded data: URIs, and .glb) on top of tinygltf 2.7.0, which does
// the JSON schema and base64 work; everything it leaves to the caller is checked here: the GLB
// container, JSON depth, external URIs (refused; its file callbacks refuse too; image and buffer URIs
// only through a MeshResources reader, the CLI's), accessor/bufferView bounds, component types, indices,
// node graph (cycles, shared nodes), transformed coordinates, and baseColorTexture: its image
// (bufferView, data: URI or file) decoded by decode_image, the sampler and KHR_texture_transform.
// The same reader gives the file as a scene description (import_gltf_asset, gltf_asset.h).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <map>
#include <limits>
#include <string>
#include <vector>

#include <glm/glm.hpp>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/quaternion.hpp>
#include <nlohmann/json.hpp>
#include <tiny_gltf.h>

#include "render/error.h"
#include "render/image/image_decode.h"
#include "render/image/texture.h"
#include "render/mesh/gltf_asset.h"
#include "render/mesh/mesh.h"
#include "render/mesh/mesh_resources.h"

namespace clshade {

namespace {

constexpr int kMaxJsonDepth = 64;  // tinygltf parses "extras" recursively: bound the nesting first

// ---- tinygltf callbacks: no file system, no image decoding.
bool no_file_exists(const std::string&, void*) { return false; }
std::string no_expand(const std::string& path, void*) { return path; }
bool no_read(std::vector<unsigned char>*, std::string* err, const std::string& path, void*) {
  if (err) *err += "external file '" + path + "' refused (file access is disabled)\n";
  return false;
}
bool no_write(std::string* err, const std::string&, const std::vector<unsigned char>&, void*) {
  if (err) *err += "file access is disabled\n";
  return false;
}
// With a reader (the CLI's): tinygltf's file callbacks serve the external buffer URIs precheck_json
// listed, read through the MeshResources, which confines them to the glTF's folder and bounds their
// size; any other name (an image: ModelReader reads those) is not found, as without a reader.
// tinygltf hands the callbacks its own decoding of a URI (dlib::urldecode: %XX decoded and '+' made a
// space, as in a form's query string), so the names are keyed by that form and each maps to the file
// the URI names by RFC 3986 (percent_decode: '+' is a plus): every URI is decoded once, by our rules.
struct BufferFiles {
  const MeshResources* resources = nullptr;
  std::map<std::string, std::string> names;  // tinygltf's form of a buffer URI -> its file name
};
bool buffer_exists(const std::string& path, void* user) {
  const auto* b = static_cast<const BufferFiles*>(user);
  return b && b->resources && *b->resources && b->names.count(path) > 0;
}
bool read_buffer(std::vector<unsigned char>* out, std::string* err, const std::string& path, void* user) {
  const auto* b = static_cast<const BufferFiles*>(user);
  if (!buffer_exists(path, user)) return no_read(out, err, path, user);
  try {
    *out = (*b->resources)(b->names.at(path));
    return true;
  } catch (const MeshError& e) {
    if (err) *err += e.problem() + "\n";
    return false;
  }
}
// The image callback: tinygltf hands over a data: URI's decoded bytes (and a bufferView's, which
// ModelReader reads itself with its own bounds checks); nothing is decoded here.
struct ImageSink {
  std::vector<std::vector<std::uint8_t>> data_uri;  // by image index: the data: URI's bytes, else empty
};
bool keep_image(tinygltf::Image* image, const int index, std::string*, std::string*, int, int,
                const unsigned char* bytes, int size, void* user) {
  auto* sink = static_cast<ImageSink*>(user);
  if (index < 0 || !sink) return true;
  if (sink->data_uri.size() <= static_cast<std::size_t>(index)) sink->data_uri.resize(static_cast<std::size_t>(index) + 1);
  if (image->bufferView == -1 && bytes && size > 0)
    sink->data_uri[static_cast<std::size_t>(index)].assign(bytes, bytes + size);
  return true;
}

// A URI's path as a file name: %XX sequences decoded, every other character as it is ('+' too: glTF
// URIs are RFC 3986 references, where '+' is a plus). False for a malformed %XX or %00. With
// `plus_is_space`, a '+' becomes a space instead: tinygltf's form of the same URI (BufferFiles).
bool percent_decode(const std::string& uri, std::string* out, bool plus_is_space = false) {
  auto hex = [](char c) { return c >= '0' && c <= '9' ? c - '0' : c >= 'a' && c <= 'f' ? c - 'a' + 10 : c >= 'A' && c <= 'F' ? c - 'A' + 10 : -1; };
  out->clear();
  for (std::size_t i = 0; i < uri.size(); ++i) {
    if (uri[i] != '%') {
      out->push_back(plus_is_space && uri[i] == '+' ? ' ' : uri[i]);
      continue;
    }
    if (i + 2 >= uri.size() || hex(uri[i + 1]) < 0 || hex(uri[i + 2]) < 0) return false;
    const int v = hex(uri[i + 1]) * 16 + hex(uri[i + 2]);
    if (v == 0) return false;
    out->push_back(static_cast<char>(v));
    i += 2;
  }
  return true;
}

std::uint32_t le32(const std::uint8_t* p) {
  return std::uint32_t{p[0]} | (std::uint32_t{p[1]} << 8) | (std::uint32_t{p[2]} << 16) | (std::uint32_t{p[3]} << 24);
}

std::string clip(const std::string& s, std::size_t n = 60) {
  std::string out;
  for (char c : s.substr(0, n)) out += (c >= 32 && c < 127) ? c : '?';
  return s.size() > n ? out + "..." : out;
}

// What both readers of a parsed model share: the scene's roots, node transforms, checked accessor
// views and the triangles of one primitive.
class ModelReader {
 public:
  ModelReader(const tinygltf::Model& model, const char* format, const Limits& limits, const ImageSink& images,
              const MeshResources& resources)
      : model_(model), fmt_(format), limits_(limits), images_(images), resources_(resources) {}

 protected:
  [[noreturn]] void fail(const std::string& where, const std::string& problem) const {
    throw MeshError(fmt_, where, problem);
  }

  // The root nodes of the default scene (or scene 0, or every parentless node when there are no scenes).
  void collect_roots() {
    const int nn = static_cast<int>(model_.nodes.size());
    for (int n = 0; n < nn; ++n) {
      const auto& ch = model_.nodes[static_cast<std::size_t>(n)].children;
      for (std::size_t k = 0; k < ch.size(); ++k)
        if (ch[k] < 0 || ch[k] >= nn)
          fail("/nodes/" + std::to_string(n) + "/children/" + std::to_string(k),
               "node index " + std::to_string(ch[k]) + " out of range (" + std::to_string(nn) + " nodes)");
    }
    if (!model_.scenes.empty()) {
      int s = model_.defaultScene;
      if (s >= static_cast<int>(model_.scenes.size()))
        fail("/scene", "scene index " + std::to_string(s) + " out of range (" +
                           std::to_string(model_.scenes.size()) + " scenes)");
      if (s < 0) s = 0;
      const auto& nodes = model_.scenes[static_cast<std::size_t>(s)].nodes;
      for (std::size_t k = 0; k < nodes.size(); ++k) {
        const std::string path = "/scenes/" + std::to_string(s) + "/nodes/" + std::to_string(k);
        if (nodes[k] < 0 || nodes[k] >= nn)
          fail(path, "node index " + std::to_string(nodes[k]) + " out of range (" + std::to_string(nn) + " nodes)");
        roots_.emplace_back(nodes[k], path);
      }
    } else {
      std::vector<char> is_child(static_cast<std::size_t>(nn), 0);
      for (const auto& node : model_.nodes)
        for (int c : node.children) is_child[static_cast<std::size_t>(c)] = 1;
      for (int n = 0; n < nn; ++n)
        if (!is_child[static_cast<std::size_t>(n)]) roots_.emplace_back(n, "/nodes/" + std::to_string(n));
    }
    visited_.assign(static_cast<std::size_t>(nn), 0);
  }

  // The node's local transform (matrix, or T * R * S), checked for size and finiteness.
  glm::dmat4 local_transform(const tinygltf::Node& node, const std::string& path) const {
    auto finite = [&](const std::vector<double>& v, std::size_t n, const char* what) {
      if (!v.empty() && v.size() != n)
        fail(path + "/" + what, "needs " + std::to_string(n) + " numbers, got " + std::to_string(v.size()));
      for (double x : v)
        if (!std::isfinite(x) || std::fabs(x) > limits_.max_abs_coordinate)
          fail(path + "/" + what, "value is not finite or over the limit");
      return !v.empty();
    };
    if (finite(node.matrix, 16, "matrix")) {
      glm::dmat4 m(1.0);
      for (int c = 0; c < 4; ++c)
        for (int r = 0; r < 4; ++r) m[c][r] = node.matrix[static_cast<std::size_t>(4 * c + r)];  // column-major
      return m;
    }
    glm::dmat4 t(1.0), r(1.0), s(1.0);
    if (finite(node.translation, 3, "translation"))
      t[3] = glm::dvec4(node.translation[0], node.translation[1], node.translation[2], 1.0);
    if (finite(node.rotation, 4, "rotation")) {
      glm::dquat q(node.rotation[3], node.rotation[0], node.rotation[1], node.rotation[2]);  // glTF is x,y,z,w
      const double len = glm::length(q);
      if (!(len > 0) || !std::isfinite(len)) fail(path + "/rotation", "quaternion has zero length");
      r = glm::mat4_cast(q / len);
    }
    if (finite(node.scale, 3, "scale")) s = glm::scale(glm::dmat4(1.0), glm::dvec3(node.scale[0], node.scale[1], node.scale[2]));
    return t * r * s;
  }

  // Depth-first over the node tree with an explicit stack (a long chain cannot overflow the C++ stack);
  // `visit(node, world, path)` for every node reached.
  template <class Visit>
  void walk(int root, const std::string& root_path, Visit&& visit) {
    struct Item { int node; glm::dmat4 parent; std::string path; };
    std::vector<Item> stack{{root, glm::dmat4(1.0), root_path}};
    while (!stack.empty()) {
      Item it = std::move(stack.back());
      stack.pop_back();
      const std::string path = "/nodes/" + std::to_string(it.node);
      if (visited_[static_cast<std::size_t>(it.node)])
        fail(it.path, "node " + std::to_string(it.node) + " is reached twice (a cycle or a node with two parents)");
      visited_[static_cast<std::size_t>(it.node)] = 1;
      const tinygltf::Node& node = model_.nodes[static_cast<std::size_t>(it.node)];
      const glm::dmat4 world = it.parent * local_transform(node, path);
      visit(node, world, path);
      for (std::size_t k = node.children.size(); k-- > 0;)
        stack.push_back({node.children[k], world, path + "/children/" + std::to_string(k)});
    }
  }

  void walk_scene(const std::function<void(const tinygltf::Node&, const glm::dmat4&, const std::string&)>& visit) {
    collect_roots();
    for (std::size_t i = 0; i < roots_.size(); ++i) walk(roots_[i].first, roots_[i].second, visit);
  }

  // The mesh a node names, checked.
  const tinygltf::Mesh* node_mesh(const tinygltf::Node& node, const std::string& path) const {
    if (node.mesh == -1) return nullptr;
    if (node.mesh >= static_cast<int>(model_.meshes.size()) || node.mesh < 0)
      fail(path + "/mesh", "mesh index " + std::to_string(node.mesh) + " out of range");
    return &model_.meshes[static_cast<std::size_t>(node.mesh)];
  }

  // A checked view of an accessor's elements: `count` elements of `elem` bytes, `stride` apart.
  struct View {
    const std::uint8_t* base = nullptr;  // nullptr: no bufferView, every element is zero
    std::size_t stride = 0, count = 0;
    int component = 0;
    bool normalized = false;
  };

  View accessor_view(int index, int type, std::initializer_list<int> components, std::uint64_t max_count,
                     const std::string& path) const {
    if (index < 0 || index >= static_cast<int>(model_.accessors.size()))
      fail(path, "accessor index " + std::to_string(index) + " out of range (" +
                     std::to_string(model_.accessors.size()) + " accessors)");
    const std::string apath = "/accessors/" + std::to_string(index);
    const tinygltf::Accessor& a = model_.accessors[static_cast<std::size_t>(index)];
    if (a.sparse.isSparse) fail(apath, "sparse accessors are not supported");
    if (a.type != type)
      fail(apath, std::string("type must be ") +
                      (type == TINYGLTF_TYPE_VEC2   ? "VEC2"
                       : type == TINYGLTF_TYPE_VEC3 ? "VEC3"
                       : type == TINYGLTF_TYPE_VEC4 ? "VEC4"
                                                    : "SCALAR"));
    bool ok = false;
    for (int c : components) ok = ok || a.componentType == c;
    if (!ok) fail(apath, "unsupported componentType " + std::to_string(a.componentType));
    if (a.count > max_count)
      fail(apath, "count " + std::to_string(a.count) + " is over the limit of " + std::to_string(max_count));
    const std::uint64_t csize = a.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE ? 1
                                : a.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT ? 2 : 4;
    const std::uint64_t elem =
        csize * (type == TINYGLTF_TYPE_VEC2 ? 2 : type == TINYGLTF_TYPE_VEC3 ? 3 : type == TINYGLTF_TYPE_VEC4 ? 4 : 1);
    View v;
    v.count = a.count;
    v.component = a.componentType;
    v.normalized = a.normalized;
    v.stride = static_cast<std::size_t>(elem);
    if (a.bufferView < 0) {
      if (a.bufferView != -1) fail(apath + "/bufferView", "index out of range");
      return v;  // all zeros, per the spec
    }
    if (a.bufferView >= static_cast<int>(model_.bufferViews.size()))
      fail(apath + "/bufferView", "index " + std::to_string(a.bufferView) + " out of range");
    const std::string vpath = "/bufferViews/" + std::to_string(a.bufferView);
    const tinygltf::BufferView& bv = model_.bufferViews[static_cast<std::size_t>(a.bufferView)];
    if (bv.buffer < 0 || bv.buffer >= static_cast<int>(model_.buffers.size()))
      fail(vpath + "/buffer", "index " + std::to_string(bv.buffer) + " out of range");
    const std::vector<unsigned char>& data = model_.buffers[static_cast<std::size_t>(bv.buffer)].data;
    const std::uint64_t size = data.size(), off = bv.byteOffset, len = bv.byteLength;
    if (len > size || off > size - len)  // off + len <= size, without overflow
      fail(vpath, "byteOffset " + std::to_string(off) + " + byteLength " + std::to_string(len) +
                      " exceeds buffer " + std::to_string(bv.buffer) + " (" + std::to_string(size) + " bytes)");
    const std::uint64_t stride = bv.byteStride ? bv.byteStride : elem;
    if (stride < elem)
      fail(vpath + "/byteStride", "byteStride " + std::to_string(stride) + " is smaller than the element (" +
                                      std::to_string(elem) + " bytes)");
    if (a.count > 0) {
      // byteOffset + (count - 1) * stride + elem <= byteLength, without overflow.
      const std::uint64_t aoff = a.byteOffset;
      if (aoff > len || elem > len - aoff || (a.count - 1) > (len - aoff - elem) / stride)
        fail(apath, "byteOffset " + std::to_string(aoff) + " + count " + std::to_string(a.count) + " * stride " +
                        std::to_string(stride) + " exceeds bufferView " + std::to_string(a.bufferView) + " (" +
                        std::to_string(len) + " bytes)");
    }
    v.base = data.data() + off + a.byteOffset;
    v.stride = static_cast<std::size_t>(stride);
    return v;
  }

  static float read_float(const View& v, std::size_t i, int k) {
    if (!v.base) return 0.0f;
    float f;
    const std::uint32_t u = le32(v.base + i * v.stride + 4 * static_cast<std::size_t>(k));
    std::memcpy(&f, &u, sizeof f);
    return f;
  }

  // Component k of element i of a COLOR_0 or TEXCOORD_0 view: float as is, normalized ubyte / ushort
  // scaled to [0, 1].
  static float read_color(const View& v, std::size_t i, int k) {
    if (!v.base) return 0.0f;
    const std::uint8_t* p = v.base + i * v.stride;
    switch (v.component) {
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: return static_cast<float>(p[k] / 255.0);
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
        const std::uint8_t* q = p + 2 * static_cast<std::size_t>(k);
        return static_cast<float>((std::uint32_t{q[0]} | (std::uint32_t{q[1]} << 8)) / 65535.0);
      }
      default: return read_float(v, i, k);
    }
  }

  static std::uint32_t read_index(const View& v, std::size_t i) {
    if (!v.base) return 0;
    const std::uint8_t* p = v.base + i * v.stride;
    switch (v.component) {
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: return p[0];
      case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: return std::uint32_t{p[0]} | (std::uint32_t{p[1]} << 8);
      default: return le32(p);
    }
  }

  static bool is_triangles(const tinygltf::Primitive& prim) {
    return prim.mode == -1 || prim.mode == TINYGLTF_MODE_TRIANGLES;  // points, lines, strips, fans: skipped
  }

  // The triangles of a TRIANGLES primitive in model space, within room_v more vertices and room_t
  // more triangles. `part.normals` is filled (not yet normalized) when the file has them.
  Mesh read_primitive(const tinygltf::Primitive& prim, const std::string& path, std::uint64_t room_v,
                      std::uint64_t room_t, std::string* positions_path) const {
    const auto pos_it = prim.attributes.find("POSITION");
    if (pos_it == prim.attributes.end()) fail(path, "triangle primitive has no POSITION attribute");
    const View pos = accessor_view(pos_it->second, TINYGLTF_TYPE_VEC3, {TINYGLTF_COMPONENT_TYPE_FLOAT}, room_v,
                                   path + "/attributes/POSITION");
    View nrm;
    bool has_normals = false;
    if (const auto it = prim.attributes.find("NORMAL"); it != prim.attributes.end()) {
      nrm = accessor_view(it->second, TINYGLTF_TYPE_VEC3, {TINYGLTF_COMPONENT_TYPE_FLOAT}, room_v,
                          path + "/attributes/NORMAL");
      if (nrm.count != pos.count)
        fail(path + "/attributes/NORMAL", "has " + std::to_string(nrm.count) + " elements, POSITION has " +
                                              std::to_string(pos.count));
      has_normals = true;
    }
    // COLOR_0: VEC3 or VEC4 (alpha ignored: A stays coverage), float or normalized ubyte / ushort.
    View col;
    bool has_colors = false;
    std::string cpath;
    if (const auto it = prim.attributes.find("COLOR_0"); it != prim.attributes.end()) {
      cpath = path + "/attributes/COLOR_0";
      const int ctype = it->second >= 0 && it->second < static_cast<int>(model_.accessors.size()) &&
                                model_.accessors[static_cast<std::size_t>(it->second)].type == TINYGLTF_TYPE_VEC4
                            ? TINYGLTF_TYPE_VEC4
                            : TINYGLTF_TYPE_VEC3;
      col = accessor_view(it->second, ctype,
                          {TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE,
                           TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT},
                          room_v, cpath);
      if (col.component != TINYGLTF_COMPONENT_TYPE_FLOAT && !col.normalized)
        fail("/accessors/" + std::to_string(it->second), "COLOR_0 of unsigned byte or short must be normalized");
      if (col.count != pos.count)
        fail(cpath, "has " + std::to_string(col.count) + " elements, POSITION has " + std::to_string(pos.count));
      cpath = "/accessors/" + std::to_string(it->second);
      has_colors = true;
    }
    // TEXCOORD_0: VEC2, float or normalized ubyte / ushort; glTF's v = 0 is the image's top, as in Mesh.
    View tex;
    bool has_uvs = false;
    std::string tpath;
    if (const auto it = prim.attributes.find("TEXCOORD_0"); it != prim.attributes.end()) {
      tpath = path + "/attributes/TEXCOORD_0";
      tex = accessor_view(it->second, TINYGLTF_TYPE_VEC2,
                          {TINYGLTF_COMPONENT_TYPE_FLOAT, TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE,
                           TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT},
                          room_v, tpath);
      if (tex.component != TINYGLTF_COMPONENT_TYPE_FLOAT && !tex.normalized)
        fail("/accessors/" + std::to_string(it->second), "TEXCOORD_0 of unsigned byte or short must be normalized");
      if (tex.count != pos.count)
        fail(tpath, "has " + std::to_string(tex.count) + " elements, POSITION has " + std::to_string(pos.count));
      tpath = "/accessors/" + std::to_string(it->second);
      has_uvs = true;
    }
    Mesh part;
    if (prim.indices >= 0 || prim.indices < -1) {
      const View idx = accessor_view(prim.indices, TINYGLTF_TYPE_SCALAR,
                                     {TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE, TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT,
                                      TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT},
                                     3 * room_t, path + "/indices");
      if (idx.count % 3 != 0) fail(path + "/indices", "count " + std::to_string(idx.count) + " is not a multiple of 3");
      part.indices.resize(idx.count);
      for (std::size_t i = 0; i < idx.count; ++i) {
        const std::uint32_t v = read_index(idx, i);
        if (v >= pos.count)
          fail("/accessors/" + std::to_string(prim.indices), "element " + std::to_string(i) + ": index " +
                                                                 std::to_string(v) + " out of range (" +
                                                                 std::to_string(pos.count) + " vertices)");
        part.indices[i] = v;
      }
    } else {
      if (pos.count % 3 != 0)
        fail(path, "non-indexed vertex count " + std::to_string(pos.count) + " is not a multiple of 3");
      if (pos.count / 3 > room_t) fail(path, "over the triangle limit of " + std::to_string(limits_.max_triangles));
      part.indices.resize(pos.count);
      for (std::size_t i = 0; i < pos.count; ++i) part.indices[i] = static_cast<std::uint32_t>(i);
    }
    // Positions and normals as the file gives them, checked before narrowing to float.
    *positions_path = "/accessors/" + std::to_string(pos_it->second);
    part.positions.resize(3 * pos.count);
    for (std::size_t i = 0; i < pos.count; ++i)
      for (int k = 0; k < 3; ++k) {
        const float x = read_float(pos, i, k);
        if (!std::isfinite(x) || std::fabs(x) > limits_.max_abs_coordinate)
          fail(*positions_path, "element " + std::to_string(i) + ": coordinate is not finite or over the limit");
        part.positions[3 * i + static_cast<std::size_t>(k)] = x;
      }
    if (has_normals) {
      part.normals.resize(3 * pos.count);
      for (std::size_t i = 0; i < pos.count; ++i)
        for (int k = 0; k < 3; ++k) part.normals[3 * i + static_cast<std::size_t>(k)] = read_float(nrm, i, k);
    }
    if (has_colors) {
      part.colors.resize(3 * pos.count);
      for (std::size_t i = 0; i < pos.count; ++i)
        for (int k = 0; k < 3; ++k) {
          const float c = read_color(col, i, k);
          if (!std::isfinite(c) || c < 0.0f || static_cast<double>(c) > limits_.max_abs_coordinate)
            fail(cpath, "element " + std::to_string(i) + ": colour is not finite, negative or over the limit");
          part.colors[3 * i + static_cast<std::size_t>(k)] = c;
        }
    }
    if (has_uvs) {
      part.uvs.resize(2 * pos.count);
      for (std::size_t i = 0; i < pos.count; ++i)
        for (int k = 0; k < 2; ++k) {
          const float t = read_color(tex, i, k);
          if (!std::isfinite(t) || static_cast<double>(std::fabs(t)) > limits_.max_abs_coordinate)
            fail(tpath, "element " + std::to_string(i) + ": texture coordinate is not finite or over the limit");
          part.uvs[2 * i + static_cast<std::size_t>(k)] = t;
        }
    }
    return part;
  }


  static double number_or(const std::vector<double>& v, std::size_t i, double fallback) {
    return i < v.size() ? v[i] : fallback;
  }
  void check_finite(double x, const std::string& path, bool non_negative) const {
    if (!std::isfinite(x) || std::fabs(x) > limits_.max_abs_coordinate) fail(path, "must be a finite number");
    if (non_negative && x < 0) fail(path, "must be >= 0");
  }

  // Material i as the file gives it, checked, with its baseColorTexture read (docs/scene.md, glTF scenes).
  GltfAsset::Material material(std::size_t i) {
    const tinygltf::Material& m = model_.materials[i];
    const std::string path = "/materials/" + std::to_string(i);
    GltfAsset::Material out;
    out.name = m.name;
    const auto& pbr = m.pbrMetallicRoughness;
    if (!pbr.baseColorFactor.empty() && pbr.baseColorFactor.size() != 4)
      fail(path + "/pbrMetallicRoughness/baseColorFactor", "needs 4 numbers");
    for (int k = 0; k < 4; ++k) {
      out.base_color[k] = number_or(pbr.baseColorFactor, static_cast<std::size_t>(k), 1.0);
      check_finite(out.base_color[k], path + "/pbrMetallicRoughness/baseColorFactor/" + std::to_string(k), true);
    }
    out.metallic = std::clamp(pbr.metallicFactor, 0.0, 1.0);
    out.roughness = std::clamp(pbr.roughnessFactor, 0.0, 1.0);
    if (!std::isfinite(pbr.metallicFactor) || !std::isfinite(pbr.roughnessFactor))
      fail(path + "/pbrMetallicRoughness", "metallicFactor and roughnessFactor must be finite");
    out.base_color_texture = pbr.baseColorTexture.index;
    if (out.base_color_texture < -1 || out.base_color_texture >= static_cast<int>(model_.textures.size()))
      fail(path + "/pbrMetallicRoughness/baseColorTexture/index",
           "texture index " + std::to_string(out.base_color_texture) + " out of range (" +
               std::to_string(model_.textures.size()) + " textures)");
    if (out.base_color_texture >= 0) read_base_color_map(pbr.baseColorTexture, path + "/pbrMetallicRoughness/baseColorTexture", out);
    if (!m.emissiveFactor.empty() && m.emissiveFactor.size() != 3) fail(path + "/emissiveFactor", "needs 3 numbers");
    double strength = 1;
    if (const auto it = m.extensions.find("KHR_materials_emissive_strength"); it != m.extensions.end() &&
                                                                               it->second.Has("emissiveStrength"))
      strength = it->second.Get("emissiveStrength").GetNumberAsDouble();
    check_finite(strength, path + "/extensions/KHR_materials_emissive_strength/emissiveStrength", true);
    for (int k = 0; k < 3; ++k) {
      out.emissive[k] = number_or(m.emissiveFactor, static_cast<std::size_t>(k), 0.0) * strength;
      check_finite(out.emissive[k], path + "/emissiveFactor/" + std::to_string(k), true);
    }
    out.unlit = m.extensions.count("KHR_materials_unlit") > 0;
    out.double_sided = m.doubleSided;
    return out;
  }

 private:
  // baseColorTexture (a textureInfo at `path`): KHR_texture_transform and its texCoord override, the
  // texture (image and sampler). Only TEXCOORD_0 is read: texCoord 1 and above are refused.
  void read_base_color_map(const tinygltf::TextureInfo& info, const std::string& path, GltfAsset::Material& out) {
    int tex_coord = info.texCoord;
    std::string coord_path = path + "/texCoord";
    if (const auto it = info.extensions.find("KHR_texture_transform"); it != info.extensions.end()) {
      const std::string xp = path + "/extensions/KHR_texture_transform";
      const tinygltf::Value& x = it->second;
      if (!x.IsObject()) fail(xp, "must be an object");
      auto number = [&](const tinygltf::Value& v, const std::string& p) {
        if (!v.IsNumber()) fail(p, "must be a number");
        const double d = v.GetNumberAsDouble();
        if (!std::isfinite(d) || std::fabs(d) > 1e6) fail(p, "must be a finite number within [-1e6, 1e6]");
        return d;
      };
      auto pair = [&](const char* key, double* dst) {
        if (!x.Has(key)) return;
        const tinygltf::Value& v = x.Get(key);
        const std::string p = xp + "/" + key;
        if (!v.IsArray() || v.ArrayLen() != 2) fail(p, "needs 2 numbers");
        for (int k = 0; k < 2; ++k) dst[k] = number(v.Get(k), p + "/" + std::to_string(k));
      };
      TextureTransform& t = out.base_color_transform;
      pair("offset", t.offset);
      pair("scale", t.scale);
      if (x.Has("rotation")) t.rotation = number(x.Get("rotation"), xp + "/rotation");
      if (x.Has("texCoord")) {
        const tinygltf::Value& v = x.Get("texCoord");
        coord_path = xp + "/texCoord";
        if (!v.IsInt()) fail(coord_path, "must be an integer");
        tex_coord = v.GetNumberAsInt();
      }
    }
    if (tex_coord != 0)
      fail(coord_path, "texCoord " + std::to_string(tex_coord) + " is not supported (only TEXCOORD_0 is read)");
    out.base_color_map = texture(out.base_color_texture);
    out.base_color_file = image_files_.at(static_cast<std::size_t>(model_.textures[static_cast<std::size_t>(out.base_color_texture)].source));
  }

  // Texture t (sampler and image) as a Texture, made once however many materials use it.
  std::shared_ptr<const Texture> texture(int t) {
    const auto ti = static_cast<std::size_t>(t);
    if (textures_.size() < model_.textures.size()) textures_.resize(model_.textures.size());
    if (textures_[ti]) return textures_[ti];
    const tinygltf::Texture& tex = model_.textures[ti];
    const std::string path = "/textures/" + std::to_string(t);
    if (tex.source == -1)
      fail(path + "/source", "required (images given only by an extension, e.g. KHR_texture_basisu or "
                             "EXT_texture_webp, are not read: PNG and JPEG are)");
    if (tex.source < 0 || tex.source >= static_cast<int>(model_.images.size()))
      fail(path + "/source", "image index " + std::to_string(tex.source) + " out of range (" +
                                 std::to_string(model_.images.size()) + " images)");
    const Sampler sampler = read_sampler(tex.sampler, path + "/sampler");
    const std::string ipath = "/images/" + std::to_string(tex.source);
    const auto& file = image_file(tex.source);
    std::shared_ptr<const Texture> made;
    try {
      const DecodedImage image = decode_image(std::span<const std::uint8_t>(file->data(), file->size()), limits_);
      made = std::make_shared<const Texture>(make_texture(image, ColorSpace::srgb, sampler, limits_));
    } catch (const ImageError& e) {
      if (e.over_limit()) throw CostError(std::string(fmt_) + ": " + ipath + ": " + e.what());
      fail(ipath, e.what());
    } catch (const CostError& e) {
      throw CostError(std::string(fmt_) + ": " + ipath + ": " + e.what());
    }
    texels_ += std::uint64_t(made->width) * std::uint64_t(made->height);
    if (texels_ > limits_.max_scene_texels)
      throw CostError(std::string(fmt_) + ": " + path + ": the file's textures have " + std::to_string(texels_) +
                      " texels or more, over the limit of " + std::to_string(limits_.max_scene_texels) +
                      " (max_scene_texels)");
    textures_[ti] = made;
    return made;
  }

  // glTF sampler s onto ours (docs/scene.md, glTF scenes): wrap modes one to one; the filter follows
  // minFilter (NEAREST: nearest, LINEAR: bilinear, any *_MIPMAP_*: trilinear; absent: trilinear, or
  // nearest when magFilter is NEAREST). No sampler: repeat, trilinear.
  Sampler read_sampler(int s, const std::string& from) const {
    Sampler out;
    if (s == -1) return out;
    if (s < 0 || s >= static_cast<int>(model_.samplers.size()))
      fail(from, "sampler index " + std::to_string(s) + " out of range (" + std::to_string(model_.samplers.size()) +
                     " samplers)");
    const tinygltf::Sampler& g = model_.samplers[static_cast<std::size_t>(s)];
    const std::string path = "/samplers/" + std::to_string(s);
    auto wrap = [&](int w, const char* key) {
      switch (w) {
        case TINYGLTF_TEXTURE_WRAP_REPEAT: return WrapMode::repeat;
        case TINYGLTF_TEXTURE_WRAP_CLAMP_TO_EDGE: return WrapMode::clamp;
        case TINYGLTF_TEXTURE_WRAP_MIRRORED_REPEAT: return WrapMode::mirrored_repeat;
        default: fail(path + "/" + key, "must be 10497 (REPEAT), 33071 (CLAMP_TO_EDGE) or 33648 (MIRRORED_REPEAT)");
      }
    };
    out.wrap_s = wrap(g.wrapS, "wrapS");
    out.wrap_t = wrap(g.wrapT, "wrapT");
    if (g.magFilter != -1 && g.magFilter != TINYGLTF_TEXTURE_FILTER_NEAREST && g.magFilter != TINYGLTF_TEXTURE_FILTER_LINEAR)
      fail(path + "/magFilter", "must be 9728 (NEAREST) or 9729 (LINEAR)");
    switch (g.minFilter) {
      case -1:
        out.filter = g.magFilter == TINYGLTF_TEXTURE_FILTER_NEAREST ? TextureFilter::nearest : TextureFilter::trilinear;
        break;
      case TINYGLTF_TEXTURE_FILTER_NEAREST: out.filter = TextureFilter::nearest; break;
      case TINYGLTF_TEXTURE_FILTER_LINEAR: out.filter = TextureFilter::bilinear; break;
      case TINYGLTF_TEXTURE_FILTER_NEAREST_MIPMAP_NEAREST:
      case TINYGLTF_TEXTURE_FILTER_LINEAR_MIPMAP_NEAREST:
      case TINYGLTF_TEXTURE_FILTER_NEAREST_MIPMAP_LINEAR:
      case TINYGLTF_TEXTURE_FILTER_LINEAR_MIPMAP_LINEAR: out.filter = TextureFilter::trilinear; break;
      default: fail(path + "/minFilter", "must be 9728, 9729 or 9984 to 9987");
    }
    return out;
  }

  // The encoded bytes of image i: its bufferView (bounds checked here), its data: URI, or the file its
  // URI names, read through the resources reader (the CLI's; none in the server: refused).
  const std::shared_ptr<const std::vector<std::uint8_t>>& image_file(int i) {
    const auto ii = static_cast<std::size_t>(i);
    if (image_files_.size() < model_.images.size()) image_files_.resize(model_.images.size());
    if (image_files_[ii]) return image_files_[ii];
    const tinygltf::Image& im = model_.images[ii];
    const std::string path = "/images/" + std::to_string(i);
    if (!im.mimeType.empty() && im.mimeType != "image/png" && im.mimeType != "image/jpeg")
      fail(path + "/mimeType", "'" + clip(im.mimeType, 40) + "' is not supported (image/png and image/jpeg are)");
    auto bytes = std::make_shared<std::vector<std::uint8_t>>();
    if (im.bufferView >= 0) {
      if (im.bufferView >= static_cast<int>(model_.bufferViews.size()))
        fail(path + "/bufferView", "index " + std::to_string(im.bufferView) + " out of range");
      const tinygltf::BufferView& bv = model_.bufferViews[static_cast<std::size_t>(im.bufferView)];
      const std::string vpath = "/bufferViews/" + std::to_string(im.bufferView);
      if (bv.buffer < 0 || bv.buffer >= static_cast<int>(model_.buffers.size()))
        fail(vpath + "/buffer", "index " + std::to_string(bv.buffer) + " out of range");
      const std::vector<unsigned char>& data = model_.buffers[static_cast<std::size_t>(bv.buffer)].data;
      const std::uint64_t size = data.size(), off = bv.byteOffset, len = bv.byteLength;
      if (len > size || off > size - len)
        fail(vpath, "byteOffset " + std::to_string(off) + " + byteLength " + std::to_string(len) + " exceeds buffer " +
                        std::to_string(bv.buffer) + " (" + std::to_string(size) + " bytes)");
      bytes->assign(data.begin() + static_cast<std::ptrdiff_t>(off), data.begin() + static_cast<std::ptrdiff_t>(off + len));
    } else if (!im.uri.empty()) {  // not a data: URI (tinygltf keeps only those it could not load)
      if (!resources_) fail(path + "/uri", "external URI '" + clip(im.uri) + "' refused (only embedded images are read)");
      std::string name;
      if (!percent_decode(im.uri, &name)) fail(path + "/uri", "'" + clip(im.uri) + "' is not a valid URI");
      try {
        *bytes = resources_(name);
      } catch (const MeshError& e) {
        fail(path + "/uri", e.problem());
      }
    } else {
      if (ii < images_.data_uri.size()) *bytes = images_.data_uri[ii];
    }
    if (bytes->empty()) fail(path, "the image has no bytes");
    image_files_[ii] = std::move(bytes);
    return image_files_[ii];
  }

 protected:
  const tinygltf::Model& model_;
  const char* fmt_;
  const Limits& limits_;
  const ImageSink& images_;
  const MeshResources& resources_;
  std::vector<std::pair<int, std::string>> roots_;
  std::vector<char> visited_;
  std::vector<std::shared_ptr<const Texture>> textures_;                     // by texture index, once made
  std::vector<std::shared_ptr<const std::vector<std::uint8_t>>> image_files_;  // by image index, once read
  std::uint64_t texels_ = 0;                                                  // level 0 of every texture made
};

// import_gltf: every TRIANGLES primitive of every node, transformed to the scene root, in one mesh.
class Importer : ModelReader {
 public:
  using ModelReader::ModelReader;

  Mesh run() {
    walk_scene([&](const tinygltf::Node& node, const glm::dmat4& world, const std::string& path) {
      if (const tinygltf::Mesh* mesh = node_mesh(node, path))
        for (std::size_t p = 0; p < mesh->primitives.size(); ++p)
          add_primitive(mesh->primitives[p], world,
                        "/meshes/" + std::to_string(node.mesh) + "/primitives/" + std::to_string(p));
    });
    add_materials();
    return std::move(out_);
  }

 private:
  void add_primitive(const tinygltf::Primitive& prim, const glm::dmat4& world, const std::string& path) {
    if (!is_triangles(prim)) return;
    if (prim.material < -1 || prim.material >= static_cast<int>(model_.materials.size()))
      fail(path + "/material", "material index " + std::to_string(prim.material) + " out of range");
    std::string ppath;
    Mesh part = read_primitive(prim, path, limits_.max_vertices - out_.vertex_count(),
                               limits_.max_triangles - out_.triangle_count(), &ppath);
    const std::size_t count = part.vertex_count();
    const bool has_normals = !part.normals.empty();
    // Positions: model -> scene root, checked before narrowing to float.
    const double bound = std::min(limits_.max_abs_coordinate, static_cast<double>(std::numeric_limits<float>::max()));
    for (std::size_t i = 0; i < count; ++i) {
      glm::dvec4 p(part.positions[3 * i], part.positions[3 * i + 1], part.positions[3 * i + 2], 1.0);
      p = world * p;
      for (int k = 0; k < 3; ++k) {
        if (!std::isfinite(p[k]) || std::fabs(p[k]) > bound)
          fail(ppath, "element " + std::to_string(i) + ": transformed coordinate is not finite or over the limit");
        part.positions[3 * i + static_cast<std::size_t>(k)] = static_cast<float>(p[k]);
      }
    }
    // Normals: by the inverse-transpose of the linear part; a singular transform drops them.
    const glm::dmat3 lin(world);
    const double det = glm::determinant(lin);
    if (has_normals && det != 0 && std::isfinite(det)) {
      const glm::dmat3 nmat = glm::transpose(glm::inverse(lin));
      for (std::size_t i = 0; i < count; ++i) {
        const glm::dvec3 n0(part.normals[3 * i], part.normals[3 * i + 1], part.normals[3 * i + 2]);
        glm::dvec3 n = nmat * n0;
        const double len = glm::length(n);
        n = (len > 0 && std::isfinite(len)) ? n / len : glm::dvec3(0.0);  // zero: replaced by the smooth normal
        for (int k = 0; k < 3; ++k) part.normals[3 * i + static_cast<std::size_t>(k)] = static_cast<float>(n[k]);
      }
    } else {
      part.normals.clear();
    }
    // A mirroring transform (det < 0) makes the file's clockwise order the front: restore CCW.
    if (det < 0)
      for (std::size_t t = 0; t + 2 < part.indices.size(); t += 3) std::swap(part.indices[t + 1], part.indices[t + 2]);
    if (part.normals.empty()) compute_smooth_normals(part);
    // Append to the output mesh.
    // Colours: once any primitive has them, the merged mesh has them for every vertex (white, i.e.
    // kd unchanged, for primitives without COLOR_0).
    const auto base = static_cast<std::uint32_t>(out_.vertex_count());
    if (part.has_colors() && !colored_) {
      out_.colors.assign(out_.positions.size(), 1.0f);
      colored_ = true;
    }
    if (colored_) {
      if (part.has_colors()) out_.colors.insert(out_.colors.end(), part.colors.begin(), part.colors.end());
      else out_.colors.insert(out_.colors.end(), part.positions.size(), 1.0f);
    }
    // UVs the same way: (0, 0) for the vertices of primitives without TEXCOORD_0.
    if (part.has_uvs() && !textured_) {
      out_.uvs.assign(2 * out_.vertex_count(), 0.0f);
      textured_ = true;
    }
    if (textured_) {
      if (part.has_uvs()) out_.uvs.insert(out_.uvs.end(), part.uvs.begin(), part.uvs.end());
      else out_.uvs.insert(out_.uvs.end(), 2 * count, 0.0f);
    }
    out_.positions.insert(out_.positions.end(), part.positions.begin(), part.positions.end());
    out_.normals.insert(out_.normals.end(), part.normals.begin(), part.normals.end());
    for (std::uint32_t i : part.indices) out_.indices.push_back(base + i);
    // The triangles' material: (glTF material, whether this primitive has TEXCOORD_0), -1 for none.
    const int key = prim.material < 0 ? -1 : 2 * prim.material + (part.has_uvs() ? 1 : 0);
    triangle_keys_.insert(triangle_keys_.end(), part.triangle_count(), key);
  }

  // Mesh::materials once every primitive is in, when some primitive names a material: the Phong
  // terms of phong_from_gltf, its baseColorTexture with sampler and KHR_texture_transform; a primitive
  // without TEXCOORD_0 gets its material without the texture; one without a material, white.
  void add_materials() {
    bool any = false;
    for (int k : triangle_keys_) any = any || k >= 0;
    if (!any) return;
    std::map<int, std::uint32_t> index;  // key -> Mesh::materials index
    std::map<int, GltfAsset::Material> read;
    out_.triangle_materials.reserve(triangle_keys_.size());
    for (int key : triangle_keys_) {
      auto [it, fresh] = index.emplace(key, static_cast<std::uint32_t>(out_.materials.size()));
      if (fresh) {
        if (out_.materials.size() >= static_cast<std::size_t>(limits_.max_materials))
          throw CostError(std::string(fmt_) + ": the mesh uses more than " + std::to_string(limits_.max_materials) +
                          " materials (max_materials)");
        MeshMaterial mm;
        if (key >= 0) {
          const int g = key / 2;
          auto r = read.find(g);
          if (r == read.end()) r = read.emplace(g, material(static_cast<std::size_t>(g))).first;
          const GltfAsset::Material& m = r->second;
          mm.name = m.name;
          // Every Phong term as a glTF scene maps it (phong_from_gltf), so a file looks the same as a
          // scene and as an uploaded mesh, and doubleSided.
          const GltfPhong p = phong_from_gltf(m);
          auto rgb = [](const glm::dvec3& v) {
            return MeshMaterial::Rgb{static_cast<float>(v.x), static_cast<float>(v.y), static_cast<float>(v.z)};
          };
          const MeshMaterial::Rgb kd = rgb(p.kd);
          std::copy(kd.begin(), kd.end(), mm.kd);
          mm.ka = rgb(p.ka);
          mm.ks = rgb(p.ks);
          mm.emission = rgb(p.emission);
          mm.shininess = static_cast<float>(p.shininess);
          mm.double_sided = m.double_sided;
          // Unlit: the colour is emission, which is untextured (as for a glTF scene): no texture.
          if (key % 2 == 1 && m.base_color_map && !m.unlit) {
            mm.kd_texture = m.base_color_map;
            mm.kd_texture_file = m.base_color_file;
            mm.transform = m.base_color_transform;
            const std::string w = textured_metal_warning(m, "/materials/" + std::to_string(g));
            if (!w.empty()) out_.warnings.push_back(w);
          }
        }
        out_.materials.push_back(std::move(mm));
      }
      out_.triangle_materials.push_back(it->second);
    }
  }

  Mesh out_;
  bool colored_ = false;   // some primitive so far had COLOR_0
  bool textured_ = false;  // some primitive so far had TEXCOORD_0
  std::vector<int> triangle_keys_;  // per triangle of out_: 2 * material + has TEXCOORD_0, or -1
};

// import_gltf_asset: the file as a scene description (gltf_asset.h). Each glTF mesh's primitives are
// read once in model space however many nodes instance it.
class AssetReader : ModelReader {
 public:
  using ModelReader::ModelReader;

  GltfAsset run() {
    read_materials();
    read_cameras();
    read_lights();
    out_.meshes.resize(model_.meshes.size());
    std::vector<char> mesh_read(model_.meshes.size(), 0);
    std::uint64_t vertices = 0;
    walk_scene([&](const tinygltf::Node& node, const glm::dmat4& world, const std::string& path) {
      if (const tinygltf::Mesh* mesh = node_mesh(node, path)) {
        const auto m = static_cast<std::size_t>(node.mesh);
        if (!mesh_read[m]) {
          mesh_read[m] = 1;
          read_mesh(*mesh, node.mesh, &vertices);
        }
        for (const auto& prim : out_.meshes[m]) out_.triangles += prim.mesh->triangle_count();
        out_.mesh_instances.push_back({node.mesh, world, path});
      }
      if (node.camera != -1) {
        if (node.camera < 0 || node.camera >= static_cast<int>(out_.cameras.size()))
          fail(path + "/camera", "camera index " + std::to_string(node.camera) + " out of range");
        out_.camera_instances.push_back({node.camera, world, path});
      }
      if (const auto it = node.extensions.find("KHR_lights_punctual"); it != node.extensions.end()) {
        const std::string lp = path + "/extensions/KHR_lights_punctual/light";
        if (!it->second.IsObject() || !it->second.Has("light") || !it->second.Get("light").IsNumber())
          fail(lp, "required (a light index)");
        const double l = it->second.Get("light").GetNumberAsDouble();
        if (!(l >= 0 && l < static_cast<double>(out_.lights.size())) || l != std::floor(l))
          fail(lp, "light index out of range (" + std::to_string(out_.lights.size()) + " lights)");
        out_.light_instances.push_back({static_cast<int>(l), world, path});
      }
    });
    return std::move(out_);
  }

 private:
  void read_materials() {
    for (std::size_t i = 0; i < model_.materials.size(); ++i) out_.materials.push_back(material(i));
  }

  void read_cameras() {
    for (std::size_t i = 0; i < model_.cameras.size(); ++i) {
      const tinygltf::Camera& c = model_.cameras[i];
      const std::string path = "/cameras/" + std::to_string(i);
      GltfAsset::Camera out;
      if (c.type == "perspective") {
        const auto& p = c.perspective;
        out.yfov = p.yfov;
        out.aspect = p.aspectRatio;
        out.znear = p.znear;
        out.zfar = p.zfar;
        if (!(p.yfov > 0 && p.yfov < 3.14159265358979)) fail(path + "/perspective/yfov", "must be within (0, pi)");
        if (!(p.aspectRatio >= 0) || !std::isfinite(p.aspectRatio)) fail(path + "/perspective/aspectRatio", "must be > 0");
        if (!(p.znear > 0) || !std::isfinite(p.znear)) fail(path + "/perspective/znear", "must be > 0");
        if (p.zfar != 0 && !(p.zfar > p.znear && std::isfinite(p.zfar)))
          fail(path + "/perspective/zfar", "must be greater than znear");
      } else if (c.type == "orthographic") {
        const auto& o = c.orthographic;
        out.perspective = false;
        out.xmag = o.xmag;
        out.ymag = o.ymag;
        out.znear = o.znear;
        out.zfar = o.zfar;
        if (!(o.xmag != 0 && std::isfinite(o.xmag))) fail(path + "/orthographic/xmag", "must be a non-zero number");
        if (!(o.ymag != 0 && std::isfinite(o.ymag))) fail(path + "/orthographic/ymag", "must be a non-zero number");
        if (!(o.znear >= 0) || !std::isfinite(o.znear)) fail(path + "/orthographic/znear", "must be >= 0");
        if (!(o.zfar > o.znear) || !std::isfinite(o.zfar)) fail(path + "/orthographic/zfar", "must be greater than znear");
      } else {
        fail(path + "/type", "must be perspective or orthographic");
      }
      out_.cameras.push_back(out);
    }
  }

  void read_lights() {
    for (std::size_t i = 0; i < model_.lights.size(); ++i) {
      const tinygltf::Light& l = model_.lights[i];
      const std::string path = "/extensions/KHR_lights_punctual/lights/" + std::to_string(i);
      GltfAsset::Light out;
      if (l.type == "directional") out.type = GltfAsset::LightType::directional;
      else if (l.type == "point") out.type = GltfAsset::LightType::point;
      else if (l.type == "spot") out.type = GltfAsset::LightType::spot;
      else fail(path + "/type", "must be directional, point or spot");
      if (!l.color.empty() && l.color.size() != 3) fail(path + "/color", "needs 3 numbers");
      for (int k = 0; k < 3; ++k) {
        out.color[k] = number_or(l.color, static_cast<std::size_t>(k), 1.0);
        check_finite(out.color[k], path + "/color/" + std::to_string(k), true);
      }
      out.intensity = l.intensity;
      check_finite(out.intensity, path + "/intensity", true);
      out.range = l.range;
      check_finite(out.range, path + "/range", true);
      out.inner_cone = l.spot.innerConeAngle;
      out.outer_cone = l.spot.outerConeAngle;
      if (out.type == GltfAsset::LightType::spot &&
          !(out.inner_cone >= 0 && out.inner_cone < out.outer_cone && out.outer_cone <= 1.5707963267948966))
        fail(path + "/spot", "needs 0 <= innerConeAngle < outerConeAngle <= pi/2");
      out_.lights.push_back(out);
    }
  }

  void read_mesh(const tinygltf::Mesh& mesh, int index, std::uint64_t* vertices) {
    auto& prims = out_.meshes[static_cast<std::size_t>(index)];
    for (std::size_t p = 0; p < mesh.primitives.size(); ++p) {
      const tinygltf::Primitive& prim = mesh.primitives[p];
      const std::string path = "/meshes/" + std::to_string(index) + "/primitives/" + std::to_string(p);
      if (!is_triangles(prim)) {
        static const char* kModes[] = {"POINTS", "LINES", "LINE_LOOP", "LINE_STRIP", "TRIANGLES", "TRIANGLE_STRIP",
                                       "TRIANGLE_FAN"};
        const std::string mode = prim.mode >= 0 && prim.mode <= 6 ? kModes[prim.mode] : std::to_string(prim.mode);
        out_.skipped.push_back(path + ": mode " + mode + " skipped (only TRIANGLES are drawn)");
        continue;
      }
      if (prim.material < -1 || prim.material >= static_cast<int>(out_.materials.size()))
        fail(path + "/material", "material index " + std::to_string(prim.material) + " out of range");
      std::string ppath;
      const std::uint64_t room_v = limits_.max_vertices > *vertices ? limits_.max_vertices - *vertices : 0;
      auto part = std::make_shared<Mesh>(read_primitive(prim, path, room_v, limits_.max_triangles, &ppath));
      *vertices += part->vertex_count();
      finish_mesh(*part, !part->normals.empty(), fmt_, limits_);
      prims.push_back({std::move(part), prim.material, path});
    }
  }

  GltfAsset out_;
};

// 1-based line of byte offset `off` in `text`.
std::size_t line_of(std::span<const std::uint8_t> text, std::size_t off) {
  std::size_t line = 1;
  for (std::size_t i = 0; i < off && i < text.size(); ++i) line += text[i] == '\n';
  return line;
}

// Parses the JSON once with a depth bound and refuses external buffer/image URIs before tinygltf runs.
// Image URIs: data: URIs of PNG or JPEG (or octet-stream) only; other URIs name files, refused
// unless `external_images` (the CLI, which reads them through its MeshResources), as are buffer URIs
// that are not data: URIs; those are listed in *buffer_files (tinygltf's form -> the file name, see
// BufferFiles). Two buffer URIs that tinygltf would take for one name but that name two files are
// refused (it could not be told which file it asks for).
void precheck_json(std::span<const std::uint8_t> json, bool binary, std::size_t json_offset, const char* fmt,
                   bool external_images, std::map<std::string, std::string>* buffer_files) {
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(
        json.begin(), json.end(),
        [&](int depth, nlohmann::json::parse_event_t, nlohmann::json&) {
          if (depth > kMaxJsonDepth)
            throw MeshError(fmt, "", "JSON nesting deeper than " + std::to_string(kMaxJsonDepth) + " levels");
          return true;
        },
        true, false);
  } catch (const nlohmann::json::parse_error& e) {
    const std::size_t at = e.byte > 0 ? e.byte - 1 : 0;
    const std::string where = binary ? "byte " + std::to_string(json_offset + at) : "line " + std::to_string(line_of(json, at));
    std::string msg = e.what();
    if (const std::size_t p = msg.find("syntax error"); p != std::string::npos) msg = msg.substr(p);
    throw MeshError(fmt, where, "invalid JSON: " + clip(msg, 160));
  } catch (const nlohmann::json::exception& e) {  // e.g. out_of_range 406: a number too large for a double
    std::string msg = e.what();
    if (const std::size_t p = msg.find("] "); p != std::string::npos) msg = msg.substr(p + 2);
    throw MeshError(fmt, "", "invalid JSON: " + clip(msg, 160));
  }
  if (!doc.is_object()) throw MeshError(fmt, "", "the JSON root is not an object");
  // glTF 1.0 (asset.version "1.x", or the dictionaries 1.0 used where 2.0 has arrays) is refused by name.
  if (const auto a = doc.find("asset"); a != doc.end() && a->is_object())
    if (const auto v = a->find("version"); v != a->end() && v->is_string() &&
                                           v->get_ref<const std::string&>().rfind("2.", 0) != 0)
      throw MeshError(fmt, "/asset/version",
                      "glTF " + clip(v->get<std::string>(), 16) + " is not supported (only glTF 2.0; convert the file)");
  for (const char* key : {"meshes", "nodes", "accessors", "buffers"})
    if (const auto it = doc.find(key); it != doc.end() && it->is_object())
      throw MeshError(fmt, std::string("/") + key,
                      "an object where glTF 2.0 has an array: this looks like glTF 1.0, which is not supported");
  for (const char* key : {"buffers", "images"}) {
    const auto it = doc.find(key);
    if (it == doc.end() || !it->is_array()) continue;
    for (std::size_t i = 0; i < it->size(); ++i) {
      const auto& item = (*it)[i];
      if (!item.is_object()) continue;
      const auto u = item.find("uri");
      if (u == item.end()) continue;
      const std::string where = std::string("/") + key + "/" + std::to_string(i) + "/uri";
      if (!u->is_string()) throw MeshError(fmt, where, "uri must be a string");
      const std::string& uri = u->get_ref<const std::string&>();
      const bool image = std::string_view(key) == "images";
      if (uri.rfind("data:", 0) != 0) {
        if (image && external_images) continue;
        if (!image && external_images) {  // a buffer file next to the glTF (the CLI)
          std::string name, asked;
          if (!percent_decode(uri, &name) || !percent_decode(uri, &asked, true))
            throw MeshError(fmt, where, "'" + clip(uri) + "' is not a valid URI");
          if (const auto [at, fresh] = buffer_files->emplace(asked, name); !fresh && at->second != name)
            throw MeshError(fmt, where,
                            "'" + clip(uri) + "' names the file '" + clip(name) + "', another buffer the file '" +
                                clip(at->second) + "', which the glTF parser cannot tell apart (rename one of the files)");
          continue;
        }
        throw MeshError(fmt, where,
                        "external URI '" + clip(uri) + "' refused (only embedded data: URIs are read" +
                            (image ? std::string("; image files only by the CLI, next to the glTF)")
                                   : std::string("; buffer files only by the CLI, next to the glTF)")));
      }
      if (image && uri.rfind("data:image/png;base64,", 0) != 0 && uri.rfind("data:image/jpeg;base64,", 0) != 0 &&
          uri.rfind("data:application/octet-stream;base64,", 0) != 0)
        throw MeshError(fmt, where,
                        "'" + clip(uri, 40) + "': only base64 data: URIs of image/png or image/jpeg are read");
    }
  }
  // An image's bufferView must lie inside its buffer's byteLength (tinygltf hands the image callback a
  // pointer into the buffer without checking).
  const auto images = doc.find("images"), views = doc.find("bufferViews"), buffers = doc.find("buffers");
  if (images != doc.end() && images->is_array())
    for (std::size_t i = 0; i < images->size(); ++i) {
      const auto& im = (*images)[i];
      if (!im.is_object() || !im.contains("bufferView")) continue;
      const std::string where = "/images/" + std::to_string(i) + "/bufferView";
      const auto& bv = im["bufferView"];
      if (!bv.is_number_unsigned() || views == doc.end() || !views->is_array() || bv.get<std::uint64_t>() >= views->size())
        throw MeshError(fmt, where, "must be the index of a bufferView");
      const auto& v = (*views)[bv.get<std::size_t>()];
      const std::string vwhere = "/bufferViews/" + std::to_string(bv.get<std::size_t>());
      if (!v.is_object() || !v.contains("buffer") || !v["buffer"].is_number_unsigned() || buffers == doc.end() ||
          !buffers->is_array() || v["buffer"].get<std::uint64_t>() >= buffers->size())
        throw MeshError(fmt, vwhere + "/buffer", "must be the index of a buffer");
      const auto& b = (*buffers)[v["buffer"].get<std::size_t>()];
      auto count = [](const nlohmann::json& o, const char* k) -> std::uint64_t {
        const auto it = o.find(k);
        return it != o.end() && it->is_number_unsigned() ? it->get<std::uint64_t>() : 0;
      };
      const std::uint64_t size = b.is_object() ? count(b, "byteLength") : 0, off = count(v, "byteOffset"),
                          len = count(v, "byteLength");
      if (len > size || off > size - len)
        throw MeshError(fmt, vwhere, "byteOffset " + std::to_string(off) + " + byteLength " + std::to_string(len) +
                                         " exceeds its buffer's byteLength " + std::to_string(size));
    }
}

}  // namespace

namespace {

// The container and JSON checks, then tinygltf's parse into `model` (images left undecoded; the
// bytes of data: URI images in `images`). With a reader, image and buffer URIs may name files.
void load_model(std::span<const std::uint8_t> bytes, bool binary, const Limits& limits, const char* fmt,
                const MeshResources& resources, tinygltf::Model& model, ImageSink& images) {
  const bool external_images = bool(resources);
  if (bytes.size() > limits.max_mesh_bytes)
    throw MeshError(fmt, "", "file is " + std::to_string(bytes.size()) + " bytes, over the limit of " +
                                 std::to_string(limits.max_mesh_bytes));
  if (bytes.size() > std::numeric_limits<unsigned int>::max())
    throw MeshError(fmt, "", "file of 4 GiB or more");
  std::span<const std::uint8_t> json = bytes;
  std::size_t glb_length = bytes.size();
  if (binary) {
    // GLB container: 12-byte header, then chunks of (uint32 length, uint32 type, data).
    if (bytes.size() < 20) throw MeshError(fmt, "byte 0", "file too short for a GLB header (" + std::to_string(bytes.size()) + " bytes)");
    if (std::memcmp(bytes.data(), "glTF", 4) != 0) throw MeshError(fmt, "byte 0", "missing 'glTF' magic (not a GLB file)");
    const std::uint32_t version = le32(&bytes[4]), length = le32(&bytes[8]);
    if (version != 2) throw MeshError(fmt, "byte 4", "unsupported GLB version " + std::to_string(version));
    if (length > bytes.size() || length < 20)
      throw MeshError(fmt, "byte 8", "GLB length " + std::to_string(length) + " does not fit the file (" +
                                         std::to_string(bytes.size()) + " bytes)");
    const std::uint64_t json_len = le32(&bytes[12]);
    if (le32(&bytes[16]) != 0x4E4F534Au) throw MeshError(fmt, "byte 16", "first chunk is not JSON");
    if (20 + json_len > length)
      throw MeshError(fmt, "byte 12", "JSON chunk of " + std::to_string(json_len) + " bytes runs past the GLB length");
    const std::uint64_t bin_at = 20 + json_len;
    if (bin_at + 8 <= length) {
      const std::uint64_t bin_len = le32(&bytes[bin_at]);
      if (bin_at + 8 + bin_len > length)
        throw MeshError(fmt, "byte " + std::to_string(bin_at),
                        "BIN chunk of " + std::to_string(bin_len) + " bytes runs past the GLB length");
    } else if (bin_at != length) {
      throw MeshError(fmt, "byte " + std::to_string(bin_at), "truncated chunk header");
    }
    json = bytes.subspan(20, static_cast<std::size_t>(json_len));
    glb_length = length;
  }
  BufferFiles buffers{&resources, {}};
  precheck_json(json, binary, 20, fmt, external_images, &buffers.names);

  tinygltf::TinyGLTF loader;
  if (buffers.names.empty())
    loader.SetFsCallbacks({&no_file_exists, &no_expand, &no_read, &no_write, nullptr});
  else
    loader.SetFsCallbacks({&buffer_exists, &no_expand, &read_buffer, &no_write, &buffers});
  loader.SetImageLoader(&keep_image, &images);
  std::string err, warn;
  const bool ok =
      binary ? loader.LoadBinaryFromMemory(&model, &err, &warn, bytes.data(), static_cast<unsigned int>(glb_length), "")
             : loader.LoadASCIIFromString(&model, &err, &warn, reinterpret_cast<const char*>(bytes.data()),
                                          static_cast<unsigned int>(bytes.size()), "");
  if (!ok) {
    while (!err.empty() && (err.back() == '\n' || err.back() == ' ')) err.pop_back();
    for (char& c : err)
      if (c == '\n') c = ';';
    throw MeshError(fmt, "", "rejected by the glTF parser: " + clip(err.empty() ? std::string("unknown error") : err, 300));
  }
}

}  // namespace

GltfPhong phong_from_gltf(const GltfAsset::Material& g) {
  constexpr double kMinShininess = 1, kMaxShininess = 4096;
  constexpr double kDielectricF0 = 0.04;  // glTF's specular reflectance of a non-metal at normal incidence
  GltfPhong m;
  const glm::dvec3 base(g.base_color);
  m.emission = g.emissive;
  if (g.unlit) {  // KHR_materials_unlit: the base colour is the colour, whatever the lights
    m.emission += base;
    return m;  // ka = kd = ks = 0
  }
  m.kd = base * (1.0 - g.metallic);                              // metals have no diffuse term
  m.ka = m.kd;                                                   // ambient light is reflected like diffuse
  m.ks = glm::mix(glm::dvec3(kDielectricF0), base, g.metallic);  // F0: 0.04 for dielectrics, base for metals
  const double alpha = g.roughness * g.roughness;                // glTF's alpha = roughness^2
  const double n = alpha > 0 ? 2.0 / (alpha * alpha) - 2.0 : kMaxShininess;  // Blinn-Phong exponent of that lobe
  m.shininess = std::clamp(n, kMinShininess, kMaxShininess);
  return m;
}

std::string textured_metal_warning(const GltfAsset::Material& g, const std::string& path) {
  if (!g.base_color_map || g.unlit || !(g.metallic > 0)) return "";
  char m[32];
  std::snprintf(m, sizeof m, "%g", g.metallic);
  const std::string shows = g.metallic >= 1 ? std::string("does not show")
                                            : "shows at " + std::to_string(std::lround(100 * (1 - g.metallic))) + " %";
  return path + ": metallicFactor " + m + (g.metallic >= 1 ? " (glTF's default where a file gives none)" : "") +
         " with a baseColorTexture: the Phong mapping draws a metal's base colour as untextured specular and the "
         "texture only in kd = baseColorFactor x (1 - metallic), so the texture " + shows +
         " (docs/scene.md, glTF textures)";
}

Mesh import_gltf(std::span<const std::uint8_t> bytes, bool binary, const Limits& limits) {
  return import_gltf(bytes, binary, limits, MeshResources{});
}

Mesh import_gltf(std::span<const std::uint8_t> bytes, bool binary, const Limits& limits, const MeshResources& resources) {
  const char* fmt = binary ? "glb" : "gltf";
  tinygltf::Model model;
  ImageSink images;
  load_model(bytes, binary, limits, fmt, resources, model, images);
  Mesh m = Importer(model, fmt, limits, images, resources).run();
  finish_mesh(m, true, fmt, limits);
  return m;
}

GltfAsset import_gltf_asset(std::span<const std::uint8_t> bytes, bool binary, const Limits& limits,
                            const MeshResources& resources) {
  const char* fmt = binary ? "glb" : "gltf";
  tinygltf::Model model;
  ImageSink images;
  load_model(bytes, binary, limits, fmt, resources, model, images);
  return AssetReader(model, fmt, limits, images, resources).run();
}

}  // namespace clshade
