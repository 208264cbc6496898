// A glTF 2.0 document builder for tests: unit boxes (make_box) in one embedded buffer, nodes,
// cameras, KHR_lights_punctual lights; written as .gltf text with a data: URI.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "render/mesh/mesh.h"

namespace clshade::testing_gltf {

using json = nlohmann::json;
using Bytes = std::vector<std::uint8_t>;

inline std::string base64(const Bytes& in) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  for (std::size_t i = 0; i < in.size(); i += 3) {
    std::uint32_t v = std::uint32_t(in[i]) << 16;
    if (i + 1 < in.size()) v |= std::uint32_t(in[i + 1]) << 8;
    if (i + 2 < in.size()) v |= in[i + 2];
    out += k[(v >> 18) & 63];
    out += k[(v >> 12) & 63];
    out += i + 1 < in.size() ? k[(v >> 6) & 63] : '=';
    out += i + 2 < in.size() ? k[v & 63] : '=';
  }
  return out;
}

// Builds a glTF document whose meshes are unit boxes (make_box) in one embedded buffer.
struct Builder {
  json doc = {{"asset", {{"version", "2.0"}}}, {"scenes", {{{"nodes", json::array()}}}}, {"nodes", json::array()},
              {"meshes", json::array()}, {"accessors", json::array()}, {"bufferViews", json::array()}};
  Bytes bin;

  int view(const void* data, std::size_t bytes) {
    while (bin.size() % 4) bin.push_back(0);
    const std::size_t at = bin.size();
    const auto* p = static_cast<const std::uint8_t*>(data);
    bin.insert(bin.end(), p, p + bytes);
    doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", at}, {"byteLength", bytes}});
    return int(doc["bufferViews"].size()) - 1;
  }
  int accessor(int bv, int component, std::size_t count, const char* type) {
    doc["accessors"].push_back({{"bufferView", bv}, {"componentType", component}, {"count", count}, {"type", type}});
    return int(doc["accessors"].size()) - 1;
  }
  // A mesh with one box primitive (mode 4 unless given) and an optional material.
  int box_mesh(int material = -1, int mode = 4, float size = 1.0f) {
    const Mesh m = make_box(size, size, size);
    const int pos = accessor(view(m.positions.data(), m.positions.size() * 4), 5126, m.vertex_count(), "VEC3");
    const int nrm = accessor(view(m.normals.data(), m.normals.size() * 4), 5126, m.vertex_count(), "VEC3");
    const int idx = accessor(view(m.indices.data(), m.indices.size() * 4), 5125, m.indices.size(), "SCALAR");
    json prim = {{"attributes", {{"POSITION", pos}, {"NORMAL", nrm}}}, {"indices", idx}, {"mode", mode}};
    if (material >= 0) prim["material"] = material;
    doc["meshes"].push_back({{"primitives", {prim}}});
    return int(doc["meshes"].size()) - 1;
  }
  int node(json n, bool root = true) {
    doc["nodes"].push_back(std::move(n));
    const int i = int(doc["nodes"].size()) - 1;
    if (root) doc["scenes"][0]["nodes"].push_back(i);
    return i;
  }
  int camera(json c) {
    doc["cameras"].push_back(std::move(c));
    return int(doc["cameras"].size()) - 1;
  }
  int light(json l) {
    doc["extensions"]["KHR_lights_punctual"]["lights"].push_back(std::move(l));
    return int(doc["extensions"]["KHR_lights_punctual"]["lights"].size()) - 1;
  }
  Bytes gltf() const {
    json d = doc;
    d["buffers"] = {{{"byteLength", bin.size()}, {"uri", "data:application/octet-stream;base64," + base64(bin)}}};
    const std::string s = d.dump();
    return Bytes(s.begin(), s.end());
  }
};

}  // namespace clshade::testing_gltf
