// The stored form of a validated mesh ("CLSM"), shared by the server's store and its workers:
// counts, flags, positions, normals, [vertex colours], [uvs], indices, [materials with the encoded
// images of their textures], in host byte order.
#pragma once
#include <cstdint>
#include <string>
#include <string_view>

#include "render/limits.h"
#include "render/mesh/mesh.h"

namespace clshade {

// Version 3 (flags: bit 0 colours, bit 1 uvs) for a mesh without materials, version 5 (flags bit 2:
// materials) for one with them: Mesh::materials and triangle_materials, each texture as the encoded
// image (PNG/JPEG) it came from (MeshMaterial::kd_texture_file) with its sampler, colour space and
// transform, and the ka, ks, emission, shininess and double_sided the file gave. Readers also take v1 (no flags),
// v2 (no uvs) and v4 (materials of kd and texture only: a mesh stored before v5 renders as it did;
// docs/api.md says how to pick up the file's other terms). A material with a texture but no image
// file cannot be stored: std::invalid_argument.
std::string serialize_mesh(const Mesh& mesh);
// Reads it back and re-validates every invariant; textures are decoded again (decode_image,
// make_texture: the limits apply). Throws MeshError("stored mesh", ...), CostError (a texture over
// a limit lowered since the mesh was stored).
Mesh deserialize_mesh(std::string_view bytes, const Limits& limits);
// The largest stored mesh the limits allow (what a reader may read before deserialize_mesh refuses it).
std::uint64_t max_stored_mesh_bytes(const Limits& limits);

}  // namespace clshade
