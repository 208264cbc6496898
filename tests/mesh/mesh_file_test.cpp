// The stored mesh format (render/mesh/mesh_file.h): v3 round trips colours and uvs; v5 materials with
// their textures' image files and the ka / ks / emission / shininess a file gave; v1, v2 and v4
// files, laid out by hand here, still load; damaged files are refused.
#include "render/mesh/mesh_file.h"

#include <cstdint>
#include <cstring>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "render/error.h"
#include "render/image/image_decode.h"
#include "render/image/preview.h"
#include "render/image/texture.h"

namespace {

using clshade::deserialize_mesh;
using clshade::Limits;
using clshade::Mesh;
using clshade::MeshError;
using clshade::serialize_mesh;
using namespace clshade;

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
  bad[24] = 4;  // the materials flag in a version 3 file
  EXPECT_THROW(deserialize_mesh(bad, Limits{}), MeshError);
  bad[24] = 8;  // an unknown flag
  EXPECT_THROW(deserialize_mesh(bad, Limits{}), MeshError);
  bad = v3;
  bad[4] = 6;  // a version from the future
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

// A 3x2 RGBA PNG (texel (x, y) = (80 x, 100 y, 7, 255)).
std::shared_ptr<const std::vector<std::uint8_t>> png_3x2() {
  Rgba8Image img;
  img.width = 3;
  img.height = 2;
  for (int y = 0; y < 2; ++y)
    for (int x = 0; x < 3; ++x)
      for (int v : {80 * x, 100 * y, 7, 255}) img.pixels.push_back(static_cast<std::uint8_t>(v));
  return std::make_shared<const std::vector<std::uint8_t>>(encode_png(img, false));
}

// Two triangles, three materials: textured (mirrored / clamp, nearest, a transform), the same image
// with another sampler, and a plain one (triangle 1).
Mesh with_materials() {
  Mesh m = triangle();
  m.positions.insert(m.positions.end(), {0, 0, 1, 1, 0, 1, 0, 1, 1});
  m.normals.insert(m.normals.end(), {0, 0, 1, 0, 0, 1, 0, 0, 1});
  m.colors.insert(m.colors.end(), {1, 1, 1, 1, 1, 1, 1, 1, 1});
  m.uvs.insert(m.uvs.end(), {0, 0, 1, 0, 0, 1});
  m.indices.insert(m.indices.end(), {3, 4, 5});
  const auto file = png_3x2();
  const DecodedImage img = decode_image(*file, Limits{});
  MeshMaterial a;
  a.name = "painted";
  a.kd[0] = 0.5f;
  a.kd_texture = std::make_shared<const Texture>(
      make_texture(img, ColorSpace::srgb, Sampler{WrapMode::mirrored_repeat, WrapMode::clamp, TextureFilter::nearest}, Limits{}));
  a.kd_texture_file = file;
  a.transform.offset[0] = 0.25;
  a.transform.scale[1] = -2;
  a.transform.rotation = 1.5;
  MeshMaterial b = a;
  b.name = "same image, trilinear";
  b.kd_texture = std::make_shared<const Texture>(make_texture(img, ColorSpace::srgb, Sampler{}, Limits{}));
  MeshMaterial c;
  c.name = "plain";
  c.kd[2] = 0.125f;
  c.ks = MeshMaterial::Rgb{0.5f, 0.25f, 2.0f};  // what an MTL Ks / a glTF mapping gives
  c.shininess = 0.0f;
  c.emission = MeshMaterial::Rgb{0.0f, 0.0f, 0.75f};
  b.ka = MeshMaterial::Rgb{0.125f, 0.0f, 1.0f};
  b.double_sided = true;
  c.double_sided = false;
  m.materials = {a, b, c};
  m.triangle_materials = {0, 2};
  return m;
}

TEST(StoredMesh, VersionFiveKeepsMaterialsTheirTexturesAndPhongTerms) {
  const Mesh m = with_materials();
  const std::string v4 = serialize_mesh(m);  // (named v4 before version 5; the checks are v5's)
  std::uint32_t version = 0, flags = 0;
  std::memcpy(&version, v4.data() + 4, 4);
  std::memcpy(&flags, v4.data() + 24, 4);
  EXPECT_EQ(version, 5u);
  EXPECT_EQ(flags, 7u);
  // The image is stored once although two materials use it (with different samplers).
  const std::size_t fixed = 32 + 6 * 11 * 4 + 2 * 3 * 4, section = 8 + 2 * 4;
  // 64 bytes of v4's record + 44 of v5's terms; names padded to 4: "painted" (7), 21, "plain" (5).
  const std::size_t records = 3 * (64 + 44) + (8 + 24 + 8);
  EXPECT_EQ(v4.size(), fixed + section + records + 8 + ((m.materials[0].kd_texture_file->size() + 3) / 4) * 4);
  const Mesh back = deserialize_mesh(v4, Limits{});
  EXPECT_EQ(back.positions, m.positions);
  EXPECT_EQ(back.uvs, m.uvs);
  EXPECT_EQ(back.triangle_materials, m.triangle_materials);
  ASSERT_EQ(back.materials.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    SCOPED_TRACE(i);
    const MeshMaterial &x = m.materials[i], &y = back.materials[i];
    EXPECT_EQ(y.name, x.name);
    for (int k = 0; k < 3; ++k) EXPECT_EQ(y.kd[k], x.kd[k]);
    EXPECT_EQ(y.transform.offset[0], x.transform.offset[0]);
    EXPECT_EQ(y.transform.scale[1], x.transform.scale[1]);
    EXPECT_EQ(y.transform.rotation, x.transform.rotation);
    EXPECT_EQ(y.ka, x.ka);  // given or not, and the values
    EXPECT_EQ(y.ks, x.ks);
    EXPECT_EQ(y.emission, x.emission);
    EXPECT_EQ(y.shininess, x.shininess);
    EXPECT_EQ(y.double_sided, x.double_sided);
    ASSERT_EQ(bool(y.kd_texture), bool(x.kd_texture));
    if (!x.kd_texture) continue;
    EXPECT_EQ(*y.kd_texture_file, *x.kd_texture_file);
    EXPECT_EQ(y.kd_texture->sampler.wrap_s, x.kd_texture->sampler.wrap_s);
    EXPECT_EQ(y.kd_texture->sampler.wrap_t, x.kd_texture->sampler.wrap_t);
    EXPECT_EQ(y.kd_texture->sampler.filter, x.kd_texture->sampler.filter);
    EXPECT_EQ(y.kd_texture->texels, x.kd_texture->texels);  // decoded again: the same texels and mips
  }
  EXPECT_EQ(back.materials[0].kd_texture_file, back.materials[1].kd_texture_file);  // one image, shared
  EXPECT_EQ(serialize_mesh(back), v4);  // and stored again byte for byte
  // Without materials: version 3, as before.
  Mesh plain = m;
  plain.materials.clear();
  plain.triangle_materials.clear();
  EXPECT_EQ(serialize_mesh(plain), by_hand(3, 3, plain, true, true));
  // A texture without the image file it came from (e.g. an OBJ's map_Kd) cannot be stored.
  Mesh no_file = m;
  no_file.materials[0].kd_texture_file.reset();
  EXPECT_THROW(serialize_mesh(no_file), std::invalid_argument);
}

TEST(StoredMesh, DamagedMaterialSectionsAreRefused) {
  const std::string v4 = serialize_mesh(with_materials());
  const std::size_t at = 32 + 6 * 11 * 4 + 2 * 3 * 4;  // the material count
  auto refused = [](std::string bytes, const char* why) {
    SCOPED_TRACE(why);
    EXPECT_THROW(deserialize_mesh(bytes, Limits{}), MeshError);
  };
  refused(v4.substr(0, v4.size() - 1), "truncated image");
  refused(v4.substr(0, at + 4), "truncated section");
  refused(v4 + std::string(4, '\0'), "trailing bytes");
  std::string bad = v4;
  bad[at] = 0;  // no materials
  refused(bad, "material count 0");
  bad = v4;
  bad[at + 8] = 5;  // triangle 0 uses material 5
  refused(bad, "triangle material out of range");
  bad = v4;
  bad[at + 16 + 12] = 3;  // material 0 names image 3
  refused(bad, "image index out of range");
  bad = v4;
  bad[at + 16 + 16] = 9;  // wrap_s 9
  refused(bad, "unknown wrap mode");
  bad = v4;
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(bad.data() + at + 16, &nan, 4);  // material 0's kd
  refused(bad, "NaN kd");
  bad = v4;
  bad[at + 16 + 60] = 64;  // material 0's given bits: an unknown field
  refused(bad, "unknown given bit");
  bad = v4;
  bad[at + 16 + 60] = 32;  // double_sided's value without its "given" bit
  refused(bad, "double_sided value not given");
  bad = v4;
  const float minus = -1.0f;
  std::memcpy(bad.data() + at + 16 + 64 + 12, &minus, 4);  // material 0's ks (not given, but must be the 0 written)
  refused(bad, "negative ks");
  bad = v4;
  bad[bad.size() - 20] ^= 0x55;  // inside the PNG: its CRC no longer matches
  refused(bad, "damaged image");
  Limits small;
  small.max_texture_side = 2;  // lowered since the mesh was stored: over a limit, not a broken file
  EXPECT_THROW(deserialize_mesh(v4, small), CostError);
}

// A version 4 file (stored before v5), laid out by hand: it still loads, each material with its kd
// and texture and no other term, so it renders as it did (the scene's "default" supplies ka, ks,
// shininess and emission); written again it is version 5.
TEST(StoredMesh, VersionFourStillLoadsWithKdAndTextureOnly) {
  Mesh m = triangle();
  m.positions.insert(m.positions.end(), {0, 0, 1, 1, 0, 1, 0, 1, 1});
  m.normals.insert(m.normals.end(), {0, 0, 1, 0, 0, 1, 0, 0, 1});
  m.colors.insert(m.colors.end(), {1, 1, 1, 1, 1, 1, 1, 1, 1});
  m.uvs.insert(m.uvs.end(), {0, 0, 1, 0, 0, 1});
  m.indices.insert(m.indices.end(), {3, 4, 5});
  std::string s = by_hand(4, 7, m, true, true);
  const auto png = png_3x2();
  put(s, std::uint32_t{2});  // materials
  put(s, std::uint32_t{1});  // images
  put(s, std::uint32_t{1});  // triangle 0: material 1
  put(s, std::uint32_t{0});  // triangle 1: material 0
  auto record = [&s](float r, float g, float b, std::int32_t image, const std::string& name) {
    for (float k : {r, g, b}) put(s, k);
    put(s, image);
    s.append({0, 0, 2, 0});  // wrap_s, wrap_t, filter, colour space: repeat, repeat, trilinear, sRGB
    for (double d : {0.0, 0.0, 1.0, 1.0, 0.0}) put(s, d);                 // offset, scale, rotation
    put(s, std::uint32_t(name.size()));
    s += name;
    while (s.size() % 4) s.push_back('\0');
  };
  record(0.5f, 0.25f, 1.0f, -1, "plain");
  record(1.0f, 1.0f, 1.0f, 0, "painted");
  put(s, std::uint64_t{png->size()});
  s.append(reinterpret_cast<const char*>(png->data()), png->size());
  while (s.size() % 4) s.push_back('\0');

  const Mesh back = deserialize_mesh(s, Limits{});
  ASSERT_EQ(back.materials.size(), 2u);
  EXPECT_EQ(back.triangle_materials, (std::vector<std::uint32_t>{1, 0}));
  EXPECT_EQ(back.materials[0].name, "plain");
  EXPECT_EQ(back.materials[0].kd[1], 0.25f);
  EXPECT_FALSE(back.materials[0].kd_texture);
  ASSERT_TRUE(back.materials[1].kd_texture);
  EXPECT_EQ(back.materials[1].kd_texture->width, 3);
  for (const MeshMaterial& mm : back.materials) {
    EXPECT_FALSE(mm.ka.has_value());
    EXPECT_FALSE(mm.ks.has_value());
    EXPECT_FALSE(mm.emission.has_value());
    EXPECT_FALSE(mm.shininess.has_value());
    EXPECT_FALSE(mm.double_sided.has_value());
  }
  const std::string again = serialize_mesh(back);
  std::uint32_t version = 0;
  std::memcpy(&version, again.data() + 4, 4);
  EXPECT_EQ(version, 5u);
  EXPECT_EQ(again.size(), s.size() + 2 * 44);  // each record gains the given bits and the four terms
  const Mesh back5 = deserialize_mesh(again, Limits{});
  EXPECT_EQ(back5.materials[1].name, "painted");
  EXPECT_FALSE(back5.materials[1].ks.has_value());
  // A v4 record read as v5 (the version word changed, nothing else) is refused, not misread.
  std::string as5 = s;
  as5[4] = 5;
  EXPECT_THROW(deserialize_mesh(as5, Limits{}), MeshError);
}

}  // namespace
