// Tests of render/scene/gltf_scene.h (and import_gltf_asset): glTF fixtures generated here (boxes in
// one embedded buffer, node trees, cameras, KHR_lights_punctual, materials) mapped onto the scene
// model with the rules of docs/scene.md, checked against hand-computed values, and one rendered;
// baseColorTexture (images, samplers, KHR_texture_transform, import_gltf's materials) rendered by the
// reference and checked texel by texel, and bad textures refused naming their JSON path.
#include "render/scene/gltf_scene.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <string>
#include <vector>

#include <glm/gtc/matrix_transform.hpp>
#include <nlohmann/json.hpp>

#include <unistd.h>

#include "render/error.h"
#include "render/mesh/mesh_resources.h"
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

// A glTF used as a mesh (import_gltf: what POST /v1/meshes stores) maps its materials as a glTF
// scene does (phong_from_gltf, one home): every Phong term but double_sided, rounded to float; unlit
// keeps no texture. Then one pixel by hand: the quad x, y in [-1, 1] facing +z in material 0 (base
// (0.8, 0.2, 0.2), metallic 0, roughness 0.7, emissive (0, 0, 0.3)), an orthographic camera at
// (0, 0, 5) looking down -z over a 2x2 image (pixel centres at x, y = +-0.5), a directional light
// along -z (so R = N = +z), ambient 0.5: R.V = 5 / sqrt(25.5), shininess n = 2 / 0.49^2 - 2,
//   colour = emission + ka * 0.5 + kd + ks * (R.V)^n  with ka = kd = base, ks = 0.04.
TEST(GltfScene, MeshUploadMapsMaterialsAsTheSceneAndRendersThemByHand) {
  Builder b;
  b.doc["materials"] = {
      {{"pbrMetallicRoughness", {{"baseColorFactor", {0.8, 0.2, 0.2, 1}}, {"metallicFactor", 0}, {"roughnessFactor", 0.7}}},
       {"emissiveFactor", {0, 0, 0.3}}},
      {{"pbrMetallicRoughness", {{"baseColorFactor", {0.8, 0.4, 0.2, 1}}, {"metallicFactor", 0.25}, {"roughnessFactor", 0.5}}},
       {"emissiveFactor", {0.5, 0.25, 0}},
       {"extensions", {{"KHR_materials_emissive_strength", {{"emissiveStrength", 4}}}}},
       {"doubleSided", true}},
      {{"pbrMetallicRoughness", {{"baseColorFactor", {0.1, 0.9, 0.3, 1}}}}, {"extensions", {{"KHR_materials_unlit", json::object()}}}}};
  b.node({{"mesh", b.quad_mesh(0)}});
  b.node({{"mesh", b.quad_mesh(1)}, {"translation", {3, 0, 0}}});
  b.node({{"mesh", b.quad_mesh(2)}, {"translation", {6, 0, 0}}});
  b.node({{"camera", b.camera(perspective(0.8))}});
  const auto mesh = std::make_shared<const Mesh>(import_gltf(b.glb(), true, Limits{}));
  const GltfScene g = load(b);
  ASSERT_EQ(mesh->materials.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    SCOPED_TRACE(i);
    const MeshMaterial& mm = mesh->materials[i];
    const Material& sm = g.scene.materials.at("gltf" + std::to_string(i));
    ASSERT_TRUE(mm.ka && mm.ks && mm.emission && mm.shininess);
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(mm.kd[k], float(sm.kd[k]));
      EXPECT_EQ((*mm.ka)[std::size_t(k)], float(sm.ka[k]));
      EXPECT_EQ((*mm.ks)[std::size_t(k)], float(sm.ks[k]));
      EXPECT_EQ((*mm.emission)[std::size_t(k)], float(sm.emission[k]));
    }
    EXPECT_EQ(*mm.shininess, float(sm.shininess));
    EXPECT_EQ(mm.double_sided, sm.double_sided);
  }
  EXPECT_NEAR(*mesh->materials[0].shininess, 2 / (0.49 * 0.49) - 2, 1e-5);  // roughness 0.7
  EXPECT_EQ((*mesh->materials[1].emission)[0], 2.0f);                        // 0.5 x strength 4
  EXPECT_EQ(mesh->materials[2].kd[1], 0.0f);                                 // unlit: base is emission
  EXPECT_EQ((*mesh->materials[2].emission)[1], 0.9f);

  Scene s;
  s.width = s.height = 2;
  Camera cam;
  cam.view = glm::translate(glm::dmat4(1.0), glm::dvec3(0, 0, -5));
  cam.eye = {0, 0, 5};
  cam.projection.kind = ProjectionKind::orthographic;
  cam.projection.near = 1;
  cam.projection.far = 10;
  s.cameras.push_back(cam);
  Light l;
  l.type = LightType::directional;
  l.direction = {0, 0, -1};
  s.lights.push_back(l);
  s.ambient = {0.5, 0.5, 0.5};
  s.materials["default"] = Material{};  // ka 0.1, ks 0.2, shininess 32: none of them used
  Object o;
  o.mesh.mesh = mesh;
  s.objects.push_back(o);
  s.outputs.channels = {OutputChannel::rgba, OutputChannel::id};
  s.outputs.pixel_type = PixelType::float32;
  const Frame f = make_reference_renderer()->render(s).at(0);
  const double spec = std::pow(5 / std::sqrt(25.5), 2 / (0.49 * 0.49) - 2);
  const double want[3] = {0.4 + 0.8 + 0.04 * spec, 0.1 + 0.2 + 0.04 * spec, 0.3 + 0.1 + 0.2 + 0.04 * spec};
  for (std::size_t p = 0; p < 4; ++p) {
    ASSERT_EQ(f.id[p], 0u);
    for (std::size_t c = 0; c < 3; ++c) EXPECT_NEAR(f.rgba[c * 4 + p], want[c], 2e-6) << c << " at " << p;
  }

  // Culling is per object: seen from behind (the camera at (0, 0, -5) looking down +z), a mesh is
  // drawn when any of its materials is doubleSided (here material 1, on another quad) or "default"
  // is double-sided, else culled.
  s.cameras[0].view = glm::rotate(glm::translate(glm::dmat4(1.0), glm::dvec3(0, 0, -5)), kPi, glm::dvec3(0, 1, 0));
  s.cameras[0].eye = {0, 0, -5};
  auto covered_from_behind = [&](std::shared_ptr<const Mesh> m, bool default_two_sided) {
    Scene t = s;
    t.objects[0].mesh.mesh = std::move(m);
    t.materials["default"].double_sided = default_two_sided;
    const Frame back = make_reference_renderer()->render(t).at(0);
    int n = 0;
    for (std::size_t p = 0; p < 4; ++p) n += back.id[p] == 0 ? 1 : 0;
    return n;
  };
  EXPECT_EQ(covered_from_behind(mesh, false), 4);
  Builder one;
  one.doc["materials"] = b.doc["materials"];
  one.node({{"mesh", one.quad_mesh(0)}});  // material 0 only: doubleSided false
  const auto single = std::make_shared<const Mesh>(import_gltf(one.glb(), true, Limits{}));
  EXPECT_EQ(covered_from_behind(single, false), 0);
  EXPECT_EQ(covered_from_behind(single, true), 4);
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

