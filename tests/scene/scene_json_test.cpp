// Tests of render/scene/scene_json.h: the scene contract of docs/scene.md. Valid scenes (every key, the
// defaults, each projection and light kind) and one table row per rule with its exact message.
#include "render/scene/scene_json.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <glm/gtc/matrix_transform.hpp>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "render/error.h"
#include "render/scene/projection.h"

namespace clshade {
namespace {

using nlohmann::json;

// The smallest valid scene; table rows patch it (RFC 7386 merge patch: null deletes a key).
const char* const kBase = R"({
  "width": 4, "height": 3,
  "camera": {"eye": [0, 0, 5], "target": [0, 0, 0], "projection": "perspective", "fovy": 60,
             "near": 0.1, "far": 100},
  "objects": [{"mesh": {"positions": [0, 0, 0, 1, 0, 0, 0, 1, 0], "indices": [0, 1, 2]}}]
})";

std::string patched(const std::string& patch) {
  json j = json::parse(kBase);
  j.merge_patch(json::parse(patch));
  return j.dump();
}

// what() of the RequestError that parsing `text` throws, or a note that it threw none.
std::string request_error(const std::string& text, const Limits& limits = Limits{}) {
  try {
    parse_scene(text, limits);
  } catch (const RequestError& e) {
    return e.what();
  } catch (const std::exception& e) {
    return std::string("other exception: ") + e.what();
  }
  return "no error";
}

std::string cost_error(const std::string& text, const Limits& limits = Limits{}) {
  try {
    parse_scene(text, limits);
  } catch (const CostError& e) {
    return e.what();
  } catch (const std::exception& e) {
    return std::string("other exception: ") + e.what();
  }
  return "no error";
}

std::string identity16() { return "[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]"; }

// A scene whose lights are exactly `lights` (a JSON array).
std::string with_lights(const std::string& lights) { return patched(R"({"lights":)" + lights + "}"); }
std::string with_object(const std::string& object) { return patched(R"({"objects":[)" + object + "]}"); }
const char* const kTri = R"("mesh":{"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2]})";
std::string frustum_camera(const std::string& kind, const std::string& extra) {
  return patched(R"({"camera":{"projection":")" + kind +
                 R"(","fovy":null,"left":-1,"right":1,"bottom":-1,"top":1,"near":1,"far":10)" + extra + "}}");
}

struct Row {
  std::string text;      // a whole request
  std::string expected;  // what() of the RequestError
};

void expect_rows(const std::vector<Row>& rows) {
  for (const Row& r : rows) EXPECT_EQ(request_error(r.text), r.expected) << "request: " << r.text;
}

// ---------------------------------------------------------------------------------------------
// Valid scenes

TEST(SceneJson, BaseSceneIsValidAndDefaultsApply) {
  const Scene s = parse_scene(kBase, Limits{});
  EXPECT_EQ(s.width, 4);
  EXPECT_EQ(s.height, 3);
  EXPECT_EQ(s.background, glm::dvec4(0.0));
  EXPECT_EQ(s.ambient, glm::dvec3(0.0));
  EXPECT_EQ(s.shading, ShadingMode::phong);
  ASSERT_EQ(s.cameras.size(), 1u);
  EXPECT_FALSE(s.batch);
  EXPECT_DOUBLE_EQ(s.cameras[0].projection.aspect, 4.0 / 3.0);  // default aspect = width / height
  EXPECT_TRUE(s.lights.empty());
  ASSERT_EQ(s.materials.size(), 1u);
  const Material& d = s.materials.at("default");
  EXPECT_EQ(d.ka, glm::dvec3(0.1));
  EXPECT_EQ(d.kd, glm::dvec3(0.7));
  EXPECT_EQ(d.ks, glm::dvec3(0.2));
  EXPECT_EQ(d.shininess, 32);
  EXPECT_EQ(d.emission, glm::dvec3(0.0));
  EXPECT_FALSE(d.double_sided);
  ASSERT_EQ(s.objects.size(), 1u);
  EXPECT_EQ(s.objects[0].material, "default");
  EXPECT_EQ(s.objects[0].model, glm::dmat4(1.0));
  EXPECT_EQ(s.outputs.channels, (std::vector<OutputChannel>{OutputChannel::rgba, OutputChannel::z}));
  EXPECT_EQ(s.outputs.pixel_type, PixelType::half);
  EXPECT_EQ(s.outputs.compression, "zip");
}

TEST(SceneJson, FullSceneWithEveryKey) {
  const std::string text = R"({
    "width": 64, "height": 32,
    "background": [0.1, 0.2, 0.3, 1],
    "ambient": [0.05, 0.06, 0.07],
    "shading": "blinn_phong",
    "camera": {"eye": [1, 2, 10], "target": [1, 2, 0], "up": [0, 2, 0], "projection": "perspective",
               "fovy": 45, "aspect": 1.5, "near": 0.5, "far": 50},
    "lights": [
      {"type": "point", "position": [1, 2, 3], "color": [1, 0.5, 0.25], "intensity": 2,
       "attenuation": [1, 0.1, 0.01]},
      {"type": "directional", "direction": [0, -1, 0], "color": [0.5, 0.5, 0.5], "intensity": 0.5},
      {"type": "spot", "position": [0, 5, 0], "direction": [0, -1, 0], "color": [1, 1, 1], "intensity": 3,
       "attenuation": [0.5, 0, 0.1], "exponent": 8, "cutoff": 30},
      {"type": "area", "position": [0, 4, 0], "u": [2, 0, 0], "v": [0, 0, -1], "color": [1, 1, 0.9],
       "intensity": 10, "attenuation": [1, 0, 0.05], "samples": 3}
    ],
    "materials": {
      "red": {"ka": [0.2, 0, 0], "kd": [0.8, 0.1, 0.1], "ks": [0.5, 0.5, 0.5], "shininess": 64,
              "emission": [0.01, 0, 0], "double_sided": true},
      "default": {"kd": [0.3, 0.3, 0.3]}
    },
    "objects": [
      {"mesh": "part:torus", "material": "red", "translation": [1, 2, 3],
       "rotation": [0, 0, 0.7071067811865476, 0.7071067811865476], "scale": [2, 1, 1]},
      {"mesh": "sha256:0123456789abcdef0123456789abcdef0123456789abcdef0123456789abcdef",
       "matrix": [2,0,0,0, 0,2,0,0, 0,0,2,0, 5,6,7,1]},
      {"mesh": {"positions": [0,0,0, 1,0,0, 0,1,0], "indices": [0,1,2], "normals": [0,0,2, 0,0,1, 0,0,1]}}
    ],
    "outputs": {"channels": ["rgba", "z", "n", "p", "albedo", "id"], "pixel_type": "float",
                "compression": "piz"}
  })";
  const Scene s = parse_scene(text, Limits{});
  EXPECT_EQ(s.width, 64);
  EXPECT_EQ(s.height, 32);
  EXPECT_EQ(s.background, glm::dvec4(0.1, 0.2, 0.3, 1));
  EXPECT_EQ(s.ambient, glm::dvec3(0.05, 0.06, 0.07));
  EXPECT_EQ(s.shading, ShadingMode::blinn_phong);

  const Camera& c = s.cameras.at(0);
  EXPECT_EQ(c.eye, glm::dvec3(1, 2, 10));
  const glm::dmat4 ref_view = glm::lookAt(glm::dvec3(1, 2, 10), glm::dvec3(1, 2, 0), glm::dvec3(0, 1, 0));
  for (int i = 0; i < 4; ++i)
    for (int k = 0; k < 4; ++k) EXPECT_NEAR(c.view[i][k], ref_view[i][k], 1e-12);
  EXPECT_EQ(c.projection.kind, ProjectionKind::perspective);
  EXPECT_EQ(c.projection.fovy, 45);
  EXPECT_EQ(c.projection.aspect, 1.5);
  EXPECT_EQ(c.projection.near, 0.5);
  EXPECT_EQ(c.projection.far, 50);

  ASSERT_EQ(s.lights.size(), 4u);
  EXPECT_EQ(s.lights[0].type, LightType::point);
  EXPECT_EQ(s.lights[0].position, glm::dvec3(1, 2, 3));
  EXPECT_EQ(s.lights[0].color, glm::dvec3(1, 0.5, 0.25));
  EXPECT_EQ(s.lights[0].intensity, 2);
  EXPECT_EQ(s.lights[0].attenuation, glm::dvec3(1, 0.1, 0.01));
  EXPECT_EQ(s.lights[1].type, LightType::directional);
  EXPECT_EQ(s.lights[1].direction, glm::dvec3(0, -1, 0));
  EXPECT_EQ(s.lights[1].intensity, 0.5);
  EXPECT_EQ(s.lights[2].type, LightType::spot);
  EXPECT_EQ(s.lights[2].exponent, 8);
  EXPECT_EQ(s.lights[2].cutoff, 30);
  EXPECT_EQ(s.lights[2].attenuation, glm::dvec3(0.5, 0, 0.1));
  EXPECT_EQ(s.lights[3].type, LightType::area);
  EXPECT_EQ(s.lights[3].u, glm::dvec3(2, 0, 0));
  EXPECT_EQ(s.lights[3].v, glm::dvec3(0, 0, -1));
  EXPECT_EQ(s.lights[3].samples, 3);
  EXPECT_EQ(s.lights[3].intensity, 10);

  ASSERT_EQ(s.materials.size(), 2u);
  const Material& red = s.materials.at("red");
  EXPECT_EQ(red.ka, glm::dvec3(0.2, 0, 0));
  EXPECT_EQ(red.kd, glm::dvec3(0.8, 0.1, 0.1));
  EXPECT_EQ(red.ks, glm::dvec3(0.5));
  EXPECT_EQ(red.shininess, 64);
  EXPECT_EQ(red.emission, glm::dvec3(0.01, 0, 0));
  EXPECT_TRUE(red.double_sided);
  const Material& def = s.materials.at("default");  // overridden: given keys replace, others keep defaults
  EXPECT_EQ(def.kd, glm::dvec3(0.3));
  EXPECT_EQ(def.ka, glm::dvec3(0.1));

  ASSERT_EQ(s.objects.size(), 3u);
  EXPECT_EQ(s.objects[0].mesh.kind, MeshRef::Kind::part);
  EXPECT_EQ(s.objects[0].mesh.key, "torus");
  EXPECT_EQ(s.objects[0].mesh.mesh, nullptr);
  EXPECT_EQ(s.objects[0].material, "red");
  // T * R * S: (1,0,0) scaled to (2,0,0), rotated 90 degrees about z to (0,2,0), translated to (1,4,3).
  const glm::dvec4 p = s.objects[0].model * glm::dvec4(1, 0, 0, 1);
  EXPECT_NEAR(p.x, 1, 1e-12);
  EXPECT_NEAR(p.y, 4, 1e-12);
  EXPECT_NEAR(p.z, 3, 1e-12);
  EXPECT_EQ(s.objects[1].mesh.kind, MeshRef::Kind::stored);
  EXPECT_EQ(s.objects[1].mesh.key, "sha256:0123456789abcdef0123456789abcdef0123456789abcdef0123456789abcdef");
  EXPECT_EQ(s.objects[1].model[3], glm::dvec4(5, 6, 7, 1));  // column-major: translation in column 3
  EXPECT_EQ(s.objects[1].model[0], glm::dvec4(2, 0, 0, 0));
  EXPECT_EQ(s.objects[2].mesh.kind, MeshRef::Kind::inline_mesh);
  ASSERT_NE(s.objects[2].mesh.mesh, nullptr);
  EXPECT_EQ(s.objects[2].mesh.mesh->normals, (std::vector<float>{0, 0, 1, 0, 0, 1, 0, 0, 1}));  // normalized

  EXPECT_EQ(s.outputs.channels.size(), 6u);
  EXPECT_TRUE(s.outputs.has(OutputChannel::albedo));
  EXPECT_EQ(s.outputs.pixel_type, PixelType::float32);
  EXPECT_EQ(s.outputs.compression, "piz");
}

