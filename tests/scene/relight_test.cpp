// Tests of relighting's request side: parse_relight (render/scene/scene_json.h: the contract's rules
// applied directly, errors naming the JSON path) and render/relight.h (checks against the G-buffer,
// one setup per rig), and the reference's relight of a hand-made G-buffer against values computed
// by hand.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>

#include "render/error.h"
#include "render/image/exr.h"
#include "render/relight.h"
#include "render/scene/scene_json.h"

namespace clshade {
namespace {

using nlohmann::json;

const std::string kHex(64, 'a');

json base_request() {
  return json::parse(R"({
    "gbuffer": "sha256:)" + kHex + R"(",
    "camera": {"eye": [0, 0, 5], "target": [0, 0, 0], "projection": "perspective", "fovy": 60, "near": 0.1, "far": 100}
  })");
}

RelightRequest parse(const json& j, const Limits& limits = Limits{}, GBufferSize size = {4, 3}) {
  return parse_relight(j.dump(), limits, [&](const std::string& hex) {
    if (hex != kHex) throw RequestError("/gbuffer", "no G-buffer with this id");
    return size;
  });
}

// what() of the RequestError parsing `j` throws (or a note that it threw something else / nothing).
std::string error_of(const json& j, const Limits& limits = Limits{}) {
  try {
    parse(j, limits);
  } catch (const RequestError& e) {
    return e.what();
  } catch (const std::exception& e) {
    return std::string("other exception: ") + e.what();
  }
  return "no error";
}

json patched(const std::string& patch) {
  json j = base_request();
  j.merge_patch(json::parse(patch));
  return j;
}

TEST(ParseRelight, OneRigWithDefaults) {
  const RelightRequest r = parse(base_request());
  EXPECT_EQ(r.gbuffer, kHex);
  EXPECT_FALSE(r.batch);
  ASSERT_EQ(r.rigs.size(), 1u);
  const Scene& s = r.rigs[0].scene;
  EXPECT_EQ(s.width, 4);
  EXPECT_EQ(s.height, 3);
  ASSERT_EQ(s.cameras.size(), 1u);
  EXPECT_TRUE(s.objects.empty());
  EXPECT_EQ(s.materials.count("default"), 1u);
  ASSERT_EQ(s.outputs.channels.size(), 1u);  // rgba only unless asked
  EXPECT_EQ(s.outputs.channels[0], OutputChannel::rgba);
  EXPECT_TRUE(r.rigs[0].object_materials.empty());
}

TEST(ParseRelight, RigsInheritTheTopLevelAndReplaceWhatTheyGive) {
  const json j = patched(R"({
    "lights": [{"type": "directional", "direction": [0, 0, -1]}],
    "materials": {"gold": {"kd": [1, 0.8, 0]}},
    "object_materials": ["gold", "default"],
    "ambient": [0.1, 0.1, 0.1],
    "rigs": [
      {"name": "key"},
      {"lights": [{"type": "point", "position": [1, 2, 3]}, {"type": "area", "position": [0, 3, 0],
                   "u": [1, 0, 0], "v": [0, 0, 1], "samples": 2}], "shading": "blinn_phong"},
      {"materials": {"red": {"kd": [1, 0, 0]}}, "object_materials": ["red"]}
    ]})");
  const RelightRequest r = parse(j);
  EXPECT_TRUE(r.batch);
  ASSERT_EQ(r.rigs.size(), 3u);
  EXPECT_EQ(r.rigs[0].name, "key");
  EXPECT_EQ(r.rigs[1].name, "rig1");
  EXPECT_EQ(r.rigs[0].scene.lights.size(), 1u);
  EXPECT_EQ(r.rigs[1].scene.lights.size(), 2u);
  EXPECT_EQ(r.rigs[1].scene.shading, ShadingMode::blinn_phong);
  EXPECT_EQ(r.rigs[0].scene.shading, ShadingMode::phong);
  EXPECT_EQ(r.rigs[1].scene.ambient, glm::dvec3(0.1));
  EXPECT_EQ(r.rigs[0].object_materials, (std::vector<std::string>{"gold", "default"}));
  EXPECT_EQ(r.rigs[0].object_materials_path, "/object_materials");
  EXPECT_EQ(r.rigs[2].object_materials, (std::vector<std::string>{"red"}));
  EXPECT_EQ(r.rigs[2].object_materials_path, "/rigs/2/object_materials");
  EXPECT_EQ(r.rigs[2].scene.materials.count("gold"), 0u);  // replaced, not merged
}

