// Files a mesh file names (an OBJ's mtllib, an MTL's map_Kd, a glTF's image URIs) and the importers that read them: the
// CLI passes folder_resources (confined to the mesh file's folder); the server passes nothing, so its
// importers never open a file (a server never reads a path from a request).
#pragma once
#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include "render/limits.h"
#include "render/mesh/mesh.h"

namespace clshade {

// Reads a file that a mesh file names, `name` as written there. Returns its bytes, or throws
// MeshError("", "", problem) for a missing, unreadable, oversized or refused file.
using MeshResources = std::function<std::vector<std::uint8_t>(const std::string& name)>;

// The reader for a mesh file at `mesh_path`: names are relative to its folder and must stay inside it
// after every symlink is resolved (an absolute path, "../x", or a link out of the folder is refused,
// naming the path); at most max_bytes per file.
MeshResources folder_resources(const std::string& mesh_path, std::uint64_t max_bytes);

// import_obj / import_mesh (mesh.h) with a reader: OBJ mtllib files are read and usemtl groups become
// Mesh::materials (Kd; map_Kd decoded with decode_image and made a texture, sRGB). An empty reader is
// the plain import (mtllib and usemtl ignored). Other formats ignore the reader. load_mesh_file
// (mesh.h) imports with folder_resources(path, ...).
Mesh import_obj(std::span<const std::uint8_t> bytes, const Limits& limits, const MeshResources& resources);
// import_gltf (mesh.h) with a reader: image and buffer URIs that are not data: URIs are read through
// it (percent-decoded, relative to the glTF's folder); an empty reader refuses them.
Mesh import_gltf(std::span<const std::uint8_t> bytes, bool binary, const Limits& limits, const MeshResources& resources);
Mesh import_mesh(std::span<const std::uint8_t> bytes, MeshFormat format, const Limits& limits,
                 const MeshResources& resources);

}  // namespace clshade
