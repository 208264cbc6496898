// A glTF 2.0 document builder for tests: unit boxes (make_box) and textured quads in one embedded
// buffer, nodes, cameras, KHR_lights_punctual lights, images (PNGs encoded by libpng through
// encode_png), textures, samplers; written as .gltf text with a data: URI, or as a GLB.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "render/image/preview.h"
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
  // A quad x, y in [-1, 1] at z = 0 facing +z (two triangles), TEXCOORD_0 (0, 0) at (-1, 1) and
  // (1, 1) at (1, -1), i.e. u = (x + 1) / 2, v = (1 - y) / 2: float (5126), or normalized unsigned byte
  // (5121) / short (5123); uv_component 0: no TEXCOORD_0.
  int quad_mesh(int material = -1, int uv_component = 5126) {
    const float pos[] = {-1, 1, 0, 1, 1, 0, 1, -1, 0, -1, -1, 0};
    const float nrm[] = {0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 1};
    const float uv[] = {0, 0, 1, 0, 1, 1, 0, 1};
    const std::uint16_t idx[] = {0, 3, 2, 0, 2, 1};
    json attrs = {{"POSITION", accessor(view(pos, sizeof pos), 5126, 4, "VEC3")},
                  {"NORMAL", accessor(view(nrm, sizeof nrm), 5126, 4, "VEC3")}};
    if (uv_component == 5126) {
      attrs["TEXCOORD_0"] = accessor(view(uv, sizeof uv), 5126, 4, "VEC2");
    } else if (uv_component == 5121 || uv_component == 5123) {
      Bytes q;
      for (float f : uv) {
        if (uv_component == 5121) q.push_back(f > 0 ? 255 : 0);
        else for (int k = 0; k < 2; ++k) q.push_back(f > 0 ? 255 : 0);
      }
      attrs["TEXCOORD_0"] = accessor(view(q.data(), q.size()), uv_component, 4, "VEC2");
      doc["accessors"].back()["normalized"] = true;
    }
    json prim = {{"attributes", attrs}, {"indices", accessor(view(idx, sizeof idx), 5123, 6, "SCALAR")}};
    if (material >= 0) prim["material"] = material;
    doc["meshes"].push_back({{"primitives", {prim}}});
    return int(doc["meshes"].size()) - 1;
  }
  // An image held in the buffer (a bufferView), or as a data: URI.
  int image(const Bytes& file, const char* mime = "image/png", bool data_uri = false) {
    json im = data_uri ? json{{"uri", std::string("data:") + mime + ";base64," + base64(file)}}
                       : json{{"bufferView", view(file.data(), file.size())}, {"mimeType", mime}};
    doc["images"].push_back(im);
    return int(doc["images"].size()) - 1;
  }
  int sampler(json s) {
    doc["samplers"].push_back(std::move(s));
    return int(doc["samplers"].size()) - 1;
  }
  int texture(int source, int sampler = -1) {
    json t = {{"source", source}};
    if (sampler >= 0) t["sampler"] = sampler;
    doc["textures"].push_back(t);
    return int(doc["textures"].size()) - 1;
  }
  // A non-metal material with baseColorFactor `factor` and baseColorTexture `texture` (-1: none);
  // `info` adds keys to its textureInfo (texCoord, extensions).
  int material(int texture, json factor = {1, 1, 1, 1}, json info = json::object()) {
    json pbr = {{"baseColorFactor", factor}, {"metallicFactor", 0}};
    if (texture >= 0) {
      info["index"] = texture;
      pbr["baseColorTexture"] = info;
    }
    doc["materials"].push_back({{"pbrMetallicRoughness", pbr}});
    return int(doc["materials"].size()) - 1;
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
  // The same document as a GLB: JSON chunk, then the buffer as the BIN chunk.
  Bytes glb() const {
    json d = doc;
    d["buffers"] = {{{"byteLength", bin.size()}}};
    std::string js = d.dump();
    while (js.size() % 4) js += ' ';
    Bytes b = bin;
    while (b.size() % 4) b.push_back(0);
    Bytes out;
    auto u32 = [&out](std::size_t v) {
      for (int k = 0; k < 4; ++k) out.push_back(static_cast<std::uint8_t>(v >> (8 * k)));
    };
    out = {'g', 'l', 'T', 'F'};
    u32(2);
    u32(12 + 8 + js.size() + 8 + b.size());
    u32(js.size());
    u32(0x4E4F534Au);
    out.insert(out.end(), js.begin(), js.end());
    u32(b.size());
    u32(0x004E4942u);
    out.insert(out.end(), b.begin(), b.end());
    return out;
  }
};

// The 4x4 test image: texel (x, y) (row 0 at the top) is sRGB (20 + 70 x, 10 + 80 y, 250 - 35 (x + y)),
// alpha 255; as an 8-bit RGBA PNG.
inline std::uint8_t texel_4x4(int x, int y, int c) {
  const int v[3] = {20 + 70 * x, 10 + 80 * y, 250 - 35 * (x + y)};
  return c == 3 ? 255 : static_cast<std::uint8_t>(v[c]);
}
inline Bytes png_4x4() {
  Rgba8Image img;
  img.width = img.height = 4;
  for (int y = 0; y < 4; ++y)
    for (int x = 0; x < 4; ++x)
      for (int c = 0; c < 4; ++c) img.pixels.push_back(texel_4x4(x, y, c));
  return encode_png(img, false);
}

}  // namespace clshade::testing_gltf