TEST(ParseRelight, ErrorsNameTheJsonPath) {
  Limits few;
  few.max_rigs = 2;
  few.max_lights = 1;
  const std::vector<std::pair<json, std::string>> rows = {
      {json::parse(R"({"camera": {}})"), "/gbuffer: required"},
      {patched(R"({"gbuffer": "sha1:abc"})"),
       "/gbuffer: must be \"sha256:\" followed by 64 lower-case hex digits (the id of an uploaded G-buffer)"},
      {patched(R"({"gbuffer": "sha256:)" + std::string(64, 'b') + R"("})"), "/gbuffer: no G-buffer with this id"},
      {patched(R"({"camera": null})"), "/camera: required"},
      {patched(R"({"extra": 1})"), "/extra: unknown key"},
      {patched(R"({"shading": "gouraud"})"),
       "/shading: gouraud interpolates vertex colours, which a G-buffer does not have: use phong, blinn_phong or flat"},
      {patched(R"({"rigs": [{"shading": "gouraud"}]})"),
       "/rigs/0/shading: gouraud interpolates vertex colours, which a G-buffer does not have: use phong, blinn_phong "
       "or flat"},
      {patched(R"({"rigs": []})"), "/rigs: must not be empty"},
      {patched(R"({"rigs": {}})"), "/rigs: must be an array of rigs"},
      {patched(R"({"rigs": [{}, {}, {}]})"), "/rigs: at most 2 rigs allowed, got 3"},
      {patched(R"({"rigs": [{"camera": {}}]})"), "/rigs/0/camera: unknown key"},
      {patched(R"({"rigs": [{"name": "a"}, {"name": "a"}]})"), "/rigs/1/name: duplicate rig name \"a\""},
      {patched(R"({"rigs": [{"name": "a b"}]})"), "/rigs/0/name: must be 1-64 characters of A-Z a-z 0-9 _ - ."},
      {patched(R"({"lights": [{"type": "directional"}, {"type": "directional"}]})"),
       "/lights: at most 1 lights allowed, got 2"},
      {patched(R"({"rigs": [{"lights": [{"type": "point", "position": [0, 0, 0]}, {"type": "directional"}]}]})"),
       "/rigs/0/lights: at most 1 lights allowed, got 2"},
      {patched(R"({"rigs": [{"lights": [{"type": "point"}]}]})"), "/rigs/0/lights/0/position: required"},
      {patched(R"({"object_materials": []})"), "/object_materials: must be a non-empty array of material names"},
      {patched(R"({"object_materials": [1]})"), "/object_materials/0: must be a string naming a material"},
      {patched(R"({"object_materials": ["default", "nope"]})"), "/object_materials/1: unknown material \"nope\""},
      // The top level's names are checked against a rig's own materials too.
      {patched(R"({"materials": {"gold": {}}, "object_materials": ["gold"], "rigs": [{"materials": {"red": {}}}]})"),
       "/object_materials/0: unknown material \"gold\""},
      {patched(R"({"outputs": {"channels": ["rgba", "rgba"]}})"), "/outputs/channels/1: duplicate channel"},
      {patched(R"({"ambient": [0, -1, 0]})"), "/ambient/1: must be >= 0"},
      {patched(R"({"width": 5})"), "/width: the G-buffer is 4x3, not 5 pixels wide"},
      {patched(R"({"width": 4, "height": 2})"), "/height: the G-buffer is 4x3, not 2 pixels high"},
  };
  for (const auto& [j, expected] : rows) EXPECT_EQ(error_of(j, few), expected) << j.dump();
  EXPECT_EQ(error_of(json::parse("[1]")), "/: must be an object");
}