// ============================================================================ baseColorTexture

// The sRGB EOTF written out (IEC 61966-2-1): the linear value of 8-bit sample c8.
double srgb8(int c8) {
  const double c = c8 / 255.0;
  return c <= 0.04045 ? c / 12.92 : std::pow((c + 0.055) / 1.055, 2.4);
}

const json kNearestClamp = {{"magFilter", 9728}, {"minFilter", 9728}, {"wrapS", 33071}, {"wrapT", 33071}};

// The 4x4 test texture on the quad, seen whole by an orthographic camera (8x8 pixels: texel (x, y)
// covers pixels (2x .. 2x+1, 2y .. 2y+1)), baseColorFactor (0.5, 1, 1).
Builder textured_quad(json info = json::object(), json sampler = kNearestClamp, bool data_uri = false,
                      int uv_component = 5126) {
  Builder b;
  const int tex = b.texture(b.image(testing_gltf::png_4x4(), "image/png", data_uri), b.sampler(std::move(sampler)));
  b.node({{"mesh", b.quad_mesh(b.material(tex, {0.5, 1, 1, 1}, std::move(info)), uv_component)}});
  b.node({{"camera", b.camera({{"type", "orthographic"},
                               {"orthographic", {{"xmag", 1}, {"ymag", 1}, {"znear", 0.1}, {"zfar", 10}}}})},
          {"translation", {0, 0, 2}}});
  return b;
}

