// libFuzzer target for import_stl (render/mesh/stl.cpp). A bad file may only throw MeshError; anything
// else escaping (or a sanitizer report) is a bug. Limits are tightened so every input runs fast.
#include <cstddef>
#include <cstdint>
#include <span>

#include "render/error.h"
#include "render/mesh/mesh.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  clshade::Limits limits;
  limits.max_vertices = 1u << 18;
  limits.max_triangles = 1u << 18;
  try {
    const clshade::Mesh mesh = clshade::import_stl(std::span<const std::uint8_t>(data, size), limits);
    clshade::validate_mesh(mesh, "stl", limits);  // what an importer returns must hold the invariants
  } catch (const clshade::MeshError&) {
  }
  return 0;
}
