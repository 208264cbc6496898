// Parameter packing of the OpenCL host (render/cl/pack.h) without a device: band geometry, want
// bits, area-light samples, the device structs of a hand-built FrameSetup and the mesh upload plan,
// each against values computed by hand.
#include <gtest/gtest.h>

#include <cstring>
#include <memory>
#include <stdexcept>
#include <vector>

#include "render/cl/cl_renderer.h"
#include "render/cl/pack.h"
#include "render/image/texture.h"

namespace clshade {
namespace {

using namespace cl_layout;
using namespace cl_pack;

TEST(ClPack, BandLayoutOfWholeTileRows) {
  // 100 x 40: 7 x 3 tiles, padded width 112; 4 Mi pixels hold every tile row.
  BandLayout b = band_layout(100, 40, std::size_t(4) << 20);
  EXPECT_EQ(b.tiles_x, 7);
  EXPECT_EQ(b.tiles_y, 3);
  EXPECT_EQ(b.padded_width, 112);
  EXPECT_EQ(b.band_tiles, 3);
  EXPECT_EQ(b.band_rows, 48);
  EXPECT_EQ(b.plane_stride, 112u * 48u);
  EXPECT_EQ(b.tile_count(), 21u);
  EXPECT_EQ(b.band_count(), 1);
  // 2048 pixels: one tile row of 112 x 16 = 1792 pixels per band, 3 bands.
  b = band_layout(100, 40, 2048);
  EXPECT_EQ(b.band_tiles, 1);
  EXPECT_EQ(b.band_rows, 16);
  EXPECT_EQ(b.plane_stride, 1792u);
  EXPECT_EQ(b.band_count(), 3);
  // 4000 pixels: two tile rows (3584) per band; the last band has one.
  b = band_layout(100, 40, 4000);
  EXPECT_EQ(b.band_tiles, 2);
  EXPECT_EQ(b.band_count(), 2);
  // A band smaller than one tile row still holds one; a 1x1 image is one tile.
  b = band_layout(1, 1, 1);
  EXPECT_EQ(b.tiles_x, 1);
  EXPECT_EQ(b.band_tiles, 1);
  EXPECT_EQ(b.plane_stride, 256u);
  b = band_layout(1920, 1080, std::size_t(4) << 20);  // 120 x 68 tiles, all in one band
  EXPECT_EQ(b.tiles_x, 120);
  EXPECT_EQ(b.tiles_y, 68);
  EXPECT_EQ(b.band_count(), 1);
  EXPECT_EQ(b.plane_stride, 1920u * 1088u);
}

TEST(ClPack, WantBits) {
  Outputs o;
  o.channels = {OutputChannel::rgba, OutputChannel::z};
  o.pixel_type = PixelType::half;
  EXPECT_EQ(want_bits(o), kWantRgba | kWantZ | kWantHalf);
  EXPECT_EQ(want_bits(o), 1u + 4u + 64u);
  o.channels = {OutputChannel::n, OutputChannel::p, OutputChannel::albedo, OutputChannel::id};
  o.pixel_type = PixelType::float32;
  EXPECT_EQ(want_bits(o), 8u + 16u + 2u + 32u);
  o.channels.clear();
  EXPECT_EQ(want_bits(o), 0u);
}

LightSetup area_light(float px, float py, float pz, float ux, float vz, int k, float r) {
  LightSetup l{};
  l.type = LightType::area;
  l.position[0] = px, l.position[1] = py, l.position[2] = pz;
  l.u[0] = ux;
  l.v[2] = vz;
  l.radiance[0] = r, l.radiance[1] = 2 * r, l.radiance[2] = 3 * r;
  l.samples = k;
  return l;
}

TEST(ClPack, AreaLightSamplesByHand) {
  LightSetup point{};
  point.type = LightType::point;
  // k = 2: fu, fv in {-0.25, 0.25}; position (1, 2, 3), u = (2, 0, 0), v = (0, 0, 4):
  // x = 1 + 2 fu in {0.5, 1.5}, z = 3 + 4 fv in {2, 4}; radiance / 4.
  const std::vector<float> s = light_samples({point, area_light(1, 2, 3, 2, 4, 2, 4), point});
  const std::vector<float> want = {1, 2, 3, 0,                                     // radiance / (k*k)
                                   0.5f, 2, 2, 0, 0.5f, 2, 4, 0, 1.5f, 2, 2, 0, 1.5f, 2, 4, 0};  // a outer
  EXPECT_EQ(s, want);
  // Two area lights: each one's radiance record and k*k samples in light order; k = 3 gives
  // fu = 1/6 - 1/2, 1/2 - 1/2 = 0, 5/6 - 1/2 (each step rounded to float).
  const std::vector<float> s2 = light_samples({area_light(0, 0, 0, 1, 1, 1, 1), area_light(0, 0, 0, 3, 0, 3, 9)});
  ASSERT_EQ(s2.size(), 4u + 4u + 4u + 9u * 4u);
  EXPECT_EQ(s2[4], 0.0f);  // k = 1: the centre
  EXPECT_EQ(s2[8], 1.0f);  // radiance 9 / 9
  const float fu0 = (0.5f / 3.0f) - 0.5f;
  EXPECT_EQ(s2[12], 3.0f * fu0);
  EXPECT_EQ(s2[12 + 3 * 4], 0.0f);  // a = 1: fu = 1.5/3 - 0.5 = 0
  EXPECT_EQ(s2[12 + 6 * 4], 3.0f * ((2.5f / 3.0f) - 0.5f));
  EXPECT_TRUE(light_samples({point}).empty());
}

// Two meshes (a triangle and a quad), two objects and materials, a spot and an area light.
struct Fixture {
  Mesh tri, quad;
  FrameSetup fs;
  std::map<const Mesh*, MeshSlot> slots;
  Outputs outputs;