TEST(SceneJson, IntegersMayBeWrittenWithAFraction) {
  const Scene s = parse_scene(patched(R"({"width": 4.0, "height": 3e0})"), Limits{});
  EXPECT_EQ(s.width, 4);
  EXPECT_EQ(s.height, 3);
}

TEST(SceneJson, EachProjectionKind) {
  {
    const Scene s = parse_scene(frustum_camera("frustum", R"(,"left":-2,"bottom":-0.5)"), Limits{});
    const Projection& p = s.cameras[0].projection;
    EXPECT_EQ(p.kind, ProjectionKind::frustum);
    EXPECT_EQ(p.left, -2);
    EXPECT_EQ(p.right, 1);
    EXPECT_EQ(p.bottom, -0.5);
    EXPECT_EQ(p.top, 1);
    EXPECT_EQ(p.near, 1);
    EXPECT_EQ(p.far, 10);
    const glm::dmat4 ref = glm::frustum(-2.0, 1.0, -0.5, 1.0, 1.0, 10.0);
    const glm::dmat4 m = projection_matrix(p);
    for (int i = 0; i < 4; ++i)
      for (int k = 0; k < 4; ++k) EXPECT_NEAR(m[i][k], ref[i][k], 1e-12);
  }
  {
    // Orthographic: near may be <= 0, only near < far is required.
    const Scene s = parse_scene(frustum_camera("orthographic", R"(,"near":-5,"far":5,"top":3)"), Limits{});
    const Projection& p = s.cameras[0].projection;
    EXPECT_EQ(p.kind, ProjectionKind::orthographic);
    EXPECT_EQ(p.near, -5);
    EXPECT_EQ(p.far, 5);
    EXPECT_EQ(p.top, 3);
  }
  {
    const Scene s = parse_scene(
        patched(R"({"camera":{"projection":"angles","fovy":null,"width_angle":100,"height_angle":70}})"), Limits{});
    const Projection& p = s.cameras[0].projection;
    EXPECT_EQ(p.kind, ProjectionKind::angles);
    EXPECT_EQ(p.width_angle, 100);
    EXPECT_EQ(p.height_angle, 70);
    EXPECT_EQ(p.near, 0.1);
  }
  {
    const Scene s = parse_scene(patched(R"({"camera":{"fovy":90,"aspect":2}})"), Limits{});
    const glm::dmat4 ref = glm::perspective(glm::radians(90.0), 2.0, 0.1, 100.0);
    const glm::dmat4 m = projection_matrix(s.cameras[0].projection);
    for (int i = 0; i < 4; ++i)
      for (int k = 0; k < 4; ++k) EXPECT_NEAR(m[i][k], ref[i][k], 1e-12);
  }
}

TEST(SceneJson, EachLightTypeKeepsDefaults) {
  const Scene s = parse_scene(with_lights(R"([
      {"type":"point","position":[1,2,3]},
      {"type":"directional","direction":[0,0,-3]},
      {"type":"spot","position":[0,1,0],"direction":[0,-1,0]},
      {"type":"area","position":[0,2,0],"u":[1,0,0],"v":[0,0,1]}])"),
                              Limits{});
  ASSERT_EQ(s.lights.size(), 4u);
  for (const Light& l : s.lights) {
    EXPECT_EQ(l.color, glm::dvec3(1.0));
    EXPECT_EQ(l.intensity, 1);
  }
  EXPECT_EQ(s.lights[0].attenuation, glm::dvec3(1, 0, 0));
  EXPECT_EQ(s.lights[1].direction, glm::dvec3(0, 0, -3));  // kept as given; prepare_frame normalizes
  EXPECT_EQ(s.lights[2].exponent, 0);
  EXPECT_EQ(s.lights[2].cutoff, 90);
  EXPECT_EQ(s.lights[3].samples, 4);
  EXPECT_EQ(s.lights[3].position, glm::dvec3(0, 2, 0));
}

TEST(SceneJson, ViewMatrixGivesTheSameEyeAsLookAt) {
  const glm::dvec3 eye(3, -2, 7), target(0.5, 1, -1), up(0, 1, 0.2);
  const glm::dmat4 v = glm::lookAt(eye, target, up);
  std::ostringstream view;
  view.precision(17);
  view << "[";
  for (int c = 0; c < 4; ++c)
    for (int r = 0; r < 4; ++r) view << (c || r ? "," : "") << (r == 3 ? (c == 3 ? 1.0 : 0.0) : v[c][r]);
  view << "]";
  const Scene by_matrix =
      parse_scene(patched(R"({"camera":{"eye":null,"target":null,"view":)" + view.str() + "}}"), Limits{});
  const Scene by_look_at =
      parse_scene(patched(R"({"camera":{"eye":[3,-2,7],"target":[0.5,1,-1],"up":[0,1,0.2]}})"), Limits{});
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(by_matrix.cameras[0].eye[i], eye[i], 1e-12);
    EXPECT_EQ(by_look_at.cameras[0].eye[i], eye[i]);
  }
  for (int c = 0; c < 4; ++c)
    for (int r = 0; r < 4; ++r) EXPECT_NEAR(by_look_at.cameras[0].view[c][r], v[c][r], 1e-12);

  // A translation-only view: the eye is minus the translation.
  const Scene t = parse_scene(
      patched(R"({"camera":{"eye":null,"target":null,"view":[1,0,0,0, 0,1,0,0, 0,0,1,0, -1,-2,-3,1]}})"), Limits{});
  EXPECT_EQ(t.cameras[0].eye, glm::dvec3(1, 2, 3));
}

TEST(SceneJson, CamerasMakeABatch) {
  const Scene s = parse_scene(patched(R"({"camera":null,"cameras":[
      {"eye":[0,0,5],"target":[0,0,0],"projection":"perspective","fovy":60,"near":0.1,"far":100},
      {"eye":[5,0,0],"target":[0,0,0],"projection":"orthographic","left":-1,"right":1,"bottom":-1,"top":1,
       "near":0.1,"far":100}]})"),
                              Limits{});
  EXPECT_TRUE(s.batch);
  ASSERT_EQ(s.cameras.size(), 2u);
  EXPECT_EQ(s.cameras[1].eye, glm::dvec3(5, 0, 0));
  EXPECT_EQ(s.cameras[1].projection.kind, ProjectionKind::orthographic);
}

TEST(SceneJson, QuaternionIsNormalized) {
  // [0,0,2,0] is 180 degrees about z once normalized.
  const Scene s = parse_scene(with_object(std::string("{") + kTri + R"(,"rotation":[0,0,2,0]})"), Limits{});
  const glm::dmat4& m = s.objects[0].model;
  EXPECT_NEAR(m[0][0], -1, 1e-12);
  EXPECT_NEAR(m[1][1], -1, 1e-12);
  EXPECT_NEAR(m[2][2], 1, 1e-12);
}

TEST(SceneJson, InlineMeshGetsSmoothNormals) {
  const Scene s = parse_scene(kBase, Limits{});
  const Mesh& m = *s.objects[0].mesh.mesh;
  EXPECT_EQ(m.positions, (std::vector<float>{0, 0, 0, 1, 0, 0, 0, 1, 0}));
  EXPECT_EQ(m.indices, (std::vector<std::uint32_t>{0, 1, 2}));
  EXPECT_EQ(m.normals, (std::vector<float>{0, 0, 1, 0, 0, 1, 0, 0, 1}));  // CCW in xy: +z
}

TEST(SceneJson, OutputSamples) {
  EXPECT_EQ(parse_scene(kBase, Limits{}).outputs.samples, 1);
  for (int n : {1, 4, 9, 16})
    EXPECT_EQ(parse_scene(patched(R"({"outputs":{"samples":)" + std::to_string(n) + "}}"), Limits{}).outputs.samples, n);
  for (const char* bad : {"0", "2", "3", "8", "25", "4.5", "\"4\"", "-4", "true"}) {
    try {
      parse_scene(patched(std::string(R"({"outputs":{"samples":)") + bad + "}}"), Limits{});
      ADD_FAILURE() << bad;
    } catch (const RequestError& e) {
      EXPECT_EQ(std::string(e.what()), "/outputs/samples: must be 1, 4, 9 or 16") << bad;
    }
  }
}

TEST(SceneJson, InlineMeshVertexColors) {
  const Scene s = parse_scene(
      with_object(R"({"mesh":{"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2],"colors":[1,0,0,0,0.5,0,0,0,2]}})"),
      Limits{});
  EXPECT_EQ(s.objects[0].mesh.mesh->colors, (std::vector<float>{1, 0, 0, 0, 0.5f, 0, 0, 0, 2}));
  EXPECT_TRUE(parse_scene(kBase, Limits{}).objects[0].mesh.mesh->colors.empty());
}

TEST(SceneJson, EmptyInlineMeshIsValid) {
  const Scene s = parse_scene(with_object(R"({"mesh":{"positions":[],"indices":[]}})"), Limits{});
  EXPECT_EQ(s.objects[0].mesh.mesh->triangle_count(), 0u);
}