Frame render_albedo(const Bytes& file, bool glb, std::vector<std::string>* warnings = nullptr) {
  GltfSceneOptions o;
  o.width = o.height = 8;
  GltfScene g = load_gltf_scene(file, glb, o, Limits{});
  if (warnings) *warnings = g.warnings;
  g.scene.outputs.channels = {OutputChannel::albedo, OutputChannel::id};
  g.scene.outputs.pixel_type = PixelType::float32;
  return make_reference_renderer()->render(g.scene).at(0);
}

// Every pixel's albedo is the texel `texel(px, py)` gives, decoded from sRGB, times (0.5, 1, 1).
template <class TexelOf>
void expect_texels(const Frame& f, TexelOf texel) {
  ASSERT_EQ(f.albedo.size(), 3u * 64);
  for (int py = 0; py < 8; ++py)
    for (int px = 0; px < 8; ++px) {
      const auto [tx, ty] = texel(px, py);
      const std::size_t i = std::size_t(py) * 8 + std::size_t(px);
      ASSERT_EQ(f.id[i], 0u) << px << "," << py;
      for (int c = 0; c < 3; ++c)
        EXPECT_NEAR(f.albedo[std::size_t(c) * 64 + i], (c == 0 ? 0.5 : 1.0) * srgb8(testing_gltf::texel_4x4(tx, ty, c)), 1e-4)
            << "pixel " << px << "," << py << " channel " << c << " texel " << tx << "," << ty;
    }
}

TEST(GltfTextures, BaseColorTextureTimesFactorOnEveryPixel) {
  std::vector<std::string> warnings;
  const Frame f = render_albedo(textured_quad().glb(), true, &warnings);
  EXPECT_TRUE(warnings.empty()) << warnings.at(0);
  // By hand: pixel (5, 3) is texel (2, 1) = sRGB (160, 90, 145); 0.5 * ((160/255 + 0.055) / 1.055)^2.4 = 0.17577,
  // ((90/255 + 0.055) / 1.055)^2.4 = 0.10224, ((145/255 + 0.055) / 1.055)^2.4 = 0.28315.
  EXPECT_NEAR(f.albedo[3 * 8 + 5], 0.17577, 2e-4);
  EXPECT_NEAR(f.albedo[64 + 3 * 8 + 5], 0.10224, 2e-4);
  EXPECT_NEAR(f.albedo[128 + 3 * 8 + 5], 0.28315, 2e-4);
  expect_texels(f, [](int px, int py) { return std::pair{px / 2, py / 2}; });
  // The same image as a data: URI in a .gltf, and TEXCOORD_0 as normalized unsigned bytes and shorts.
  expect_texels(render_albedo(textured_quad(json::object(), kNearestClamp, true).gltf(), false),
                [](int px, int py) { return std::pair{px / 2, py / 2}; });
  for (int component : {5121, 5123})
    expect_texels(render_albedo(textured_quad(json::object(), kNearestClamp, false, component).glb(), true),
                  [](int px, int py) { return std::pair{px / 2, py / 2}; });
}

TEST(GltfTextures, KhrTextureTransformOffsetScaleRotation) {
  // u' = 0.5 u + 0.5: pixel px (u = (px + 0.5) / 8) reads texel floor(4 u') = 2 + px / 4.
  const json shift = {{"extensions", {{"KHR_texture_transform", {{"offset", {0.5, 0}}, {"scale", {0.5, 1}}}}}}};
  expect_texels(render_albedo(textured_quad(shift).glb(), true), [](int px, int py) { return std::pair{2 + px / 4, py / 2}; });
  // rotation pi/2, offset (1, 0): u' = cos r u - sin r v + 1 = 1 - v, v' = sin r u + cos r v = u (the
  // extension's matrix T * R * S): texel x = floor(4 (1 - (py + 0.5) / 8)) = 3 - py / 2, y = px / 2.
  const json turn = {{"extensions", {{"KHR_texture_transform", {{"offset", {1, 0}}, {"rotation", kPi / 2}}}}}};
  expect_texels(render_albedo(textured_quad(turn).glb(), true), [](int px, int py) { return std::pair{3 - py / 2, px / 2}; });
  // texCoord 0 given by the extension is fine; 1 is refused (only TEXCOORD_0 is read).
  const json zero = {{"extensions", {{"KHR_texture_transform", {{"texCoord", 0}}}}}};
  expect_texels(render_albedo(textured_quad(zero).glb(), true), [](int px, int py) { return std::pair{px / 2, py / 2}; });
}

