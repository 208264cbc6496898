// The stored mesh format (render/mesh/mesh_file.h): v3 round trips colours and uvs; v1 and v2 files,
// laid out by hand here, still load; damaged files are refused.
#include "render/mesh/mesh_file.h"

#include <cstdint>
#include <cstring>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "render/error.h"

namespace {

using clshade::deserialize_mesh;
using clshade::Limits;
using clshade::Mesh;
using clshade::MeshError;
using clshade::serialize_mesh;

Mesh triangle() {
  Mesh m;
  m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  m.normals = {0, 0, 1, 0, 0, 1, 0, 0, 1};
  m.colors = {1, 0, 0, 0, 0.5f, 0, 0, 0, 0.25f};
  m.uvs = {0, 0, 1, 0, 0.5f, 1e6f};
  m.indices = {0, 1, 2};
  return m;
}

template <class T>
void put(std::string& s, T v) {
  s.append(reinterpret_cast<const char*>(&v), sizeof v);
}

// magic, version, counts, [flags, reserved], then the arrays given.
std::string by_hand(std::uint32_t version, std::uint32_t flags, const Mesh& m, bool colors, bool uvs) {
  std::string s = "CLSM";
  put(s, version);
  put(s, std::uint64_t{m.vertex_count()});
  put(s, std::uint64_t{m.triangle_count()});
  if (version >= 2) {
    put(s, flags);
    put(s, std::uint32_t{0});
  }
  s.append(reinterpret_cast<const char*>(m.positions.data()), m.positions.size() * 4);
  s.append(reinterpret_cast<const char*>(m.normals.data()), m.normals.size() * 4);
  if (colors) s.append(reinterpret_cast<const char*>(m.colors.data()), m.colors.size() * 4);
  if (uvs) s.append(reinterpret_cast<const char*>(m.uvs.data()), m.uvs.size() * 4);
  s.append(reinterpret_cast<const char*>(m.indices.data()), m.indices.size() * 4);
  return s;
}

TEST(StoredMesh, VersionThreeRoundTripsColoursAndUvs) {
  const Mesh m = triangle();
  const std::string v3 = serialize_mesh(m);
  ASSERT_EQ(v3.size(), 32u + 3 * (3 + 3 + 3 + 2) * 4 + 3 * 4);
  EXPECT_EQ(v3, by_hand(3, 3, m, true, true));  // the layout is exactly the documented one
  const Mesh back = deserialize_mesh(v3, Limits{});
  EXPECT_EQ(back.positions, m.positions);
  EXPECT_EQ(back.normals, m.normals);
  EXPECT_EQ(back.colors, m.colors);
  EXPECT_EQ(back.uvs, m.uvs);
  EXPECT_EQ(back.indices, m.indices);

  Mesh plain = m;
  plain.colors.clear();
  const Mesh uv_only = deserialize_mesh(serialize_mesh(plain), Limits{});
  EXPECT_TRUE(uv_only.colors.empty());
  EXPECT_EQ(uv_only.uvs, m.uvs);
  plain.uvs.clear();
  const Mesh bare = deserialize_mesh(serialize_mesh(plain), Limits{});
  EXPECT_TRUE(bare.colors.empty());
  EXPECT_TRUE(bare.uvs.empty());
}

TEST(StoredMesh, VersionOneAndTwoFilesStillLoad) {
  const Mesh m = triangle();
  const Mesh v1 = deserialize_mesh(by_hand(1, 0, m, false, false), Limits{});
  EXPECT_EQ(v1.positions, m.positions);
  EXPECT_TRUE(v1.colors.empty());
  EXPECT_TRUE(v1.uvs.empty());
  const Mesh v2 = deserialize_mesh(by_hand(2, 1, m, true, false), Limits{});
  EXPECT_EQ(v2.colors, m.colors);
  EXPECT_TRUE(v2.uvs.empty());
  // The uv flag did not exist in version 2.
  EXPECT_THROW(deserialize_mesh(by_hand(2, 3, m, true, true), Limits{}), MeshError);
}

TEST(StoredMesh, DamagedFilesAreRefused) {
  const std::string v3 = serialize_mesh(triangle());
  std::string bad = v3;
  bad[24] = 4;  // an unknown flag
  EXPECT_THROW(deserialize_mesh(bad, Limits{}), MeshError);
  bad = v3;
  bad[4] = 4;  // a version from the future
  EXPECT_THROW(deserialize_mesh(bad, Limits{}), MeshError);
  EXPECT_THROW(deserialize_mesh(v3.substr(0, v3.size() - 4), Limits{}), MeshError);
  EXPECT_THROW(deserialize_mesh("CLSM", Limits{}), MeshError);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  bad = v3;  // a NaN colour (vertex 0, green)
  std::memcpy(bad.data() + 32 + 2 * 36 + 4, &nan, 4);
  EXPECT_THROW(deserialize_mesh(bad, Limits{}), MeshError);
  bad = v3;  // a NaN uv (vertex 1, u)
  std::memcpy(bad.data() + 32 + 3 * 36 + 8, &nan, 4);
  EXPECT_THROW(deserialize_mesh(bad, Limits{}), MeshError);
  bad = v3;  // an index out of range
  bad[bad.size() - 4] = 7;
  EXPECT_THROW(deserialize_mesh(bad, Limits{}), MeshError);
}

}  // namespace