// ---------------------------------------------------------------------------------------------
// Rules, one row each, with the exact message

TEST(SceneJsonRules, TopLevel) {
  const std::string w = "/width: must be an integer in [1, 16384]";
  expect_rows({
      {"[]", "/: must be an object"},
      {"3", "/: must be an object"},
      {patched(R"({"width":null})"), "/width: required"},
      {patched(R"({"height":null})"), "/height: required"},
      {patched(R"({"width":0})"), w},
      {patched(R"({"width":-1})"), w},
      {patched(R"({"width":3.5})"), w},
      {patched(R"({"width":1e300})"), w},
      {patched(R"({"width":18446744073709551615})"), w},
      {patched(R"({"width":184467440737095516150})"), w},
      {patched(R"({"width":-9223372036854775808})"), w},
      {patched(R"({"width":"4"})"), w},
      {patched(R"({"width":true})"), w},
      {patched(R"({"width":16385})"), w},
      {patched(R"({"height":16385})"), "/height: must be an integer in [1, 16384]"},
      {patched(R"({"background":[0,0,0]})"), "/background: must be an array of 4 numbers"},
      {patched(R"({"background":[0,0,-1,0]})"), "/background/2: must be >= 0"},
      {patched(R"({"background":"black"})"), "/background: must be an array of 4 numbers"},
      {patched(R"({"ambient":[0,"x",0]})"), "/ambient/1: must be a number"},
      {patched(R"({"ambient":[0,1e19,0]})"), "/ambient/1: must be a finite number with magnitude <= 1e+18"},
      {patched(R"({"ambient":[0,null,0]})"), "/ambient/1: must be a number"},
      {patched(R"({"ambient":[0,true,0]})"), "/ambient/1: must be a number"},
      {patched(R"({"shading":"toon"})"), "/shading: must be one of phong, blinn_phong, gouraud, flat"},
      {patched(R"({"shading":1})"), "/shading: must be one of phong, blinn_phong, gouraud, flat"},
      {patched(R"({"materail":{}})"), "/materail: unknown key"},
      {patched(R"({"version":1})"), "/version: unknown key"},
      {patched(R"({"camera":null})"), "/camera: required (or cameras)"},
      {patched(R"({"cameras":[]})"), "/cameras: not allowed together with camera"},
      {patched(R"({"camera":null,"cameras":[]})"), "/cameras: must not be empty"},
      {patched(R"({"camera":null,"cameras":{}})"), "/cameras: must be an array of cameras"},
      {patched(R"({"camera":[1]})"), "/camera: must be an object"},
      {patched(R"({"camera":null,"cameras":[1]})"), "/cameras/0: must be an object"},
      {patched(R"({"lights":{}})"), "/lights: must be an array of lights"},
      {patched(R"({"lights":[3]})"), "/lights/0: must be an object"},
      {patched(R"({"objects":[]})"), "/objects: must not be empty"},
      {patched(R"({"objects":null})"), "/objects: required"},
      {patched(R"({"objects":{}})"), "/objects: must be an array of objects"},
      {patched(R"({"materials":[]})"), "/materials: must be an object"},
      {patched(R"({"outputs":[]})"), "/outputs: must be an object"},
  });
}

TEST(SceneJsonRules, Camera) {
  const std::string view_camera = R"({"camera":{"eye":null,"target":null,"view":)";
  expect_rows({
      {patched(R"({"camera":{"fovy":null}})"), "/camera/fovy: required"},
      {patched(R"({"camera":{"fovy":0}})"), "/camera/fovy: must be within (0, 180)"},
      {patched(R"({"camera":{"fovy":180}})"), "/camera/fovy: must be within (0, 180)"},
      {patched(R"({"camera":{"fovy":"60"}})"), "/camera/fovy: must be a number"},
      {patched(R"({"camera":{"near":0}})"), "/camera/near: must be > 0"},
      {patched(R"({"camera":{"near":-1}})"), "/camera/near: must be > 0"},
      {patched(R"({"camera":{"near":null}})"), "/camera/near: required"},
      {patched(R"({"camera":{"far":null}})"), "/camera/far: required"},
      {patched(R"({"camera":{"far":0.1}})"), "/camera/far: must be greater than near"},
      {patched(R"({"camera":{"far":0.05}})"), "/camera/far: must be greater than near"},
      {patched(R"({"camera":{"aspect":0}})"), "/camera/aspect: must be > 0"},
      {patched(R"({"camera":{"aspect":-1}})"), "/camera/aspect: must be > 0"},
      {patched(R"({"camera":{"projection":null}})"), "/camera/projection: required"},
      {patched(R"({"camera":{"projection":"fisheye"}})"),
       "/camera/projection: must be one of perspective, frustum, orthographic, angles, intrinsics"},
      {patched(R"({"camera":{"left":-1}})"), "/camera/left: unknown key for projection \"perspective\""},
      {patched(R"({"camera":{"fvoy":60}})"), "/camera/fvoy: unknown key for projection \"perspective\""},
      {patched(R"({"camera":{"projection":null,"fvoy":60}})"), "/camera/fvoy: unknown key"},
      {patched(R"({"camera":{"eye":null}})"), "/camera/eye: required (or view, or pose)"},
      {patched(R"({"camera":{"target":null}})"), "/camera/target: required"},
      {patched(R"({"camera":{"target":[0,0,5]}})"), "/camera/target: must differ from eye"},
      {patched(R"({"camera":{"up":[0,0,0]}})"), "/camera/up: must not be zero-length"},
      {patched(R"({"camera":{"up":[0,0,2]}})"),
       "/camera/up: must not be parallel to the view direction (target - eye)"},
      {patched(R"({"camera":{"up":[0,0,-1]}})"),
       "/camera/up: must not be parallel to the view direction (target - eye)"},
      {patched(R"({"camera":{"up":[1e-9,0,-1]}})"),
       "/camera/up: must not be parallel to the view direction (target - eye)"},
      {patched(R"({"camera":{"eye":[0,0]}})"), "/camera/eye: must be an array of 3 numbers"},
      {R"({"width":4,"height":3,"camera":{"eye":[0,0,1e400]}})",
       "/camera/eye/2: invalid JSON at byte 47 (line 1, column 48): number overflow parsing '1e400'"},
      {patched(R"({"camera":{"view":)" + identity16() + "}}"), "/camera/eye: not allowed together with view"},
      {patched(R"({"camera":{"eye":null,"view":)" + identity16() + "}}"),
       "/camera/target: not allowed together with view"},
      {patched(view_camera + R"([1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0]}})"),
       "/camera/view: must be an array of 16 numbers"},
      {patched(view_camera + R"([0,0,0,0, 0,0,0,0, 0,0,0,0, 0,0,0,1]}})"), "/camera/view: must be invertible"},
      {patched(view_camera + R"([1,0,0,0, 2,0,0,0, 0,0,1,0, 0,0,0,1]}})"), "/camera/view: must be invertible"},
      {patched(view_camera + R"([1,0,0,1, 0,1,0,0, 0,0,1,0, 0,0,0,1]}})"),
       "/camera/view: last row must be [0, 0, 0, 1]"},
      {patched(view_camera + R"([1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,2]}})"),
       "/camera/view: last row must be [0, 0, 0, 1]"},
      {patched(view_camera + R"([1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,"x",1]}})"), "/camera/view/14: must be a number"},
      {patched(R"({"camera":{"fovy":1e-300}})"),
       "/camera: the projection matrix overflows float (parameters too extreme)"},
  });
}

TEST(SceneJsonRules, FrustumOrthographicAngles) {
  expect_rows({
      {frustum_camera("frustum", R"(,"right":-1)"), "/camera/right: must differ from left"},
      {frustum_camera("frustum", R"(,"top":-1)"), "/camera/top: must differ from bottom"},
      {frustum_camera("frustum", R"(,"near":0)"), "/camera/near: must be > 0"},
      {frustum_camera("frustum", R"(,"near":20)"), "/camera/far: must be greater than near"},
      {frustum_camera("frustum", R"(,"left":null)"), "/camera/left: required"},
      {frustum_camera("frustum", R"(,"top":null)"), "/camera/top: required"},
      {frustum_camera("frustum", R"(,"fovy":60)"), "/camera/fovy: unknown key for projection \"frustum\""},
      {frustum_camera("frustum", R"(,"width_angle":60)"),
       "/camera/width_angle: unknown key for projection \"frustum\""},
      {frustum_camera("orthographic", R"(,"near":-1,"far":-1)"), "/camera/far: must be greater than near"},
      {frustum_camera("orthographic", R"(,"bottom":1)"), "/camera/top: must differ from bottom"},
      {frustum_camera("orthographic", R"(,"aspect":1)"), "/camera/aspect: unknown key for projection \"orthographic\""},
      {frustum_camera("frustum", R"(,"left":-0.0005,"right":0.0005,"near":1e-300)"), "no error"},
      {patched(R"({"camera":{"projection":"angles","fovy":null,"width_angle":180,"height_angle":60}})"),
       "/camera/width_angle: must be within (0, 180)"},
      {patched(R"({"camera":{"projection":"angles","fovy":null,"width_angle":60,"height_angle":0}})"),
       "/camera/height_angle: must be within (0, 180)"},
      {patched(R"({"camera":{"projection":"angles","fovy":null,"width_angle":60}})"), "/camera/height_angle: required"},
      {patched(R"({"camera":{"projection":"angles","fovy":null,"width_angle":60,"height_angle":60,"near":0}})"),
       "/camera/near: must be > 0"},
      {patched(R"({"camera":{"projection":"angles","width_angle":60,"height_angle":60}})"),
       "/camera/fovy: unknown key for projection \"angles\""},
      {patched(R"({"camera":null,"cameras":[
          {"eye":[0,0,5],"target":[0,0,0],"projection":"perspective","fovy":60,"near":0.1,"far":100},
          {"projection":"perspective"}]})"),
       "/cameras/1/eye: required (or view, or pose)"},
  });
}

// A pinhole camera with an OpenCV pose: fx != fy, principal point off centre.
std::string intrinsics_camera(const std::string& extra) {
  return patched(R"({"camera":{"eye":null,"target":null,"fovy":null,"projection":"intrinsics","fx":500,"fy":400,"cx":1.25,"cy":0.75,"near":0.1,"far":100,"convention":"opencv","pose":[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,-5,1])" +
                 extra + "}}");
}