TEST(ParseRelight, MaterialsTakeNoTexture) {
  // A G-buffer has no UVs: its albedo plane is the base colour, so kd_texture is refused by name.
  EXPECT_EQ(error_of(patched(R"({"materials":{"wood":{"kd_texture":"part:wood.png"}}})")),
            "/materials/wood/kd_texture: not allowed in a relight request (a G-buffer has no UVs; its albedo is "
            "the base colour)");
  EXPECT_EQ(error_of(patched(R"({"rigs":[{"materials":{"m":{"kd_texture":"part:a"}}}]})")),
            "/rigs/0/materials/m/kd_texture: not allowed in a relight request (a G-buffer has no UVs; its albedo is "
            "the base colour)");
}

TEST(ParseRelight, PixelsTimesRigsIsACostError) {
  Limits l;
  l.max_pixels_per_request = 24;  // two rigs of 4x3
  EXPECT_NO_THROW(parse(patched(R"({"rigs": [{}, {}]})"), l));
  EXPECT_THROW(parse(patched(R"({"rigs": [{}, {}, {}]})"), l), CostError);
}

// A 2x1 G-buffer: pixel 0 object 0 facing +z at the origin, pixel 1 empty.
GBuffer tiny_gbuffer() {
  GBuffer g;
  g.width = 2;
  g.height = 1;
  g.id = {0, kEmptyId};
  g.normal = {0, 0, 0, 0, 1, 0};
  g.position = {0, 0, 0, 0, 0, 0};
  return g;
}

TEST(Relight, SetupsCheckTheGBuffer) {
  GBuffer g = tiny_gbuffer();
  g.id[0] = 2;
  const RelightRequest one = parse(patched(R"({"object_materials": ["default", "default"]})"), Limits{}, {2, 1});
  try {
    relight_setups(one, gbuffer_facts(g));
    ADD_FAILURE() << "id 2 with two object_materials entries must be refused";
  } catch (const RequestError& e) {
    EXPECT_EQ(std::string(e.what()), "/object_materials: the G-buffer has object id 2 but only 2 entries are given");
  }
  const RelightRequest rigs =
      parse(patched(R"({"rigs": [{}, {"object_materials": ["default"]}]})"), Limits{}, {2, 1});
  try {
    relight_setups(rigs, gbuffer_facts(g));
    ADD_FAILURE() << "id 2 with one object_materials entry must be refused";
  } catch (const RequestError& e) {
    EXPECT_EQ(e.path(), "/rigs/1/object_materials");
  }
  // Without object_materials every id uses "default".
  EXPECT_EQ(relight_setups(parse(base_request(), Limits{}, {2, 1}), gbuffer_facts(g)).size(), 1u);
  const RelightRequest z = parse(patched(R"({"outputs": {"channels": ["rgba", "z"]}})"), Limits{}, {2, 1});
  try {
    relight_setups(z, gbuffer_facts(g));
    ADD_FAILURE() << "a Z output without a Z plane must be refused";
  } catch (const RequestError& e) {
    EXPECT_EQ(std::string(e.what()), "/outputs/channels/1: the G-buffer has no such channel");
  }
  const RelightRequest uv = parse(patched(R"({"outputs": {"channels": ["uv"]}})"), Limits{}, {2, 1});
  try {
    relight_setups(uv, gbuffer_facts(g));
    ADD_FAILURE() << "a uv output must be refused: uploaded G-buffers carry no uv";
  } catch (const RequestError& e) {
    EXPECT_EQ(std::string(e.what()), "/outputs/channels/0: the G-buffer has no such channel");
  }
}

