// The stored form of a validated mesh ("CLSM"), shared by the server's store and its workers:
// counts, flags, positions, normals, [vertex colours], [uvs], indices, in host byte order.
#pragma once
#include <string>
#include <string_view>

#include "render/limits.h"
#include "render/mesh/mesh.h"

namespace clshade {

// Version 3 (flags: bit 0 colours, bit 1 uvs). Readers also take v1 (no flags) and v2 (no uvs).
std::string serialize_mesh(const Mesh& mesh);
// Reads it back and re-validates every invariant; throws MeshError("stored mesh", ...).
Mesh deserialize_mesh(std::string_view bytes, const Limits& limits);

}  // namespace clshade