TEST(SceneJson, IntrinsicsCameraAndConventions) {
  const Scene s = parse_scene(intrinsics_camera(""), Limits{});
  const Camera& c = s.cameras[0];
  EXPECT_EQ(c.projection.kind, ProjectionKind::intrinsics);
  EXPECT_EQ(c.projection.fx, 500);
  EXPECT_EQ(c.projection.fy, 400);
  EXPECT_EQ(c.projection.cx, 1.25);
  EXPECT_EQ(c.projection.cy, 0.75);
  EXPECT_EQ(c.projection.image_width, 4);
  EXPECT_EQ(c.projection.image_height, 3);
  EXPECT_EQ(c.eye, glm::dvec3(0, 0, -5));
  // An OpenCV camera at (0, 0, -5) looking down world +z (its own +z): the world origin is 5 in front,
  // i.e. at OpenGL eye (0, 0, -5); world +y (OpenCV: image down) is eye -y.
  EXPECT_EQ(c.view * glm::dvec4(0, 0, 0, 1), glm::dvec4(0, 0, -5, 1));
  EXPECT_EQ(c.view * glm::dvec4(0, 1, 0, 1), glm::dvec4(0, -1, -5, 1));
  // The same camera as an OpenCV view (world -> camera) and as an OpenGL pose.
  const Scene v = parse_scene(
      patched(R"({"camera":{"eye":null,"target":null,"convention":"opencv","view":[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,5,1]}})"),
      Limits{});
  EXPECT_EQ(v.cameras[0].view, c.view);
  EXPECT_EQ(v.cameras[0].eye, c.eye);
  const Scene g = parse_scene(
      patched(R"({"camera":{"eye":null,"target":null,"pose":[1,0,0,0, 0,-1,0,0, 0,0,-1,0, 0,0,-5,1]}})"), Limits{});
  EXPECT_EQ(g.cameras[0].view, c.view);
  EXPECT_EQ(g.cameras[0].eye, c.eye);
}

TEST(SceneJsonRules, IntrinsicsAndPose) {
  expect_rows({
      {intrinsics_camera(R"(,"fx":0)"), "/camera/fx: must be > 0"},
      {intrinsics_camera(R"(,"fy":-400)"), "/camera/fy: must be > 0"},
      {intrinsics_camera(R"(,"cx":null)"), "/camera/cx: required"},
      {intrinsics_camera(R"(,"cy":"1")"), "/camera/cy: must be a number"},
      {intrinsics_camera(R"(,"near":0)"), "/camera/near: must be > 0"},
      {intrinsics_camera(R"(,"far":0.05)"), "/camera/far: must be greater than near"},
      {intrinsics_camera(R"(,"fovy":60)"), "/camera/fovy: unknown key for projection \"intrinsics\""},
      {intrinsics_camera(R"(,"cx":-3.5,"cy":100)"), "no error"},  // a principal point outside the image is valid
      {intrinsics_camera(R"(,"convention":"ros")"), "/camera/convention: must be one of opengl, opencv"},
      {intrinsics_camera(R"(,"view":[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1])"),
       "/camera/pose: not allowed together with view"},
      {intrinsics_camera(R"(,"eye":[0,0,0])"), "/camera/eye: not allowed together with pose"},
      {intrinsics_camera(R"(,"pose":[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,2])"),
       "/camera/pose: last row must be [0, 0, 0, 1]"},
      {intrinsics_camera(R"(,"pose":[1,0,0,0, 1,0,0,0, 0,0,1,0, 0,0,0,1])"), "/camera/pose: must be invertible"},
      {patched(R"({"camera":{"convention":"opencv"}})"), "/camera/convention: only allowed with view or pose"},
      {intrinsics_camera(R"(,"fx":1e18,"fy":1e-18)"), "no error"},  // |K| <= 1e18 keeps every element a float
  });
}

TEST(LightRig, EveryKeyCameraLightsFollowTheCameraAndRules) {
  const LightRig rig = parse_light_rig(R"({"ambient": [0.1, 0.2, 0.3], "background": [1, 0, 0, 1], "exposure": -1,
      "encoding": "linear",
      "camera_lights": [{"type": "point", "position": [0, 1, 0]}, {"type": "directional", "direction": [0, 0, -1]}],
      "world_lights": [{"type": "directional", "direction": [0, -1, 0], "intensity": 2}]})",
                                       Limits{});
  EXPECT_EQ(rig.ambient, glm::dvec3(0.1, 0.2, 0.3));
  EXPECT_EQ(rig.background, glm::dvec4(1, 0, 0, 1));
  EXPECT_EQ(rig.exposure, -1);
  EXPECT_FALSE(rig.srgb);
  // A camera at (0, 0, 5) looking down -z: camera lights move with it, world lights stay.
  const std::vector<Light> lights = rig_lights(rig, look_at({0, 0, 5}, {0, 0, 0}, {0, 1, 0}));
  ASSERT_EQ(lights.size(), 3u);
  EXPECT_EQ(lights[0].position, glm::dvec3(0, 1, 5));
  EXPECT_EQ(lights[1].direction, glm::dvec3(0, 0, -1));
  EXPECT_EQ(lights[2].direction, glm::dvec3(0, -1, 0));
  EXPECT_EQ(lights[2].intensity, 2);
  EXPECT_TRUE(parse_light_rig("{}", Limits{}).srgb);
  auto err = [](const char* text) {
    try {
      parse_light_rig(text, Limits{});
    } catch (const RequestError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_EQ(err(R"({"lights": []})"), "/lights: unknown key");
  EXPECT_EQ(err(R"({"encoding": "gamma"})"), "/encoding: must be one of srgb, linear");
  EXPECT_EQ(err(R"({"camera_lights": [{"type": "point"}]})"), "/camera_lights/0/position: required");
  EXPECT_EQ(err(R"({"world_lights": {}})"), "/world_lights: must be an array of lights");
  EXPECT_EQ(err(R"({"exposure": 100})"), "/exposure: must be within [-64, 64]");
}

// The glTF wrapper (POST /v1/render with a top-level "gltf"): the contract's readers for what it
// overrides, its own rules for the rest, the same error form.
TEST(GltfWrapper, KeysOverridesAndRules) {
  const std::string id = "sha256:" + std::string(64, 'a');
  GltfWrapper w = parse_gltf_wrapper(R"({"gltf": ")" + id + R"("})", Limits{});
  EXPECT_EQ(w.gltf, std::string(64, 'a'));
  EXPECT_EQ(w.width, 640);
  EXPECT_EQ(w.height, 480);
  EXPECT_EQ(w.gltf_camera, -1);
  EXPECT_TRUE(w.cameras.empty());
  EXPECT_FALSE(w.lights || w.ambient || w.background || w.shading || w.outputs);
  w = parse_gltf_wrapper(R"({"gltf": ")" + id + R"(", "width": 64, "height": 32, "cameras": [
      {"eye": [0, 0, 5], "target": [0, 0, 0], "projection": "intrinsics", "fx": 50, "fy": 60, "cx": 31.5, "cy": 15.5,
       "near": 0.1, "far": 10}],
      "lights": [], "ambient": [0.1, 0, 0], "background": [0, 0, 0, 1], "shading": "flat",
      "outputs": {"channels": ["rgba", "z"]}})",
                         Limits{});
  EXPECT_EQ(w.width, 64);
  ASSERT_EQ(w.cameras.size(), 1u);
  EXPECT_TRUE(w.batch);
  ASSERT_TRUE(w.lights);
  EXPECT_TRUE(w.lights->empty());
  EXPECT_EQ(*w.shading, ShadingMode::flat);
  EXPECT_EQ(w.outputs->channels, (std::vector<OutputChannel>{OutputChannel::rgba, OutputChannel::z}));
  EXPECT_EQ(parse_gltf_wrapper(R"({"gltf": ")" + id + R"(", "gltf_camera": 3})", Limits{}).gltf_camera, 3);
  auto err = [&](const std::string& rest) {
    try {
      parse_gltf_wrapper(R"({"gltf": ")" + id + "\"" + rest + "}", Limits{});
    } catch (const RequestError& e) {
      return std::string(e.what());
    } catch (const CostError& e) {
      return std::string("cost: ") + e.what();
    }
    return std::string("no error");
  };
  const std::string cam = R"({"eye": [0, 0, 5], "target": [0, 0, 0], "projection": "perspective", "fovy": 60, "near": 0.1, "far": 9})";
  EXPECT_EQ(err(R"(, "objects": [])"), "/objects: unknown key");
  EXPECT_EQ(err(R"(, "width": 0)"), "/width: must be an integer in [1, 16384]");
  EXPECT_EQ(err(R"(, "gltf_camera": -1)"), "/gltf_camera: must be an integer in [0, 1023]");
  EXPECT_EQ(err(R"(, "gltf_camera": 0, "camera": )" + cam), "/gltf_camera: not allowed together with camera or cameras (they replace the file's cameras)");
  EXPECT_EQ(err(R"(, "camera": )" + cam + R"(, "cameras": [])"), "/cameras: not allowed together with camera");
  EXPECT_EQ(err(R"(, "cameras": [])"), "/cameras: must not be empty");
  EXPECT_EQ(err(R"(, "camera": {"eye": [0, 0, 5]})"), "/camera/projection: required");
  EXPECT_EQ(err(R"(, "lights": [{"type": "point"}])"), "/lights/0/position: required");
  EXPECT_EQ(err(R"(, "shading": "toon")"), "/shading: must be one of phong, blinn_phong, gouraud, flat");
  EXPECT_EQ(err(R"(, "outputs": {"channels": ["colour"]})").substr(0, 40), "/outputs/channels/0: must be one of rgba");
  EXPECT_EQ(err(R"(, "gltf": 1)"), "/gltf: duplicate key");
  EXPECT_EQ(err(R"(, "width": 16384, "height": 16384, "camera": )" + cam).substr(0, 5), "cost:");
  EXPECT_THROW(parse_gltf_wrapper(R"({"gltf": "sha256:abc"})", Limits{}), RequestError);
  EXPECT_THROW(parse_gltf_wrapper(R"({"width": 4})", Limits{}), RequestError);  // /gltf: required
}

