// Every limit the parser, the importers and the renderers enforce, with its default.
// Documented in README.md ("Limits"); the server exposes each as a flag.
#pragma once
#include <cstdint>

namespace clshade {

// The contract's bound on an image's width and height (docs/scene.md); --max-image-side can only lower
// it. The OpenCL backend's own bound, cl_layout::kMaxImageSide, is asserted to be at least this.
inline constexpr int kImageSideBound = 16384;

struct Limits {
  // Scene JSON.
  int max_json_depth = 32;             // nesting depth of arrays/objects
  std::uint64_t max_json_bytes = 256ull << 20;  // request body size
  int max_image_side = kImageSideBound;  // width, height
  std::uint64_t max_pixels_per_request = 64ull << 20;  // width*height*frames
  int max_lights = 256;                // contract default
  int max_objects = 1024;
  int max_cameras = 1024;
  int max_materials = 1024;
  int max_rigs = 256;                  // light rigs of one relight request (POST /v1/shade "rigs")
  // Meshes (per mesh and per scene).
  std::uint64_t max_mesh_bytes = 512ull << 20;   // bytes of one mesh file
  std::uint64_t max_vertices = 16ull << 20;      // per mesh
  std::uint64_t max_triangles = 16ull << 20;     // per mesh
  std::uint64_t max_scene_triangles = 32ull << 20;  // summed over objects
  // Textures (render/image/texture.h): 8 bytes a texel on the host and the device, mips add a third.
  int max_texture_side = 8192;                       // width, height of one texture image (422 above)
  std::uint64_t max_scene_texels = 32ull << 20;      // level-0 texels of a scene's textures, summed (422)
  std::uint64_t max_texture_decoded_bytes = 256ull << 20;  // one image's decoded samples (decoders, 422)
  // Magnitude bound for every real number in a request or mesh: keeps float products finite.
  double max_abs_coordinate = 1e18;
};

}  // namespace clshade
