// libFuzzer target for import_gltf (render/mesh/gltf.cpp): inputs starting with "glTF" go through the
// GLB path, all others through the .gltf (JSON) path. Only MeshError and CostError (an image or the
// textures over a limit) may escape; limits are tightened so every input runs fast (images included).
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>

#include "render/error.h"
#include "render/mesh/mesh.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  clshade::Limits limits;
  limits.max_vertices = 1u << 18;
  limits.max_triangles = 1u << 18;
  limits.max_texture_side = 256;
  limits.max_texture_decoded_bytes = 1u << 20;
  limits.max_scene_texels = 1u << 18;
  const bool binary = size >= 4 && std::memcmp(data, "glTF", 4) == 0;
  try {
    const clshade::Mesh mesh = clshade::import_gltf(std::span<const std::uint8_t>(data, size), binary, limits);
    clshade::validate_mesh(mesh, binary ? "glb" : "gltf", limits);
  } catch (const clshade::MeshError&) {
  } catch (const clshade::CostError&) {
  }
  return 0;
}
