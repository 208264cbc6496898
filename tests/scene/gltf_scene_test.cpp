// Tests of render/scene/gltf_scene.h (and import_gltf_asset): glTF fixtures generated here (boxes in
// one embedded buffer, node trees, cameras, KHR_lights_punctual, materials) mapped onto the scene
// model with the rules of docs/scene.md, checked against hand-computed values, and one rendered.
#include "render/scene/gltf_scene.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include <glm/gtc/matrix_transform.hpp>
#include <nlohmann/json.hpp>

#include "render/error.h"
#include "render/renderer.h"
#include "tests/scene/gltf_builder.h"

namespace clshade {
namespace {

using json = nlohmann::json;
using testing_gltf::Builder;
using testing_gltf::Bytes;
constexpr double kPi = std::numbers::pi;

json perspective(double yfov, double aspect = 0, double zfar = 0) {
  json p = {{"yfov", yfov}, {"znear", 0.1}};
  if (aspect > 0) p["aspectRatio"] = aspect;
  if (zfar > 0) p["zfar"] = zfar;
  return {{"type", "perspective"}, {"perspective", p}};
}

GltfScene load(const Builder& b, GltfSceneOptions o = {}) { return load_gltf_scene(b.gltf(), false, o, Limits{}); }

void expect_mat(const glm::dmat4& a, const glm::dmat4& b, double tol = 1e-12) {
  for (int c = 0; c < 4; ++c)
    for (int r = 0; r < 4; ++r) EXPECT_NEAR(a[c][r], b[c][r], tol) << "column " << c << " row " << r;
}

std::string error_of(const Builder& b, GltfSceneOptions o = {}) {
  try {
    load(b, o);
  } catch (const std::exception& e) {
    return e.what();
  }
  return "no error";
}

TEST(GltfScene, NodeHierarchyComposesMatrixAndTrs) {
  Builder b;
  const int mesh = b.box_mesh();
  b.node({{"camera", b.camera(perspective(0.8))}, {"translation", {0, 0, 5}}});
  // parent: T(1, 2, 3) * R(90 deg about z) * S(2); child: a column-major matrix translating by (0, 0, -1).
  const int child = b.node({{"mesh", mesh}, {"matrix", {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, -1, 1}}}, false);
  b.node({{"translation", {1, 2, 3}},
          {"rotation", {0, 0, std::sin(kPi / 4), std::cos(kPi / 4)}},
          {"scale", {2, 2, 2}},
          {"children", {child}},
          {"mesh", mesh}});
  const GltfScene g = load(b);
  ASSERT_EQ(g.scene.objects.size(), 2u);
  const glm::dmat4 parent = glm::translate(glm::dmat4(1.0), glm::dvec3(1, 2, 3)) *
                            glm::rotate(glm::dmat4(1.0), kPi / 2, glm::dvec3(0, 0, 1)) *
                            glm::scale(glm::dmat4(1.0), glm::dvec3(2.0));
  // Depth-first: the parent's own mesh first, then its child's.
  expect_mat(g.scene.objects[0].model, parent);
  expect_mat(g.scene.objects[1].model, parent * glm::translate(glm::dmat4(1.0), glm::dvec3(0, 0, -1)));
  // One glTF mesh instanced twice is read once: both objects share it.
  EXPECT_EQ(g.scene.objects[0].mesh.mesh.get(), g.scene.objects[1].mesh.mesh.get());
  EXPECT_EQ(g.scene.objects[0].mesh.mesh->triangle_count(), 12u);
}

TEST(GltfScene, OtherModesAreSkippedAndNoTrianglesIsAnError) {
  Builder b;
  b.node({{"camera", b.camera(perspective(0.8))}});
  b.node({{"mesh", b.box_mesh(-1, 1)}});  // LINES
  EXPECT_NE(error_of(b).find("the scene has no triangles to draw (only primitives of other modes, skipped)"),
            std::string::npos)
      << error_of(b);
  b.node({{"mesh", b.box_mesh()}});
  const GltfScene g = load(b);
  ASSERT_EQ(g.scene.objects.size(), 1u);
  ASSERT_EQ(g.warnings.size(), 1u);
  EXPECT_EQ(g.warnings[0], "/meshes/0/primitives/0: mode LINES skipped (only TRIANGLES are drawn)");
}

TEST(GltfScene, MaterialsMapOntoPhong) {
  Builder b;
  b.doc["materials"] = {
      {{"pbrMetallicRoughness", {{"baseColorFactor", {0.8, 0.4, 0.2, 1}}, {"metallicFactor", 0.25},
                                 {"roughnessFactor", 0.5}}},
       {"emissiveFactor", {0.5, 0.25, 0}},
       {"extensions", {{"KHR_materials_emissive_strength", {{"emissiveStrength", 4}}}}},
       {"doubleSided", true}},
      {{"pbrMetallicRoughness", {{"baseColorFactor", {0.1, 0.9, 0.3, 1}}}},
       {"extensions", {{"KHR_materials_unlit", json::object()}}}},
      {{"pbrMetallicRoughness", {{"metallicFactor", 0}, {"roughnessFactor", 1}}}}};
  b.node({{"camera", b.camera(perspective(0.8))}});
  for (int m : {0, 1, 2, -1}) b.node({{"mesh", b.box_mesh(m)}});
  const GltfScene g = load(b);
  ASSERT_EQ(g.scene.objects.size(), 4u);
  EXPECT_EQ(g.scene.objects[0].material, "gltf0");
  EXPECT_EQ(g.scene.objects[3].material, "default");
  const Material& m0 = g.scene.materials.at("gltf0");
  // kd = base (1 - metallic) = (0.6, 0.3, 0.15); ks = 0.04 (1 - m) + base m = (0.23, 0.13, 0.08);
  // alpha = 0.5^2 = 0.25, shininess = 2 / alpha^2 - 2 = 30; emission = factor * strength.
  EXPECT_NEAR(m0.kd.r, 0.6, 1e-12);
  EXPECT_NEAR(m0.kd.b, 0.15, 1e-12);
  EXPECT_EQ(m0.ka, m0.kd);
  EXPECT_NEAR(m0.ks.r, 0.23, 1e-12);
  EXPECT_NEAR(m0.ks.g, 0.13, 1e-12);
  EXPECT_NEAR(m0.ks.b, 0.08, 1e-12);
  EXPECT_NEAR(m0.shininess, 30, 1e-9);
  EXPECT_EQ(m0.emission, glm::dvec3(2, 1, 0));
  EXPECT_TRUE(m0.double_sided);
  const Material& m1 = g.scene.materials.at("gltf1");  // unlit: emission only
  EXPECT_EQ(m1.kd, glm::dvec3(0.0));
  EXPECT_EQ(m1.ks, glm::dvec3(0.0));
  EXPECT_EQ(m1.ka, glm::dvec3(0.0));
  EXPECT_EQ(m1.emission, glm::dvec3(0.1, 0.9, 0.3));
  const Material& m2 = g.scene.materials.at("gltf2");  // white dielectric, roughness 1: shininess clamped to 1
  EXPECT_EQ(m2.kd, glm::dvec3(1.0));
  EXPECT_EQ(m2.ks, glm::dvec3(0.04));
  EXPECT_EQ(m2.shininess, 1);
  EXPECT_FALSE(m2.double_sided);
}

TEST(GltfScene, CamerasBecomeABatchUnlessOneIsChosen) {
  Builder b;
  b.node({{"mesh", b.box_mesh()}});
  const int persp = b.camera(perspective(0.5, 2.0, 40));
  const int ortho = b.camera({{"type", "orthographic"},
                              {"orthographic", {{"xmag", 2}, {"ymag", 1.5}, {"znear", 0}, {"zfar", 20}}}});
  b.node({{"camera", persp}, {"translation", {0, 0, 6}}});
  // A camera under a parent turned 90 degrees about y: it looks down world -x.
  const int cam = b.node({{"camera", ortho}}, false);
  b.node({{"rotation", {0, std::sin(kPi / 4), 0, std::cos(kPi / 4)}}, {"translation", {4, 0, 0}}, {"children", {cam}}});
  GltfSceneOptions o;
  o.width = 320;
  o.height = 200;
  const GltfScene all = load(b, o);
  ASSERT_EQ(all.scene.cameras.size(), 2u);
  EXPECT_TRUE(all.scene.batch);
  EXPECT_EQ(all.scene.width, 320);
  const Camera& c0 = all.scene.cameras[0];
  EXPECT_EQ(c0.projection.kind, ProjectionKind::perspective);
  EXPECT_NEAR(c0.projection.fovy, 0.5 * 180 / kPi, 1e-12);
  EXPECT_EQ(c0.projection.aspect, 2.0);  // the file's aspectRatio, not width / height
  EXPECT_EQ(c0.projection.near, 0.1);
  EXPECT_EQ(c0.projection.far, 40);
  EXPECT_EQ(c0.eye, glm::dvec3(0, 0, 6));
  expect_mat(c0.view, glm::translate(glm::dmat4(1.0), glm::dvec3(0, 0, -6)));
  const Camera& c1 = all.scene.cameras[1];
  EXPECT_EQ(c1.projection.kind, ProjectionKind::orthographic);
  EXPECT_EQ(c1.projection.left, -2);
  EXPECT_EQ(c1.projection.top, 1.5);
  EXPECT_EQ(c1.projection.far, 20);
  EXPECT_NEAR(c1.eye.x, 4, 1e-12);
  // World origin seen by the second camera: 4 in front of it (eye -z).
  const glm::dvec4 origin = c1.view * glm::dvec4(0, 0, 0, 1);
  EXPECT_NEAR(origin.x, 0, 1e-12);
  EXPECT_NEAR(origin.z, -4, 1e-12);

  o.camera = 1;
  const GltfScene one = load(b, o);
  ASSERT_EQ(one.scene.cameras.size(), 1u);
  EXPECT_FALSE(one.scene.batch);
  EXPECT_EQ(one.scene.cameras[0].projection.kind, ProjectionKind::orthographic);
  o.camera = 2;
  EXPECT_EQ(error_of(b, o), "/camera: camera 2 does not exist (the glTF places 2 cameras)");
}

TEST(GltfScene, InfiniteFarPlaneAndMissingCamera) {
  Builder b;
  b.node({{"mesh", b.box_mesh()}});  // box corners at +-0.5
  EXPECT_EQ(error_of(b), "/cameras: the glTF places no camera in its scene (give one, or choose another file)");
  GltfSceneOptions o;
  o.require_camera = false;
  EXPECT_TRUE(load(b, o).scene.cameras.empty());
  b.node({{"camera", b.camera(perspective(0.8))}, {"translation", {0, 0, 3}}});
  const GltfScene g = load(b);
  // No zfar: twice the distance to the farthest box corner, |(0.5, 0.5, -0.5) - (0, 0, 3)| = sqrt(12.75).
  EXPECT_NEAR(g.scene.cameras[0].projection.far, 2 * std::sqrt(12.75), 1e-9);
  EXPECT_EQ(g.scene.cameras[0].projection.aspect, 640.0 / 480.0);
}

TEST(GltfScene, PunctualLightsMapOntoTheLightModel) {
  Builder b;
  b.node({{"mesh", b.box_mesh()}});
  b.node({{"camera", b.camera(perspective(0.8))}});
  const int point = b.light({{"type", "point"}, {"color", {1, 0.5, 0.25}}, {"intensity", 10}, {"range", 5}});
  const int spot = b.light({{"type", "spot"}, {"intensity", kPi}, {"spot", {{"innerConeAngle", 0.2}, {"outerConeAngle", 0.6}}}});
  const int sun = b.light({{"type", "directional"}, {"intensity", 2 * kPi}});
  b.node({{"extensions", {{"KHR_lights_punctual", {{"light", point}}}}}, {"translation", {1, 2, 3}}});
  // Spot and sun turned 90 degrees about x: their -z becomes world -y (pointing down).
  const json down = {std::sin(-kPi / 4), 0, 0, std::cos(-kPi / 4)};
  b.node({{"extensions", {{"KHR_lights_punctual", {{"light", spot}}}}}, {"rotation", down}, {"translation", {0, 4, 0}}});
  b.node({{"extensions", {{"KHR_lights_punctual", {{"light", sun}}}}}, {"rotation", down}});
  const GltfScene g = load(b);
  ASSERT_EQ(g.scene.lights.size(), 3u);
  EXPECT_TRUE(g.file_has_lights);
  const Light& p = g.scene.lights[0];
  EXPECT_EQ(p.type, LightType::point);
  EXPECT_EQ(p.position, glm::dvec3(1, 2, 3));
  EXPECT_NEAR(p.intensity, 10 / kPi, 1e-12);  // candela / pi
  EXPECT_EQ(p.color, glm::dvec3(1, 0.5, 0.25));
  EXPECT_EQ(p.attenuation, glm::dvec3(0, 0, 1));  // inverse square
  const Light& s = g.scene.lights[1];
  EXPECT_EQ(s.type, LightType::spot);
  EXPECT_NEAR(s.intensity, 1, 1e-12);
  EXPECT_NEAR(s.direction.y, -1, 1e-12);
  EXPECT_NEAR(s.cutoff, 0.6 * 180 / kPi, 1e-12);
  EXPECT_NEAR(std::pow(std::cos(0.4), s.exponent), 0.5, 1e-12);  // half-way between the cones: one half
  const Light& d = g.scene.lights[2];
  EXPECT_EQ(d.type, LightType::directional);
  EXPECT_NEAR(d.intensity, 2, 1e-12);
  EXPECT_NEAR(d.direction.y, -1, 1e-12);
  ASSERT_EQ(g.warnings.size(), 1u);
  EXPECT_EQ(g.warnings[0], "KHR_lights_punctual range is ignored: lights fall off as 1/d^2 to infinity");
}

TEST(GltfScene, RefusesGltf1ExternalUrisAndBadReferences) {
  Builder b;
  b.node({{"mesh", b.box_mesh()}});
  b.node({{"camera", b.camera(perspective(0.8))}});
  Builder v1 = b;
  v1.doc["asset"]["version"] = "1.0";
  EXPECT_EQ(error_of(v1), "gltf: /asset/version: glTF 1.0 is not supported (only glTF 2.0; convert the file)");
  Builder dict = b;
  dict.doc.erase("asset");
  dict.doc["meshes"] = {{"box", json::object()}};
  EXPECT_NE(error_of(dict).find("this looks like glTF 1.0"), std::string::npos) << error_of(dict);
  json ext = json::parse(b.gltf());
  ext["buffers"][0]["uri"] = "box.bin";
  const std::string text = ext.dump();
  try {
    load_gltf_scene(Bytes(text.begin(), text.end()), false, {}, Limits{});
    ADD_FAILURE() << "external uri accepted";
  } catch (const MeshError& e) {
    EXPECT_NE(std::string(e.what()).find("external URI 'box.bin' refused"), std::string::npos) << e.what();
  }
  Builder badlight = b;
  badlight.node({{"extensions", {{"KHR_lights_punctual", {{"light", 3}}}}}});
  EXPECT_NE(error_of(badlight).find("light index out of range"), std::string::npos) << error_of(badlight);
  Builder badcam = b;
  badcam.node({{"camera", 7}});
  EXPECT_NE(error_of(badcam).find("camera index 7 out of range"), std::string::npos) << error_of(badcam);
}

TEST(GltfScene, RendersWhereTheCameraLooks) {
  // A box 2 units wide, 5 in front of a 90-degree camera: it covers the middle of the image
  // (|x| < 1/4 of the half-width at depth 4..6) and not the corners.
  Builder b;
  b.doc["materials"] = {{{"pbrMetallicRoughness", {{"baseColorFactor", {1, 0, 0, 1}}, {"metallicFactor", 0}}}}};
  b.node({{"mesh", b.box_mesh(0, 4, 2.0f)}});
  b.node({{"camera", b.camera(perspective(kPi / 2, 1.0, 100))}, {"translation", {0, 0, 5}}});
  b.light({{"type", "directional"}, {"intensity", 3 * kPi}});
  b.node({{"extensions", {{"KHR_lights_punctual", {{"light", 0}}}}}});
  GltfSceneOptions o;
  o.width = o.height = 64;
  GltfScene g = load(b, o);
  g.scene.outputs.channels = {OutputChannel::rgba, OutputChannel::id, OutputChannel::z};
  g.scene.outputs.pixel_type = PixelType::float32;
  const auto frames = make_reference_renderer()->render(g.scene);
  const Frame& f = frames.at(0);
  const std::size_t centre = 32 * 64 + 32, corner = 0, n = f.pixel_count();
  EXPECT_EQ(f.id[centre], 0u);
  EXPECT_EQ(f.id[corner], kEmptyId);
  EXPECT_NEAR(f.z[centre], 4.0, 1e-5);  // the box's front face at z = 1, the camera at z = 5
  // Red diffuse, lit head-on by a directional light of intensity 3 pi / pi = 3: R = 3 * 1 * 1 (+ specular).
  EXPECT_GT(f.rgba[centre], 2.9f);
  EXPECT_LT(f.rgba[n + centre], 0.2f);  // green: only the specular 0.04 lobe
}

}  // namespace
}  // namespace clshade