TEST(SceneJsonRules, Lights) {
  const std::string ok = R"({"type":"point","position":[0,0,0]})";
  expect_rows({
      {with_lights("[{}]"), "/lights/0/type: required"},
      {with_lights(R"([{"type":"laser"}])"), "/lights/0/type: must be one of point, directional, spot, area"},
      {with_lights(R"([{"type":"point"}])"), "/lights/0/position: required"},
      {with_lights(R"([{"type":"point","position":[0,0,0],"direction":[0,0,1]}])"),
       "/lights/0/direction: unknown key for light type \"point\""},
      {with_lights(R"([{"type":"point","position":[0,0,0],"colour":[1,1,1]}])"),
       "/lights/0/colour: unknown key for light type \"point\""},
      {with_lights(R"([{"type":"point","position":[0,0,0],"color":[1,-1,1]}])"), "/lights/0/color/1: must be >= 0"},
      {with_lights(R"([{"type":"point","position":[0,0,0],"intensity":-1}])"), "/lights/0/intensity: must be >= 0"},
      {with_lights(R"([{"type":"point","position":[0,0,0],"attenuation":[0,0,0]}])"),
       "/lights/0/attenuation: must not be all zero"},
      {with_lights(R"([{"type":"point","position":[0,0,0],"attenuation":[1,-0.5,0]}])"),
       "/lights/0/attenuation/1: must be >= 0"},
      {with_lights(R"([{"type":"point","position":[0,0,0],"attenuation":[1,0]}])"),
       "/lights/0/attenuation: must be an array of 3 numbers"},
      {with_lights(R"([{"type":"directional"}])"), "/lights/0/direction: required"},
      {with_lights(R"([{"type":"directional","direction":[0,0,0]}])"), "/lights/0/direction: must not be zero-length"},
      {with_lights(R"([{"type":"directional","direction":[1e-200,0,0]}])"),
       "/lights/0/direction: must not be zero-length"},
      {with_lights(R"([{"type":"directional","direction":[0,-1,0],"position":[0,0,0]}])"),
       "/lights/0/position: unknown key for light type \"directional\""},
      {with_lights(R"([{"type":"directional","direction":[0,-1,0],"attenuation":[1,0,0]}])"),
       "/lights/0/attenuation: unknown key for light type \"directional\""},
      {with_lights(R"([{"type":"spot","position":[0,0,0]}])"), "/lights/0/direction: required"},
      {with_lights(R"([{"type":"spot","position":[0,0,0],"direction":[0,0,0]}])"),
       "/lights/0/direction: must not be zero-length"},
      {with_lights(R"([{"type":"spot","position":[0,0,0],"direction":[0,0,-1],"cutoff":91}])"),
       "/lights/0/cutoff: must be within [0, 90]"},
      {with_lights(R"([{"type":"spot","position":[0,0,0],"direction":[0,0,-1],"cutoff":-1}])"),
       "/lights/0/cutoff: must be within [0, 90]"},
      {with_lights(R"([{"type":"spot","position":[0,0,0],"direction":[0,0,-1],"exponent":-1}])"),
       "/lights/0/exponent: must be >= 0"},
      {with_lights(R"([{"type":"spot","position":[0,0,0],"direction":[0,0,-1],"samples":2}])"),
       "/lights/0/samples: unknown key for light type \"spot\""},
      {with_lights(R"([{"type":"area","position":[0,0,0],"v":[0,0,1]}])"), "/lights/0/u: required"},
      {with_lights(R"([{"type":"area","position":[0,0,0],"u":[0,0,0],"v":[0,0,1]}])"),
       "/lights/0/u: must not be zero-length"},
      {with_lights(R"([{"type":"area","position":[0,0,0],"u":[1,0,0],"v":[0,0,0]}])"),
       "/lights/0/v: must not be zero-length"},
      {with_lights(R"([{"type":"area","position":[0,0,0],"u":[1,0,0],"v":[-3,0,0]}])"),
       "/lights/0/v: must not be parallel to u"},
      {with_lights(R"([{"type":"area","position":[0,0,0],"u":[1,0,0],"v":[0,0,1],"samples":0}])"),
       "/lights/0/samples: must be an integer in [1, 8]"},
      {with_lights(R"([{"type":"area","position":[0,0,0],"u":[1,0,0],"v":[0,0,1],"samples":9}])"),
       "/lights/0/samples: must be an integer in [1, 8]"},
      {with_lights(R"([{"type":"area","position":[0,0,0],"u":[1,0,0],"v":[0,0,1],"samples":2.5}])"),
       "/lights/0/samples: must be an integer in [1, 8]"},
      {with_lights(R"([{"type":"area","position":[0,0,0],"u":[1,0,0],"v":[0,0,1],"cutoff":45}])"),
       "/lights/0/cutoff: unknown key for light type \"area\""},
      {with_lights("[" + ok + "," + ok + R"(,{"type":"spot","position":[0,0,0],"direction":[0,0,-1],"cutoff":95}])"),
       "/lights/2/cutoff: must be within [0, 90]"},
      {with_lights(R"([{"type":"point","position":[0,0,0],"color":[1e18,1,1],"intensity":1e18}])"), "no error"},
  });
}

TEST(SceneJsonRules, Materials) {
  expect_rows({
      {patched(R"({"materials":{"m":{"kd":[1,1]}}})"), "/materials/m/kd: must be an array of 3 numbers"},
      {patched(R"({"materials":{"m":{"ka":[-0.1,0,0]}}})"), "/materials/m/ka/0: must be >= 0"},
      {patched(R"({"materials":{"m":{"ks":[0,0,-1]}}})"), "/materials/m/ks/2: must be >= 0"},
      {patched(R"({"materials":{"m":{"emission":[-1,0,0]}}})"), "/materials/m/emission/0: must be >= 0"},
      {patched(R"({"materials":{"m":{"shininess":-1}}})"), "/materials/m/shininess: must be >= 0"},
      {patched(R"({"materials":{"m":{"double_sided":1}}})"), "/materials/m/double_sided: must be a boolean"},
      {patched(R"({"materials":{"m":{"double_sided":"true"}}})"), "/materials/m/double_sided: must be a boolean"},
      {patched(R"({"materials":{"m":{"colour":[1,1,1]}}})"), "/materials/m/colour: unknown key"},
      {patched(R"({"materials":{"m":1}})"), "/materials/m: must be an object"},
      {patched(R"({"materials":{"a/b~c":{"x":1}}})"), "/materials/a~1b~0c/x: unknown key"},
      {patched(R"({"materials":{"default":{"kd":[1,1,-1]}}})"), "/materials/default/kd/2: must be >= 0"},
  });
}

TEST(SceneJsonRules, Objects) {
  const std::string tri = kTri;
  auto obj = [&](const std::string& extra) { return with_object("{" + tri + extra + "}"); };
  const std::string ref_rule =
      "/objects/0/mesh: must be \"sha256:<64 hex digits>\", \"part:<name>\" or an inline mesh object";
  const std::string hex64(64, 'a');
  expect_rows({
      {obj(R"(,"materail":"m")"), "/objects/0/materail: unknown key"},
      {obj(R"(,"material":"nope")"), "/objects/0/material: unknown material \"nope\""},
      {obj(R"(,"material":3)"), "/objects/0/material: must be a string naming a material"},
      {with_object(R"({"material":"default"})"), "/objects/0/mesh: required"},
      {with_object(R"({"mesh":"foo"})"), ref_rule},
      {with_object(R"({"mesh":3})"), ref_rule},
      {with_object(R"({"mesh":[]})"), ref_rule},
      {with_object(R"({"mesh":"sha256:)" + std::string(64, 'A') + "\"}"),
       "/objects/0/mesh: a sha256 id must be 64 lowercase hex digits"},
      {with_object(R"({"mesh":"sha256:)" + std::string(63, 'a') + "\"}"),
       "/objects/0/mesh: a sha256 id must be 64 lowercase hex digits"},
      {with_object(R"({"mesh":"sha256:)" + hex64 + "0\"}"),
       "/objects/0/mesh: a sha256 id must be 64 lowercase hex digits"},
      {with_object(R"({"mesh":"sha256:)" + hex64 + "\"}"), "no error"},
      {with_object(R"({"mesh":"part:"})"), "/objects/0/mesh: a part name must be 1 to 64 of A-Z a-z 0-9 _ . -"},
      {with_object(R"({"mesh":"part:a b"})"), "/objects/0/mesh: a part name must be 1 to 64 of A-Z a-z 0-9 _ . -"},
      {with_object(R"({"mesh":"part:../x"})"), "/objects/0/mesh: a part name must be 1 to 64 of A-Z a-z 0-9 _ . -"},
      {with_object(R"({"mesh":"part:)" + std::string(65, 'x') + "\"}"),
       "/objects/0/mesh: a part name must be 1 to 64 of A-Z a-z 0-9 _ . -"},
      {with_object(R"({"mesh":"part:)" + std::string(64, 'x') + "\"}"), "no error"},
      {with_object(R"({"mesh":"part:Torus_1.v-2"})"), "no error"},
      {obj(R"(,"matrix":)" + identity16() + R"(,"translation":[0,0,0])"),
       "/objects/0/matrix: not allowed together with translation, rotation or scale"},
      {obj(R"(,"matrix":[1,0,0,0, 0,1,0,0, 0,0,0,0, 0,0,0,1])"),
       "/objects/0/matrix: must be invertible (its upper 3x3 is singular)"},
      {obj(R"(,"matrix":[1,0,0,0, 0,1,0,0, 1,1,0,0, 5,5,5,1])"),
       "/objects/0/matrix: must be invertible (its upper 3x3 is singular)"},
      {obj(R"(,"matrix":[1,0,0,0, 0,1,0,0, 0,0,1,1, 0,0,0,1])"), "/objects/0/matrix: last row must be [0, 0, 0, 1]"},
      {obj(R"(,"matrix":[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0])"), "/objects/0/matrix: must be an array of 16 numbers"},
      {obj(R"(,"rotation":[0,0,0,0])"), "/objects/0/rotation: must not be zero-length"},
      {obj(R"(,"rotation":[0,0,1])"), "/objects/0/rotation: must be an array of 4 numbers"},
      {obj(R"(,"scale":[1,0,1])"), "/objects/0/scale: components must be non-zero"},
      {obj(R"(,"scale":[1e-200,1e-200,1e-200])"), "/objects/0/scale: must give an invertible transform"},
      {obj(R"(,"scale":[1e-39,1e-39,1e-39])"), "/objects/0/scale: its inverse overflows float"},
      {obj(R"(,"scale":[-1,1,1])"), "no error"},
      {obj(R"(,"translation":[0,0,1e19])"),
       "/objects/0/translation/2: must be a finite number with magnitude <= 1e+18"},
      {with_object(std::string("{") + tri + "}," + "[]"), "/objects/1: must be an object"},
      {patched(R"({"camera":{"projection":"frustum","fovy":null,"left":-0.0005,"right":0.0005,"bottom":-0.0005,
                  "top":0.0005,"near":5e17,"far":1e18},
                  "objects":[{)" +
               tri + R"(,"scale":[1e18,1e18,1e18]}]})"),
       "/objects/0: its transform combined with /camera overflows float"},
  });
}