TEST(GltfTextures, SamplerMapsOntoWrapAndFilter) {
  struct Case {
    json sampler;
    WrapMode s, t;
    TextureFilter filter;
  };
  const Case cases[] = {
      {json::object(), WrapMode::repeat, WrapMode::repeat, TextureFilter::trilinear},
      {{{"wrapS", 33071}, {"wrapT", 33648}}, WrapMode::clamp, WrapMode::mirrored_repeat, TextureFilter::trilinear},
      {{{"wrapS", 33648}, {"wrapT", 10497}, {"minFilter", 9729}}, WrapMode::mirrored_repeat, WrapMode::repeat, TextureFilter::bilinear},
      {{{"minFilter", 9728}, {"magFilter", 9729}}, WrapMode::repeat, WrapMode::repeat, TextureFilter::nearest},
      {{{"magFilter", 9728}}, WrapMode::repeat, WrapMode::repeat, TextureFilter::nearest},
      {{{"minFilter", 9984}, {"magFilter", 9728}}, WrapMode::repeat, WrapMode::repeat, TextureFilter::trilinear},
      {{{"minFilter", 9987}}, WrapMode::repeat, WrapMode::repeat, TextureFilter::trilinear},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.sampler.dump());
    const GltfAsset a = import_gltf_asset(textured_quad(json::object(), c.sampler).glb(), true, Limits{});
    ASSERT_EQ(a.materials.size(), 1u);
    const auto& t = a.materials[0].base_color_map;
    ASSERT_TRUE(t);
    EXPECT_EQ(t->sampler.wrap_s, c.s);
    EXPECT_EQ(t->sampler.wrap_t, c.t);
    EXPECT_EQ(t->sampler.filter, c.filter);
    EXPECT_EQ(t->color_space, ColorSpace::srgb);
    EXPECT_EQ(t->levels.size(), c.filter == TextureFilter::trilinear ? 3u : 1u);  // 4x4: 4, 2, 1
  }
}

TEST(GltfTextures, PrimitiveWithoutUvsAndUnlitAreDrawnUntexturedWithAWarning) {
  Builder b = textured_quad(json::object(), kNearestClamp, false, 0);  // no TEXCOORD_0
  std::vector<std::string> warnings;
  const Frame f = render_albedo(b.glb(), true, &warnings);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("/meshes/0/primitives/0: no TEXCOORD_0"), std::string::npos) << warnings[0];
  EXPECT_NEAR(f.albedo[0], 0.5, 1e-6);  // the factor alone
  EXPECT_NEAR(f.albedo[64], 1.0, 1e-6);
  Builder u = textured_quad();
  u.doc["materials"][0]["extensions"]["KHR_materials_unlit"] = json::object();
  const GltfScene g = load_gltf_scene(u.glb(), true, {}, Limits{});
  ASSERT_EQ(g.warnings.size(), 1u);
  EXPECT_NE(g.warnings[0].find("/materials/0: KHR_materials_unlit"), std::string::npos) << g.warnings[0];
  EXPECT_FALSE(g.scene.materials.at("gltf0").kd_texture.has_value());
}