// One directional light straight down the normal, the eye on the normal: N.L = 1, R.V = 1, so
// colour = ka*Ia + kd*I + ks*I (recipe section 9), each channel computed by hand.
TEST(Relight, ReferenceMatchesHandComputedValues) {
  const json j = patched(R"({
    "camera": {"eye": [0, 0, 5], "target": [0, 0, 0], "projection": "orthographic", "fovy": null, "left": -1, "right": 1,
               "bottom": -1, "top": 1, "near": 0.1, "far": 100},
    "lights": [{"type": "directional", "direction": [0, 0, -1], "color": [1, 0.5, 0.25], "intensity": 2}],
    "materials": {"m": {"ka": [0.5, 0.5, 0.5], "kd": [0.25, 0.5, 0.75], "ks": [0.125, 0.125, 0.125], "shininess": 8}},
    "object_materials": ["m"],
    "ambient": [0.2, 0.2, 0.2],
    "background": [0.1, 0.2, 0.3, 0.0],
    "outputs": {"channels": ["rgba", "albedo", "id"], "pixel_type": "float"},
    "rigs": [{"name": "lit"}, {"name": "dark", "lights": []}]})");
  const RelightRequest r = parse(j, Limits{}, {2, 1});
  GBuffer g = tiny_gbuffer();
  const std::unique_ptr<Renderer> ref = make_reference_renderer();
  std::vector<Frame> f = relight(*ref, r, g, gbuffer_facts(g));
  ASSERT_EQ(f.size(), 2u);
  EXPECT_EQ(f[0].attributes["rig"], "lit");
  const float I[3] = {2.0f, 1.0f, 0.5f}, kd[3] = {0.25f, 0.5f, 0.75f};
  for (int c = 0; c < 3; ++c) {
    EXPECT_FLOAT_EQ(f[0].rgba[std::size_t(c) * 2], 0.5f * 0.2f + kd[c] * I[c] + 0.125f * I[c]) << c;
    EXPECT_FLOAT_EQ(f[1].rgba[std::size_t(c) * 2], 0.5f * 0.2f) << c;  // no lights: ambient only
    EXPECT_FLOAT_EQ(f[0].rgba[std::size_t(c) * 2 + 1], float(0.1 * (c + 1))) << c;  // background
    EXPECT_FLOAT_EQ(f[0].albedo[std::size_t(c) * 2], kd[c]);
  }
  EXPECT_EQ(f[0].rgba[6], 1.0f);
  EXPECT_EQ(f[0].rgba[7], 0.0f);
  EXPECT_EQ(f[0].id, (std::vector<std::uint32_t>{0, kEmptyId}));
  // The albedo plane replaces kd, and ka scales with it (recipe 9: ka * albedo / kd): albedo 1 in R
  // against kd 0.25 is ka 0.5 * 4 = 2, albedo 0 in G makes ka 0; B's albedo 0 likewise.
  g.albedo = {1, 0, 0, 0, 0, 0};
  f = relight(*ref, r, g, gbuffer_facts(g));
  EXPECT_FLOAT_EQ(f[0].rgba[0], 2.0f * 0.2f + 1.0f * I[0] + 0.125f * I[0]);
  EXPECT_FLOAT_EQ(f[0].rgba[2], 0.0f + 0.0f + 0.125f * I[1]);
  EXPECT_FLOAT_EQ(f[0].rgba[4], 0.0f + 0.0f + 0.125f * I[2]);
  EXPECT_FLOAT_EQ(f[1].rgba[0], 2.0f * 0.2f);  // the rig without lights: the ambient term alone
  EXPECT_FLOAT_EQ(f[0].albedo[0], 1.0f);
}