TEST(SceneJsonRules, Outputs) {
  expect_rows({
      {patched(R"({"outputs":{"channels":[]}})"), "/outputs/channels: must not be empty"},
      {patched(R"({"outputs":{"channels":["rgba","rgb"]}})"),
       "/outputs/channels/1: must be one of rgba, z, n, p, albedo, id, uv"},
      {patched(R"({"outputs":{"channels":["z","z"]}})"), "/outputs/channels/1: duplicate channel"},
      {patched(R"({"outputs":{"channels":"rgba"}})"), "/outputs/channels: must be an array of channel names"},
      {patched(R"({"outputs":{"pixel_type":"double"}})"), "/outputs/pixel_type: must be one of half, float"},
      {patched(R"({"outputs":{"compression":"lzw"}})"),
       "/outputs/compression: must be one of none, rle, zips, zip, piz, pxr24, b44, b44a, dwaa, dwab"},
      {patched(R"({"outputs":{"compression":"ZIP"}})"),
       "/outputs/compression: must be one of none, rle, zips, zip, piz, pxr24, b44, b44a, dwaa, dwab"},
      {patched(R"({"outputs":{"format":"exr"}})"), "/outputs/format: unknown key"},
  });
  for (const char* c : {"none", "rle", "zips", "zip", "piz", "pxr24", "b44", "b44a", "dwaa", "dwab"})
    EXPECT_EQ(
        parse_scene(patched(std::string(R"({"outputs":{"compression":")") + c + "\"}}"), Limits{}).outputs.compression,
        c);
}

TEST(SceneJsonRules, InlineMesh) {
  auto mesh = [](const std::string& m) { return with_object(R"({"mesh":)" + m + "}"); };
  expect_rows({
      {mesh(R"({"indices":[]})"), "/objects/0/mesh/positions: required"},
      {mesh(R"({"positions":[0,0,0,1],"indices":[]})"), "/objects/0/mesh/positions: length must be a multiple of 3"},
      {mesh(R"({"positions":"x","indices":[]})"), "/objects/0/mesh/positions: must be an array of numbers"},
      {mesh(R"({"positions":[0,0,0,1,"a",0],"indices":[]})"), "/objects/0/mesh/positions/4: must be a number"},
      {mesh(R"({"positions":[0,0,0,1,1e19,0],"indices":[]})"),
       "/objects/0/mesh/positions/4: must be a finite number with magnitude <= 1e+18"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0]})"), "/objects/0/mesh/indices: required"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1]})"),
       "/objects/0/mesh/indices: length must be a multiple of 3"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":{}})"),
       "/objects/0/mesh/indices: must be an array of integers"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,3]})"),
       "/objects/0/mesh/indices/2: must be an integer in [0, 2]"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,-1]})"),
       "/objects/0/mesh/indices/2: must be an integer in [0, 2]"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,1.5]})"),
       "/objects/0/mesh/indices/2: must be an integer in [0, 2]"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,"2"]})"),
       "/objects/0/mesh/indices/2: must be an integer in [0, 2]"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,4294967296]})"),
       "/objects/0/mesh/indices/2: must be an integer in [0, 2]"},
      {mesh(R"({"positions":[],"indices":[0,0,0]})"),
       "/objects/0/mesh/indices/0: must be a vertex index, but the mesh has no vertices"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2],"normals":[0,0,1,0,0,1]})"),
       "/objects/0/mesh/normals: length must equal that of positions"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2],"normals":[0,0,1,0,0,0,0,0,1]})"),
       "/objects/0/mesh/normals/3: the normal of vertex 1 must not be zero-length"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2],"normals":[0,0,"x",0,0,1,0,0,1]})"),
       "/objects/0/mesh/normals/2: must be a number"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2],"normals":3})"),
       "/objects/0/mesh/normals: must be an array of numbers"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2],"colors":[1,1,1,1,1,1]})"),
       "/objects/0/mesh/colors: length must equal that of positions (r, g, b per vertex)"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2],"colors":[1,1,1,1,-0.5,1,1,1,1]})"),
       "/objects/0/mesh/colors/4: must be >= 0"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2],"colors":[1,1,1,1,"r",1,1,1,1]})"),
       "/objects/0/mesh/colors/4: must be a number"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2],"colors":{}})"),
       "/objects/0/mesh/colors: must be an array of numbers"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2],"uvs":[]})"),
       "/objects/0/mesh/uvs: length must be 2 per vertex (u, v)"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2],"uvs":[0,0,1,0,0,"u"]})"),
       "/objects/0/mesh/uvs/5: must be a number"},
      {mesh(R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2],"tangents":[]})"),
       "/objects/0/mesh/tangents: unknown key"},
  });
  // The brief's example: the eighth index of the fourth object.
  const std::string good = std::string("{") + kTri + "}";
  EXPECT_EQ(request_error(with_object(good + "," + good + "," + good +
                                      R"(,{"mesh":{"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2,2,1,0,1,7,0]}})")),
            "/objects/3/mesh/indices/7: must be an integer in [0, 2]");
}

TEST(SceneJsonRules, UnknownKeysAtEveryLevel) {
  expect_rows({
      {patched(R"({"extra":1})"), "/extra: unknown key"},
      {patched(R"({"camera":{"extra":1}})"), "/camera/extra: unknown key for projection \"perspective\""},
      {patched(R"({"camera":null,"cameras":[{"eye":[0,0,5],"target":[0,0,0],"projection":"perspective","fovy":60,
                  "near":0.1,"far":100,"extra":1}]})"),
       "/cameras/0/extra: unknown key for projection \"perspective\""},
      {with_lights(R"([{"type":"point","position":[0,0,0],"extra":1}])"),
       "/lights/0/extra: unknown key for light type \"point\""},
      {with_lights(R"([{"type":"directional","direction":[0,0,-1],"extra":1}])"),
       "/lights/0/extra: unknown key for light type \"directional\""},
      {with_lights(R"([{"type":"spot","position":[0,0,0],"direction":[0,0,-1],"extra":1}])"),
       "/lights/0/extra: unknown key for light type \"spot\""},
      {with_lights(R"([{"type":"area","position":[0,0,0],"u":[1,0,0],"v":[0,0,1],"extra":1}])"),
       "/lights/0/extra: unknown key for light type \"area\""},
      {patched(R"({"materials":{"m":{"extra":1}}})"), "/materials/m/extra: unknown key"},
      {with_object(std::string("{") + kTri + R"(,"extra":1})"), "/objects/0/extra: unknown key"},
      {with_object(R"({"mesh":{"positions":[],"indices":[],"extra":1}})"), "/objects/0/mesh/extra: unknown key"},
      {patched(R"({"outputs":{"extra":1}})"), "/outputs/extra: unknown key"},
      // User text in a path is escaped (JSON pointer) and kept printable and short.
      {patched(R"({"a\u0001b":1})"), "/a\\u0001b: unknown key"},
      {patched("{\"" + std::string(100, 'k') + "\":1}"), "/" + std::string(64, 'k') + "...: unknown key"},
  });
}

// ---------------------------------------------------------------------------------------------
// What the DOM cannot show: syntax, duplicates, depth, size

TEST(SceneJsonSyntax, DuplicateKeysAtAnyLevel) {
  expect_rows({
      {R"({"width":4,"width":5})", "/width: duplicate key"},
      {R"({"lights":[{"type":"point"},{"type":"point","type":"spot"}]})", "/lights/1/type: duplicate key"},
      {R"({"materials":{"m":{},"m":{}}})", "/materials/m: duplicate key"},
      {R"({"objects":[{"mesh":{"positions":[],"indices":[],"indices":[]}}]})",
       "/objects/0/mesh/indices: duplicate key"},
      {R"({"camera":{"view":[1,2],"view":[]}})", "/camera/view: duplicate key"},
      {R"({"a/b":1,"a/b":2})", "/a~1b: duplicate key"},
  });
}

// JSON text is UTF-8 (RFC 8259): the parser refuses other bytes in a string, and its message,
// which quotes what it read last, escapes them, so the error is valid UTF-8 itself (a worker sends it
// as JSON; raw bytes there crashed it).
TEST(SceneJsonSyntax, BytesThatAreNotUtf8AreRefusedAndEscaped) {
  const struct {
    std::string text, quoted;
  } rows[] = {
      {"{\"width\":64,\"height\":48,\"\xff\xfe\":1}", "last read: '\"\\xFF'"},
      {"{\"materials\":{\"m\":{\"k\xc3\":1}}}", "last read: '\"k\\xC3\"'"},
      {"{\"objects\":[{\"material\":\"\xed\xa0\x80\"}]}", "last read: '\"\\xED\\xA0'"},  // a surrogate
      {"{\"objects\":[{\"material\":\"\xc0\xaf\"}]}", "last read: '\"\\xC0'"},              // an overlong "/"
  };
  for (const auto& r : rows) {
    const std::string e = request_error(r.text);
    EXPECT_NE(e.find("invalid JSON at byte"), std::string::npos) << e;
    EXPECT_NE(e.find("ill-formed UTF-8 byte; " + r.quoted), std::string::npos) << e;
    EXPECT_NO_THROW((void)json(e).dump()) << "the message itself is not UTF-8";
  }
  // Control characters in what the parser quotes are escaped too; well-formed multi-byte keys stay.
  EXPECT_EQ(request_error("{\"a\x01\":1}").find('\x01'), std::string::npos);
  EXPECT_EQ(request_error(patched("{\"caf\xc3\xa9 \xf0\x9f\x98\x80\":1}")), "/caf\xc3\xa9 \xf0\x9f\x98\x80: unknown key");
}

TEST(SceneJsonSyntax, NestingDepthIsLimited) {
  // The root object is level 1; 31 arrays fit under "width", the 32nd is one level too deep.
  std::string deep = R"({"width":)" + std::string(40, '[') + std::string(40, ']') + "}";
  std::string path = "/width";
  for (int i = 0; i < 31; ++i) path += "/0";
  EXPECT_EQ(request_error(deep), path + ": nesting deeper than 32 levels");
  // At exactly the limit the SAX pass accepts it and the validator reports the type.
  const std::string fits = R"({"width":)" + std::string(31, '[') + std::string(31, ']') + "}";
  EXPECT_EQ(request_error(fits), "/width: must be an integer in [1, 16384]");
  // Very deep input ends at the limit, quickly, without recursion.
  const std::string huge = std::string(1000000, '[');
  EXPECT_EQ(request_error(huge).find("nesting deeper than 32 levels") != std::string::npos, true);
  Limits l;
  l.max_json_depth = 2;
  EXPECT_EQ(request_error(R"({"a":{"b":{}}})", l), "/a/b: nesting deeper than 2 levels");
}

