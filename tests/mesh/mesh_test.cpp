// Tests of render/mesh*.cpp: every importer and flavour on valid files, malformed files (each error
// names the format, the line or byte, and the problem), normals, the shape generator, the writers,
// and every stored fuzz input (must import or throw MeshError, never crash).
#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include "render/error.h"
#include "render/image/preview.h"
#include "render/mesh/mesh.h"
#include "render/mesh/mesh_resources.h"

namespace clshade {
namespace {

using Bytes = std::vector<std::uint8_t>;
namespace fs = std::filesystem;

Bytes to_bytes(std::string_view s) { return Bytes(s.begin(), s.end()); }

Bytes read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return Bytes(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

fs::path data_dir() { return fs::path(CLSHADE_TEST_DATA) / "mesh"; }
Bytes data(const std::string& name) {
  Bytes b = read_file(data_dir() / name);
  EXPECT_FALSE(b.empty()) << "missing test data " << name;
  return b;
}

// Runs `f`, expecting a MeshError whose message contains every one of `parts`.
template <class F>
void expect_mesh_error(F&& f, std::initializer_list<std::string> parts) {
  try {
    f();
    ADD_FAILURE() << "no MeshError thrown (expected: " << *parts.begin() << " ...)";
  } catch (const MeshError& e) {
    const std::string what = e.what();
    for (const std::string& p : parts) EXPECT_NE(what.find(p), std::string::npos) << "'" << p << "' not in: " << what;
  }
}

// The pyramid of tests/data/mesh (see make_data.py): 5 vertices, quad base + 4 sides, 6 triangles.
const float kPyramid[5][3] = {{0, 0, 0}, {1, 0, 0}, {1, 0, 1}, {0, 0, 1}, {0.5f, 1, 0.5f}};
const std::uint32_t kPyramidTris[6][3] = {{0, 1, 2}, {0, 2, 3}, {0, 4, 1}, {1, 4, 2}, {2, 4, 3}, {3, 4, 0}};

void expect_pyramid_indexed(const Mesh& m) {
  ASSERT_EQ(m.vertex_count(), 5u);
  ASSERT_EQ(m.triangle_count(), 6u);
  for (int v = 0; v < 5; ++v)
    for (int k = 0; k < 3; ++k) EXPECT_EQ(m.positions[static_cast<std::size_t>(3 * v + k)], kPyramid[v][k]);
  for (int t = 0; t < 6; ++t)
    for (int k = 0; k < 3; ++k) EXPECT_EQ(m.indices[static_cast<std::size_t>(3 * t + k)], kPyramidTris[t][k]);
}

std::array<double, 3> face_normal(const Mesh& m, std::size_t t) {
  const float* a = &m.positions[3 * std::size_t{m.indices[3 * t]}];
  const float* b = &m.positions[3 * std::size_t{m.indices[3 * t + 1]}];
  const float* c = &m.positions[3 * std::size_t{m.indices[3 * t + 2]}];
  const double e1[3] = {double{b[0]} - a[0], double{b[1]} - a[1], double{b[2]} - a[2]};
  const double e2[3] = {double{c[0]} - a[0], double{c[1]} - a[1], double{c[2]} - a[2]};
  return {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]};
}

double norm(const std::array<double, 3>& v) { return std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }

// Every vertex normal unit length (or zero) and finite.
void expect_unit_normals(const Mesh& m) {
  ASSERT_EQ(m.normals.size(), m.positions.size());
  for (std::size_t v = 0; v < m.vertex_count(); ++v) {
    const std::array<double, 3> n = {m.normals[3 * v], m.normals[3 * v + 1], m.normals[3 * v + 2]};
    ASSERT_TRUE(std::isfinite(n[0]) && std::isfinite(n[1]) && std::isfinite(n[2])) << "vertex " << v;
    EXPECT_NEAR(norm(n), 1.0, 1e-5) << "vertex " << v;
  }
}

// ---- little binary builders for malformed variants.
void put_u32(Bytes& b, std::uint32_t v) {
  for (int k = 0; k < 4; ++k) b.push_back(static_cast<std::uint8_t>(v >> (8 * k)));
}
void put_f32(Bytes& b, float f) { put_u32(b, std::bit_cast<std::uint32_t>(f)); }

std::string base64(const Bytes& in) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  for (std::size_t i = 0; i < in.size(); i += 3) {
    std::uint32_t v = std::uint32_t{in[i]} << 16;
    if (i + 1 < in.size()) v |= std::uint32_t{in[i + 1]} << 8;
    if (i + 2 < in.size()) v |= in[i + 2];
    out += k[(v >> 18) & 63];
    out += k[(v >> 12) & 63];
    out += i + 1 < in.size() ? k[(v >> 6) & 63] : '=';
    out += i + 2 < in.size() ? k[v & 63] : '=';
  }
  return out;
}

Bytes make_glb(const std::string& json, const Bytes& bin) {
  std::string js = json;
  while (js.size() % 4) js += ' ';
  Bytes b2 = bin;
  while (b2.size() % 4) b2.push_back(0);
  Bytes out = to_bytes("glTF");
  put_u32(out, 2);
  put_u32(out, static_cast<std::uint32_t>(12 + 8 + js.size() + (b2.empty() ? 0 : 8 + b2.size())));
  put_u32(out, static_cast<std::uint32_t>(js.size()));
  put_u32(out, 0x4E4F534A);
  out.insert(out.end(), js.begin(), js.end());
  if (!b2.empty()) {
    put_u32(out, static_cast<std::uint32_t>(b2.size()));
    put_u32(out, 0x004E4942);
    out.insert(out.end(), b2.begin(), b2.end());
  }
  return out;
}

// A one-triangle glTF document: POSITION (float VEC3), optional NORMAL, u16 indices, in buffer 0.
struct TriGltf {
  nlohmann::json doc;
  Bytes bin;
};
TriGltf tri_gltf(bool normals) {
  TriGltf g;
  for (float f : {0.f, 0.f, 0.f, 1.f, 0.f, 0.f, 0.f, 1.f, 0.f}) put_f32(g.bin, f);
  if (normals)
    for (int i = 0; i < 3; ++i)
      for (float f : {0.f, 0.f, 2.f}) put_f32(g.bin, f);  // not unit: the importer normalizes
  const std::size_t idx_at = g.bin.size();
  for (int b : {0, 0, 1, 0, 2, 0, 0, 0}) g.bin.push_back(static_cast<std::uint8_t>(b));  // u16 0 1 2 + padding
  g.doc = {{"asset", {{"version", "2.0"}}},
           {"scenes", {{{"nodes", {0}}}}},
           {"nodes", {{{"mesh", 0}}}},
           {"meshes", {{{"primitives", {{{"attributes", {{"POSITION", 0}}}, {"indices", 1}}}}}}},
           {"buffers", {{{"byteLength", g.bin.size()}}}},
           {"bufferViews", {{{"buffer", 0}, {"byteOffset", 0}, {"byteLength", 36}},
                            {{"buffer", 0}, {"byteOffset", idx_at}, {"byteLength", 6}}}},
           {"accessors", {{{"bufferView", 0}, {"componentType", 5126}, {"count", 3}, {"type", "VEC3"}},
                          {{"bufferView", 1}, {"componentType", 5123}, {"count", 3}, {"type", "SCALAR"}}}}};
  if (normals) {
    g.doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", 36}, {"byteLength", 36}});
    g.doc["accessors"].push_back({{"bufferView", 2}, {"componentType", 5126}, {"count", 3}, {"type", "VEC3"}});
    g.doc["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = 2;
  }
  return g;
}
Bytes embedded(TriGltf g) {
  g.doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64(g.bin);
  return to_bytes(g.doc.dump(1));
}
Bytes glb(const TriGltf& g) { return make_glb(g.doc.dump(), g.bin); }

Limits lim;

// ============================================================================ format helpers
TEST(MeshFormat, NamesPathsAndSniffing) {
  MeshFormat f{};
  EXPECT_TRUE(mesh_format_from_name("PLY", &f));
  EXPECT_EQ(f, MeshFormat::ply);
  EXPECT_FALSE(mesh_format_from_name("fbx", &f));
  EXPECT_STREQ(mesh_format_name(MeshFormat::glb), "glb");
  EXPECT_TRUE(mesh_format_from_path("/a.b/model.GLTF", &f));
  EXPECT_EQ(f, MeshFormat::gltf);
  EXPECT_FALSE(mesh_format_from_path("/a.obj/model", &f));
  EXPECT_FALSE(mesh_format_from_path("model.", &f));
  EXPECT_EQ(mesh_format_sniff(data("pyramid_hierarchy.glb")), MeshFormat::glb);
  EXPECT_EQ(mesh_format_sniff(data("pyramid_le.ply")), MeshFormat::ply);
  EXPECT_EQ(mesh_format_sniff(data("pyramid_ascii.stl")), MeshFormat::stl);
  EXPECT_EQ(mesh_format_sniff(data("pyramid_binary.stl")), MeshFormat::stl);
  EXPECT_EQ(mesh_format_sniff(data("pyramid_solid_header.stl")), MeshFormat::stl);
  EXPECT_EQ(mesh_format_sniff(data("pyramid_embedded.gltf")), MeshFormat::gltf);
  EXPECT_EQ(mesh_format_sniff(data("pyramid.obj")), MeshFormat::obj);
}

TEST(MeshBounds, BoxAndEmpty) {
  const Bounds b = mesh_bounds(make_box(2, 4, 6));
  EXPECT_EQ(b.min[0], -1);
  EXPECT_EQ(b.max[1], 2);
  EXPECT_EQ(b.min[2], -3);
  const Bounds e = mesh_bounds(Mesh{});
  EXPECT_EQ(e.min[0], 0);
  EXPECT_EQ(e.max[2], 0);
}

TEST(MeshFile, LoadByExtensionAndBySniffing) {
  expect_pyramid_indexed(load_mesh_file((data_dir() / "pyramid_ascii.ply").string(), lim));
  const char* env = std::getenv("CLSHADE_TEST_OUT");
  const fs::path dir = fs::path(env ? env : fs::temp_directory_path().string()) / "mesh_test";
  fs::create_directories(dir);
  const fs::path noext = dir / "pyramid_no_extension";
  fs::copy_file(data_dir() / "pyramid_le.ply", noext, fs::copy_options::overwrite_existing);
  expect_pyramid_indexed(load_mesh_file(noext.string(), lim));
  expect_mesh_error([&] { load_mesh_file((dir / "missing.obj").string(), lim); }, {"obj: ", "cannot open", "missing.obj"});
  Limits small;
  small.max_mesh_bytes = 100;
  expect_mesh_error([&] { load_mesh_file(noext.string(), small); }, {"over the limit of 100"});
}

TEST(MeshImport, DispatchAndByteLimit) {
  expect_pyramid_indexed(import_mesh(data("pyramid_ascii.ply"), MeshFormat::ply, lim));
  Limits small;
  small.max_mesh_bytes = 10;
  expect_mesh_error([&] { import_mesh(data("pyramid.obj"), MeshFormat::obj, small); }, {"obj: ", "over the limit of 10"});
}

// A file with nothing to draw is refused by the dispatcher (uploads and the CLI read files through
// it): point clouds and line sets in OBJ, a vertex-only PLY, an empty STL, a glTF with no meshes.
TEST(MeshImport, FilesWithNoTrianglesAreRefused) {
  const auto refused = [](const std::string& text, MeshFormat f, std::initializer_list<std::string> parts) {
    expect_mesh_error([&] { import_mesh(to_bytes(text), f, lim); }, parts);
  };
  refused("v 0 0 0\nv 1 0 0\nv 0 1 0\np 1 2 3\n", MeshFormat::obj, {"obj: ", "no triangles to draw", "3 vertices"});
  refused("v 0 0 0\nv 1 0 0\nl 1 2\n", MeshFormat::obj, {"obj: ", "no triangles to draw", "2 vertices"});
  refused("ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
          "end_header\n0 0 0\n1 0 0\n",
          MeshFormat::ply, {"ply: ", "no triangles to draw"});
  refused("solid empty\nendsolid empty\n", MeshFormat::stl, {"stl: ", "no triangles to draw", "0 vertices"});
  refused(R"({"asset": {"version": "2.0"}, "scenes": [{"nodes": []}], "scene": 0})", MeshFormat::gltf,
          {"gltf: ", "no triangles"});
  // One triangle is enough.
  EXPECT_EQ(import_mesh(to_bytes("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"), MeshFormat::obj, lim).triangle_count(), 1u);
}

// ============================================================================ normals / validation
TEST(MeshNormals, AreaWeightedAndDegenerateSafe) {
  Mesh m;
  // Two triangles sharing vertex 0: a big one in the z=0 plane (normal +z, area 2) and a small one in
  // the x=0 plane (normal +x, area 0.5), plus a degenerate triangle on vertices 5, 6 (repeated).
  m.positions = {0, 0, 0, 2, 0, 0, 0, 2, 0, 0, 0, 1, 0, 1, 0, 5, 5, 5, 6, 6, 6};
  m.indices = {0, 1, 2, 0, 4, 3, 5, 6, 6};
  compute_smooth_normals(m);
  const double ex = 0.5, ez = 2.0, len = std::sqrt(ex * ex + ez * ez);
  EXPECT_NEAR(m.normals[0], ex / len, 1e-6);
  EXPECT_NEAR(m.normals[1], 0, 1e-6);
  EXPECT_NEAR(m.normals[2], ez / len, 1e-6);
  EXPECT_NEAR(m.normals[5], 1, 1e-6);  // vertex 1 only in the +z triangle
  for (std::size_t v = 5; v < 7; ++v)
    for (std::size_t k = 0; k < 3; ++k) EXPECT_EQ(m.normals[3 * v + k], 0.0f) << "degenerate-only vertex " << v;
  EXPECT_NO_THROW(validate_mesh(m, "test", lim));
}

TEST(MeshNormals, HugeCoordinatesStayFinite) {
  Mesh m;
  m.positions = {-1e18f, -1e18f, 0, 1e18f, -1e18f, 0, 0, 1e18f, 0};
  m.indices = {0, 1, 2};
  compute_smooth_normals(m);
  for (int v = 0; v < 3; ++v) EXPECT_NEAR(m.normals[static_cast<std::size_t>(3 * v + 2)], 1.0, 1e-6);
}

TEST(MeshValidate, EachInvariant) {
  Mesh good = make_box(1, 1, 1);
  EXPECT_NO_THROW(validate_mesh(good, "x", lim));
  Mesh m = good;
  m.indices[5] = 24;
  expect_mesh_error([&] { validate_mesh(m, "x", lim); }, {"x: ", "triangle 1", "index 24 out of range"});
  m = good;
  m.positions[4] = NAN;
  expect_mesh_error([&] { validate_mesh(m, "x", lim); }, {"vertex 1", "not finite"});
  m = good;
  m.normals.pop_back();
  expect_mesh_error([&] { validate_mesh(m, "x", lim); }, {"normals and positions differ"});
  m = good;
  m.normals[0] = 3;
  expect_mesh_error([&] { validate_mesh(m, "x", lim); }, {"normal 0 is not unit length"});
  m = good;
  m.indices.pop_back();
  expect_mesh_error([&] { validate_mesh(m, "x", lim); }, {"multiple of 3"});
  Limits small;
  small.max_triangles = 11;
  expect_mesh_error([&] { validate_mesh(good, "x", small); }, {"12 triangles, over the limit of 11"});
}

TEST(MeshFinish, KeepsGivenNormalsAndRepairsZeroOnes) {
  Mesh m;
  m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  m.indices = {0, 1, 2};
  m.normals = {0, 0, 5, 0, 0, 0, 1, 1, 0};
  finish_mesh(m, true, "t", lim);
  EXPECT_FLOAT_EQ(m.normals[2], 1.0f);                      // normalized
  EXPECT_FLOAT_EQ(m.normals[5], 1.0f);                      // zero -> the smooth normal (+z)
  EXPECT_FLOAT_EQ(m.normals[6], static_cast<float>(M_SQRT1_2));  // the file's direction is kept
}

// ============================================================================ OBJ
TEST(ObjImport, PyramidWithQuadNegativeIndicesMixedFormsAndMtllib) {
  // mtllib names a file that does not exist: it is ignored, never opened.
  // Some corners name a vt, so vertices are split per (v, vt): same triangles, same corner positions.
  const Mesh m = import_obj(data("pyramid.obj"), lim);
  ASSERT_EQ(m.triangle_count(), 6u);
  ASSERT_EQ(m.uvs.size(), 2 * m.vertex_count());
  for (std::size_t t = 0; t < 6; ++t)
    for (std::size_t k = 0; k < 3; ++k)
      for (std::size_t c = 0; c < 3; ++c)
        EXPECT_EQ(m.positions[3 * std::size_t{m.indices[3 * t + k]} + c], kPyramid[kPyramidTris[t][k]][c]) << t;
  expect_unit_normals(m);  // some corners lack vn, so normals are computed: the apex points up
  EXPECT_NEAR(m.normals[3 * std::size_t{m.indices[7]} + 1], 1.0, 1e-6);  // triangle 2's corner 1: the apex
  EXPECT_EQ(m.uvs[2 * std::size_t{m.indices[7]} + 1], 0.0f);  // vt 0.5 1 -> v = 0 (the image's top)
}

TEST(ObjImport, NgonFanAndRelativeIndices) {
  const Mesh m = import_obj(to_bytes("v 0 0 0\nv 1 0 0\nv 2 1 0\nv 1 2 0\nv 0 1 0\nf -5 -4 -3 -2 -1\n"), lim);
  ASSERT_EQ(m.triangle_count(), 3u);
  const std::vector<std::uint32_t> fan = {0, 1, 2, 0, 2, 3, 0, 3, 4};
  EXPECT_EQ(m.indices, fan);
  for (std::size_t v = 0; v < 5; ++v) EXPECT_NEAR(m.normals[3 * v + 2], 1.0, 1e-6);
}

TEST(ObjImport, FileNormalsUsedWhenEveryCornerHasOne) {
  const std::string obj =
      "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 2\nvn 1 0 0\n"
      "f 1/1/1 2/1/1 3/1/2\n"   // v/vt/vn
      "f 1//2 3//1 2//1\n";     // v//vn (back face, its own normals)
  const Mesh m = import_obj(to_bytes(obj), lim);
  // distinct (v, vt, vn): (1,1,1) (2,1,1) (3,1,2) (1,-,2) (3,-,1) (2,-,1) -> 6 vertices
  ASSERT_EQ(m.vertex_count(), 6u);
  ASSERT_EQ(m.triangle_count(), 2u);
  EXPECT_FLOAT_EQ(m.normals[2], 1.0f);  // vn 0 0 2, normalized
  EXPECT_FLOAT_EQ(m.normals[6], 1.0f);  // vertex 3 with vn 2 = +x
  const std::vector<std::uint32_t> idx = {0, 1, 2, 3, 4, 5};
  EXPECT_EQ(m.indices, idx);
}

TEST(ObjImport, ForwardReferenceAndComments) {
  const Mesh m = import_obj(to_bytes("# c\r\nf 1 2 3 # tail\r\nv 0 0 0\r\nv 1 0 0\r\nv 0 1 0 1.0\r\ng x\r\n"), lim);
  EXPECT_EQ(m.triangle_count(), 1u);
}

TEST(ObjImport, Malformed) {
  auto obj = [](const std::string& s) { return [s] { import_obj(to_bytes(s), Limits{}); }; };
  expect_mesh_error(obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n"), {"obj: line 4: ", "vertex index 4 out of range (3 vertices)"});
  expect_mesh_error(obj("v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 -4\n"), {"obj: line 5: ", "relative vertex index -4 out of range"});
  expect_mesh_error(obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n"), {"line 4", "index 0 is invalid"});
  expect_mesh_error(obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//2\n"), {"line 5", "normal index 2 out of range"});
  expect_mesh_error(obj("v 0 0 0\nf 1/2 1/1 1/1\n"), {"line 2", "texture index"});
  expect_mesh_error(obj("v 0 nan 0\n"), {"obj: line 1: ", "not finite"});
  expect_mesh_error(obj("v 0 0 0\nv inf 0 0\n"), {"line 2", "not finite"});
  expect_mesh_error(obj("v 1e400 0 0\n"), {"line 1", "out of range"});
  expect_mesh_error(obj("v 1e30 0 0\n"), {"line 1", "magnitude over the limit"});
  expect_mesh_error(obj("v 1 2\n"), {"line 1", "needs 3 to 7 numbers, got 2"});
  expect_mesh_error(obj("v 1 2 x\n"), {"line 1", "expected a number, got 'x'"});
  expect_mesh_error(obj("v 0 0 0\nv 1 0 0\nf 1 2\n"), {"line 3", "face has 2 vertices"});
  expect_mesh_error(obj("v 0 0 0\nf 1 1 99999999999999999999\n"), {"line 2", "out of range"});
  expect_mesh_error(obj("v 0 0 0\nf 1 1 1/\n"), {"line 2", "empty texture index"});
  expect_mesh_error(obj("v 0 0 0\nf 1 1 1//\n"), {"line 2", "empty normal index"});
  expect_mesh_error(obj("v 0 0 0\nf 1 1 a\n"), {"line 2", "bad vertex index 'a'"});
  expect_mesh_error(obj("\x7f" "ELF\x02\x01\n"), {"line 1", "unknown statement"});
  Limits small;
  small.max_vertices = 2;
  expect_mesh_error([&] { import_obj(to_bytes("v 0 0 0\nv 0 0 0\nv 0 0 0\n"), small); }, {"line 3", "more than 2 vertices"});
  small = Limits{};
  small.max_triangles = 2;
  expect_mesh_error([&] { import_obj(to_bytes("v 0 0 0\nf 1 1 1 1 1 1\n"), small); }, {"line 2", "more than 2 triangles"});
  small = Limits{};
  small.max_vertices = 4;  // 3 v and 2 vn are fine, but 6 distinct (v, vn) pairs are not
  expect_mesh_error([&] { import_obj(to_bytes("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvn 1 0 0\nf 1//1 2//1 3//1\nf 1//2 2//2 3//2\n"), small); },
                    {"line 7", "more than 4 distinct vertex/texture/normal combinations"});
}

// ============================================================================ PLY
TEST(PlyImport, AsciiWithExtraPropertiesAndElements) {
  const Mesh m = import_ply(data("pyramid_ascii.ply"), lim);
  expect_pyramid_indexed(m);
  expect_unit_normals(m);  // no nx/ny/nz: computed
}

TEST(PlyImport, BinaryBothEndiannessesWithNormalsListsAndExtraElement) {
  for (const char* name : {"pyramid_le.ply", "pyramid_be.ply"}) {
    SCOPED_TRACE(name);
    const Mesh m = import_ply(data(name), lim);
    expect_pyramid_indexed(m);
    // The file's normals are used: base vertices -y, apex +y.
    EXPECT_EQ(m.normals[1], -1.0f);
    EXPECT_EQ(m.normals[13], 1.0f);
  }
}

TEST(PlyImport, OtherScalarTypesAndVertexIndexName) {
  std::string s =
      "ply\r\nformat binary_little_endian 1.0\r\nelement vertex 3\r\nproperty short x\r\nproperty char y\r\n"
      "property uint16 z\r\nelement face 1\r\nproperty list uint32 uint8 vertex_index\r\nend_header\r\n";
  Bytes b = to_bytes(s);
  for (int v = 0; v < 3; ++v) {
    const std::int16_t x = static_cast<std::int16_t>(v == 1 ? -300 : 0);
    const std::int8_t y = static_cast<std::int8_t>(v == 2 ? -5 : 0);
    b.push_back(static_cast<std::uint8_t>(x & 0xFF));
    b.push_back(static_cast<std::uint8_t>((x >> 8) & 0xFF));
    b.push_back(static_cast<std::uint8_t>(y));
    b.push_back(7);
    b.push_back(0);
  }
  put_u32(b, 3);
  for (int i : {0, 2, 1}) b.push_back(static_cast<std::uint8_t>(i));
  const Mesh m = import_ply(b, lim);
  ASSERT_EQ(m.vertex_count(), 3u);
  EXPECT_EQ(m.positions[3], -300.0f);
  EXPECT_EQ(m.positions[7], -5.0f);
  EXPECT_EQ(m.positions[8], 7.0f);
  EXPECT_EQ(m.indices, (std::vector<std::uint32_t>{0, 2, 1}));
}

TEST(PlyImport, Malformed) {
  const std::string head3 = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                            "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
  auto ply = [](const std::string& s) { return [s] { import_ply(to_bytes(s), Limits{}); }; };
  expect_mesh_error(ply(head3 + "0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n"), {"ply: line 13: ", "vertex index 3 out of range (3 vertices)"});
  expect_mesh_error(ply(head3 + "0 0 0\n1 0 0\n0 1 0\n3 0 1 -1\n"), {"line 13", "is negative"});
  expect_mesh_error(ply(head3 + "0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n"), {"ply: line 11: ", "y is not finite"});
  expect_mesh_error(ply(head3 + "0 0 0\n1 0 0\n0 1 0\n2 0 1\n"), {"line 13", "face 0 has 2 vertices"});
  expect_mesh_error(ply(head3 + "0 0 0\n1 0 0\n"), {"ply: line 3: ", "declares 3 items", "truncated"});
  expect_mesh_error(ply(head3 + "0 0 0\n1 0 0\n0 1 0\n3 0 1"), {"ply: line 13: ", "unexpected end of file"});
  expect_mesh_error(ply(head3 + "0 0 0\n1 0 0\n0 1 0\n3 0 1.5 2\n"), {"line 13", "must be an integer"});
  expect_mesh_error(ply(head3 + "0 0 0\n1 0 0\n0 1 0\n300 0 1 2\n"), {"line 13", "out of range for its type"});
  expect_mesh_error(ply("PLY\nformat ascii 1.0\n"), {"ply: line 1: ", "missing 'ply' magic"});
  expect_mesh_error(ply("ply\nformat ascii 1.0\nelement vertex 1\n"), {"missing 'end_header'"});
  expect_mesh_error(ply("ply\nformat utf8 1.0\nend_header\n"), {"line 2", "unknown format 'utf8'"});
  expect_mesh_error(ply("ply\nformat ascii 1.0\nproperty float x\nend_header\n"), {"line 3", "before any 'element'"});
  expect_mesh_error(ply("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n0\n"), {"line 3", "lacks x, y or z"});
  expect_mesh_error(ply("ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n"), {"line 4", "unknown property type"});
  expect_mesh_error(ply("ply\nformat ascii 1.0\nelement vertex -1\nend_header\n"), {"line 3", "bad element count"});
  // Huge headers fail fast (before any allocation), naming the header line.
  expect_mesh_error(ply("ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\n"
                        "property float y\nproperty float z\nend_header\n"),
                    {"ply: line 3: ", "element vertex 4000000000 is over the vertex limit"});
  expect_mesh_error(ply("ply\nformat binary_little_endian 1.0\nelement vertex 1000000\nproperty float x\n"
                        "property float y\nproperty float z\nend_header\nabcdefghijkl"),
                    {"ply: byte ", "declares 1000000 items", "truncated"});
  expect_mesh_error(ply("ply\nformat ascii 1.0\nelement junk 18446744073709551615\nproperty float a\nend_header\n1 2\n"),
                    {"line 3", "declares 18446744073709551615 items"});
  expect_mesh_error(ply("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\n"
                        "element face 4000000000\nproperty list uchar int vertex_indices\nend_header\n"),
                    {"line 7", "over the triangle limit"});
}

TEST(PlyImport, MalformedBinary) {
  Bytes good = data("pyramid_le.ply");
  // Truncated in the middle of the face element.
  Bytes cut(good.begin(), good.end() - 40);
  expect_mesh_error([&] { import_ply(cut, lim); }, {"ply: byte ", "end of file"});
  // A NaN x in vertex 1 (after the 244-byte header: 8 (x) of 37-byte vertex 0).
  Bytes bad = good;
  const std::string h(good.begin(), good.end());
  const std::size_t data_at = h.find("end_header\n") + 11;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::memcpy(&bad[data_at + 37], &nan, 8);
  expect_mesh_error([&] { import_ply(bad, lim); }, {"ply: byte " + std::to_string(data_at + 37) + ": ", "vertex 1: x is not finite"});
  // A face index out of range: first index of face 0 (after 5 vertices, flags byte and ushort count).
  bad = good;
  const std::size_t face0 = data_at + 5 * 37 + 3;
  bad[face0] = 9;
  expect_mesh_error([&] { import_ply(bad, lim); }, {"byte " + std::to_string(face0), "vertex index 9 out of range"});
  // A list count that runs past the end of the file.
  bad = good;
  bad[data_at + 5 * 37 + 1] = 0xFF;
  bad[data_at + 5 * 37 + 2] = 0xFF;
  expect_mesh_error([&] { import_ply(bad, lim); }, {"byte " + std::to_string(data_at + 5 * 37 + 1), "runs past the end"});
}

// ============================================================================ STL
void expect_pyramid_unwelded(const Mesh& m) {
  ASSERT_EQ(m.vertex_count(), 18u);
  ASSERT_EQ(m.triangle_count(), 6u);
  for (std::size_t t = 0; t < 6; ++t)
    for (std::size_t k = 0; k < 3; ++k) {
      EXPECT_EQ(m.indices[3 * t + k], 3 * t + k);
      for (std::size_t c = 0; c < 3; ++c)
        EXPECT_EQ(m.positions[9 * t + 3 * k + c], kPyramid[kPyramidTris[t][k]][c]) << "triangle " << t;
    }
  // Flat shading: every vertex normal is its triangle's face normal (the file's facet normals are ignored).
  for (std::size_t t = 0; t < 6; ++t) {
    const auto n = face_normal(m, t);
    const double len = norm(n);
    for (std::size_t k = 0; k < 3; ++k)
      for (std::size_t c = 0; c < 3; ++c) EXPECT_NEAR(m.normals[9 * t + 3 * k + c], n[c] / len, 1e-6);
  }
}

TEST(StlImport, AsciiBinaryAndBinaryStartingWithSolid) {
  expect_pyramid_unwelded(import_stl(data("pyramid_ascii.stl"), lim));
  expect_pyramid_unwelded(import_stl(data("pyramid_binary.stl"), lim));
  Bytes solid = data("pyramid_solid_header.stl");
  ASSERT_EQ(std::string(solid.begin(), solid.begin() + 5), "solid");
  expect_pyramid_unwelded(import_stl(solid, lim));
}

TEST(StlImport, EmptyAndMultipleSolids) {
  EXPECT_EQ(import_stl(to_bytes("solid empty\nendsolid empty\n"), lim).triangle_count(), 0u);
  const std::string f = "facet normal 0 0 0 outer loop vertex 0 0 0 vertex 1 0 0 vertex 0 1 0 endloop endfacet\n";
  EXPECT_EQ(import_stl(to_bytes("solid a\n" + f + "endsolid a\nsolid b\n" + f + f + "endsolid\n"), lim).triangle_count(), 3u);
}

TEST(StlImport, Malformed) {
  Bytes good = data("pyramid_binary.stl");
  // Count mismatch: the header says 7 triangles, the file holds 6.
  Bytes bad = good;
  bad[80] = 7;
  expect_mesh_error([&] { import_stl(bad, lim); }, {"stl: byte 80: ", "triangle count 7 needs 434 bytes, but the file has 384"});
  // Huge count (also a mismatch, never allocated).
  bad = good;
  bad[83] = 0xFF;
  expect_mesh_error([&] { import_stl(bad, lim); }, {"stl: byte 80: ", "triangle count"});
  // Truncated.
  Bytes cut(good.begin(), good.end() - 1);
  expect_mesh_error([&] { import_stl(cut, lim); }, {"stl: byte 80: "});
  // NaN coordinate: triangle 1, vertex 0, y.
  bad = good;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(&bad[84 + 50 + 12 + 4], &nan, 4);
  expect_mesh_error([&] { import_stl(bad, lim); }, {"stl: byte 150: ", "triangle 1: coordinate is not finite"});
  expect_mesh_error([&] { import_stl(to_bytes("hello"), lim); }, {"stl: byte 5: ", "too short"});
  Limits small;
  small.max_triangles = 5;
  expect_mesh_error([&] { import_stl(good, small); }, {"byte 80", "6 triangles, over the limit of 5"});

  auto stl = [](const std::string& s) { return [s] { import_stl(to_bytes(s), Limits{}); }; };
  const std::string f = "facet normal 0 0 0\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\n";
  expect_mesh_error(stl("solid t\n" + f), {"stl: line 9: ", "unexpected end of file, expected 'facet' or 'endsolid'"});
  expect_mesh_error(stl("solid t\nfacet normal 0 0 0\nouter loop\nvertex 0 0 0\nvertex 1 0"), {"line 5", "expected a coordinate"});
  expect_mesh_error(stl("solid t\nfacet normal 0 0 0\nouter loop\nvertex 0 0 0\nvertex 1 inf 0\n"), {"line 5", "not finite"});
  expect_mesh_error(stl("solid t\nfacet normal 0 0 0\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\n"), {"line 6", "facet has 2 vertices"});
  expect_mesh_error(stl("solid t\nfacet normal 0 0 0\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 1 0 0\nvertex 1 0 0\n"),
                    {"line 7", "more than 3 vertices"});
  expect_mesh_error(stl("solid t\nfacet normal 0 0 0\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nbanana\n"),
                    {"line 9", "got 'banana'"});
  expect_mesh_error(stl("solid t\nfacet norma 0 0 0\n"), {"line 2", "expected 'normal'"});
}

// ============================================================================ glTF / GLB
TEST(GltfImport, EmbeddedPyramidWithHierarchyAndSkippedLines) {
  for (const char* name : {"pyramid_embedded.gltf", "pyramid_hierarchy.glb"}) {
    SCOPED_TRACE(name);
    const bool binary = std::string(name).ends_with(".glb");
    const Mesh m = import_gltf(data(name), binary, lim);
    ASSERT_EQ(m.vertex_count(), 5u);
    ASSERT_EQ(m.triangle_count(), 6u);  // the lines primitive is skipped
    // world = T(10,0,0) * S(2) * Rz(90): (x,y,z) -> (10 - 2y, 2x, 2z).
    for (std::size_t v = 0; v < 5; ++v) {
      EXPECT_NEAR(m.positions[3 * v], 10 - 2 * kPyramid[v][1], 1e-5) << v;
      EXPECT_NEAR(m.positions[3 * v + 1], 2 * kPyramid[v][0], 1e-5) << v;
      EXPECT_NEAR(m.positions[3 * v + 2], 2 * kPyramid[v][2], 1e-5) << v;
    }
    for (std::size_t i = 0; i < 18; ++i) EXPECT_EQ(m.indices[i], kPyramidTris[i / 3][i % 3]);
    expect_unit_normals(m);
    EXPECT_NEAR(m.normals[12], -1.0, 1e-5);  // the apex pointed +y, after Rz(90) it points -x
  }
}

TEST(GltfImport, NormalsAreTransformedByTheInverseTranspose) {
  TriGltf g = tri_gltf(true);
  // Non-uniform scale: normal (0,0,1) of the z=0 triangle stays (0,0,1) under diag(1,1,4).
  g.doc["nodes"][0]["matrix"] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 4, 0, 0, 0, 0, 1};
  const Mesh m = import_gltf(glb(g), true, lim);
  ASSERT_EQ(m.vertex_count(), 3u);
  for (std::size_t v = 0; v < 3; ++v) EXPECT_NEAR(m.normals[3 * v + 2], 1.0, 1e-6);
  // Shear in x by z: the inverse-transpose tilts the normal, plain M would not.
  g.doc["nodes"][0]["matrix"] = {1, 0, 1, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};  // z' = z + x
  const Mesh s = import_gltf(embedded(g), false, lim);
  EXPECT_NEAR(s.normals[0], -M_SQRT1_2, 1e-6);
  EXPECT_NEAR(s.normals[2], M_SQRT1_2, 1e-6);
}

TEST(GltfImport, MirrorKeepsCounterClockwiseFront) {
  TriGltf g = tri_gltf(false);
  g.doc["nodes"][0]["scale"] = {-1, 1, 1};
  const Mesh m = import_gltf(glb(g), true, lim);
  EXPECT_EQ(m.indices, (std::vector<std::uint32_t>{0, 2, 1}));
  EXPECT_GT(face_normal(m, 0)[2], 0);  // the front still faces +z
}

TEST(GltfImport, NoScenesUsesRootNodesAndNoIndices) {
  TriGltf g = tri_gltf(false);
  g.doc.erase("scenes");
  g.doc["meshes"][0]["primitives"][0].erase("indices");
  g.doc["nodes"] = {{{"children", {1}}}, {{"mesh", 0}, {"translation", {0, 0, 3}}}};
  const Mesh m = import_gltf(glb(g), true, lim);
  ASSERT_EQ(m.triangle_count(), 1u);
  EXPECT_EQ(m.positions[2], 3.0f);
}

TEST(GltfImport, ExternalUrisAreRefused) {
  TriGltf g = tri_gltf(false);
  g.doc["buffers"][0]["uri"] = "pyramid.bin";
  expect_mesh_error([&] { import_gltf(to_bytes(g.doc.dump()), false, lim); },
                    {"gltf: /buffers/0/uri: ", "external URI 'pyramid.bin' refused"});
  g.doc["buffers"][0]["uri"] = "file:///etc/passwd";
  expect_mesh_error([&] { import_gltf(make_glb(g.doc.dump(), g.bin), true, lim); }, {"glb: /buffers/0/uri: ", "refused"});
  g = tri_gltf(false);
  g.doc["images"] = {{{"uri", "texture.png"}}};
  expect_mesh_error([&] { import_gltf(embedded(g), false, lim); }, {"/images/0/uri", "refused"});
  g.doc["images"] = {{{"uri", "http://example.com/t.png"}}};
  expect_mesh_error([&] { import_gltf(glb(g), true, lim); }, {"/images/0/uri", "refused"});
}

TEST(GltfImport, MalformedAccessorsAndGraph) {
  auto mutate = [](auto&& f) {
    TriGltf g = tri_gltf(false);
    f(g.doc);
    return glb(g);
  };
  int case_no = 0;
  auto err = [&](auto&& f, std::initializer_list<std::string> parts) {
    SCOPED_TRACE("mutation #" + std::to_string(++case_no));
    const Bytes b = mutate(f);
    expect_mesh_error([&] { import_gltf(b, true, Limits{}); }, parts);
  };
  using J = nlohmann::json;
  err([](J& d) { d["accessors"][0]["count"] = 4; }, {"glb: /accessors/0: ", "exceeds bufferView 0"});
  err([](J& d) { d["accessors"][0]["byteOffset"] = 4; }, {"/accessors/0", "exceeds bufferView"});
  err([](J& d) { d["accessors"][0]["count"] = 1099511627776ull; }, {"/accessors/0", "over the limit"});
  err([](J& d) { d["bufferViews"][0]["byteLength"] = 1000; }, {"/bufferViews/0", "exceeds buffer 0"});
  err([](J& d) { d["bufferViews"][0]["byteOffset"] = 18446744073709551000ull; }, {"/bufferViews/0"});
  err([](J& d) { d["bufferViews"][0]["byteStride"] = 8; }, {"/bufferViews/0/byteStride", "smaller than the element"});
  err([](J& d) { d["accessors"][0]["componentType"] = 5123; }, {"/accessors/0", "unsupported componentType 5123"});
  err([](J& d) { d["accessors"][0]["type"] = "VEC2"; }, {"/accessors/0", "type must be VEC3"});
  err([](J& d) { d["accessors"][1]["componentType"] = 5126; }, {"/accessors/1", "unsupported componentType"});
  err([](J& d) { d["accessors"][1]["count"] = 2; }, {"/meshes/0/primitives/0/indices", "not a multiple of 3"});
  err([](J& d) { d["meshes"][0]["primitives"][0]["indices"] = 7; }, {"glb: ", "indices accessor out of bounds"});  // tinygltf's check
  err([](J& d) { d["nodes"][0]["mesh"] = 3; }, {"/nodes/0/mesh", "out of range"});
  err([](J& d) { d["scenes"][0]["nodes"] = {5}; }, {"/scenes/0/nodes/0", "node index 5 out of range"});
  err([](J& d) { d["nodes"][0]["children"] = {0}; }, {"reached twice"});
  err([](J& d) { d["nodes"].push_back({{"children", {0}}}); d["scenes"][0]["nodes"] = {1, 0}; }, {"reached twice"});
  err([](J& d) { d["nodes"][0]["rotation"] = {0, 0, 0, 0}; }, {"/nodes/0/rotation", "zero length"});
  err([](J& d) { d["nodes"][0]["scale"] = {1e30, 1e30, 1e30}; }, {"/nodes/0/scale", "over the limit"});
  err([](J& d) { d["nodes"][0]["scale"] = {1e18, 1, 1}; d["nodes"][0]["translation"] = {1e18, 0, 0}; },
      {"/accessors/0", "element 1: transformed coordinate"});
  err([](J& d) { d["meshes"][0]["primitives"][0]["attributes"].erase("POSITION"); d["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] = 0; },
      {"no POSITION"});
  err([](J& d) { d["accessors"][0]["sparse"] = {{"count", 1}, {"indices", {{"bufferView", 1}, {"componentType", 5123}}}, {"values", {{"bufferView", 0}}}}; },
      {"/accessors/0", "sparse"});
  err([](J& d) { d.erase("asset"); }, {"glb: ", "rejected by the glTF parser"});

  // Index out of range inside the buffer.
  TriGltf g = tri_gltf(false);
  g.bin[36 + 4] = 3;
  expect_mesh_error([&] { import_gltf(glb(g), true, lim); }, {"/accessors/1", "element 2: index 3 out of range (3 vertices)"});
  // NaN position.
  g = tri_gltf(false);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(&g.bin[4], &nan, 4);
  expect_mesh_error([&] { import_gltf(embedded(g), false, lim); }, {"gltf: /accessors/0: ", "element 0", "not finite"});
}

TEST(GltfImport, MalformedContainerAndJson) {
  const Bytes good = glb(tri_gltf(false));
  Bytes bad = good;
  bad[0] = 'g';
  bad[1] = 'L';
  expect_mesh_error([&] { import_gltf(bad, true, lim); }, {"glb: byte 0: ", "missing 'glTF' magic"});
  bad = good;
  bad[4] = 1;
  expect_mesh_error([&] { import_gltf(bad, true, lim); }, {"glb: byte 4: ", "version 1"});
  Bytes cut(good.begin(), good.end() - 8);
  expect_mesh_error([&] { import_gltf(cut, true, lim); }, {"glb: byte 8: ", "does not fit the file"});
  bad = good;
  bad[12] = 0xF0;
  bad[13] = 0xFF;
  bad[14] = 0xFF;
  bad[15] = 0xFF;
  expect_mesh_error([&] { import_gltf(bad, true, lim); }, {"glb: byte 12: ", "JSON chunk"});
  expect_mesh_error([&] { import_gltf(Bytes(good.begin(), good.begin() + 10), true, lim); }, {"glb: byte 0: ", "too short"});
  expect_mesh_error([&] { import_gltf(to_bytes("{\n\"asset\": {\"version\": \"2.0\"},\n\"nodes\": [}\n"), false, lim); },
                    {"gltf: line 3: ", "invalid JSON"});
  expect_mesh_error([&] { import_gltf(to_bytes("[1, 2]"), false, lim); }, {"gltf: ", "root is not an object"});
  // nlohmann reports a number beyond double range as out_of_range, not parse_error (found by fuzz_gltf).
  expect_mesh_error([&] { import_gltf(to_bytes("{\"asset\":{\"version\":\"2.0\"},\"nodes\":[{\"scale\":[1e999,1,1]}]}"), false, lim); },
                    {"gltf: ", "invalid JSON", "number overflow"});
  // Deep nesting must fail cleanly, not overflow the stack (tinygltf parses extras recursively).
  const std::string deep = "{\"asset\":{\"version\":\"2.0\",\"extras\":" + std::string(100000, '[') +
                           std::string(100000, ']') + "}}";
  expect_mesh_error([&] { import_gltf(to_bytes(deep), false, lim); }, {"gltf: ", "nesting deeper than"});
}

TEST(GltfImport, LimitsOnVerticesAndTriangles) {
  Limits small;
  small.max_vertices = 2;
  expect_mesh_error([&] { import_gltf(glb(tri_gltf(false)), true, small); }, {"/accessors/0", "count 3 is over the limit of 2"});
  small = Limits{};
  small.max_triangles = 0;
  expect_mesh_error([&] { import_gltf(glb(tri_gltf(false)), true, small); }, {"/accessors/1", "over the limit of 0"});
}

// ============================================================================ generator
// Every undirected edge in exactly two triangles, once in each direction (closed, consistently oriented).
void expect_closed(const Mesh& m) {
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> directed;
  for (std::size_t t = 0; t < m.triangle_count(); ++t)
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t a = m.indices[3 * t + static_cast<std::size_t>(k)];
      const std::uint32_t b = m.indices[3 * t + static_cast<std::size_t>((k + 1) % 3)];
      ++directed[{a, b}];
    }
  for (const auto& [e, n] : directed) {
    EXPECT_EQ(n, 1) << "edge " << e.first << "-" << e.second << " used " << n << " times in one direction";
    const auto back = directed.find({e.second, e.first});
    EXPECT_TRUE(back != directed.end() && back->second == 1) << "edge " << e.first << "-" << e.second << " is a border";
  }
}

// Face normals (from the CCW winding) and vertex normals point away from `centre`-ish: dot with position > 0.
void expect_outward(const Mesh& m) {
  for (std::size_t t = 0; t < m.triangle_count(); ++t) {
    const auto n = face_normal(m, t);
    double c[3] = {0, 0, 0};
    for (int k = 0; k < 3; ++k)
      for (int j = 0; j < 3; ++j) c[j] += m.positions[3 * std::size_t{m.indices[3 * t + static_cast<std::size_t>(k)]} + static_cast<std::size_t>(j)] / 3.0;
    EXPECT_GT(n[0] * c[0] + n[1] * c[1] + n[2] * c[2], 0) << "triangle " << t;
  }
  for (std::size_t v = 0; v < m.vertex_count(); ++v) {
    double d = 0;
    for (std::size_t k = 0; k < 3; ++k) d += double{m.normals[3 * v + k]} * m.positions[3 * v + k];
    EXPECT_GT(d, 0) << "vertex " << v;
  }
}

double signed_volume(const Mesh& m) {  // divergence theorem: sum of a . (b x c) / 6
  double vol = 0;
  for (std::size_t t = 0; t < m.triangle_count(); ++t) {
    const float* a = &m.positions[3 * std::size_t{m.indices[3 * t]}];
    const float* b = &m.positions[3 * std::size_t{m.indices[3 * t + 1]}];
    const float* c = &m.positions[3 * std::size_t{m.indices[3 * t + 2]}];
    vol += (double{a[0]} * (double{b[1]} * c[2] - double{b[2]} * c[1]) - double{a[1]} * (double{b[0]} * c[2] - double{b[2]} * c[0]) +
            double{a[2]} * (double{b[0]} * c[1] - double{b[1]} * c[0])) / 6.0;
  }
  return vol;
}

TEST(MeshGen, UvSphereCountsClosedOutward) {
  const Mesh m = make_uv_sphere(2.0f, 16, 8);
  EXPECT_EQ(m.vertex_count(), 2u + 16u * 7u);
  EXPECT_EQ(m.triangle_count(), 2u * 16u * 7u);
  EXPECT_NO_THROW(validate_mesh(m, "gen", lim));
  expect_closed(m);
  expect_outward(m);
  expect_unit_normals(m);
  for (std::size_t v = 0; v < m.vertex_count(); ++v) {
    const std::array<double, 3> p = {m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]};
    EXPECT_NEAR(norm(p), 2.0, 1e-5);
  }
  const double vol = signed_volume(make_uv_sphere(1.0f, 128, 64));
  EXPECT_NEAR(vol, 4.0 / 3.0 * M_PI, 0.01);  // inscribed polyhedron: slightly less
  EXPECT_LT(vol, 4.0 / 3.0 * M_PI);
}

TEST(MeshGen, TorusCountsClosedVolume) {
  const Mesh m = make_torus(2.0f, 0.5f, 24, 12);
  EXPECT_EQ(m.vertex_count(), 24u * 12u);
  EXPECT_EQ(m.triangle_count(), 2u * 24u * 12u);
  EXPECT_NO_THROW(validate_mesh(m, "gen", lim));
  expect_closed(m);
  expect_unit_normals(m);
  // Outward: each vertex normal points away from the tube centre circle.
  for (std::size_t v = 0; v < m.vertex_count(); ++v) {
    const double x = m.positions[3 * v], y = m.positions[3 * v + 1], z = m.positions[3 * v + 2];
    const double r = std::sqrt(x * x + z * z);
    const double cx = 2.0 * x / r, cz = 2.0 * z / r;
    EXPECT_GT(m.normals[3 * v] * (x - cx) + m.normals[3 * v + 1] * y + m.normals[3 * v + 2] * (z - cz), 0.49);
  }
  EXPECT_NEAR(signed_volume(make_torus(2.0f, 0.5f, 256, 128)), 2 * M_PI * M_PI * 2.0 * 0.25, 0.02);
}

TEST(MeshGen, BlobIsBunnySizedDeterministicClosedOutward) {
  const Mesh m = make_blob(1.0f, 64, 40);
  EXPECT_EQ(m.triangle_count(), 2u * 64u * 39u);  // 4992, "about 5k"
  EXPECT_NO_THROW(validate_mesh(m, "gen", lim));
  expect_closed(m);
  expect_outward(m);
  expect_unit_normals(m);
  const Mesh again = make_blob(1.0f, 64, 40);
  EXPECT_EQ(m.positions, again.positions);
  EXPECT_EQ(m.normals, again.normals);
  // Lumpy: radii vary, but stay within 1 +- 0.24.
  double rmin = 10, rmax = 0;
  for (std::size_t v = 0; v < m.vertex_count(); ++v) {
    const double r = norm({m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]});
    rmin = std::min(rmin, r);
    rmax = std::max(rmax, r);
  }
  EXPECT_GT(rmax - rmin, 0.1);
  EXPECT_GT(rmin, 0.75);
  EXPECT_LT(rmax, 1.25);
  // Analytic normals agree with the mesh's own smooth normals (both describe the same surface).
  Mesh smooth = m;
  compute_smooth_normals(smooth);
  double worst = 1;
  for (std::size_t v = 0; v < m.vertex_count(); ++v) {
    double d = 0;
    for (std::size_t k = 0; k < 3; ++k) d += double{m.normals[3 * v + k]} * smooth.normals[3 * v + k];
    worst = std::min(worst, d);
  }
  EXPECT_GT(worst, 0.95);
}

TEST(MeshGen, PlaneAreaAndNormals) {
  const Mesh m = make_plane(3.0f, 2.0f, 4, 5);
  EXPECT_EQ(m.vertex_count(), 5u * 6u);
  EXPECT_EQ(m.triangle_count(), 2u * 4u * 5u);
  double area = 0;
  for (std::size_t t = 0; t < m.triangle_count(); ++t) {
    const auto n = face_normal(m, t);
    EXPECT_GT(n[1], 0) << "triangle " << t << " faces down";
    area += 0.5 * norm(n);
  }
  EXPECT_NEAR(area, 6.0, 1e-5);
  for (std::size_t v = 0; v < m.vertex_count(); ++v) {
    EXPECT_EQ(m.normals[3 * v + 1], 1.0f);
    EXPECT_EQ(m.positions[3 * v + 1], 0.0f);
  }
  const Bounds b = mesh_bounds(m);
  EXPECT_FLOAT_EQ(b.min[0], -1.5f);
  EXPECT_FLOAT_EQ(b.max[2], 1.0f);
}

TEST(MeshGen, BoxFlatFacesOutwardVolume) {
  const Mesh m = make_box(1.0f, 2.0f, 3.0f);
  EXPECT_EQ(m.vertex_count(), 24u);
  EXPECT_EQ(m.triangle_count(), 12u);
  expect_outward(m);
  for (std::size_t t = 0; t < 12; ++t) {
    const auto n = face_normal(m, t);
    for (std::size_t k = 0; k < 3; ++k)
      for (std::size_t c = 0; c < 3; ++c)
        EXPECT_NEAR(m.normals[3 * std::size_t{m.indices[3 * t + k]} + c], n[c] / norm(n), 1e-6);
  }
  EXPECT_NEAR(signed_volume(m), 6.0, 1e-5);
}

TEST(MeshGen, BadCountsThrow) {
  EXPECT_THROW(make_uv_sphere(1, 2, 8), std::invalid_argument);
  EXPECT_THROW(make_torus(1, 0.5f, 3, 2), std::invalid_argument);
  EXPECT_THROW(make_plane(1, 1, 0, 1), std::invalid_argument);
  EXPECT_THROW(make_blob(1, 100000, 100000), std::invalid_argument);
}

// ============================================================================ writers (round trips)
TEST(MeshWriters, PlyRoundTripIsExact) {
  for (const Mesh& m : {make_blob(1.0f, 24, 12), make_box(1, 2, 3), make_torus(1.5f, 0.25f, 9, 7)}) {
    const Mesh back = import_ply(write_ply(m), lim);
    EXPECT_EQ(back.positions, m.positions);
    EXPECT_EQ(back.indices, m.indices);
    ASSERT_EQ(back.normals.size(), m.normals.size());
    for (std::size_t i = 0; i < m.normals.size(); ++i) EXPECT_NEAR(back.normals[i], m.normals[i], 1e-7);
  }
}

TEST(MeshWriters, ObjRoundTripKeepsGeometry) {
  for (const Mesh& m : {make_uv_sphere(1.0f, 12, 6), make_box(1, 2, 3)}) {
    const std::string text = write_obj(m);
    const Mesh back = import_obj(to_bytes(text), lim);
    ASSERT_EQ(back.triangle_count(), m.triangle_count());
    // The importer makes one vertex per distinct (v, vn) pair in order of use: compare corner by corner.
    for (std::size_t i = 0; i < m.indices.size(); ++i)
      for (std::size_t k = 0; k < 3; ++k) {
        EXPECT_EQ(back.positions[3 * std::size_t{back.indices[i]} + k], m.positions[3 * std::size_t{m.indices[i]} + k]);
        EXPECT_NEAR(back.normals[3 * std::size_t{back.indices[i]} + k], m.normals[3 * std::size_t{m.indices[i]} + k], 1e-6);
      }
  }
  // Without normals: plain "f a b c" and computed normals on the way back.
  Mesh bare = make_box(1, 1, 1);
  bare.normals.clear();
  const std::string text = write_obj(bare);
  EXPECT_EQ(text.find("vn"), std::string::npos);
  EXPECT_EQ(import_obj(to_bytes(text), lim).vertex_count(), 24u);
}

// ============================================================================ stored fuzz inputs
// Every stored input (seed or past crash) must import or throw MeshError: never crash or throw else.
TEST(MeshFuzzRegression, StoredInputsNeverCrash) {
  const fs::path root = fs::path(CLSHADE_TEST_DATA);
  int files = 0;
  for (const char* sub : {"fuzz/obj", "fuzz/ply", "fuzz/stl", "fuzz/gltf", "mesh"}) {
    const fs::path dir = root / sub;
    if (!fs::exists(dir)) continue;
    for (const auto& entry : fs::directory_iterator(dir)) {
      if (!entry.is_regular_file() || entry.path().extension() == ".py" || entry.path().extension() == ".md") continue;
      const Bytes b = read_file(entry.path());
      std::vector<MeshFormat> formats;
      const std::string s = sub;
      if (s == "fuzz/obj") formats = {MeshFormat::obj};
      else if (s == "fuzz/ply") formats = {MeshFormat::ply};
      else if (s == "fuzz/stl") formats = {MeshFormat::stl};
      else if (s == "fuzz/gltf") formats = {MeshFormat::gltf, MeshFormat::glb};
      else formats = {MeshFormat::obj, MeshFormat::ply, MeshFormat::stl, MeshFormat::gltf, MeshFormat::glb};
      for (MeshFormat f : formats) {
        SCOPED_TRACE(entry.path().string() + " as " + mesh_format_name(f));
        try {
          const Mesh m = import_mesh(b, f, lim);
          EXPECT_NO_THROW(validate_mesh(m, "check", lim));
        } catch (const MeshError& e) {
          EXPECT_NE(std::string(e.what()).find(e.format() + ": "), std::string::npos);
        } catch (const std::exception& e) {
          ADD_FAILURE() << "non-MeshError exception: " << e.what();
        }
      }
      ++files;
    }
  }
  EXPECT_GE(files, 9);
}

}  // namespace
}  // namespace clshade

namespace clshade {
namespace {

// ============================================================================ vertex colours
// Generated fixtures only: small PLY / OBJ / glTF texts built here, values checked by hand.

TEST(VertexColors, PlyUcharAndUshortAreScaledFloatAsGivenAlphaIgnored) {
  const std::string head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n";
  const std::string face = "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
  const Mesh a = import_ply(to_bytes(head + "property uchar red\nproperty uchar green\nproperty uchar blue\n"
                                            "property uchar alpha\n" + face +
                                            "0 0 0 255 0 51 7\n1 0 0 0 255 102 7\n0 1 0 0 0 255 7\n3 0 1 2\n"),
                            lim);
  ASSERT_EQ(a.colors.size(), 9u);
  const float want_a[9] = {1, 0, 51 / 255.0f, 0, 1, 102 / 255.0f, 0, 0, 1};
  for (int i = 0; i < 9; ++i) EXPECT_FLOAT_EQ(a.colors[std::size_t(i)], want_a[i]) << i;
  const Mesh b = import_ply(to_bytes(head + "property ushort red\nproperty float green\nproperty double blue\n" + face +
                                            "0 0 0 65535 0.25 2\n1 0 0 0 0.5 0\n0 1 0 32768 1 0.125\n3 0 1 2\n"),
                            lim);
  ASSERT_EQ(b.colors.size(), 9u);
  EXPECT_FLOAT_EQ(b.colors[0], 1.0f);
  EXPECT_FLOAT_EQ(b.colors[1], 0.25f);
  EXPECT_FLOAT_EQ(b.colors[2], 2.0f);  // reals as given (>= 0)
  EXPECT_FLOAT_EQ(b.colors[6], float(32768 / 65535.0));
  EXPECT_FLOAT_EQ(b.colors[8], 0.125f);
  // No colours: empty; a lone 'red' is an unknown property, skipped (as before).
  EXPECT_TRUE(import_ply(data("pyramid_be.ply"), lim).colors.empty());
}

TEST(VertexColors, PlyBadColoursAreErrors) {
  const std::string head = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n";
  auto ply = [&](const std::string& props, const std::string& row) {
    return [=] {
      import_ply(to_bytes(head + props + "element face 0\nproperty list uchar int vertex_indices\nend_header\n" + row),
                 lim);
    };
  };
  const std::string rgb_f = "property float red\nproperty float green\nproperty float blue\n";
  expect_mesh_error(ply(rgb_f, "0 0 0 nan 0 0\n"), {"ply: line 13", "vertex 0: red must be a finite colour value >= 0"});
  expect_mesh_error(ply(rgb_f, "0 0 0 0 -0.5 0\n"), {"ply: line 13", "vertex 0: green must be a finite colour value >= 0"});
  expect_mesh_error(ply("property int red\nproperty int green\nproperty int blue\n", "0 0 0 1 1 1\n"),
                    {"ply: line 3", "'red' must be uchar, ushort, float or double"});
  // Binary NaN (the ascii reader may not see every NaN spelling): written by hand.
  Mesh m;
  m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  m.normals = {0, 0, 1, 0, 0, 1, 0, 0, 1};
  m.colors = {0, 0, 0, 0.5f, 0.5f, 0.5f, 1, 1, 1};
  m.indices = {0, 1, 2};
  Bytes bytes = write_ply(m);
  const Mesh back = import_ply(bytes, lim);
  EXPECT_EQ(back.colors, m.colors);  // the writer's float colours round-trip exactly
  const std::string text(bytes.begin(), bytes.end());
  const std::size_t body = text.find("end_header\n") + 11;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(&bytes[body + 7 * 4], &nan, 4);  // vertex 0's green (x y z nx ny nz r g b)
  expect_mesh_error([&] { import_ply(bytes, lim); }, {"ply: byte", "vertex 0: green must be a finite colour"});
}

TEST(VertexColors, ObjRgbExtension) {
  const Mesh m = import_obj(to_bytes("v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 0 0 1 0.5\nf 1 2 3\n"), lim);
  EXPECT_EQ(m.colors, (std::vector<float>{1, 0, 0, 0, 1, 0, 0, 0, 1}));
  // With per-corner normals the (v, vn) pairs take their v's colour.
  const Mesh n = import_obj(
      to_bytes("v 0 0 0 0.1 0.2 0.3\nv 1 0 0 0.4 0.5 0.6\nv 0 1 0 0.7 0.8 0.9\nvn 0 0 1\nvn 0 0 1\nf 1//1 2//2 3//1\n"), lim);
  ASSERT_EQ(n.colors.size(), 9u);
  EXPECT_FLOAT_EQ(n.colors[3], 0.4f);
  EXPECT_FLOAT_EQ(n.colors[8], 0.9f);
  EXPECT_TRUE(import_obj(to_bytes("v 0 0 0\nv 1 0 0\nv 0 1 0 1\nf 1 2 3\n"), lim).colors.empty());  // 4th number: w
  expect_mesh_error([] { import_obj(to_bytes("v 0 0 0 1 1 1\nv 1 0 0\nv 0 1 0 1 1 1\nf 1 2 3\n"), lim); },
                    {"obj: line 2", "vertex colours on some 'v' lines only (line 1 has one)"});
  expect_mesh_error([] { import_obj(to_bytes("v 0 0 0 1 -1 1\n"), lim); }, {"obj: line 1", "vertex colour '-1' is negative"});
  expect_mesh_error([] { import_obj(to_bytes("v 0 0 0 1 nan 1\n"), lim); }, {"obj: line 1", "not finite"});
  // The OBJ writer emits the extension; it round-trips.
  Mesh w;
  w.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  w.colors = {0.25f, 0.5f, 0.75f, 1, 0, 0, 0, 0, 1};
  w.indices = {0, 1, 2};
  compute_smooth_normals(w);
  const std::string text = write_obj(w);
  EXPECT_EQ(import_obj(to_bytes(text), lim).colors, w.colors);
}

TEST(VertexColors, GltfColor0FloatUbyteUshort) {
  // COLOR_0 of the one-triangle glTF: float VEC3, normalized ubyte VEC4 (alpha ignored), normalized
  // ushort VEC3; each appended to the buffer with its own view.
  struct Case {
    int component;
    const char* type;
    std::vector<double> values;  // as stored
    bool normalized;
    float expect[9];
  };
  const Case cases[] = {
      {5126, "VEC3", {1, 0, 0, 0, 0.5, 0, 0, 0, 0.25}, false, {1, 0, 0, 0, 0.5f, 0, 0, 0, 0.25f}},
      {5121, "VEC4", {255, 0, 51, 9, 0, 255, 0, 9, 0, 0, 255, 9}, true, {1, 0, 0.2f, 0, 1, 0, 0, 0, 1}},
      {5123, "VEC3", {65535, 0, 0, 0, 65535, 0, 0, 0, 13107}, true, {1, 0, 0, 0, 1, 0, 0, 0, 0.2f}},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(std::string(c.type) + " " + std::to_string(c.component));
    TriGltf g = tri_gltf(false);
    while (g.bin.size() % 4) g.bin.push_back(0);
    const std::size_t at = g.bin.size();
    for (double v : c.values) {
      if (c.component == 5126) put_f32(g.bin, float(v));
      else if (c.component == 5121) g.bin.push_back(std::uint8_t(v));
      else {
        g.bin.push_back(std::uint8_t(int(v) & 0xFF));
        g.bin.push_back(std::uint8_t(int(v) >> 8));
      }
    }
    g.doc["buffers"][0]["byteLength"] = g.bin.size();
    g.doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", at}, {"byteLength", g.bin.size() - at}});
    nlohmann::json acc = {{"bufferView", 2}, {"componentType", c.component}, {"count", 3}, {"type", c.type}};
    if (c.normalized) acc["normalized"] = true;
    g.doc["accessors"].push_back(acc);
    g.doc["meshes"][0]["primitives"][0]["attributes"]["COLOR_0"] = 2;
    const Mesh m = import_gltf(embedded(g), false, lim);
    ASSERT_EQ(m.colors.size(), 9u);
    for (int i = 0; i < 9; ++i) EXPECT_NEAR(m.colors[std::size_t(i)], c.expect[i], 1e-7) << i;
    if (c.normalized) {  // an un-normalized integer colour is refused
      g.doc["accessors"][2].erase("normalized");
      expect_mesh_error([&] { import_gltf(embedded(g), false, lim); }, {"/accessors/2", "must be normalized"});
    }
  }
  // Wrong count, NaN.
  TriGltf g = tri_gltf(false);
  while (g.bin.size() % 4) g.bin.push_back(0);
  const std::size_t at = g.bin.size();
  for (float f : {1.f, 1.f, 1.f, 1.f, std::numeric_limits<float>::quiet_NaN(), 1.f}) put_f32(g.bin, f);
  g.doc["buffers"][0]["byteLength"] = g.bin.size();
  g.doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", at}, {"byteLength", 24}});
  g.doc["accessors"].push_back({{"bufferView", 2}, {"componentType", 5126}, {"count", 2}, {"type", "VEC3"}});
  g.doc["meshes"][0]["primitives"][0]["attributes"]["COLOR_0"] = 2;
  expect_mesh_error([&] { import_gltf(embedded(g), false, lim); },
                    {"/meshes/0/primitives/0/attributes/COLOR_0", "has 2 elements, POSITION has 3"});
}

TEST(VertexColors, ValidateChecksLengthAndValues) {
  Mesh m;
  m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  m.normals = {0, 0, 1, 0, 0, 1, 0, 0, 1};
  m.indices = {0, 1, 2};
  m.colors = {1, 1, 1};
  expect_mesh_error([&] { validate_mesh(m, "t", lim); }, {"colors and positions differ in length"});
  m.colors = {1, 1, 1, 1, 1, 1, 1, std::numeric_limits<float>::infinity(), 1};
  expect_mesh_error([&] { validate_mesh(m, "t", lim); }, {"vertex 2: colour is not finite"});
  m.colors = {1, 1, 1, 1, 1, 1, 1, 1, 1};
  validate_mesh(m, "t", lim);
}

// ============================================================================ texture coordinates
// Mesh::uvs has v = 0 at the image's top (glTF's convention); OBJ and PLY grow v upwards, so their
// importers store 1 - v. Generated fixtures only, values checked by hand.

// The uv of the mesh vertex at `position` (x, y) whose uv is nearest `near`: for split vertices.
bool has_vertex(const Mesh& m, float x, float y, float u, float v) {
  for (std::size_t i = 0; i < m.vertex_count(); ++i)
    if (m.positions[3 * i] == x && m.positions[3 * i + 1] == y && m.uvs[2 * i] == u && m.uvs[2 * i + 1] == v)
      return true;
  return false;
}

TEST(TexCoords, ObjVtFlippedAndSplitWherePositionsHaveSeveral) {
  // Two triangles sharing the edge v1-v3; v1 carries a different vt in each (a UV seam), v3 the same.
  const std::string obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n"
                          "vt 0 0\nvt 1 0\nvt 0 1\nvt 0.25 0.75\nvt 1 1\n"
                          "f 1/1 2/2 3/3\nf 2/2 4/5 3/3\nf 1/4 2/2 4/5\n";
  const Mesh m = import_obj(to_bytes(obj), lim);
  ASSERT_EQ(m.uvs.size(), 2 * m.vertex_count());
  EXPECT_EQ(m.vertex_count(), 5u);  // v1 twice (vt 1 and vt 4), the others once
  EXPECT_EQ(m.triangle_count(), 3u);
  EXPECT_TRUE(has_vertex(m, 0, 0, 0, 1));        // vt 0 0 -> (0, 1 - 0)
  EXPECT_TRUE(has_vertex(m, 0, 0, 0.25f, 0.25f));  // vt 0.25 0.75 -> (0.25, 0.25)
  EXPECT_TRUE(has_vertex(m, 1, 0, 1, 1));
  EXPECT_TRUE(has_vertex(m, 0, 1, 0, 0));
  EXPECT_TRUE(has_vertex(m, 1, 1, 1, 0));
  // No 'vn': the split copies of v1 share one smooth normal (no shading seam at a UV seam).
  expect_unit_normals(m);
  for (std::size_t i = 0; i < m.vertex_count(); ++i) EXPECT_NEAR(m.normals[3 * i + 2], 1.0f, 1e-6) << i;
  // Triangles keep their corners: triangle 0 is (v1, v2, v3) with vt (1, 2, 3).
  const std::uint32_t a = m.indices[0], b = m.indices[1], c = m.indices[2];
  EXPECT_EQ(m.uvs[2 * a + 1], 1.0f);
  EXPECT_EQ(m.uvs[2 * b], 1.0f);
  EXPECT_EQ(m.uvs[2 * c + 1], 0.0f);
}

TEST(TexCoords, ObjWithNormalsSplitsByVertexTextureAndNormal) {
  const std::string obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0.5 0.5\nvt 0 0\nvn 0 0 1\nvn 0 0 -1\n"
                          "f 1/1/1 2/2/1 3/2/1\nf 1/1/2 3/2/2 2/2/2\nf 1/2/1 2/2/1 3/2/1\n";
  const Mesh m = import_obj(to_bytes(obj), lim);
  // Distinct (v, vt, vn): (1,1,1) (2,2,1) (3,2,1) (1,1,2) (3,2,2) (2,2,2) (1,2,1) = 7.
  EXPECT_EQ(m.vertex_count(), 7u);
  ASSERT_EQ(m.uvs.size(), 14u);
  EXPECT_EQ(m.uvs[0], 0.5f);
  EXPECT_EQ(m.uvs[1], 0.5f);
  EXPECT_EQ(m.normals[3 * m.indices[3] + 2], -1.0f);  // the second triangle's file normals
  // A file whose faces name no vt: no uvs (and vt lines alone change nothing).
  EXPECT_TRUE(import_obj(to_bytes("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1 2 3\n"), lim).uvs.empty());
  // A corner without vt where others have one: uv (0, 0).
  const Mesh mixed = import_obj(to_bytes("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 1 0\nf 1/1 2/1 3/1\nf 2 4 3\n"), lim);
  ASSERT_EQ(mixed.uvs.size(), 2 * mixed.vertex_count());
  EXPECT_TRUE(has_vertex(mixed, 1, 1, 0, 0));
  EXPECT_TRUE(has_vertex(mixed, 1, 0, 1, 1));
  EXPECT_TRUE(has_vertex(mixed, 1, 0, 0, 0));  // v2 used with and without vt: two vertices
  // 'vt u' alone: v = 0, stored as 1.
  const Mesh one = import_obj(to_bytes("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0.5\nf 1/1 2/1 3/1\n"), lim);
  EXPECT_EQ(one.uvs, (std::vector<float>{0.5f, 1, 0.5f, 1, 0.5f, 1}));
}

TEST(TexCoords, ObjBadVtAreErrorsNamingTheLine) {
  expect_mesh_error([] { import_obj(to_bytes("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 nan\nf 1/1 2/1 3/1\n"), lim); },
                    {"obj: line 4", "'nan' is not finite"});
  expect_mesh_error([] { import_obj(to_bytes("vt inf 0\n"), lim); }, {"obj: line 1", "not finite"});
  expect_mesh_error([] { import_obj(to_bytes("vt 0 1e300\n"), lim); }, {"obj: line 1", "over the limit"});
  expect_mesh_error([] { import_obj(to_bytes("vt\n"), lim); }, {"obj: line 1", "'vt' needs 1 to 3 numbers"});
  expect_mesh_error([] { import_obj(to_bytes("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/1\n"), lim); },
                    {"obj: line 5", "texture index 2 out of range (1 texture coordinates)"});
}

TEST(TexCoords, PlyPairsOfEveryNameAndType) {
  const std::string head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n";
  const std::string face = "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
  struct Case {
    std::string props, rows;
    std::vector<float> want;
  };
  const Case cases[] = {
      {"property float s\nproperty float t\n", "0 0 0 0 0\n1 0 0 1 0.25\n0 1 0 2 -1\n", {0, 1, 1, 0.75f, 2, 2}},
      {"property double u\nproperty double v\n", "0 0 0 0.5 0.5\n1 0 0 1 1\n0 1 0 0 0\n", {0.5f, 0.5f, 1, 0, 0, 1}},
      {"property uchar texture_u\nproperty uchar texture_v\n", "0 0 0 255 0\n1 0 0 51 255\n0 1 0 0 51\n",
       {1, 1, 0.2f, 0, 0, 0.8f}},
      {"property ushort texture_s\nproperty ushort texture_t\n", "0 0 0 65535 0\n1 0 0 0 65535\n0 1 0 13107 0\n",
       {1, 1, 0, 0, 0.2f, 1}},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.props);
    const Mesh m = import_ply(to_bytes(head + c.props + face + c.rows + "3 0 1 2\n"), lim);
    ASSERT_EQ(m.uvs.size(), 6u);
    for (std::size_t i = 0; i < 6; ++i) EXPECT_NEAR(m.uvs[i], c.want[i], 1e-7) << i;
  }
  // Half a pair is an unknown property (skipped); no uvs.
  EXPECT_TRUE(import_ply(to_bytes(head + "property float s\n" + face + "0 0 0 1\n1 0 0 1\n0 1 0 1\n3 0 1 2\n"), lim)
                  .uvs.empty());
  // Binary little-endian floats, properties between others.
  Bytes bin = to_bytes("ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float u\n"
                       "property float y\nproperty float z\nproperty float v\nelement face 1\n"
                       "property list uchar int vertex_indices\nend_header\n");
  const float rows[3][5] = {{0, 0.5f, 0, 0, 0.5f}, {1, 1, 0, 0, 0}, {0, 0, 1, 0, 1}};
  for (const auto& r : rows)
    for (float f : r) put_f32(bin, f);
  bin.push_back(3);
  for (std::uint32_t i : {0u, 1u, 2u}) put_u32(bin, i);
  const Mesh b = import_ply(bin, lim);
  EXPECT_EQ(b.uvs, (std::vector<float>{0.5f, 0.5f, 1, 1, 0, 0}));
  EXPECT_EQ(b.positions[3], 1.0f);
}

TEST(TexCoords, PlyBadUvsAreErrorsNamingWhere) {
  const std::string head = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n";
  const std::string face = "element face 0\nproperty list uchar int vertex_indices\nend_header\n";
  expect_mesh_error([&] { import_ply(to_bytes(head + "property float s\nproperty float t\n" + face + "0 0 0 0 nan\n"), lim); },
                    {"ply: line 12", "vertex 0: texture coordinate t is not finite"});
  expect_mesh_error([&] { import_ply(to_bytes(head + "property int u\nproperty int v\n" + face + "0 0 0 0 0\n"), lim); },
                    {"ply: line 3", "'u' must be uchar, ushort, float or double"});
  Bytes bin = to_bytes("ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                       "property float z\nproperty float u\nproperty float v\nend_header\n");
  const std::size_t at = bin.size();
  for (float f : {0.f, 0.f, 0.f, std::numeric_limits<float>::quiet_NaN(), 0.f}) put_f32(bin, f);
  expect_mesh_error([&] { import_ply(bin, lim); },
                    {"ply: byte " + std::to_string(at + 12), "vertex 0: texture coordinate u is not finite"});
}

TEST(TexCoords, GltfTexcoord0FloatUbyteUshort) {
  struct Case {
    int component;
    std::vector<double> values;  // as stored
    bool normalized;
    float expect[6];
  };
  const Case cases[] = {
      {5126, {0, 0, 1, 0, 0.25, -3}, false, {0, 0, 1, 0, 0.25f, -3}},  // float: as given, v as given
      {5121, {255, 0, 51, 255, 0, 102}, true, {1, 0, 0.2f, 1, 0, 0.4f}},
      {5123, {65535, 0, 0, 13107, 65535, 65535}, true, {1, 0, 0, 0.2f, 1, 1}},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.component);
    TriGltf g = tri_gltf(false);
    while (g.bin.size() % 4) g.bin.push_back(0);
    const std::size_t at = g.bin.size();
    for (double v : c.values) {
      if (c.component == 5126) put_f32(g.bin, float(v));
      else if (c.component == 5121) g.bin.push_back(std::uint8_t(v));
      else {
        g.bin.push_back(std::uint8_t(int(v) & 0xFF));
        g.bin.push_back(std::uint8_t(int(v) >> 8));
      }
    }
    // ubyte VEC2 elements are 2 bytes: a vertex attribute stride must be a multiple of 4 in glTF,
    // but tightly packed data is what most writers emit for accessors, and the importer accepts both.
    g.doc["buffers"][0]["byteLength"] = g.bin.size();
    g.doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", at}, {"byteLength", g.bin.size() - at}});
    nlohmann::json acc = {{"bufferView", 2}, {"componentType", c.component}, {"count", 3}, {"type", "VEC2"}};
    if (c.normalized) acc["normalized"] = true;
    g.doc["accessors"].push_back(acc);
    g.doc["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] = 2;
    for (bool binary : {false, true}) {
      const Mesh m = binary ? import_gltf(glb(g), true, lim) : import_gltf(embedded(g), false, lim);
      ASSERT_EQ(m.uvs.size(), 6u);
      for (int i = 0; i < 6; ++i) EXPECT_NEAR(m.uvs[std::size_t(i)], c.expect[i], 1e-7) << i;
    }
    if (c.normalized) {
      g.doc["accessors"][2].erase("normalized");
      expect_mesh_error([&] { import_gltf(embedded(g), false, lim); }, {"/accessors/2", "TEXCOORD_0", "must be normalized"});
    }
  }
  // NaN, wrong type, wrong count: each names the accessor or attribute.
  TriGltf g = tri_gltf(false);
  while (g.bin.size() % 4) g.bin.push_back(0);
  const std::size_t at = g.bin.size();
  for (float f : {0.f, 0.f, 1.f, std::numeric_limits<float>::quiet_NaN(), 0.f, 1.f}) put_f32(g.bin, f);
  g.doc["buffers"][0]["byteLength"] = g.bin.size();
  g.doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", at}, {"byteLength", 24}});
  g.doc["accessors"].push_back({{"bufferView", 2}, {"componentType", 5126}, {"count", 3}, {"type", "VEC2"}});
  g.doc["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] = 2;
  expect_mesh_error([&] { import_gltf(embedded(g), false, lim); },
                    {"gltf: /accessors/2", "element 1: texture coordinate is not finite"});
  g.doc["accessors"][2]["type"] = "VEC3";
  g.doc["accessors"][2]["count"] = 2;
  expect_mesh_error([&] { import_gltf(embedded(g), false, lim); }, {"/accessors/2", "type must be VEC2"});
  g.doc["accessors"][2]["type"] = "VEC2";
  expect_mesh_error([&] { import_gltf(embedded(g), false, lim); },
                    {"/meshes/0/primitives/0/attributes/TEXCOORD_0", "has 2 elements, POSITION has 3"});
}

TEST(TexCoords, GltfPrimitivesWithoutTexcoordGetZeros) {
  // Two nodes on the one mesh, whose primitive has TEXCOORD_0, plus a second mesh without: the merged
  // mesh has uvs for every vertex, (0, 0) for the untextured primitive.
  TriGltf g = tri_gltf(false);
  while (g.bin.size() % 4) g.bin.push_back(0);
  const std::size_t at = g.bin.size();
  for (float f : {0.f, 0.f, 1.f, 0.f, 0.f, 1.f}) put_f32(g.bin, f);
  g.doc["buffers"][0]["byteLength"] = g.bin.size();
  g.doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", at}, {"byteLength", 24}});
  g.doc["accessors"].push_back({{"bufferView", 2}, {"componentType", 5126}, {"count", 3}, {"type", "VEC2"}});
  nlohmann::json plain = g.doc["meshes"][0];
  g.doc["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] = 2;
  g.doc["meshes"].push_back(plain);
  g.doc["nodes"] = {{{"mesh", 1}}, {{"mesh", 0}}};
  g.doc["scenes"][0]["nodes"] = {0, 1};
  const Mesh m = import_gltf(embedded(g), false, lim);
  ASSERT_EQ(m.vertex_count(), 6u);
  EXPECT_EQ(m.uvs, (std::vector<float>{0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 1}));
}

// ============================================================================ OBJ + MTL materials
// The CLI's reader (folder_resources): mtllib and map_Kd next to the OBJ, never outside its folder.

struct ObjFolder {
  fs::path dir;
  explicit ObjFolder(const std::string& name) {
    dir = fs::temp_directory_path() / ("clshade-mtl-" + name + "-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir / "inner");
  }
  ~ObjFolder() { fs::remove_all(dir); }
  void write(const std::string& name, const std::string& text) const {
    std::ofstream(dir / name, std::ios::binary) << text;
  }
  void write(const std::string& name, const std::vector<std::uint8_t>& bytes) const {
    std::ofstream(dir / name, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()),
                                                      static_cast<std::streamsize>(bytes.size()));
  }
  std::string path(const std::string& name) const { return (dir / name).string(); }
};

std::vector<std::uint8_t> checker_png(int size) {
  Rgba8Image img;
  img.width = img.height = size;
  img.pixels.assign(std::size_t(size * size * 4), 255);
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x)
      if ((x + y) % 2) img.pixels[std::size_t((y * size + x) * 4)] = 0;
  return encode_png(img);
}

const std::string kQuadObj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n";

TEST(ObjMaterials, MtllibUsemtlKdAndMapKdNextToTheFile) {
  ObjFolder f("ok");
  f.write("checker.png", checker_png(4));
  f.write("box.mtl", "# materials\nnewmtl red\nKd 1 0 0\nKa 0.1 0.1 0.1\nillum 2\n"
                     "newmtl checker\nKd 0.5 0.5 0.5\nmap_Kd -s 2 2 1 -clamp on checker.png\n");
  f.write("box.obj", "mtllib box.mtl\n" + kQuadObj + "f 1/1 2/2 3/3\nusemtl checker\nf 1/1 3/3 4/4\nusemtl red\nf 1/1 2/2 4/4\n");
  const Mesh m = load_mesh_file(f.path("box.obj"), lim);
  ASSERT_EQ(m.triangle_count(), 3u);
  // Faces before any usemtl: a white material of no name; then checker, red, in order of first use.
  ASSERT_EQ(m.materials.size(), 3u);
  EXPECT_EQ(m.triangle_materials, (std::vector<std::uint32_t>{0, 1, 2}));
  EXPECT_EQ(m.materials[0].name, "");
  EXPECT_FALSE(m.materials[0].kd_texture);
  EXPECT_EQ(m.materials[1].name, "checker");
  EXPECT_FLOAT_EQ(m.materials[1].kd[0], 0.5f);
  ASSERT_TRUE(m.materials[1].kd_texture);
  EXPECT_EQ(m.materials[1].kd_texture->width, 4);
  EXPECT_EQ(m.materials[1].kd_texture->sampler.wrap_s, WrapMode::clamp);
  // -s 2 2 in OBJ's v-up space: scale 2, v offset 1 - 2 - 0 = -1 in Mesh::uvs' v-down space.
  EXPECT_EQ(m.materials[1].transform.scale[0], 2.0);
  EXPECT_EQ(m.materials[1].transform.scale[1], 2.0);
  EXPECT_EQ(m.materials[1].transform.offset[1], -1.0);
  EXPECT_EQ(m.materials[2].name, "red");
  EXPECT_FLOAT_EQ(m.materials[2].kd[1], 0.0f);
  EXPECT_FALSE(m.materials[2].kd_texture);
  // Without a reader (the server) mtllib and usemtl are ignored: no materials, no file opened.
  std::ifstream in(f.path("box.obj"), std::ios::binary);
  const Bytes bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const Mesh plain = import_obj(bytes, lim);
  EXPECT_TRUE(plain.materials.empty());
  EXPECT_EQ(plain.triangle_count(), 3u);
}

TEST(ObjMaterials, PathsOutsideTheFolderAreRefused) {
  ObjFolder f("out");
  const fs::path outside = f.dir.parent_path() / ("clshade-mtl-outside-" + std::to_string(::getpid()) + ".mtl");
  std::ofstream(outside) << "newmtl a\nKd 1 1 1\n";
  f.write("inner/ok.mtl", "newmtl a\nKd 1 1 1\nmap_Kd ../" + outside.filename().string() + "\n");
  const std::string tri = kQuadObj + "usemtl a\nf 1/1 2/2 3/3\n";
  struct Case {
    std::string mtllib, expect;
  };
  const Case cases[] = {
      {"../" + outside.filename().string(), "leaves the mesh file's folder"},
      {outside.string(), "is an absolute path"},
      {"missing.mtl", "cannot open 'missing.mtl'"},
      {"../no-such-file.mtl", "leaves the mesh file's folder"},  // refused before any look at the disk
      {"link.mtl", "leaves the mesh file's folder"},  // a symlink out of the folder
      {"inner", "is not a regular file"},
  };
  fs::create_symlink(outside, f.dir / "link.mtl");
  for (const Case& c : cases) {
    SCOPED_TRACE(c.mtllib);
    f.write("a.obj", "mtllib " + c.mtllib + "\n" + tri);
    expect_mesh_error([&] { load_mesh_file(f.path("a.obj"), lim); }, {"obj: line 1", "mtllib", c.expect});
  }
  // map_Kd leaving the folder (from an MTL in a subfolder): refused naming the MTL line.
  f.write("b.obj", "mtllib inner/ok.mtl\n" + tri);
  expect_mesh_error([&] { load_mesh_file(f.path("b.obj"), lim); },
                    {"inner/ok.mtl line 1", "map_Kd", "leaves the mesh file's folder"});
  fs::remove(outside);
}

TEST(ObjMaterials, BadMaterialsAreErrorsNamingTheLine) {
  ObjFolder f("bad");
  f.write("not.png", std::string("this is not an image"));
  f.write("m.mtl", "newmtl img\nmap_Kd not.png\nnewmtl neg\nKd 1 -1 1\n");
  f.write("a.obj", "mtllib m.mtl\n" + kQuadObj + "usemtl img\nf 1/1 2/2 3/3\n");
  expect_mesh_error([&] { load_mesh_file(f.path("a.obj"), lim); }, {"obj: m.mtl line 4", "Kd '-1' is negative"});
  f.write("m.mtl", "newmtl img\nmap_Kd not.png\n");
  expect_mesh_error([&] { load_mesh_file(f.path("a.obj"), lim); },
                    {"m.mtl line 1", "map_Kd 'not.png'", "not a PNG or JPEG file"});
  f.write("a.obj", "mtllib m.mtl\n" + kQuadObj + "usemtl nothing\nf 1/1 2/2 3/3\n");
  expect_mesh_error([&] { load_mesh_file(f.path("a.obj"), lim); },
                    {"obj: line 10", "usemtl 'nothing' names no material"});
  f.write("m.mtl", "Kd 1 1 1\n");
  expect_mesh_error([&] { load_mesh_file(f.path("a.obj"), lim); }, {"m.mtl line 1", "'Kd' before any 'newmtl'"});
}

// Ka, Ks, Ns, Ke of an MTL: read where given (absent: the scene's "default" supplies them), with the
// rules of the scene's own keys (each >= 0 and finite; Ks above 1 is allowed, as the scene's ks is);
// a bad value is an error naming the file, the line and the value.
TEST(ObjMaterials, MtlKaKsNsKeWhereGivenAndTheirErrors) {
  ObjFolder f("phong");
  f.write("m.mtl", "newmtl shiny\nKd 0.8 0 0\nKs 1.5 1 0.5\nNs 96\nKa 0.25\nd 0.5\nillum 2\n"
                   "newmtl glow\nKd 0 0 0.2\nKe 0 0 1.5\nTr 0.1\nNi 1.45\n");
  f.write("a.obj", "mtllib m.mtl\n" + kQuadObj + "usemtl shiny\nf 1/1 2/2 3/3\nusemtl glow\nf 1/1 3/3 4/4\n");
  const Mesh m = load_mesh_file(f.path("a.obj"), lim);
  ASSERT_EQ(m.materials.size(), 2u);
  const MeshMaterial &shiny = m.materials[0], &glow = m.materials[1];
  ASSERT_TRUE(shiny.ks && shiny.shininess && shiny.ka);
  EXPECT_EQ(*shiny.ks, (MeshMaterial::Rgb{1.5f, 1.0f, 0.5f}));
  EXPECT_EQ(*shiny.shininess, 96.0f);
  EXPECT_EQ(*shiny.ka, (MeshMaterial::Rgb{0.25f, 0.25f, 0.25f}));  // one number: all three
  EXPECT_FALSE(shiny.emission);
  ASSERT_TRUE(glow.emission);
  EXPECT_EQ(*glow.emission, (MeshMaterial::Rgb{0.0f, 0.0f, 1.5f}));
  EXPECT_FALSE(glow.ks);
  EXPECT_FALSE(glow.shininess);
  EXPECT_FALSE(glow.ka);
  EXPECT_EQ(glow.kd[2], 0.2f);

  const std::string obj = "mtllib m.mtl\n" + kQuadObj + "usemtl a\nf 1/1 2/2 3/3\n";
  f.write("a.obj", obj);
  const std::pair<const char*, const char*> bad[] = {
      {"Ns -1", "Ns '-1' is negative"},
      {"Ns nan", "number 'nan' is not finite"},
      {"Ns 1 2", "'Ns' needs 1 number"},
      {"Ks 0.5 nan 0.5", "number 'nan' is not finite"},
      {"Ks 0.5 -0.5 0.5", "Ks '-0.5' is negative"},
      {"Ke 1 1", "'Ke' needs 1 or 3 numbers"},
      {"Ke -2", "Ke '-2' is negative"},
      {"Ka inf", "number 'inf' is not finite"},
      {"Ks spectral x.rfl", "'Ks spectral' is not supported"},
  };
  for (const auto& [line, expect] : bad) {
    SCOPED_TRACE(line);
    f.write("m.mtl", std::string("newmtl a\nKd 1 1 1\n") + line + "\n");
    expect_mesh_error([&] { load_mesh_file(f.path("a.obj"), lim); }, {"obj: m.mtl line 3", expect});
  }
  f.write("m.mtl", "Ns 10\n");
  expect_mesh_error([&] { load_mesh_file(f.path("a.obj"), lim); }, {"m.mtl line 1", "'Ns' before any 'newmtl'"});
}

}  // namespace
}  // namespace clshade
