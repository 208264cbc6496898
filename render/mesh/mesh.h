// Triangle meshes: the in-memory form, the importers (OBJ, PLY, STL, glTF/GLB, inline JSON arrays),
// smooth normals, and the shape generator used by samples, tests and benchmarks.
#pragma once
#include <array>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "render/image/texture.h"
#include "render/limits.h"

namespace clshade {

// An indexed triangle mesh in model space. Invariants (established by every importer and by
// validate_mesh): positions.size() == normals.size() == 3 * vertex_count(); colors empty or the same
// length; uvs empty or 2 * vertex_count(); indices.size() % 3 == 0; every index < vertex_count(); every value finite; normals unit
// length (or zero for vertices that belong only to degenerate triangles); colours >= 0.
// A material the mesh file brings (glTF material, OBJ/MTL usemtl): what the importers fill and
// what an object uses when the scene gives it no "material" (docs/scene.md, "Which material an
// object uses"). kd is always given; ka, ks, shininess, emission and double_sided only where the
// file gives them (MTL Ka, Ks, Ns, Ke; every glTF material gives all five), the rest coming from the
// scene's "default".
struct MeshMaterial {
  using Rgb = std::array<float, 3>;
  std::string name;                          // glTF material name / MTL newmtl (for messages)
  float kd[3] = {1.0f, 1.0f, 1.0f};          // glTF baseColorFactor rgb * (1 - metallic) (linear), MTL Kd
  std::optional<Rgb> ka, ks, emission;       // each >= 0 and finite (validate_mesh)
  std::optional<float> shininess;            // >= 0 and finite: the specular exponent
  std::optional<bool> double_sided;          // glTF doubleSided (culling is per object: docs/scene.md)
  std::shared_ptr<const Texture> kd_texture;  // glTF baseColorTexture / MTL map_Kd (make_texture), or null
  TextureTransform transform;                // glTF KHR_texture_transform of baseColorTexture
  // The encoded image (PNG or JPEG bytes) kd_texture was made from, when the importer had it (glTF
  // images): what the stored mesh format keeps (mesh_file.h), so a stored mesh brings its texture.
  std::shared_ptr<const std::vector<std::uint8_t>> kd_texture_file;
};

struct Mesh {
  std::vector<float> positions;     // x0,y0,z0, x1,...
  std::vector<float> normals;       // per vertex, same layout
  std::vector<float> colors;        // empty, or per vertex r,g,b (linear, >= 0): multiplied into kd
  std::vector<float> uvs;           // empty, or per vertex u,v (texture coordinates, finite; v = 0 at the image's top)
  std::vector<std::uint32_t> indices;  // 3 per triangle, counter-clockwise = front
  // The file's own materials: empty, or materials plus one index per triangle into them
  // (triangle_materials.size() == triangle_count(), every entry < materials.size()).
  std::vector<MeshMaterial> materials;
  std::vector<std::uint32_t> triangle_materials;
  // What the importer drew otherwise than the file asks, one line each (a glTF material's texture that
  // the Phong mapping cannot show: textured_metal_warning). Told to the user at import (the CLI's
  // stderr, POST /v1/meshes' "warnings"); not part of the stored mesh form.
  std::vector<std::string> warnings;

  bool has_colors() const { return !colors.empty(); }
  bool has_uvs() const { return !uvs.empty(); }

  std::size_t vertex_count() const { return positions.size() / 3; }
  std::size_t triangle_count() const { return indices.size() / 3; }
};

struct Bounds {
  float min[3] = {0, 0, 0};
  float max[3] = {0, 0, 0};
};
Bounds mesh_bounds(const Mesh& mesh);  // axis-aligned box of positions (zero box if empty)

enum class MeshFormat { obj, ply, stl, gltf, glb };
// "obj", "ply", "stl", "gltf", "glb" -> format; false if unknown.
bool mesh_format_from_name(std::string_view name, MeshFormat* out);
const char* mesh_format_name(MeshFormat format);
// Guess from a file name extension (case-insensitive); false if unknown.
bool mesh_format_from_path(std::string_view path, MeshFormat* out);
// Guess from content: "glTF" magic -> glb, "ply\n" -> ply, "solid"/84-byte rule -> stl, '{' -> gltf, else obj.
MeshFormat mesh_format_sniff(std::span<const std::uint8_t> bytes);

// Parse a mesh file from memory. Never touches the file system or network (external references
// are refused). Throws MeshError naming the format, line or byte offset and the problem, and for a
// file with no triangles (points or lines only, a vertex-only PLY, a glTF without meshes).
// Normals: the file's own where every vertex has one, else area-weighted smooth normals.
Mesh import_mesh(std::span<const std::uint8_t> bytes, MeshFormat format, const Limits& limits);
Mesh import_obj(std::span<const std::uint8_t> bytes, const Limits& limits);
Mesh import_ply(std::span<const std::uint8_t> bytes, const Limits& limits);
Mesh import_stl(std::span<const std::uint8_t> bytes, const Limits& limits);
Mesh import_gltf(std::span<const std::uint8_t> bytes, bool binary, const Limits& limits);

// Reads a whole file (size-limited by limits.max_mesh_bytes) and imports it, format from extension,
// falling back to sniffing. Throws MeshError (also for I/O errors).
Mesh load_mesh_file(const std::string& path, const Limits& limits);

// Checks the Mesh invariants above; throws MeshError(format_name, "", problem) on the first violation.
void validate_mesh(const Mesh& mesh, const char* format_name, const Limits& limits);

// Replaces mesh.normals with area-weighted smooth vertex normals (sum of un-normalized face
// cross products, then normalized; zero where the sum is zero).
void compute_smooth_normals(Mesh& mesh);

// Importer epilogue (also usable for inline JSON meshes): with has_normals, normalizes the given
// normals (a zero or non-finite one gets the smooth normal); otherwise computes smooth normals.
// Then validate_mesh. Throws MeshError(format_name, "", problem).
void finish_mesh(Mesh& mesh, bool has_normals, const char* format_name, const Limits& limits);

// Shape generator (counter-clockwise front faces, outward normals, analytic normals).
Mesh make_uv_sphere(float radius, int segments, int rings);
Mesh make_torus(float major_radius, float minor_radius, int major_segments, int minor_segments);
Mesh make_plane(float size_x, float size_z, int div_x, int div_z);  // y = 0, normal +y
Mesh make_box(float sx, float sy, float sz);                        // centred, flat faces
// A lumpy "bunny-sized" blob: a sphere displaced by a fixed sum of sinusoids (deterministic).
Mesh make_blob(float radius, int segments, int rings);

// Writers used by the generator CLI and tests (binary little-endian PLY, ASCII OBJ).
std::vector<std::uint8_t> write_ply(const Mesh& mesh);
std::string write_obj(const Mesh& mesh);

}  // namespace clshade