// A textured metal (metallicFactor absent, so glTF's 1, as in Khronos' BoxTextured): kd = 0 holds the
// texture, so nothing of it is drawn; both a scene and a mesh import say so, and how much shows for
// a partial metal. A dielectric (the builder's metallicFactor 0), an untextured metal and an unlit
// material give no such warning.
TEST(GltfTextures, TexturedMetalsAreDrawnWithAWarning) {
  Builder b = textured_quad();
  b.doc["materials"][0]["pbrMetallicRoughness"].erase("metallicFactor");
  const GltfScene g = load_gltf_scene(b.glb(), true, {}, Limits{});
  ASSERT_EQ(g.warnings.size(), 1u);
  EXPECT_EQ(g.warnings[0].rfind("/materials/0: metallicFactor 1 (glTF's default where a file gives none) with a "
                                "baseColorTexture", 0), 0u) << g.warnings[0];
  EXPECT_NE(g.warnings[0].find("so the texture does not show"), std::string::npos) << g.warnings[0];
  const Material& m = g.scene.materials.at("gltf0");
  EXPECT_EQ(m.kd[0], 0.0);  // what the warning is about: the texture multiplies a zero kd
  EXPECT_TRUE(m.kd_texture.has_value());
  const Mesh flat = import_gltf(b.glb(), true, Limits{});
  EXPECT_EQ(flat.warnings, g.warnings);

  b.doc["materials"][0]["pbrMetallicRoughness"]["metallicFactor"] = 0.25;
  const GltfScene quarter = load_gltf_scene(b.glb(), true, {}, Limits{});
  ASSERT_EQ(quarter.warnings.size(), 1u);
  EXPECT_NE(quarter.warnings[0].find("/materials/0: metallicFactor 0.25 with a baseColorTexture"), std::string::npos)
      << quarter.warnings[0];
  EXPECT_NE(quarter.warnings[0].find("so the texture shows at 75 %"), std::string::npos) << quarter.warnings[0];

  EXPECT_TRUE(load_gltf_scene(textured_quad().glb(), true, {}, Limits{}).warnings.empty());  // metallicFactor 0
  EXPECT_TRUE(import_gltf(textured_quad().glb(), true, Limits{}).warnings.empty());
  Builder plain = textured_quad();
  plain.doc["materials"][0]["pbrMetallicRoughness"].erase("baseColorTexture");
  plain.doc["materials"][0]["pbrMetallicRoughness"].erase("metallicFactor");
  EXPECT_TRUE(load_gltf_scene(plain.glb(), true, {}, Limits{}).warnings.empty());
  Builder unlit = textured_quad();
  unlit.doc["materials"][0]["pbrMetallicRoughness"].erase("metallicFactor");
  unlit.doc["materials"][0]["extensions"]["KHR_materials_unlit"] = json::object();
  const GltfScene u = load_gltf_scene(unlit.glb(), true, {}, Limits{});
  ASSERT_EQ(u.warnings.size(), 1u);  // the unlit one alone
  EXPECT_NE(u.warnings[0].find("KHR_materials_unlit"), std::string::npos) << u.warnings[0];
}

TEST(GltfTextures, FlattenedImportKeepsMaterialsTexturesAndTheImageFile) {
  // Two quads: one textured (its own material), one without a material.
  Builder b = textured_quad(
      {{"extensions", {{"KHR_texture_transform", {{"offset", {0.25, 0.5}}, {"scale", {2, 3}}, {"rotation", 0.5}}}}}});
  b.node({{"mesh", b.quad_mesh(-1)}, {"translation", {3, 0, 0}}});
  const Mesh m = import_gltf(b.glb(), true, Limits{});
  ASSERT_EQ(m.triangle_count(), 4u);
  ASSERT_EQ(m.materials.size(), 2u);
  EXPECT_EQ(m.triangle_materials, (std::vector<std::uint32_t>{0, 0, 1, 1}));
  const MeshMaterial& t = m.materials[0];
  EXPECT_FLOAT_EQ(t.kd[0], 0.5f);
  ASSERT_TRUE(t.kd_texture);
  EXPECT_EQ(t.kd_texture->width, 4);
  EXPECT_EQ(t.kd_texture->sampler.filter, TextureFilter::nearest);
  ASSERT_TRUE(t.kd_texture_file);
  EXPECT_EQ(*t.kd_texture_file, testing_gltf::png_4x4());  // the PNG as the file holds it
  EXPECT_EQ(t.transform.offset[0], 0.25);
  EXPECT_EQ(t.transform.offset[1], 0.5);
  EXPECT_EQ(t.transform.scale[1], 3.0);
  EXPECT_EQ(t.transform.rotation, 0.5);
  EXPECT_FALSE(m.materials[1].kd_texture);  // no material: white, untextured
  EXPECT_FLOAT_EQ(m.materials[1].kd[0], 1.0f);
  // Without any material the mesh has none (as before textures).
  Builder plain;
  plain.node({{"mesh", plain.quad_mesh(-1)}});
  EXPECT_TRUE(import_gltf(plain.glb(), true, Limits{}).materials.empty());
}