  Fixture() {
    tri.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    tri.normals = tri.positions;
    tri.indices = {0, 1, 2};
    quad.positions = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
    quad.normals = quad.positions;
    quad.indices = {0, 1, 2, 0, 2, 3};
    slots[&tri] = {100, 200};
    slots[&quad] = {103, 203};
    fs.width = 100;
    fs.height = 40;
    fs.shading = ShadingMode::blinn_phong;
    for (int c = 0; c < 3; ++c) fs.eye[c] = float(c + 1), fs.ambient[c] = 0.5f * float(c);
    for (int c = 0; c < 4; ++c) fs.background[c] = 0.25f * float(c);
    for (int k = 0; k < 2; ++k) {
      ObjectSetup o{};
      o.mesh = k == 0 ? &tri : &quad;
      for (int i = 0; i < 16; ++i) {
        o.clip_from_model[i] = float(i + 100 * k);
        o.eye_from_model[i] = float(i + 1000 + 100 * k);
        o.world_from_model[i] = float(i + 2000 + 100 * k);
      }
      for (int i = 0; i < 9; ++i) o.normal_from_model[i] = float(i + 3000 + 100 * k);
      o.material = std::uint32_t(1 - k);
      o.first_triangle = k == 0 ? 0u : 1u;
      fs.objects.push_back(o);
    }
    for (int k = 0; k < 2; ++k) {
      MaterialSetup m{};
      for (int c = 0; c < 3; ++c) {
        m.ka[c] = 0.1f * float(c + 1);
        m.kd[c] = 0.2f * float(c + 1);
        m.ks[c] = 0.3f * float(c + 1);
        m.emission[c] = float(k);
      }
      m.shininess = 8.0f * float(k + 1);
      m.double_sided = k == 1;
      fs.materials.push_back(m);
    }
    LightSetup spot{};
    spot.type = LightType::spot;
    spot.exponent = 12;
    spot.cos_cutoff = 0.5f;
    for (int c = 0; c < 3; ++c) {
      spot.position[c] = float(c);
      spot.direction[c] = -float(c);
      spot.radiance[c] = 7;
      spot.attenuation[c] = 0.1f * float(c);
      spot.u[c] = spot.v[c] = spot.emit_normal[c] = 0;
    }
    fs.lights = {spot, area_light(1, 2, 3, 2, 4, 2, 4)};
    fs.lights[1].emit_normal[1] = -1;
    fs.triangle_count = 3;
    outputs.channels = {OutputChannel::rgba, OutputChannel::z};
    outputs.pixel_type = PixelType::half;
  }
};

TEST(ClPack, ObjectMaterialLightAndFrameRecords) {
  Fixture f;
  const PackedFrame pk = pack_frame(f.fs, f.outputs, f.slots, {std::size_t(4) << 20, 2});
  ASSERT_EQ(pk.objects.size(), 2u);
  for (int k = 0; k < 2; ++k) {
    const ObjectParams& o = pk.objects[std::size_t(k)];
    for (int i = 0; i < 16; ++i) {
      EXPECT_EQ(o.clip[i], float(i + 100 * k));
      EXPECT_EQ(o.eye[i], float(i + 1000 + 100 * k));
      EXPECT_EQ(o.world[i], float(i + 2000 + 100 * k));
    }
    for (int i = 0; i < 9; ++i) EXPECT_EQ(o.normal[i], float(i + 3000 + 100 * k));
    for (int i = 9; i < 12; ++i) EXPECT_EQ(o.normal[i], 0.0f) << "padding";
  }
  EXPECT_EQ(pk.objects[0].mesh_vertex_base, 100u);
  EXPECT_EQ(pk.objects[0].mesh_index_base, 200u);
  EXPECT_EQ(pk.objects[1].mesh_vertex_base, 103u);
  EXPECT_EQ(pk.objects[1].mesh_index_base, 203u);
  EXPECT_EQ(pk.objects[0].vertex_base, 0u);  // transformed vertices: object 0's 3, then object 1's 4
  EXPECT_EQ(pk.objects[1].vertex_base, 3u);
  EXPECT_EQ(pk.objects[0].vertex_count, 3u);
  EXPECT_EQ(pk.objects[1].vertex_count, 4u);
  EXPECT_EQ(pk.objects[0].triangle_count, 1u);
  EXPECT_EQ(pk.objects[1].triangle_count, 2u);
  EXPECT_EQ(pk.objects[1].first_triangle, 1u);
  EXPECT_EQ(pk.objects[0].material, 1u);
  EXPECT_EQ(pk.objects[0].double_sided, 1u) << "from material 1";
  EXPECT_EQ(pk.objects[1].double_sided, 0u);
  EXPECT_EQ(pk.vertex_count, 7u);

  ASSERT_EQ(pk.materials.size(), 2u);
  const MaterialParams& m = pk.materials[1];
  EXPECT_EQ(m.kd[2], 0.2f * 3.0f);
  EXPECT_EQ(m.ks[0], 0.3f);
  EXPECT_EQ(m.emission[1], 1.0f);
  EXPECT_EQ(m.ka[3], 0.0f);
  EXPECT_EQ(m.shininess, 16.0f);
  EXPECT_EQ(m.double_sided, 1u);

  // Two LightParams records, then the area light's radiance record and 4 samples.
  ASSERT_EQ(pk.lights.size(), 2 * sizeof(LightParams) + (4 + 16) * sizeof(float));
  LightParams l[2];
  std::memcpy(l, pk.lights.data(), sizeof(l));
  EXPECT_EQ(l[0].type, 2);  // LIGHT_SPOT
  EXPECT_EQ(l[0].exponent, 12.0f);
  EXPECT_EQ(l[0].cos_cutoff, 0.5f);
  EXPECT_EQ(l[0].direction[2], -2.0f);
  EXPECT_EQ(l[0].attenuation[2], 0.1f * 2.0f);
  EXPECT_EQ(l[0].position[3], 0.0f);
  EXPECT_EQ(l[1].type, 3);  // LIGHT_AREA
  EXPECT_EQ(l[1].samples, 2);
  EXPECT_EQ(l[1].emit_normal[1], -1.0f);
  float samples[20];
  std::memcpy(samples, pk.lights.data() + sizeof(l), sizeof(samples));
  EXPECT_EQ(samples[0], 1.0f);
  EXPECT_EQ(samples[4], 0.5f);
  EXPECT_EQ(samples[18], 4.0f);

  const FrameParams& fp = pk.params;
  EXPECT_EQ(fp.width, 100);
  EXPECT_EQ(fp.height, 40);
  EXPECT_EQ(fp.padded_width, 112);
  EXPECT_EQ(fp.band_rows, 48);
  EXPECT_EQ(fp.tiles_x, 7);
  EXPECT_EQ(fp.tiles_y, 3);
  EXPECT_EQ(fp.shading, 1);  // SHADE_BLINN
  EXPECT_EQ(fp.light_count, 2u);
  EXPECT_EQ(fp.eye[2], 3.0f);
  EXPECT_EQ(fp.ambient[1], 0.5f);
  EXPECT_EQ(fp.background[3], 0.75f);
  EXPECT_EQ(fp.want, 1u + 4u + 64u);
  EXPECT_EQ(fp.plane_stride, 112u * 48u);
  EXPECT_EQ(fp.triangle_count, 3u);
  EXPECT_EQ(fp.vertex_count, 7u);
  EXPECT_EQ(fp.resolve_mode, 2u);
  EXPECT_EQ(fp.vertex_capacity, 0u) << "capacities are the pass driver's";
  EXPECT_EQ(fp.bin_capacity, 0u);
}

TEST(ClPack, EmptySceneStillHasOneRecordPerTable) {
  FrameSetup fs;
  fs.width = fs.height = 8;
  const PackedFrame pk = pack_frame(fs, Outputs{}, {}, {});
  ASSERT_EQ(pk.objects.size(), 1u);
  ASSERT_EQ(pk.materials.size(), 1u);
  ASSERT_EQ(pk.lights.size(), sizeof(LightParams));
  EXPECT_EQ(pk.objects[0].vertex_count, 0u);
  for (std::uint8_t b : pk.lights) EXPECT_EQ(b, 0u);
  EXPECT_EQ(pk.params.light_count, 0u);
  EXPECT_EQ(pk.vertex_count, 0u);
}

TEST(ClPack, RefusesWhatTheKernelsCannotTake) {
  Fixture f;
  f.fs.width = 0;
  EXPECT_THROW(pack_frame(f.fs, f.outputs, f.slots, {}), std::invalid_argument);
  f.fs.width = kMaxImageSide + 1;
  EXPECT_THROW(pack_frame(f.fs, f.outputs, f.slots, {}), std::invalid_argument);
  f.fs.width = kMaxImageSide;
  EXPECT_NO_THROW(pack_frame(f.fs, f.outputs, f.slots, {}));
  f.fs.triangle_count = kMaxTriangles + 1;
  EXPECT_THROW(pack_frame(f.fs, f.outputs, f.slots, {}), ClError);
  f.fs.triangle_count = 3;
  f.slots.erase(&f.quad);
  EXPECT_THROW(pack_frame(f.fs, f.outputs, f.slots, {}), std::out_of_range) << "a mesh that was not uploaded";
}

TEST(ClPack, MeshUploadPlanListsEachMeshOnce) {
  auto a = std::make_shared<Mesh>(), b = std::make_shared<Mesh>();
  a->positions = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  a->normals = a->positions;
  a->indices = {0, 1, 2};
  b->positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0};
  b->normals = b->positions;
  b->indices = {0, 1, 2, 1, 3, 2};
  Scene s;
  for (auto m : {a, b, a}) {
    Object o;
    o.mesh.kind = MeshRef::Kind::inline_mesh;
    o.mesh.mesh = m;
    s.objects.push_back(o);
  }
  const MeshUpload up = plan_mesh_upload(s);
  ASSERT_EQ(up.order.size(), 2u);
  EXPECT_EQ(up.order[0], a.get());
  EXPECT_EQ(up.order[1], b.get());
  EXPECT_EQ(up.slots.at(a.get()).vertex_base, 0u);
  EXPECT_EQ(up.slots.at(b.get()).vertex_base, 3u);
  EXPECT_EQ(up.slots.at(b.get()).index_base, 3u);
  EXPECT_EQ(up.vertices, 7u);
  EXPECT_EQ(up.indices, 9u);

