// A G-buffer: what shading (docs/recipe.md section 9) reads per pixel, wherever it came from (a
// rasterized scene or an uploaded EXR). Planes row 0 at the top; a 3-plane vector holds plane c at
// c * width * height, as in Frame. Knows nothing of the scene model.
#pragma once
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "render/image/frame.h"

namespace clshade {

struct GBuffer {
  int width = 0, height = 0;
  std::vector<std::uint32_t> id;  // object index, kEmptyId where empty (decides coverage)
  std::vector<float> normal;      // 3 planes: unit world normal used for shading
  std::vector<float> position;    // 3 planes: world position
  std::vector<float> z;           // eye depth (optional; passed through to a Z output)
  std::vector<float> albedo;      // 3 planes: per-pixel kd replacing the material's (optional)
  std::vector<float> colour;      // 3 planes: gouraud vertex colour, shading's result as is (optional)
  std::vector<float> uv;          // 2 planes: the mesh's uv (optional; rasterized scenes only, not stored)
  // Per pixel, the index of the material shading uses (optional; rasterized scenes whose objects have
  // material tables, not stored): empty means object id's own material.
  std::vector<std::uint32_t> material;
  // A name for exactly these planes (the store's sha256 of the upload), or empty. A backend may keep
  // a G-buffer with a key on its device between shade_gbuffer calls and skip the upload when the next
  // call brings the same key, so planes must never change under a key (empty: uploaded every call).
  std::string key;

  std::size_t pixel_count() const { return std::size_t(width) * std::size_t(height); }
};

// The G-buffer planes of a rendered frame, as a user would upload them: id, N, P, and Z and albedo
// where the frame has them (empty otherwise); no key.
GBuffer gbuffer_of(const Frame& f);

// The store's ready-to-shade form of an uploaded G-buffer ("CLSG" v1, host byte order): a header
// {magic, version, width, height, flags (1: albedo, 2: z)}, then the planes id, N (3), P (3), Z,
// albedo (3) as stored in GBuffer. Loading it is a copy, not an EXR decode.
std::string serialize_gbuffer(const GBuffer& g);
// Reads it back and re-checks every invariant (header, sizes, sides within max_side, N, P and
// albedo finite, Z finite or +inf); throws GBufferFormatError.
GBuffer deserialize_gbuffer(std::string_view bytes, int max_side);
class GBufferFormatError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace clshade