TEST(GltfTextures, BadTexturesAreRefusedNamingTheJsonPath) {
  auto refused = [](const Builder& b, std::initializer_list<const char*> parts, Limits lim = {}) {
    for (bool glb : {true, false}) {
      std::string what = "no error";
      try {
        import_gltf_asset(glb ? b.glb() : b.gltf(), glb, lim);
      } catch (const std::exception& e) {
        what = e.what();
      }
      for (const char* p : parts) EXPECT_NE(what.find(p), std::string::npos) << "'" << p << "' not in: " << what;
    }
  };
  Builder b = textured_quad();
  b.doc["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["index"] = 5;
  refused(b, {"/materials/0/pbrMetallicRoughness/baseColorTexture/index", "texture index 5 out of range (1 textures)"});
  b = textured_quad();
  b.doc["textures"][0]["source"] = 3;
  refused(b, {"/textures/0/source", "image index 3 out of range (1 images)"});
  b = textured_quad();
  b.doc["textures"][0].erase("source");
  refused(b, {"/textures/0/source", "required"});
  b = textured_quad();
  const std::string hello = "hello, not an image";
  b.doc["images"][0]["bufferView"] = b.view(hello.data(), hello.size());
  refused(b, {"/images/0: image: "});
  b = textured_quad();
  b.doc["images"][0]["mimeType"] = "image/webp";
  refused(b, {"/images/0/mimeType", "image/webp"});
  b = textured_quad();
  b.doc["images"][0] = {{"uri", "data:image/gif;base64,R0lGODlhAQABAAAAACw="}};
  refused(b, {"/images/0/uri", "image/png or image/jpeg"});
  b = textured_quad();
  b.doc["images"][0] = {{"uri", "texture.png"}};
  refused(b, {"/images/0/uri", "external URI 'texture.png' refused"});
  b = textured_quad();
  b.doc["bufferViews"][b.doc["images"][0]["bufferView"].get<std::size_t>()]["byteLength"] = 1 << 20;
  refused(b, {"/bufferViews/", "exceeds"});
  b = textured_quad({{"texCoord", 1}});
  refused(b, {"/materials/0/pbrMetallicRoughness/baseColorTexture/texCoord", "only TEXCOORD_0"});
  b = textured_quad({{"extensions", {{"KHR_texture_transform", {{"texCoord", 1}}}}}});
  refused(b, {"/baseColorTexture/extensions/KHR_texture_transform/texCoord", "only TEXCOORD_0"});
  b = textured_quad({{"extensions", {{"KHR_texture_transform", {{"scale", {1}}}}}}});
  refused(b, {"/KHR_texture_transform/scale", "needs 2 numbers"});
  b = textured_quad({}, {{"wrapS", 1234}});
  refused(b, {"/samplers/0/wrapS", "must be 10497"});
  b = textured_quad({}, {{"minFilter", 1}});
  refused(b, {"/samplers/0/minFilter"});
  b = textured_quad();
  b.doc["textures"][0]["sampler"] = 4;
  refused(b, {"/textures/0/sampler", "sampler index 4 out of range"});
  // Limits: a side over max_texture_side (decoded from the header only), and texels per file.
  Limits small;
  small.max_texture_side = 2;
  refused(textured_quad(), {"/images/0", "over"}, small);
  Builder two = textured_quad();
  two.doc["materials"].push_back(two.doc["materials"][0]);
  two.doc["materials"][1]["pbrMetallicRoughness"]["baseColorTexture"]["index"] = two.texture(0);  // a second texture
  Limits texels;
  texels.max_scene_texels = 20;  // one 4x4 texture fits, two do not
  refused(two, {"/textures/1", "over the limit of 20"}, texels);
  try {
    import_gltf_asset(textured_quad().glb(), true, small);
    ADD_FAILURE() << "no error";
  } catch (const CostError&) {  // over a limit: 422 over_limit, not a broken file
  }
  // A decompression bomb: the 4x4 PNG with its IHDR claiming 65535 x 65535 (CRC recomputed), refused
  // from the header under the default limits, before any pixel memory is allocated.
  Bytes bomb = testing_gltf::png_4x4();
  for (std::size_t k : {16u, 20u}) {
    bomb[k] = bomb[k + 1] = 0;
    bomb[k + 2] = bomb[k + 3] = 0xFF;
  }
  std::uint32_t crc = 0xFFFFFFFFu;  // CRC-32 of the chunk type and data (bytes 12 .. 28)
  for (std::size_t i = 12; i < 29; ++i) {
    crc ^= bomb[i];
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
  }
  crc = ~crc;
  for (int k = 0; k < 4; ++k) bomb[29 + std::size_t(k)] = static_cast<std::uint8_t>(crc >> (24 - 8 * k));
  b = textured_quad();
  b.doc["images"][0]["bufferView"] = b.view(bomb.data(), bomb.size());
  refused(b, {"/images/0: png: ", "65535x65535", "over the texture side limit"});
}

TEST(GltfTextures, ImageFilesAreReadNextToTheGltfOnly) {
  namespace fs = std::filesystem;
  const char* out = std::getenv("CLSHADE_TEST_OUT");
  const fs::path dir = fs::path(out ? out : fs::temp_directory_path().string()) /
                       ("gltf_textures_" + std::to_string(::getpid())) / "model";
  fs::create_directories(dir / "tex");
  const Bytes png = testing_gltf::png_4x4();
  std::ofstream(dir / "tex" / "my image.png", std::ios::binary).write(reinterpret_cast<const char*>(png.data()), std::streamsize(png.size()));
  std::ofstream(dir.parent_path() / "outside.png", std::ios::binary).write(reinterpret_cast<const char*>(png.data()), std::streamsize(png.size()));
  Builder b = textured_quad();
  b.doc["images"][0] = {{"uri", "tex/my%20image.png"}};
  const Bytes file = b.gltf();
  const MeshResources next_to = folder_resources((dir / "scene.gltf").string(), 1 << 20);
  GltfSceneOptions o;
  o.width = o.height = 8;
  GltfScene g = load_gltf_scene(file, false, o, Limits{}, next_to);
  g.scene.outputs.channels = {OutputChannel::albedo, OutputChannel::id};
  g.scene.outputs.pixel_type = PixelType::float32;
  expect_texels(make_reference_renderer()->render(g.scene).at(0), [](int px, int py) { return std::pair{px / 2, py / 2}; });
  // '+' is a plus in a URI (RFC 3986), %2B one too; "tex/a b.png" does not exist.
  std::ofstream(dir / "tex" / "a+b.png", std::ios::binary).write(reinterpret_cast<const char*>(png.data()), std::streamsize(png.size()));
  for (const char* uri : {"tex/a+b.png", "tex/a%2Bb.png"}) {
    b.doc["images"][0] = {{"uri", uri}};
    GltfScene p = load_gltf_scene(b.gltf(), false, o, Limits{}, next_to);
    p.scene.outputs = g.scene.outputs;
    expect_texels(make_reference_renderer()->render(p.scene).at(0), [](int px, int py) { return std::pair{px / 2, py / 2}; });
  }
  for (const char* uri : {"../outside.png", "missing.png", "/etc/passwd", "tex/a%20b.png"}) {
    b.doc["images"][0] = {{"uri", uri}};
    std::string what = "no error";
    try {
      load_gltf_scene(b.gltf(), false, o, Limits{}, next_to);
    } catch (const MeshError& e) {
      what = e.what();
    }
    EXPECT_NE(what.find("gltf: /images/0/uri: "), std::string::npos) << uri << ": " << what;
  }
  std::error_code ec;
  fs::remove_all(dir.parent_path(), ec);
}

// The CLI reads a .gltf's buffer files next to it (as Khronos' sample models ship them: model.gltf +
// model.bin): the scene draws as with the embedded buffer; a buffer out of the folder, missing, or
// of another size than its byteLength is an error naming the file; without a reader (a server),
// refused as before.
TEST(GltfScene, BufferFilesAreReadNextToTheGltfOnly) {
  namespace fs = std::filesystem;
  const char* out = std::getenv("CLSHADE_TEST_OUT");
  const fs::path dir = fs::path(out ? out : fs::temp_directory_path().string()) /
                       ("gltf_buffers_" + std::to_string(::getpid())) / "model";
  fs::create_directories(dir);
  Builder b;
  b.node({{"mesh", b.box_mesh()}});
  b.node({{"camera", b.camera(perspective(0.8))}, {"translation", {0, 0, 3}}});
  std::ofstream(dir / "box data.bin", std::ios::binary).write(reinterpret_cast<const char*>(b.bin.data()), std::streamsize(b.bin.size()));
  std::ofstream(dir.parent_path() / "outside.bin", std::ios::binary).write(reinterpret_cast<const char*>(b.bin.data()), std::streamsize(b.bin.size()));
  std::ofstream(dir / "short.bin", std::ios::binary).write(reinterpret_cast<const char*>(b.bin.data()), 8);
  auto with_uri = [&](const std::string& uri) {
    json d = json::parse(b.gltf());
    d["buffers"][0]["uri"] = uri;
    const std::string text = d.dump();
    return Bytes(text.begin(), text.end());
  };
  const MeshResources next_to = folder_resources((dir / "scene.gltf").string(), 1 << 20);
  GltfSceneOptions o;
  o.width = o.height = 16;
  GltfScene embedded = load_gltf_scene(b.gltf(), false, o, Limits{});
  GltfScene file = load_gltf_scene(with_uri("box%20data.bin"), false, o, Limits{}, next_to);
  ASSERT_EQ(file.scene.objects.size(), 1u);
  EXPECT_EQ(file.scene.objects[0].mesh.mesh->positions, embedded.scene.objects[0].mesh.mesh->positions);
  EXPECT_EQ(file.scene.objects[0].mesh.mesh->indices, embedded.scene.objects[0].mesh.mesh->indices);
  const std::pair<const char*, const char*> bad[] = {{"../outside.bin", "leaves the mesh file's folder"},
                                                      {"missing.bin", "missing.bin"},
                                                      {"short.bin", "size mismatch"},
                                                      {"/etc/passwd", "/etc/passwd"}};
  for (const auto& [uri, says] : bad) {
    std::string what = "no error";
    try {
      load_gltf_scene(with_uri(uri), false, o, Limits{}, next_to);
    } catch (const MeshError& e) {
      what = e.what();
    }
    EXPECT_EQ(what.rfind("gltf: ", 0), 0u) << uri << ": " << what;
    EXPECT_NE(what.find(says), std::string::npos) << uri << ": " << what;
  }
  EXPECT_THROW(load_gltf_scene(with_uri("box%20data.bin"), false, o, Limits{}), MeshError);  // no reader

  // A URI is decoded once, by RFC 3986: %XX is a byte, '+' is a plus (not a space, as tinygltf's
  // own decoding of a buffer URI has it). "a b.bin" is a decoy of the wrong size: reading it for
  // "a+b.bin" fails with a size mismatch, and "c+d.bin" does not exist, so decoding %252B twice
  // finds nothing.
  for (const char* name : {"a+b.bin", "c%2Bd.bin"})
    std::ofstream(dir / name, std::ios::binary).write(reinterpret_cast<const char*>(b.bin.data()), std::streamsize(b.bin.size()));
  std::ofstream(dir / "a b.bin", std::ios::binary).write(reinterpret_cast<const char*>(b.bin.data()), 8);
  for (const char* uri : {"a+b.bin", "a%2Bb.bin", "a%2bb.bin", "c%252Bd.bin"}) {
    std::string what = "no error";
    try {
      const GltfScene g = load_gltf_scene(with_uri(uri), false, o, Limits{}, next_to);
      EXPECT_EQ(g.scene.objects.at(0).mesh.mesh->positions, embedded.scene.objects[0].mesh.mesh->positions) << uri;
      what = "";
    } catch (const MeshError& e) {
      what = e.what();
    }
    EXPECT_EQ(what, "") << uri;
  }
  for (const auto& [uri, says] : {std::pair{"a%20b.bin", "size mismatch"}, std::pair{"a%2", "not a valid URI"},
                                  std::pair{"a%00b.bin", "not a valid URI"}}) {
    std::string what = "no error";
    try {
      load_gltf_scene(with_uri(uri), false, o, Limits{}, next_to);
    } catch (const MeshError& e) {
      what = e.what();
    }
    EXPECT_NE(what.find(says), std::string::npos) << uri << ": " << what;
  }
  // Two buffers that tinygltf would ask for under one name ("a b.bin") but that name two files: refused,
  // naming the second; the same file twice is fine.
  for (const auto& [second, ok] : {std::pair{"a%20b.bin", false}, std::pair{"a%2Bb.bin", true}}) {
    json d = json::parse(with_uri("a+b.bin"));
    d["buffers"].push_back({{"uri", second}, {"byteLength", 8}});
    const std::string text = d.dump();
    std::string what = "no error";
    try {
      load_gltf_scene(Bytes(text.begin(), text.end()), false, o, Limits{}, next_to);
    } catch (const MeshError& e) {
      what = e.what();
    }
    if (ok)  // the second buffer, the whole a+b.bin, is not its byteLength 8
      EXPECT_NE(what.find("size mismatch"), std::string::npos) << second << ": " << what;
    else
      EXPECT_NE(what.find("gltf: /buffers/1/uri: 'a%20b.bin' names the file 'a b.bin'"), std::string::npos)
          << second << ": " << what;
  }
  // Without a reader (a server) every file URI is refused as written, before any decoding.
  for (const char* uri : {"a+b.bin", "a%2Bb.bin"}) {
    std::string what = "no error";
    try {
      load_gltf_scene(with_uri(uri), false, o, Limits{});
    } catch (const MeshError& e) {
      what = e.what();
    }
    EXPECT_NE(what.find(std::string("gltf: /buffers/0/uri: external URI '") + uri + "' refused"), std::string::npos)
        << uri << ": " << what;
  }
  std::error_code ec;
  fs::remove_all(dir.parent_path(), ec);
}

}  // namespace
}  // namespace clshade