  b->normals.pop_back();
  EXPECT_THROW(plan_mesh_upload(s), std::logic_error) << "a normal per vertex";
  s.objects[1].mesh.mesh.reset();
  EXPECT_THROW(plan_mesh_upload(s), std::logic_error) << "unresolved mesh";
}

// The device texel layout by hand: a 3x1 level 0 and its 1x1 mip, texel values 1, 2, 3 (red only);
// each row gets wrap(-1) first and wrap(w) last under the sampler's wrap_s.
TEST(ClPack, TextureRowsPaddedByTheirWrappedNeighbours) {
  Texture t;
  t.width = 3;
  t.height = 1;
  t.levels = {{3, 1, 0}, {1, 1, 3}};
  t.texels = {1, 11, 21, 31, 2, 12, 22, 32, 3, 13, 23, 33, 9, 19, 29, 39};  // R, G = R + 10, B = R + 20, A
  EXPECT_EQ(cl_pack::device_texel_count(t), 5u + 3u);
  EXPECT_EQ(cl_pack::device_level_offset(t, 0), 0u);
  EXPECT_EQ(cl_pack::device_level_offset(t, 1), 5u);
  const struct {
    WrapMode mode;
    std::vector<std::uint16_t> red;  // level 0 (5 texels), then level 1 (3)
  } cases[] = {{WrapMode::repeat, {3, 1, 2, 3, 1, 9, 9, 9}},
               {WrapMode::clamp, {1, 1, 2, 3, 3, 9, 9, 9}},
               {WrapMode::mirrored_repeat, {1, 1, 2, 3, 3, 9, 9, 9}}};
  for (const auto& c : cases) {
    t.sampler.wrap_s = c.mode;
    const std::size_t n = cl_pack::device_texel_count(t);
    std::vector<std::uint16_t> out(3 * n + 4, 0xFFFF);  // RG, then B, then a canary: alpha is not stored
    cl_pack::pad_texture_rows(t, out.data());
    for (std::size_t i = 0; i < c.red.size(); ++i) {
      EXPECT_EQ(out[2 * i], c.red[i]) << wrap_mode_name(c.mode) << " texel " << i;  // R, G interleaved
      EXPECT_EQ(out[2 * i + 1], c.red[i] + 10u) << wrap_mode_name(c.mode) << " green of texel " << i;
      EXPECT_EQ(out[2 * n + i], c.red[i] + 20u) << wrap_mode_name(c.mode) << " blue of texel " << i;
    }
    for (std::size_t i = 3 * n; i < out.size(); ++i) EXPECT_EQ(out[i], 0xFFFFu) << "written past the planes";
  }
}

}  // namespace
}  // namespace clshade