// Rigs relit and encoded as a pipeline: the file is byte for byte encode_exr of relight()'s frames
// (one named part per rig), pipelined or not; a relight job's per-rig files likewise.
TEST(Relight, BatchExrIsEncodeOfTheFrames) {
  const json j = patched(R"({
    "lights": [{"type": "directional", "direction": [0, 0, -1], "color": [1, 0.5, 0.25], "intensity": 2}],
    "outputs": {"channels": ["rgba", "id"], "pixel_type": "half"},
    "rigs": [{"name": "a"}, {"name": "b", "lights": []}, {"name": "c", "ambient": [1, 1, 1]}]})");
  const RelightRequest r = parse(j, Limits{}, {2, 1});
  ASSERT_TRUE(r.batch);
  const GBuffer g = tiny_gbuffer();
  const std::unique_ptr<Renderer> ref = make_reference_renderer();
  const std::vector<Frame> frames = relight(*ref, r, g, gbuffer_facts(g));
  const Outputs& outputs = r.rigs[0].scene.outputs;
  const std::vector<std::uint8_t> want = encode_exr(frames, outputs, true);
  for (const bool pipelined : {true, false}) {
    BatchExrOptions o;
    o.pipelined = pipelined;
    const BatchExrResult b = relight_batch_exr(*ref, r, g, gbuffer_facts(g), o);
    EXPECT_EQ(b.frames, 3u);
    EXPECT_TRUE(b.bytes == want) << (pipelined ? "pipelined" : "not pipelined");
    if (pipelined) {
      EXPECT_LE(b.max_in_flight, kMaxFramesInFlight);
    }
    std::vector<std::vector<std::uint8_t>> files(3);
    std::vector<std::size_t> order;
    relight_frames_exr(*ref, r, g, gbuffer_facts(g), [&](std::size_t k, const std::vector<std::uint8_t>& exr) {
      order.push_back(k);
      files.at(k) = exr;
    }, o);
    EXPECT_EQ(order, (std::vector<std::size_t>{0, 1, 2}));
    for (std::size_t k = 0; k < 3; ++k)
      EXPECT_TRUE(files[k] == encode_exr(std::vector<Frame>{frames[k]}, outputs, false)) << "rig " << k;
  }
  // An error of the request side leaves the pipeline as thrown (no file).
  GBuffer big = g;
  big.id[0] = 5;
  EXPECT_THROW(relight_batch_exr(*ref, r, big, gbuffer_facts(big)), std::invalid_argument);
}

// The store's ready-to-shade form: a round trip keeps every plane; a damaged file is refused.
TEST(GBufferFormat, RoundTripAndDamage) {
  GBuffer g = tiny_gbuffer();
  g.z = {2.5f, std::numeric_limits<float>::infinity()};
  g.albedo = {0.1f, 0, 0.2f, 0, 0.3f, 0};
  const std::string bytes = serialize_gbuffer(g);
  const GBuffer back = deserialize_gbuffer(bytes, 16384);
  EXPECT_EQ(back.width, 2);
  EXPECT_EQ(back.height, 1);
  EXPECT_EQ(back.id, g.id);
  EXPECT_EQ(back.normal, g.normal);
  EXPECT_EQ(back.position, g.position);
  EXPECT_EQ(back.z, g.z);
  EXPECT_EQ(back.albedo, g.albedo);
  EXPECT_TRUE(deserialize_gbuffer(serialize_gbuffer(tiny_gbuffer()), 16384).albedo.empty());
  EXPECT_THROW(deserialize_gbuffer(bytes.substr(0, bytes.size() - 1), 16384), GBufferFormatError);
  EXPECT_THROW(deserialize_gbuffer(bytes + "x", 16384), GBufferFormatError);
  EXPECT_THROW(deserialize_gbuffer(bytes, 1), GBufferFormatError);  // wider than max_side
  std::string nan = bytes;
  const float q = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(nan.data() + 20 + 2 * 4, &q, 4);  // N.x of pixel 0
  EXPECT_THROW(deserialize_gbuffer(nan, 16384), GBufferFormatError);
  std::string magic = bytes;
  magic[0] = 'X';
  EXPECT_THROW(deserialize_gbuffer(magic, 16384), GBufferFormatError);
}

}  // namespace
}  // namespace clshade