TEST(SceneJsonSyntax, SyntaxErrorsGiveTheByteOffset) {
  expect_rows({
      {"",
       "/: invalid JSON at byte 0 (line 1, column 1): syntax error while parsing value - unexpected end of "
       "input; expected '[', '{', or a literal"},
      {R"({"width":tru})",
       "/width: invalid JSON at byte 12 (line 1, column 13): syntax error while parsing value - "
       "invalid literal; last read: '\"width\":tru}'"},
      {"{\n  \"width\": 4,\n  x\n}",
       "/width: invalid JSON at byte 18 (line 3, column 3): syntax error while parsing "
       "object key - invalid literal; last read: '4,<U+000A>  x'; expected string literal"},
      {"{} x",
       "/: invalid JSON at byte 3 (line 1, column 4): syntax error while parsing value - invalid literal; "
       "last read: '{} x'; expected end of input"},
      {"/* c */ {}",
       "/: invalid JSON at byte 0 (line 1, column 1): syntax error while parsing value - invalid "
       "literal; last read: '/'"},
      {R"({"a":[1,,2]})",
       "/a/1: invalid JSON at byte 8 (line 1, column 9): syntax error while parsing value - "
       "unexpected ','; expected '[', '{', or a literal"},
  });
  // Invalid UTF-8 inside a string.
  const std::string bad_utf8 = std::string(R"({"k":")") + "\xff" + "\"}";
  EXPECT_NE(request_error(bad_utf8).find("/k: invalid JSON at byte 6"), std::string::npos) << request_error(bad_utf8);
}

TEST(SceneJsonSyntax, BodySizeIsLimited) {
  Limits l;
  l.max_json_bytes = 10;
  EXPECT_EQ(request_error(kBase, l),
            "/: the request is " + std::to_string(std::string(kBase).size()) + " bytes, over the limit of 10");
}

// ---------------------------------------------------------------------------------------------
// Counts and costs

TEST(SceneJsonLimits, CountsAreRequestErrors) {
  Limits l;
  l.max_cameras = 1;
  l.max_lights = 1;
  l.max_objects = 1;
  l.max_materials = 1;
  l.max_vertices = 2;
  const std::string cam =
      R"({"eye":[0,0,5],"target":[0,0,0],"projection":"perspective","fovy":60,"near":0.1,"far":100})";
  EXPECT_EQ(request_error(patched(R"({"camera":null,"cameras":[)" + cam + "," + cam + "]}"), l),
            "/cameras: at most 1 cameras allowed, got 2");
  EXPECT_EQ(
      request_error(with_lights(R"([{"type":"point","position":[0,0,0]},{"type":"point","position":[0,0,0]}])"), l),
      "/lights: at most 1 lights allowed, got 2");
  EXPECT_EQ(request_error(patched(R"({"materials":{"a":{},"b":{}}})"), l),
            "/materials: at most 1 materials allowed, got 2");
  const std::string o = std::string("{") + kTri + "}";
  EXPECT_EQ(request_error(with_object(o + "," + o), l), "/objects: at most 1 objects allowed, got 2");
  EXPECT_EQ(request_error(kBase, l), "/objects/0/mesh/positions: at most 2 vertices allowed, got 3");
  Limits t;
  t.max_triangles = 0;
  EXPECT_EQ(request_error(kBase, t), "/objects/0/mesh/indices: at most 0 triangles allowed, got 1");
  Limits side;
  side.max_image_side = 100;
  EXPECT_EQ(request_error(patched(R"({"width":101})"), side), "/width: must be an integer in [1, 100]");
}

TEST(SceneJsonLimits, PixelsAndTrianglesAreCostErrors) {
  EXPECT_EQ(cost_error(patched(R"({"width":16384,"height":16384})")),
            "width*height*frames = 268435456 pixels, over the limit of 67108864");
  Limits l;
  l.max_pixels_per_request = 4 * 3 * 2;
  const std::string cam =
      R"({"eye":[0,0,5],"target":[0,0,0],"projection":"perspective","fovy":60,"near":0.1,"far":100})";
  EXPECT_EQ(cost_error(patched(R"({"camera":null,"cameras":[)" + cam + "," + cam + "]}"), l), "no error");
  EXPECT_EQ(cost_error(patched(R"({"camera":null,"cameras":[)" + cam + "," + cam + "," + cam + "]}"), l),
            "width*height*frames = 36 pixels, over the limit of 24");
  Limits t;
  t.max_scene_triangles = 1;
  const std::string o = std::string("{") + kTri + "}";
  EXPECT_EQ(cost_error(with_object(o + "," + o), t), "the scene has 2 triangles, over the limit of 1");
  // A bad request is reported as such even when it is also too expensive.
  EXPECT_EQ(request_error(patched(R"({"width":16384,"height":16384,"shading":"x"})")),
            "/shading: must be one of phong, blinn_phong, gouraud, flat");
}

// ---------------------------------------------------------------------------------------------
// resolve_meshes

TEST(SceneJsonResolve, LooksUpStoredAndPartMeshes) {
  const std::string hex(64, 'b');
  Scene s = parse_scene(
      with_object(std::string("{") + kTri + R"(},{"mesh":"part:torus"},{"mesh":"sha256:)" + hex + "\"}"), Limits{});
  auto two = std::make_shared<Mesh>();
  two->positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0};
  two->normals = {0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 1};
  two->indices = {0, 1, 2, 2, 1, 3};
  std::vector<std::string> asked;
  auto lookup = [&](const MeshRef& r) -> std::shared_ptr<const Mesh> {
    asked.push_back((r.kind == MeshRef::Kind::part ? "part " : "stored ") + r.key);
    return two;
  };
  resolve_meshes(s, lookup, Limits{});
  EXPECT_EQ(asked, (std::vector<std::string>{"part torus", "stored sha256:" + hex}));
  for (const Object& o : s.objects) ASSERT_NE(o.mesh.mesh, nullptr);
  EXPECT_EQ(s.objects[1].mesh.mesh, two);

  Scene again = parse_scene(with_object(std::string("{") + kTri + R"(},{"mesh":"part:torus"})"), Limits{});
  Limits l;
  l.max_scene_triangles = 2;
  EXPECT_THROW(resolve_meshes(again, lookup, l), CostError);  // 1 inline + 2 looked up
}

TEST(SceneJsonResolve, UnknownMeshIsARequestError) {
  Scene s = parse_scene(with_object(std::string("{") + kTri + R"(},{"mesh":"part:torus"})"), Limits{});
  try {
    resolve_meshes(
        s, [](const MeshRef&) { return std::shared_ptr<const Mesh>(); }, Limits{});
    FAIL() << "no error";
  } catch (const RequestError& e) {
    EXPECT_STREQ(e.what(), "/objects/1/mesh: unknown mesh \"part:torus\"");
    EXPECT_EQ(e.path(), "/objects/1/mesh");
  }
}

// A mesh bringing two materials of its own renders (each triangle in its own) unless the shading is
// gouraud, which is refused at /shading naming the object; a "material" for the object lifts that.
TEST(SceneJsonResolve, MeshWithSeveralMaterialsIsRefusedOnlyUnderGouraud) {
  auto two = std::make_shared<Mesh>();
  two->positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0};
  two->normals = {0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 1};
  two->indices = {0, 1, 2, 2, 1, 3};
  two->materials.resize(2);
  two->triangle_materials = {0, 1};
  auto lookup = [&](const MeshRef&) -> std::shared_ptr<const Mesh> { return two; };
  Scene s = parse_scene(with_object(R"({"mesh":"part:q"})"), Limits{});
  EXPECT_NO_THROW(resolve_meshes(s, lookup, Limits{}));
  Scene g = parse_scene(patched(R"({"shading":"gouraud","objects":[{"mesh":"part:q"}]})"), Limits{});
  try {
    resolve_meshes(g, lookup, Limits{});
    FAIL() << "no error";
  } catch (const RequestError& e) {
    EXPECT_EQ(e.path(), "/shading");
    EXPECT_NE(std::string(e.what()).find("object 0, 2 materials"), std::string::npos) << e.what();
  }
  Scene named = parse_scene(patched(R"({"shading":"gouraud","objects":[{"mesh":"part:q","material":"default"}]})"), Limits{});
  EXPECT_NO_THROW(resolve_meshes(named, lookup, Limits{}));
}

// ---------------------------------------------------------------------------------------------
// Files: the bundled scenes and the fuzzer's regression inputs

std::string read_file(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(SceneJsonFiles, SampleScenesParse) {
  const std::filesystem::path dir = std::filesystem::path(CLSHADE_SOURCE_DIR) / "scenes";
  const Scene sample = parse_scene(read_file(dir / "sample.json"), Limits{});
  EXPECT_EQ(sample.width, 640);
  EXPECT_EQ(sample.height, 480);
  EXPECT_EQ(sample.objects.size(), 3u);
  EXPECT_EQ(sample.lights.size(), 3u);
  EXPECT_EQ(sample.materials.size(), 4u);  // three named ones and "default"
  std::vector<std::string> parts;
  for (const Object& o : sample.objects) {
    EXPECT_EQ(o.mesh.kind, MeshRef::Kind::part);
    parts.push_back(o.mesh.key);
  }
  EXPECT_EQ(parts, (std::vector<std::string>{"torus", "ground", "sphere"}));
  EXPECT_TRUE(sample.outputs.has(OutputChannel::id));
  EXPECT_TRUE(sample.outputs.has(OutputChannel::n));

  const Scene turn = parse_scene(read_file(dir / "turntable.json"), Limits{});
  EXPECT_TRUE(turn.batch);
  EXPECT_EQ(turn.cameras.size(), 8u);
  EXPECT_EQ(turn.width, 256);
  // Every camera stands at the same distance from the torus at the origin, all different.
  for (std::size_t i = 0; i < turn.cameras.size(); ++i) {
    EXPECT_NEAR(glm::length(glm::dvec2(turn.cameras[i].eye.x, turn.cameras[i].eye.z)),
                glm::length(glm::dvec2(turn.cameras[0].eye.x, turn.cameras[0].eye.z)), 1e-9);
    if (i > 0) {
      EXPECT_GT(glm::length(turn.cameras[i].eye - turn.cameras[i - 1].eye), 0.1);
    }
  }
}

// The examples in docs/scene.md are valid requests.
TEST(SceneJsonFiles, DocumentationExamplesParse) {
  const std::string doc = read_file(std::filesystem::path(CLSHADE_SOURCE_DIR) / "docs" / "scene.md");
  int n = 0;
  for (std::size_t at = doc.find("```json\n"); at != std::string::npos; at = doc.find("```json\n", at)) {
    at += 8;
    const std::size_t end = doc.find("```", at);
    ASSERT_NE(end, std::string::npos);
    EXPECT_EQ(request_error(doc.substr(at, end - at)), "no error") << doc.substr(at, end - at);
    ++n;
  }
  EXPECT_GT(n, 0);
}

TEST(SceneJsonFiles, FuzzRegressionInputsNeverCrash) {
  const std::filesystem::path dir = std::filesystem::path(CLSHADE_TEST_DATA) / "fuzz" / "scene";
  ASSERT_TRUE(std::filesystem::is_directory(dir)) << dir;
  int n = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    if (!entry.is_regular_file()) continue;
    ++n;
    const std::string text = read_file(entry.path());
    try {
      parse_scene(text, Limits{});
    } catch (const RequestError&) {
    } catch (const CostError&) {
    } catch (const std::exception& e) {
      ADD_FAILURE() << entry.path() << ": unexpected exception " << e.what();
    }
  }
  EXPECT_GT(n, 0);
}

// Every double of a parsed scene is finite, also for extreme but valid values.
TEST(SceneJsonFiles, ExtremeValidValuesStayFinite) {
  const std::string text = patched(R"({
    "background": [1e18, 0, 0, 1e18], "ambient": [1e18, 1e18, 1e18],
    "camera": {"eye": [1e18, -1e18, 1e18], "target": [-1e18, 1e18, -1e18], "up": [1e-150, 1, 1e-150],
               "fovy": 179.999999, "aspect": 1e-12, "near": 1e-300, "far": 1e18},
    "lights": [{"type":"spot","position":[1e18,1e18,1e18],"direction":[1e-150,0,0],"intensity":1e18,
                "exponent":1e18,"attenuation":[0,0,1e-300]}],
    "objects": [{"mesh": {"positions": [0,0,0, 1e18,0,0, 0,-1e18,0], "indices": [0,1,2]},
                 "translation": [1e18, 0, 0], "rotation": [1e-100, 0, 0, 1e-100], "scale": [1e-20, 1e18, 1]}]
  })");
  const Scene s = parse_scene(text, Limits{});
  auto finite = [](const auto& v, int n) {
    for (int i = 0; i < n; ++i)
      if (!std::isfinite(v[i])) return false;
    return true;
  };
  EXPECT_TRUE(finite(s.background, 4));
  EXPECT_TRUE(finite(s.cameras[0].eye, 3));
  for (int c = 0; c < 4; ++c) {
    EXPECT_TRUE(finite(s.cameras[0].view[c], 4));
    EXPECT_TRUE(finite(s.objects[0].model[c], 4));
  }
  for (float x : s.objects[0].mesh.mesh->normals) EXPECT_TRUE(std::isfinite(x));
}

}  // namespace
}  // namespace clshade

namespace clshade {
namespace {

// A textured triangle: material "t" with kd_texture `tex`, the mesh with uvs unless `uvs` is false.
std::string textured(const std::string& tex, bool uvs = true, const std::string& extra = "") {
  const std::string mesh = uvs ? R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2],"uvs":[0,0,1,0,0,1]})"
                               : R"({"positions":[0,0,0,1,0,0,0,1,0],"indices":[0,1,2]})";
  return patched(R"({"materials":{"t":{"kd_texture":)" + tex + R"(}},"objects":[{"mesh":)" + mesh +
                 R"(,"material":"t"}])" + extra + "}");
}
const char* const kImage2x1 = R"({"width":2,"height":1,"channels":3,"samples":[255,0,0, 0,0,255]})";

TEST(SceneJsonTextures, InlineStoredAndPartForms) {
  const Scene s = parse_scene(textured(std::string(R"({"image":)") + kImage2x1 +
                                           R"(,"wrap_s":"clamp","wrap_t":"mirrored_repeat","filter":"nearest",
                                              "color_space":"linear","offset":[0.5,0],"scale":[2,2],"rotation":0.25})"),
                              Limits{});
  const Material& m = s.materials.at("t");
  ASSERT_TRUE(m.kd_texture.has_value());
  const TextureBinding& b = *m.kd_texture;
  EXPECT_EQ(b.path, "/materials/t/kd_texture");
  EXPECT_EQ(b.image.kind, TextureRef::Kind::inline_texture);
  ASSERT_TRUE(b.image.texture);
  EXPECT_EQ(b.image.texture->width, 2);
  EXPECT_EQ(b.image.texture->levels.size(), 1u);  // nearest: no mips
  EXPECT_EQ(b.image.texture->texels[0], 65535);   // linear: 255 -> 1
  EXPECT_EQ(b.sampler.wrap_s, WrapMode::clamp);
  EXPECT_EQ(b.sampler.wrap_t, WrapMode::mirrored_repeat);
  EXPECT_EQ(b.color_space, ColorSpace::linear);
  EXPECT_EQ(b.transform.offset[0], 0.5);
  EXPECT_EQ(b.transform.scale[1], 2);
  EXPECT_EQ(b.transform.rotation, 0.25);
  EXPECT_TRUE(s.objects[0].material_given);

  const std::string hex(64, 'a');
  Scene st = parse_scene(textured("\"sha256:" + hex + "\""), Limits{});
  EXPECT_EQ(st.materials.at("t").kd_texture->image.kind, TextureRef::Kind::stored);
  EXPECT_EQ(st.materials.at("t").kd_texture->image.key, "sha256:" + hex);
  EXPECT_FALSE(st.materials.at("t").kd_texture->image.texture);
  Scene pt = parse_scene(textured(R"({"image":"part:checker.png"})"), Limits{});
  EXPECT_EQ(pt.materials.at("t").kd_texture->image.kind, TextureRef::Kind::part);
  EXPECT_EQ(pt.materials.at("t").kd_texture->image.key, "checker.png");

  // resolve_textures: the lookup's image becomes the texture; nullptr names the material's path.
  auto img = std::make_shared<DecodedImage>();
  img->width = 1, img->height = 1, img->channels = 1, img->bits = 8, img->samples = {255};
  int calls = 0;
  resolve_textures(st, [&](const TextureRef& r) {
    ++calls;
    return r.key == "sha256:" + hex ? img : nullptr;
  }, Limits{});
  EXPECT_EQ(calls, 1);
  ASSERT_TRUE(st.materials.at("t").kd_texture->image.texture);
  EXPECT_EQ(st.materials.at("t").kd_texture->image.texture->texels[0], 65535);
  try {
    resolve_textures(pt, [](const TextureRef&) { return std::shared_ptr<const DecodedImage>(); }, Limits{});
    ADD_FAILURE() << "no error";
  } catch (const RequestError& e) {
    EXPECT_STREQ(e.what(), "/materials/t/kd_texture: unknown texture \"part:checker.png\"");
  }
  Limits small;
  small.max_scene_texels = 0;
  EXPECT_THROW(resolve_textures(st, [&](const TextureRef&) { return img; }, small), CostError);
}

TEST(SceneJsonTextures, Rules) {
  expect_rows({
      {textured("3"), "/materials/t/kd_texture: must be \"sha256:<64 hex digits>\", \"part:<name>\" or an object with \"image\""},
      {textured("\"checker.png\""),
       "/materials/t/kd_texture: must be \"sha256:<64 hex digits>\", \"part:<name>\" or an object with \"image\""},
      {textured("\"sha256:abc\""), "/materials/t/kd_texture: a sha256 id must be 64 lowercase hex digits"},
      {textured(R"({"wrap_s":"repeat"})"), "/materials/t/kd_texture/image: required"},
      {textured(R"({"image":"part:a","wrap_s":"wrap"})"),
       "/materials/t/kd_texture/wrap_s: must be one of repeat, clamp, mirrored_repeat"},
      {textured(R"({"image":"part:a","filter":"cubic"})"),
       "/materials/t/kd_texture/filter: must be one of nearest, bilinear, trilinear"},
      {textured(R"({"image":"part:a","color_space":"rec709"})"),
       "/materials/t/kd_texture/color_space: must be one of srgb, linear"},
      {textured(R"({"image":"part:a","scale":[1]})"), "/materials/t/kd_texture/scale: must be an array of 2 numbers"},
      {textured(R"({"image":"part:a","rotation":1e7})"), "/materials/t/kd_texture/rotation: must be within [-1e6, 1e6]"},
      {textured(R"({"image":"part:a","extra":1})"), "/materials/t/kd_texture/extra: unknown key"},
      {textured(R"({"image":{"width":2,"height":1,"channels":3,"samples":[1,2,3]}})"),
       "/materials/t/kd_texture/image/samples: must be an array of width*height*channels = 6 integers (row 0 = top)"},
      {textured(R"({"image":{"width":1,"height":1,"channels":1,"samples":[256]}})"),
       "/materials/t/kd_texture/image/samples/0: must be an integer in [0, 255]"},
      {textured(R"({"image":{"width":1,"height":1,"channels":1,"bits":12,"samples":[1]}})"),
       "/materials/t/kd_texture/image/bits: must be 8 or 16"},
      {textured(R"({"image":{"width":0,"height":1,"channels":1,"samples":[]}})"),
       "/materials/t/kd_texture/image/width: must be an integer in [1, 8192]"},
      // A texture on a mesh without texture coordinates, and gouraud shading.
      {textured(R"("part:a")", false), "/objects/0/mesh: the object's material has a kd_texture but the mesh has no texture coordinates (uvs)"},
      {textured(R"("part:a")", true, R"(,"shading":"gouraud")"),
       "/materials/t/kd_texture: not allowed with shading gouraud (vertex lighting has no per-pixel base colour)"},
  });
  Limits l;
  l.max_scene_texels = 1;
  EXPECT_EQ(cost_error(textured(std::string(R"({"image":)") + kImage2x1 + "}"), l),
            "a texture has 2 texels, over the limit of 1 per scene");
}

}  // namespace
}  // namespace clshade
