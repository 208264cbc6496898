// Kernel-vs-reference tests: every scenario of render/scenarios/scenarios.h is rendered by the OpenCL backend
// (canaries checked after every launch) and by ref::render_frame, and compared in tiers
// (render/image/compare.h): coverage and id identical, G-buffer abs-or-rel, colour max-abs + normalised.
// Without an OpenCL device the tests skip, unless CLSHADE_REQUIRE_OPENCL=1 (CI), where they fail.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <utility>

#include <unistd.h>

#include "render/cl/cl_renderer.h"
#include "render/cl/pack.h"
#include "render/image/exr.h"
#include "render/scene/frame_setup.h"
#include "render/image/compare.h"
#include "render/image/half.h"
#include "render/mesh/mesh_resources.h"
#include "render/ref/reference.h"
#include "render/scenarios/scenarios.h"
#include "render/scene/gltf_scene.h"
#include "tests/scene/gltf_builder.h"

namespace clshade {
namespace {

using scenarios::Scenario;

bool require_opencl() {
  const char* v = std::getenv("CLSHADE_REQUIRE_OPENCL");
  return v && std::string(v) == "1";
}

// One renderer for the whole binary (building and warming every kernel takes a while).
Renderer* shared_renderer(std::string* why) {
  static std::unique_ptr<Renderer> renderer;
  static std::string error;
  static bool tried = false;
  if (!tried) {
    tried = true;
    if (!opencl_available()) {
      error = "no OpenCL platform/device on this machine";
    } else {
      try {
        ClOptions o = cl_options_from_env();  // development switches (CLSHADE_CL_*) apply to the run
        o.check_canaries = true;
        renderer = make_opencl_renderer(o);
      } catch (const std::exception& e) {
        error = e.what();
      }
    }
  }
  *why = error;
  return renderer.get();
}

// Skips without a device (fails under CLSHADE_REQUIRE_OPENCL=1); a device whose renderer cannot be
// built (kernel build error, bad layout) always fails.
#define CLSHADE_NEED_OPENCL(r)                                                       \
  std::string why_;                                                                  \
  Renderer* r = shared_renderer(&why_);                                              \
  if (!r) {                                                                          \
    if (require_opencl() || opencl_available()) FAIL() << "OpenCL renderer: " << why_; \
    GTEST_SKIP() << "OpenCL unavailable: " << why_;                                  \
  }

std::size_t covered_pixels(const Frame& f) {
  std::size_t n = 0;
  for (std::uint32_t id : f.id) n += id != kEmptyId;
  return n;
}

// On failure: out/ref/diff EXRs under CLSHADE_TEST_OUT (or ./test-out).
void write_failure_images(const std::string& name, const Frame& out, const Frame& ref, const Outputs& outputs) {
  const char* dir_env = std::getenv("CLSHADE_TEST_OUT");
  const std::filesystem::path dir = std::filesystem::path(dir_env ? dir_env : "test-out") / "cl_vs_ref";
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  Frame diff = ref;
  auto absdiff = [](std::vector<float>& d, const std::vector<float>& a, const std::vector<float>& b) {
    if (a.size() != b.size()) return;
    for (std::size_t i = 0; i < d.size(); ++i) d[i] = std::fabs(a[i] - b[i]);
  };
  absdiff(diff.rgba, out.rgba, ref.rgba);
  absdiff(diff.z, out.z, ref.z);
  absdiff(diff.normal, out.normal, ref.normal);
  absdiff(diff.position, out.position, ref.position);
  absdiff(diff.albedo, out.albedo, ref.albedo);
  absdiff(diff.uv, out.uv, ref.uv);
  for (std::size_t i = 0; i < diff.id.size() && i < out.id.size(); ++i) diff.id[i] = out.id[i] != ref.id[i];
  try {
    write_exr_file((dir / (name + "_out.exr")).string(), {out}, outputs, false);
    write_exr_file((dir / (name + "_ref.exr")).string(), {ref}, outputs, false);
    write_exr_file((dir / (name + "_diff.exr")).string(), {diff}, outputs, false);
    std::printf("failure images written to %s/%s_{out,ref,diff}.exr\n", dir.string().c_str(), name.c_str());
  } catch (const std::exception& e) {
    std::printf("could not write failure images: %s\n", e.what());
  }
}

// Renders `scene` with both backends and checks every camera (gtest failures name the camera).
void check_scene(Renderer& cl, const std::string& name, const Scene& scene, const CompareTolerances& tol,
                 long long expect_covered, long long expect_covered_min, const std::string& context = "") {
  std::vector<Frame> frames = cl.render(scene);
  ASSERT_EQ(frames.size(), scene.cameras.size());
  for (std::size_t i = 0; i < frames.size(); ++i) {
    SCOPED_TRACE(context + "camera " + std::to_string(i));
    const Frame ref = ref::render_frame(prepare_frame(scene, i), scene.outputs);
    EXPECT_EQ(frames[i].attributes["backend"], "opencl");
    const FrameDiff d = compare_frames(frames[i], ref, tol);
    EXPECT_TRUE(d.ok()) << name << context << " camera " << i << ":\n" << d.report();
    if (std::getenv("CLSHADE_TEST_VERBOSE"))
      std::printf("%s%s camera %zu: %zu covered\n%s", name.c_str(), context.c_str(), i, covered_pixels(frames[i]),
                  d.report().c_str());
    if (!d.ok()) write_failure_images(name + "_" + std::to_string(i), frames[i], ref, scene.outputs);
    if (i == 0 && expect_covered >= 0) {
      EXPECT_EQ(covered_pixels(frames[i]), std::size_t(expect_covered));
    }
    if (i == 0 && expect_covered_min >= 0) {
      EXPECT_GE(covered_pixels(frames[i]), std::size_t(expect_covered_min));
    }
  }
}

class ClVsRef : public ::testing::TestWithParam<Scenario> {};

}  // namespace
namespace scenarios {
void PrintTo(const Scenario& s, std::ostream* os) { *os << s.name; }
}  // namespace scenarios
namespace {

TEST_P(ClVsRef, MatchesReference) {
  CLSHADE_NEED_OPENCL(cl);
  const Scenario& sc = GetParam();
  const Scene scene = sc.build();
  check_scene(*cl, sc.name, scene, sc.tolerances, sc.expect_covered, sc.expect_covered_min);
}

INSTANTIATE_TEST_SUITE_P(Scenarios, ClVsRef, ::testing::ValuesIn(scenarios::test_scenarios()),
                         [](const ::testing::TestParamInfo<Scenario>& p) { return p.param.name; });

// The seeded randomized sweep; the seed is in every failure message. CLSHADE_SWEEP_SEED=<n> reruns one.
TEST(ClVsRefSweep, RandomScenes) {
  CLSHADE_NEED_OPENCL(cl);
  std::uint64_t first = 1, count = 24;
  if (const char* s = std::getenv("CLSHADE_SWEEP_SEED")) first = std::strtoull(s, nullptr, 10), count = 1;
  for (std::uint64_t seed = first; seed < first + count; ++seed) {
    const Scene scene = scenarios::random_scene(seed);
    check_scene(*cl, "sweep_seed_" + std::to_string(seed), scene, default_tolerances(), -1, -1,
                "seed " + std::to_string(seed) + " (rerun: CLSHADE_SWEEP_SEED=" + std::to_string(seed) + ") ");
    if (HasFailure()) break;
  }
}

// A textured glTF (a GLB written here: baseColorTexture in a bufferView, trilinear, KHR_texture_transform)
// on both backends: as a glTF scene (its material an inline kd_texture), and flattened by import_gltf
// into a mesh whose own material brings the texture, beside the same mesh with a scene material
// override (which wins: its albedo is that material's kd).
TEST(ClVsRefGltf, TexturedGltfSceneAndMeshMatchReference) {
  CLSHADE_NEED_OPENCL(cl);
  using testing_gltf::Builder;
  Builder b;
  const int tex = b.texture(b.image(testing_gltf::png_4x4()), b.sampler({{"wrapT", 33648}}));
  const int mat = b.material(
      tex, {0.9, 0.8, 1, 1},
      {{"extensions", {{"KHR_texture_transform", {{"scale", {3, 2}}, {"rotation", 0.3}, {"offset", {0.1, 0}}}}}}});
  b.node({{"mesh", b.quad_mesh(mat)}, {"rotation", {-std::sin(0.5), 0, 0, std::cos(0.5)}}});  // tilted back 1 radian
  b.node({{"camera", b.camera({{"type", "perspective"}, {"perspective", {{"yfov", 0.9}, {"znear", 0.1}, {"zfar", 20}}}})},
          {"translation", {0, 0, 2.2}}});
  const testing_gltf::Bytes glb = b.glb();
  GltfSceneOptions o;
  o.width = 48;
  o.height = 36;
  GltfScene g = load_gltf_scene(glb, true, o, Limits{});
  Scene& s = g.scene;
  s.outputs = scenarios::base_scene(o.width, o.height).outputs;
  s.lights.push_back(scenarios::point_light({0.5, 1, 3}, 6));
  ASSERT_TRUE(s.materials.at("gltf0").kd_texture.has_value());
  CompareTolerances tol = default_tolerances();
  tol.albedo = {1e-6, 1e-6};  // trilinear's log2 (as for every textured scenario)
  check_scene(*cl, "gltf_textured_scene", s, tol, -1, 200);

  auto mesh = std::make_shared<const Mesh>(import_gltf(glb, true, Limits{}));
  ASSERT_EQ(mesh->materials.size(), 1u);
  s.objects.clear();
  s.objects.push_back(scenarios::object(mesh, "default", glm::dmat4(1.0)));
  s.objects.push_back(scenarios::object(mesh, "plain", scenarios::translate(2.5, 0, -1)));
  s.objects.back().material_given = true;
  s.materials["plain"] = scenarios::material({0.25, 0.5, 0.75});
  s.cameras[0] = scenarios::look_camera({1.2, 0.3, 4}, {1.2, 0, 0}, scenarios::perspective_projection(50, 48.0 / 36));
  check_scene(*cl, "gltf_textured_mesh", s, tol, -1, 200);
  const Frame f = cl->render(s).at(0);
  std::size_t plain = 0, textured = 0;
  for (std::size_t i = 0; i < f.pixel_count(); ++i) {
    if (f.id[i] == 1) {
      ++plain;
      EXPECT_FLOAT_EQ(f.albedo[i], 0.25f);
      EXPECT_FLOAT_EQ(f.albedo[2 * f.pixel_count() + i], 0.75f);
    }
    textured += f.id[i] == 0;
  }
  EXPECT_GT(plain, 50u);
  EXPECT_GT(textured, 50u);
}

// Counts, per object id, the pixels whose albedo is `kd` (within 1e-6) and those that are not.
struct AlbedoCount {
  std::size_t match = 0, other = 0;
};
AlbedoCount count_albedo(const Frame& f, std::uint32_t id, const float kd[3]) {
  AlbedoCount c;
  const std::size_t n = f.pixel_count();
  for (std::size_t i = 0; i < n; ++i) {
    if (f.id[i] != id) continue;
    bool same = true;
    for (int k = 0; k < 3; ++k) same = same && std::fabs(f.albedo[std::size_t(k) * n + i] - kd[k]) <= 1e-6f;
    ++(same ? c.match : c.other);
  }
  return c;
}

// Materials of a mesh from files: a GLB whose one mesh has two primitives in two materials (a
// textured quad, a red unit box through its middle) and an OBJ + MTL written here whose one object switches
// usemtl between its two triangles; each drawn by both backends (identical coverage and ids, colour
// within the tiers), each object one id, each triangle in its own material, and a scene "material"
// overriding them.
TEST(ClVsRefMeshMaterials, GlbPrimitivesAndObjUsemtlMatchReference) {
  CLSHADE_NEED_OPENCL(cl);
  using testing_gltf::Builder;
  Builder b;
  const int tex = b.texture(b.image(testing_gltf::png_4x4()), b.sampler({{"magFilter", 9728}, {"minFilter", 9728}}));
  const int quad = b.quad_mesh(b.material(tex, {1, 1, 1, 1}));
  const int red = b.material(-1, {0.8, 0.1, 0.1, 1});
  const int box = b.box_mesh(red);
  b.doc["meshes"][quad]["primitives"].push_back(b.doc["meshes"][box]["primitives"][0]);
  b.doc["meshes"].erase(std::size_t(box));
  b.node({{"mesh", quad}});
  const auto glb = std::make_shared<const Mesh>(import_gltf(b.glb(), true, Limits{}));
  ASSERT_EQ(glb->materials.size(), 2u);
  ASSERT_TRUE(glb->materials[0].kd_texture);

  Scene s = scenarios::base_scene(96, 72);
  s.lights.push_back(scenarios::point_light({0.5, 1, 4}, 8));
  s.objects.push_back(scenarios::object(glb, "default", scenarios::translate(0, 0, -0.5)));
  s.objects.push_back(scenarios::object(glb, "plain", scenarios::translate(3.2, 0, -1.5)));
  s.objects.back().material_given = true;
  s.materials["plain"] = scenarios::material({0.25, 0.5, 0.75});
  s.cameras.push_back(scenarios::look_camera({1.5, 0.3, 4}, {1.5, 0, -1}, scenarios::perspective_projection(60, 96.0 / 72)));
  CompareTolerances tol = default_tolerances();
  tol.albedo = {1e-6, 1e-6};
  check_scene(*cl, "mesh_materials_glb", s, tol, -1, 300);
  Frame f = cl->render(s).at(0);
  const float kd_red[3] = {0.8f, 0.1f, 0.1f}, kd_plain[3] = {0.25f, 0.5f, 0.75f};
  const AlbedoCount own = count_albedo(f, 0, kd_red), over = count_albedo(f, 1, kd_plain);
  EXPECT_GT(own.match, 100u);  // the box through the quad, in its red
  EXPECT_GT(own.other, 200u);  // the quad around it, textured
  EXPECT_GT(over.match, 50u);  // the override: every pixel of object 1
  EXPECT_EQ(over.other, 0u);

  // OBJ + MTL: a unit quad in two triangles, usemtl "green" (shiny: Ks, Ns) then "blue" (emissive:
  // Ke) (faces before any usemtl: none), read from files next to each other.
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("clshade_mtl_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  {
    std::FILE* mtl = std::fopen((dir / "q.mtl").c_str(), "w");
    ASSERT_NE(mtl, nullptr);
    std::fputs("newmtl green\nKd 0.1 0.7 0.2\nKs 0.8 0.8 0.8\nNs 24\nnewmtl blue\nKd 0.2 0.3 0.9\nKe 0.1 0.1 0.5\n", mtl);
    std::fclose(mtl);
    std::FILE* obj = std::fopen((dir / "q.obj").c_str(), "w");
    ASSERT_NE(obj, nullptr);
    std::fputs("mtllib q.mtl\nv -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nusemtl green\nf 1 2 3\nusemtl blue\nf 1 3 4\n", obj);
    std::fclose(obj);
  }
  const auto quad_obj = std::make_shared<const Mesh>(load_mesh_file((dir / "q.obj").string(), Limits{}));
  std::filesystem::remove_all(dir);
  ASSERT_EQ(quad_obj->materials.size(), 2u);
  ASSERT_EQ(quad_obj->triangle_materials, (std::vector<std::uint32_t>{0, 1}));
  ASSERT_TRUE(quad_obj->materials[0].ks && quad_obj->materials[1].emission);
  s.objects.clear();
  s.objects.push_back(scenarios::object(quad_obj, "default"));
  s.cameras[0] = scenarios::look_camera({0, 0, 3}, {0, 0, 0}, scenarios::perspective_projection(50, 96.0 / 72));
  check_scene(*cl, "mesh_materials_obj", s, default_tolerances(), -1, 300);
  f = cl->render(s).at(0);
  const float green[3] = {0.1f, 0.7f, 0.2f}, blue[3] = {0.2f, 0.3f, 0.9f};
  const AlbedoCount g = count_albedo(f, 0, green), bl = count_albedo(f, 0, blue);
  EXPECT_GT(g.match, 100u);
  EXPECT_GT(bl.match, 100u);
  EXPECT_EQ(g.match + bl.match, g.match + g.other);  // every pixel of the object in one of the two
}

// The same renderer renders different scenes back to back (buffers reused, grown, shrunk use).
TEST(ClRenderer, ReusesBuffersAcrossScenes) {
  CLSHADE_NEED_OPENCL(cl);
  const Scene big = scenarios::sphere_scene(160, 120, 64, 32);
  const Scene small = scenarios::sphere_scene(20, 10, 8, 4);
  for (const Scene* s : {&big, &small, &big}) check_scene(*cl, "reuse", *s, default_tolerances(), -1, 1);
}

// Textures stay on the device between calls only while they are the same objects in the same
// order: a scene whose texture differs (same size, so same offsets and buffer) must upload and
// render its own texels, and one that was resident must not be uploaded again.
TEST(ClRenderer, TexturesStayResidentOnlyWhileTheSame) {
  CLSHADE_NEED_OPENCL(cl);
  auto* info = dynamic_cast<ClRendererInfo*>(cl);
  ASSERT_NE(info, nullptr);
  const Scenario floor = scenarios::find_scenario("textured_floor_trilinear");
  const CompareTolerances tol = floor.tolerances;  // trilinear: log2 is not correctly rounded
  const Scene a = floor.build();
  Scene b = a;
  const auto other = scenarios::test_texture(256, 256, 8, Sampler{}, 7);
  b.materials["floor"] = scenarios::textured_material({0.9, 0.9, 0.9}, other);
  check_scene(*cl, "resident_a", a, tol, -1, 1);
  const std::size_t after_a = info->texture_bytes_uploaded();
  check_scene(*cl, "resident_a_again", a, tol, -1, 1);
  EXPECT_EQ(info->texture_bytes_uploaded(), after_a);  // resident: nothing uploaded
  check_scene(*cl, "resident_b", b, tol, -1, 1);
  const std::size_t bytes = info->texture_bytes_uploaded() - after_a;  // the device layout's bytes
  EXPECT_EQ(bytes, 6 * cl_pack::device_texel_count(*other));  // three 16-bit planes of padded rows
  {  // b's texture freed: a new one of the same size (perhaps at the same address) is not mistaken for it
    Scene c = a;
    c.materials["floor"] = scenarios::textured_material({0.9, 0.9, 0.9}, scenarios::test_texture(256, 256, 8, Sampler{}, 9));
    b = Scene{};
    check_scene(*cl, "resident_c", c, tol, -1, 1);
  }
  EXPECT_EQ(info->texture_bytes_uploaded(), after_a + 2 * bytes);
  const std::vector<Frame> fa = cl->render(a), fb = cl->render(a);
  EXPECT_EQ(info->texture_bytes_uploaded(), after_a + 3 * bytes);  // a again after c, then resident
  ASSERT_EQ(fa.size(), 1u);
  EXPECT_EQ(fa[0].rgba, fb[0].rgba);
}

TEST(ClRenderer, ReportsBackendDeviceAndCanaries) {
  CLSHADE_NEED_OPENCL(cl);
  EXPECT_EQ(cl->backend_name(), "opencl");
  EXPECT_FALSE(cl->device_name().empty());
  const Scene s = scenarios::sphere_scene(16, 16);
  PhaseTimes times;
  const std::vector<Frame> f = cl->render(s, &times);
  EXPECT_EQ(f[0].attributes.at("device"), cl->device_name());
  for (const char* phase : {"upload", "transform", "setup", "bin", "raster", "readback"})
    EXPECT_TRUE(times.count(phase)) << phase;
  EXPECT_TRUE(times.count("resolve+shade") || (times.count("resolve") && times.count("shade")));
  auto* info = dynamic_cast<ClRendererInfo*>(cl);
  ASSERT_NE(info, nullptr);
  EXPECT_GT(info->canary_checks(), 0u);
  EXPECT_GT(info->device_bytes(), 0u);
}

// docs/opencl.md promises the device line with CLSHADE_CL_VERBOSE=1: the switch must reach the
// context before it is built (it once was read after, and the line never printed).
TEST(ClRenderer, VerbosePrintsTheDeviceLine) {
  CLSHADE_NEED_OPENCL(shared);
  for (const bool from_env : {false, true}) {
    SCOPED_TRACE(from_env ? "CLSHADE_CL_VERBOSE=1" : "ClOptions::verbose");
    ClOptions o;
    if (from_env) {
      setenv("CLSHADE_CL_VERBOSE", "1", 1);
      o = cl_options_from_env();
      unsetenv("CLSHADE_CL_VERBOSE");
    } else {
      o.verbose = true;
    }
    testing::internal::CaptureStderr();
    std::string out;
    try {
      const std::unique_ptr<Renderer> r = make_opencl_renderer(o);
      r->render(scenarios::sphere_scene(16, 16));
    } catch (...) {
      out = testing::internal::GetCapturedStderr();
      throw;
    }
    out = testing::internal::GetCapturedStderr();
    EXPECT_NE(out.find("clshade: OpenCL device "), std::string::npos) << out;
    EXPECT_NE(out.find(shared->device_name()), std::string::npos) << out;
    EXPECT_NE(out.find("kernels built in"), std::string::npos) << out;
    EXPECT_NE(out.find("warmed up in"), std::string::npos) << out;
    EXPECT_NE(out.find("clshade: frame 16x16"), std::string::npos) << out;
  }
  // And silence without it.
  testing::internal::CaptureStderr();
  make_opencl_renderer(ClOptions{})->render(scenarios::sphere_scene(16, 16));
  EXPECT_EQ(testing::internal::GetCapturedStderr(), "");
}

// Constructs an OpenCL renderer (canaries checked) with the development switches `set` applies to
// its options (docs/opencl.md: the same switches CLSHADE_CL_* set through cl_options_from_env).
std::unique_ptr<Renderer> make_renderer_with(const std::function<void(ClOptions&)>& set) {
  ClOptions o;
  o.check_canaries = true;
  set(o);
  std::unique_ptr<Renderer> r;
  std::string error;
  try {
    r = make_opencl_renderer(o);
  } catch (const std::exception& e) {
    error = e.what();
  }
  if (!r) ADD_FAILURE() << "make_opencl_renderer: " << error;
  return r;
}

// The diagnostic split path (CLSHADE_CL_SPLIT_PHASES=1: resolve and shade through a global
// G-buffer) must give the same images as the fused production path.
TEST(ClRenderer, SplitPhasesPathMatchesReference) {
  CLSHADE_NEED_OPENCL(fused);
  (void)fused;
  const std::unique_ptr<Renderer> split = make_renderer_with([](ClOptions& o) { o.split_phases = true; });
  ASSERT_TRUE(split);
  PhaseTimes times;
  split->render(scenarios::sphere_scene(16, 16), &times);
  EXPECT_TRUE(times.count("resolve") && times.count("shade"));
  for (const Scenario& sc : scenarios::test_scenarios()) {
    if (sc.name.rfind("shading_", 0) != 0 && sc.name.rfind("light", 0) != 0 && sc.name != "image_37x23" &&
        sc.name.rfind("vertex_colors_", 0) != 0 && sc.name.rfind("samples_", 0) != 0 &&
        sc.name != "back_faces_double_sided" && sc.name != "batch_cameras" && sc.name != "textured_npot" &&
        sc.name != "uv_untextured_near_clip_samples_4")
      continue;
    check_scene(*split, sc.name, sc.build(), sc.tolerances, sc.expect_covered, sc.expect_covered_min, "split path ");
  }
}

// Both resolve strategies (by record for large triangles, by pixel for many small ones; chosen per
// tile) must give identical results on every kind of scene: force each in turn.
TEST(ClRenderer, BothResolveStrategiesMatchReference) {
  CLSHADE_NEED_OPENCL(shared);
  (void)shared;
  for (const char* mode : {"record", "pixel"}) {
    const ClResolve resolve = std::string(mode) == "record" ? ClResolve::by_record : ClResolve::by_pixel;
    const std::unique_ptr<Renderer> r = make_renderer_with([&](ClOptions& o) { o.resolve = resolve; });
    ASSERT_TRUE(r);
    for (const Scenario& sc : scenarios::test_scenarios())
      check_scene(*r, sc.name, sc.build(), sc.tolerances, sc.expect_covered, sc.expect_covered_min,
                  std::string("resolve by ") + mode + " ");
    for (std::uint64_t seed = 1; seed <= 6; ++seed)
      check_scene(*r, "sweep", scenarios::random_scene(seed), default_tolerances(), -1, -1,
                  std::string("resolve by ") + mode + " seed " + std::to_string(seed) + " ");
  }
}

// Images taller than one band (the G-buffer is bounded to CLSHADE_CL_BAND_PIXELS): several bands
// of tile rows, each rastered, shaded and read back in turn; also through the device packing path.
TEST(ClRenderer, MultiBandImagesMatchReference) {
  CLSHADE_NEED_OPENCL(shared);
  (void)shared;
  for (const char* no_host : {"0", "1"}) {
    const std::unique_ptr<Renderer> r = make_renderer_with([&](ClOptions& o) {
      o.band_pixels = 2048;
      o.no_host_ptr = std::string(no_host) == "1";
    });
    ASSERT_TRUE(r);
    const std::string ctx = std::string("bands of 2048 px, no_host_ptr=") + no_host + " ";
    check_scene(*r, "bands", scenarios::sphere_scene(100, 70, 40, 20), default_tolerances(), -1, 100, ctx);
    check_scene(*r, "bands", scenarios::sphere_scene(37, 123, 40, 20), default_tolerances(), -1, 100, ctx);
    for (const Scenario& sc : scenarios::test_scenarios())
      if (sc.name == "batch_cameras" || sc.name == "near_plane_crossing" || sc.name == "image_odd_wide" ||
          sc.name == "samples_4_sphere" || sc.name == "samples_16_near_clip_flat")
        check_scene(*r, sc.name, sc.build(), sc.tolerances, sc.expect_covered, sc.expect_covered_min, ctx);
  }
}

// ---- Relighting: the device's shade_gbuffer on G-buffers, against ref::shade_gbuffer ----

// Shades `g` with both twins under every setup and compares in the tiers: coverage and id
// identical, colour (and albedo, Z, N, P) within `tol`.
void check_relight(Renderer& cl, const std::string& name, const GBuffer& g, const std::vector<FrameSetup>& setups,
                   const Outputs& outputs, const CompareTolerances& tol) {
  SCOPED_TRACE(name);
  std::vector<Frame> frames;
  PhaseTimes times;
  ASSERT_NO_THROW(frames = cl.shade_gbuffer(g, setups, outputs, &times));
  ASSERT_EQ(frames.size(), setups.size());
  if (outputs.has(OutputChannel::rgba) || outputs.has(OutputChannel::albedo)) {
    EXPECT_GT(times["shade"], 0.0) << name << ": no shade_gbuffer launch was timed";
  }
  for (std::size_t i = 0; i < setups.size(); ++i) {
    const Frame ref = ref::shade_gbuffer(setups[i], g, outputs);
    EXPECT_EQ(frames[i].attributes["backend"], "opencl");
    const FrameDiff d = compare_frames(frames[i], ref, tol);
    EXPECT_TRUE(d.ok()) << name << " setup " << i << ":\n" << d.report();
    if (!d.ok()) write_failure_images("relight_" + name + "_" + std::to_string(i), frames[i], ref, outputs);
    if (outputs.has(OutputChannel::rgba) && outputs.pixel_type == PixelType::float32) {
      // Coverage: alpha 1 exactly where the G-buffer has an id, the background's elsewhere.
      std::size_t wrong = 0;
      const std::size_t n = g.pixel_count();
      for (std::size_t p = 0; p < n; ++p)
        wrong += frames[i].rgba[3 * n + p] != (g.id[p] != kEmptyId ? 1.0f : setups[i].background[3]);
      EXPECT_EQ(wrong, 0u) << name << " setup " << i << ": alpha differs from the G-buffer's coverage";
    }
  }
}

// Every channel a relight can give, in float.
Outputs relight_outputs(bool z) {
  Outputs o;
  o.channels = {OutputChannel::rgba, OutputChannel::n, OutputChannel::p, OutputChannel::albedo, OutputChannel::id};
  if (z) o.channels.push_back(OutputChannel::z);
  o.pixel_type = PixelType::float32;
  return o;
}

// A per-pixel kd that varies across the image (so a kernel that ignored it would fail).
void add_albedo_pattern(GBuffer& g) {
  const std::size_t n = g.pixel_count();
  g.albedo.assign(3 * n, 0.0f);
  for (std::size_t p = 0; p < n; ++p) {
    const float x = float(p % std::size_t(g.width)) / float(g.width), y = float(p / std::size_t(g.width)) / float(g.height);
    g.albedo[p] = 0.2f + 0.7f * x;
    g.albedo[n + p] = 0.9f - 0.6f * y;
    g.albedo[2 * n + p] = 0.5f * (x + y);
  }
}

// Every scenario: its G-buffer (rendered by the device) relit by both twins, as rendered (gouraud
// relit as phong: a G-buffer has no vertex colours), with the albedo override, with each object
// id's material moved to another material (object_materials), and under the three modes at once
// (several setups in one call: the G-buffer uploaded once).
TEST_P(ClVsRef, RelitGBufferMatchesReference) {
  CLSHADE_NEED_OPENCL(cl);
  const Scenario& sc = GetParam();
  Scene scene = sc.build();
  scene.outputs = relight_outputs(true);
  const std::vector<Frame> rendered = cl->render(scene);
  ASSERT_EQ(rendered.size(), scene.cameras.size());
  for (std::size_t c = 0; c < rendered.size(); ++c) {
    const std::string name = sc.name + "_cam" + std::to_string(c);
    GBuffer g = gbuffer_of(rendered[c]);
    FrameSetup setup = prepare_frame(scene, c);
    if (setup.shading == ShadingMode::gouraud) {
      EXPECT_THROW(cl->shade_gbuffer(g, {setup}, scene.outputs), std::invalid_argument) << name;
      setup.shading = ShadingMode::phong;
    }
    check_relight(*cl, name, g, {setup}, scene.outputs, sc.tolerances);
    FrameSetup remapped = setup;
    for (std::size_t k = 0; k < remapped.objects.size(); ++k)
      remapped.objects[k].material = std::uint32_t((k + 1) % remapped.materials.size());
    std::vector<FrameSetup> modes;
    for (ShadingMode m : {ShadingMode::phong, ShadingMode::blinn_phong, ShadingMode::flat}) {
      modes.push_back(setup);
      modes.back().shading = m;
    }
    check_relight(*cl, name + "_object_materials", g, {remapped}, scene.outputs, sc.tolerances);
    check_relight(*cl, name + "_modes", g, modes, scene.outputs, sc.tolerances);
    add_albedo_pattern(g);
    check_relight(*cl, name + "_albedo", g, modes, scene.outputs, sc.tolerances);
  }
}

// Whether some object's material table has an entry that `differs(first, entry)` from its first
// entry: a relit G-buffer shades each id with its first entry.
template <class Differs>
bool some_entry_differs(const FrameSetup& fs, Differs differs) {
  for (const ObjectSetup& o : fs.objects)
    for (std::uint32_t k = 1; k < o.material_count; ++k)
      if (differs(fs.materials[o.material], fs.materials[o.material + k])) return true;
  return false;
}

// Entries that differ in more than kd and the texture (what a G-buffer's albedo plane carries).
bool per_triangle_phong_terms(const FrameSetup& fs) {
  return some_entry_differs(fs, [](const MaterialSetup& a, const MaterialSetup& b) {
    if (a.shininess != b.shininess) return true;
    for (int c = 0; c < 3; ++c)
      if (a.ka[c] != b.ka[c] || a.ks[c] != b.ks[c] || a.emission[c] != b.emission[c]) return true;
    return false;
  });
}

// Entries that differ in kd where their ka reflects ambient light: the ambient term scales ka by
// albedo / kd (recipe 9), and a relit G-buffer divides by its first entry's kd.
bool per_triangle_kd_under_ambient(const FrameSetup& fs) {
  return some_entry_differs(fs, [&fs](const MaterialSetup& a, const MaterialSetup& b) {
    for (int c = 0; c < 3; ++c)
      if (a.kd[c] != b.kd[c] && fs.ambient[c] != 0 && (a.ka[c] != 0 || b.ka[c] != 0)) return true;
    return false;
  });
}

// Relight == direct render through the device path: the colour of a rendered frame and of its
// G-buffer relit under the same setup agree (the same kernels read the same planes).
TEST_P(ClVsRef, RelightEqualsDirectRender) {
  CLSHADE_NEED_OPENCL(cl);
  const Scenario& sc = GetParam();
  Scene scene = sc.build();
  if (scene.shading == ShadingMode::gouraud) GTEST_SKIP() << "gouraud is refused for G-buffers (no vertices)";
  if (per_triangle_phong_terms(prepare_frame(scene, 0)))
    GTEST_SKIP() << "a mesh's own per-triangle ka / ks / shininess / emission are not in a G-buffer (per-pixel kd "
                    "only: docs/scene.md, Materials of a mesh)";
  // Such a mesh is compared without ambient light (the rest of its shading still must match).
  if (per_triangle_kd_under_ambient(prepare_frame(scene, 0))) scene.ambient = {0, 0, 0};
  scene.outputs = relight_outputs(false);
  const std::vector<Frame> rendered = cl->render(scene);
  for (std::size_t c = 0; c < rendered.size(); ++c) {
    const std::vector<Frame> relit = cl->shade_gbuffer(gbuffer_of(rendered[c]), {prepare_frame(scene, c)}, scene.outputs);
    ASSERT_EQ(relit.size(), 1u);
    CompareTolerances tight;
    tight.color = {1e-6, 1e-6};
    tight.color_normalized = 1e-7;
    const FrameDiff d = compare_frames(relit[0], rendered[c], tight);
    EXPECT_TRUE(d.ok()) << sc.name << " camera " << c << ": relight vs direct render\n" << d.report();
  }
}

// Emitters exactly at shaded points (d == 0, recipe 9: L = 0, the emitter adds nothing): a point
// light, a spot and a one-sample area light each placed on a covered pixel's P. The kernel takes no
// select for that case (its L is NaN there and ndl > 0 is false), so its colour must stay finite
// and equal the reference's, in every mode.
TEST(ClRelight, EmittersAtTheShadedPointAddNothing) {
  CLSHADE_NEED_OPENCL(shared);
  Scene scene = scenarios::sphere_scene(64, 48, 24, 12);
  scene.outputs = relight_outputs(false);
  const GBuffer g = gbuffer_of(shared->render(scene)[0]);
  std::vector<std::size_t> covered;
  for (std::size_t p = 0; p < g.pixel_count(); ++p)
    if (g.id[p] != kEmptyId) covered.push_back(p);
  ASSERT_GT(covered.size(), 100u);
  const std::size_t n = g.pixel_count();
  const std::size_t at[3] = {covered[covered.size() / 4], covered[covered.size() / 2], covered[3 * covered.size() / 4]};
  FrameSetup setup = prepare_frame(scene, 0);
  setup.lights.clear();
  for (int k = 0; k < 3; ++k) {
    LightSetup l{};
    l.type = k == 0 ? LightType::point : k == 1 ? LightType::spot : LightType::area;
    for (int c = 0; c < 3; ++c) {
      l.position[c] = g.position[std::size_t(c) * n + at[k]];
      l.radiance[c] = 2.0f;
      l.u[c] = l.v[c] = 0.0f;
    }
    l.attenuation[0] = 1.0f, l.attenuation[1] = 0.5f, l.attenuation[2] = 0.25f;
    l.direction[0] = 0.0f, l.direction[1] = -1.0f, l.direction[2] = 0.0f;
    l.cos_cutoff = 0.0f;  // a 90-degree cone: ca = 0 at d == 0 is inside it
    l.exponent = 2.0f;
    l.u[0] = 0.5f, l.v[2] = 0.5f;  // u x v = -y
    l.emit_normal[0] = 0.0f, l.emit_normal[1] = -1.0f, l.emit_normal[2] = 0.0f;
    l.samples = 1;  // the one sample is the position itself: (position + 0*u) + 0*v
    setup.lights.push_back(l);
  }
  std::vector<FrameSetup> modes;
  for (ShadingMode m : {ShadingMode::phong, ShadingMode::blinn_phong, ShadingMode::flat}) {
    modes.push_back(setup);
    modes.back().shading = m;
  }
  check_relight(*shared, "emitters_at_p", g, modes, scene.outputs, default_tolerances());
  const std::vector<Frame> frames = shared->shade_gbuffer(g, modes, scene.outputs);
  for (const Frame& f : frames)
    for (std::size_t p : at)
      for (int c = 0; c < 3; ++c) EXPECT_TRUE(std::isfinite(f.rgba[std::size_t(c) * n + p])) << "pixel " << p;
}

// Bands (a G-buffer larger than band_pixels goes up in pieces, each once for every setup), the
// device packing path, half colour packed on the device, and bad input refused before any launch.
TEST(ClRelight, BandsHalfAndRefusals) {
  CLSHADE_NEED_OPENCL(shared);
  Scene scene = scenarios::sphere_scene(100, 70, 40, 20);
  scene.outputs = relight_outputs(true);
  GBuffer g = gbuffer_of(shared->render(scene)[0]);
  add_albedo_pattern(g);
  FrameSetup setup = prepare_frame(scene, 0);
  FrameSetup blinn = setup;
  blinn.shading = ShadingMode::blinn_phong;
  for (const char* no_host : {"0", "1"}) {
    const std::unique_ptr<Renderer> r = make_renderer_with([&](ClOptions& o) {
      o.band_pixels = 1000;  // not a multiple of the image width or of 16: bands end mid-row
      o.no_host_ptr = std::string(no_host) == "1";
    });
    ASSERT_TRUE(r);
    check_relight(*r, std::string("bands_no_host_ptr_") + no_host, g, {setup, blinn}, scene.outputs,
                  default_tolerances());
  }
  Outputs half = scene.outputs;
  half.pixel_type = PixelType::half;
  check_relight(*shared, "half", g, {setup, blinn}, half, default_tolerances());
  const std::vector<Frame> hf = shared->shade_gbuffer(g, {setup}, half);
  EXPECT_TRUE(hf[0].rgba.empty() && !hf[0].rgba_half.empty()) << "half colour is packed on the device";

  GBuffer no_n = g;
  no_n.normal.clear();
  EXPECT_THROW(shared->shade_gbuffer(no_n, {setup}, scene.outputs), std::invalid_argument);
  FrameSetup one_object = setup;
  GBuffer big_id = g;
  big_id.id[big_id.id.size() / 2] = 1;  // the sphere scene has one object
  EXPECT_THROW(shared->shade_gbuffer(big_id, {one_object}, scene.outputs), std::invalid_argument);
  FrameSetup small = setup;
  small.width = 99;
  EXPECT_THROW(shared->shade_gbuffer(g, {small}, scene.outputs), std::invalid_argument);
  GBuffer no_z = g;
  no_z.z.clear();
  EXPECT_THROW(shared->shade_gbuffer(no_z, {setup}, scene.outputs), std::invalid_argument);
}

// A keyed G-buffer (GBuffer::key) stays on the device: the next call with that key does not upload
// it again (shown by planes changed under the same key, which a re-upload would shade), while a new
// key, or a render in between (which overwrites the planes), uploads it.
TEST(ClRelight, KeyedGBufferStaysOnDevice) {
  CLSHADE_NEED_OPENCL(shared);
  Scene scene = scenarios::sphere_scene(100, 70, 40, 20);
  scene.outputs = relight_outputs(false);
  const FrameSetup setup = prepare_frame(scene, 0);
  GBuffer g = gbuffer_of(shared->render(scene)[0]);
  g.key = "k1";
  GBuffer flipped = g;  // the same coverage, every normal reversed: another image
  for (float& v : flipped.normal) v = -v;
  // Colour only: N, P and id outputs are copied from the host's planes, not read from the device.
  Outputs colour;
  colour.channels = {OutputChannel::rgba};
  colour.pixel_type = PixelType::float32;
  const Frame want_g = ref::shade_gbuffer(setup, g, colour);
  const Frame want_flipped = ref::shade_gbuffer(setup, flipped, colour);
  ASSERT_NE(want_g.rgba, want_flipped.rgba) << "the test needs two different images";
  auto shade = [&](const GBuffer& gb) { return shared->shade_gbuffer(gb, {setup}, colour).at(0); };
  auto same_as = [&](const Frame& f, const Frame& want) { return compare_frames(f, want, default_tolerances()).ok(); };

  const Frame first = shade(g);
  EXPECT_TRUE(same_as(first, want_g));
  EXPECT_TRUE(same_as(shade(flipped), want_g)) << "same key: the resident planes were expected, not an upload";
  flipped.key = "k2";
  EXPECT_TRUE(same_as(shade(flipped), want_flipped)) << "a new key must upload";
  EXPECT_TRUE(same_as(shade(g), want_g)) << "k1 again after k2: uploaded again";
  shared->render(scene);  // overwrites the G-buffer planes
  flipped.key = "k1";
  EXPECT_TRUE(same_as(shade(flipped), want_flipped)) << "after a render nothing may be resident";
  GBuffer unkeyed = g;
  unkeyed.key.clear();
  EXPECT_TRUE(same_as(shade(unkeyed), want_g));
  flipped.key.clear();
  EXPECT_TRUE(same_as(shade(flipped), want_flipped)) << "no key: uploaded every call";
  // A resident G-buffer's checks use the ids scanned when it was uploaded: an id beyond the setup's
  // objects is still refused without a pass over the planes.
  GBuffer two_ids = g;
  two_ids.key = "k3";
  two_ids.id[two_ids.id.size() / 2] = 1;  // the sphere scene has one object
  FrameSetup two_objects = setup;
  two_objects.objects.push_back(setup.objects[0]);
  EXPECT_NO_THROW(shared->shade_gbuffer(two_ids, {two_objects}, colour));
  EXPECT_THROW(shared->shade_gbuffer(two_ids, {setup}, colour), std::invalid_argument) << "resident, id 1, one object";
}

// shade_gbuffer_each hands each rig over as soon as it is read back, in setup order, each frame the
// reference's; a sink that throws stops the call with its own exception and leaves the renderer usable.
TEST(ClRelight, EachHandsRigsOverInOrder) {
  CLSHADE_NEED_OPENCL(shared);
  Scene scene = scenarios::sphere_scene(100, 70, 40, 20);
  scene.outputs = relight_outputs(true);
  GBuffer g = gbuffer_of(shared->render(scene)[0]);
  g.key = "each";
  std::vector<FrameSetup> setups;
  for (int i = 0; i < 5; ++i) {
    FrameSetup s = prepare_frame(scene, 0);
    for (auto& l : s.lights) l.radiance[0] *= 1.0f + 0.25f * float(i);
    if (i % 2) s.shading = ShadingMode::blinn_phong;
    setups.push_back(s);
  }
  std::vector<std::size_t> order;
  shared->shade_gbuffer_each(g, setups, scene.outputs, [&](std::size_t i, Frame&& f) {
    order.push_back(i);
    const FrameDiff d = compare_frames(f, ref::shade_gbuffer(setups.at(i), g, scene.outputs), default_tolerances());
    EXPECT_TRUE(d.ok()) << "rig " << i << ":\n" << d.report();
  });
  EXPECT_EQ(order, (std::vector<std::size_t>{0, 1, 2, 3, 4}));
  struct Stop {};
  std::size_t seen = 0;
  EXPECT_THROW(shared->shade_gbuffer_each(g, setups, scene.outputs, [&](std::size_t i, Frame&&) {
    seen = i + 1;
    if (i == 1) throw Stop{};
  }), Stop);
  EXPECT_EQ(seen, 2u);
  check_relight(*shared, "after_a_stopped_call", g, setups, scene.outputs, default_tolerances());
}

// ---- Half outputs: packed on the device ----

// Counts values where the device's binary16 plane differs from the host's round-to-nearest-even of
// the same device's float plane (NaN matches any NaN); reports the first few.
std::size_t half_mismatches(const std::vector<std::uint16_t>& packed, const std::vector<float>& floats,
                            const std::string& what) {
  EXPECT_EQ(packed.size(), floats.size()) << what;
  std::size_t bad = 0;
  for (std::size_t i = 0; i < std::min(packed.size(), floats.size()); ++i) {
    const std::uint16_t want = float_to_half(floats[i]);
    const bool both_nan = std::isnan(floats[i]) && std::isnan(half_to_float(packed[i]));
    if (packed[i] == want || both_nan) continue;
    if (bad++ < 4) ADD_FAILURE() << what << " value " << i << ": device half 0x" << std::hex << packed[i]
                                 << ", host rounding of the device float " << floats[i] << " is 0x" << want;
  }
  return bad;
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

// Renders `scene` with pixel_type float and half on the same renderer: the half render reads back
// only binary16 colour (no float colour planes), its bits are the host rounding of the float
// render's values, the other planes are bit-identical, and the half frame matches the reference
// in frame_compare's half tier.
void check_half_packing(Renderer& cl, const std::string& name, Scene scene, const std::string& context = "") {
  SCOPED_TRACE(context + name);
  scene.outputs.pixel_type = PixelType::float32;
  const std::vector<Frame> floats = cl.render(scene);
  scene.outputs.pixel_type = PixelType::half;
  const std::vector<Frame> halves = cl.render(scene);
  ASSERT_EQ(floats.size(), halves.size());
  for (std::size_t i = 0; i < halves.size(); ++i) {
    const Frame& h = halves[i];
    const Frame& f = floats[i];
    const std::string cam = name + " camera " + std::to_string(i);
    EXPECT_TRUE(h.rgba.empty() && h.albedo.empty()) << cam << ": float colour read back for a half request";
    if (scene.outputs.has(OutputChannel::rgba)) {
      EXPECT_EQ(half_mismatches(h.rgba_half, f.rgba, cam + " rgba"), 0u);
    }
    if (scene.outputs.has(OutputChannel::albedo)) {
      EXPECT_EQ(half_mismatches(h.albedo_half, f.albedo, cam + " albedo"), 0u);
    }
    EXPECT_TRUE(same_bits(h.z, f.z)) << cam << ": Z differs between the float and half renders";
    EXPECT_TRUE(same_bits(h.normal, f.normal)) << cam << ": N differs";
    EXPECT_TRUE(same_bits(h.position, f.position)) << cam << ": P differs";
    EXPECT_TRUE(same_bits(h.uv, f.uv)) << cam << ": UV differs";
    EXPECT_EQ(h.id, f.id) << cam;
    const Frame ref = ref::render_frame(prepare_frame(scene, i), scene.outputs);
    const FrameDiff d = compare_frames(h, ref);
    EXPECT_TRUE(d.ok()) << cam << " (half) vs reference:\n" << d.report();
  }
}

TEST(ClHalf, DevicePackingEqualsHostRoundingOnEveryScenario) {
  CLSHADE_NEED_OPENCL(cl);
  for (const Scenario& sc : scenarios::test_scenarios()) check_half_packing(*cl, sc.name, sc.build());
  for (std::uint64_t seed = 1; seed <= 8; ++seed)
    check_half_packing(*cl, "sweep_seed_" + std::to_string(seed), scenarios::random_scene(seed));
}

// Horizontal strips, one object each, whose colour is exactly an emission value chosen at the edges
// of binary16: the device's bits must be the hand-computed ones (ties to even, subnormals, overflow).
TEST(ClHalf, RoundsEdgeValuesToNearestEven) {
  CLSHADE_NEED_OPENCL(cl);
  struct Case {
    double value;
    std::uint16_t bits;
  };
  const Case cases[] = {
      {0.0, 0x0000},
      {1.0, 0x3C00},
      {0.1, 0x2E66},                                  // 0.0999755859375, the nearest half
      {1.0 / 3.0, 0x3555},
      {1.0 + 0x1p-11, 0x3C00},                        // tie between 0x3C00 and 0x3C01: even
      {1.0 + 3 * 0x1p-11, 0x3C02},                    // tie between 0x3C01 and 0x3C02: even
      {1.0 + 0x1p-11 + 0x1p-20, 0x3C01},              // just past the tie
      {65504.0, 0x7BFF},                              // largest half
      {65519.0, 0x7BFF},                              // below the overflow tie
      {65520.0, 0x7C00},                              // the tie rounds to even, which is infinity
      {1e9, 0x7C00},
      {0x1p-14, 0x0400},                              // smallest normal
      {0x1p-14 - 0x1p-25, 0x0400},                    // tie between 0x03FF and 0x0400: even
      {0x1p-24, 0x0001},                              // smallest subnormal
      {0x1p-25, 0x0000},                              // tie between 0 and 0x0001: even
      {3 * 0x1p-25, 0x0002},                          // tie between 0x0001 and 0x0002: even
      {0x1p-26, 0x0000},
  };
  const int n = int(std::size(cases)), w = 16, strip = 4, h = n * strip;
  Scene s = scenarios::base_scene(w, h);
  s.ambient = {0, 0, 0};
  s.lights.clear();
  s.background = {0.0, 0.0, 0.0, 0.0};
  s.cameras.push_back(scenarios::pixel_camera(w, h));
  for (int k = 0; k < n; ++k) {
    Material m;
    m.ka = m.kd = m.ks = glm::dvec3(0.0);
    m.emission = glm::dvec3(cases[k].value);
    m.double_sided = true;
    const std::string name = "edge" + std::to_string(k);
    s.materials[name] = m;
    const float y0 = float(k * strip), y1 = float((k + 1) * strip);
    s.objects.push_back(scenarios::object(
        scenarios::make_mesh({0, y0, 0, float(w), y0, 0, float(w), y1, 0, 0, y1, 0}, {0, 1, 2, 0, 2, 3}), name));
  }
  s.outputs.pixel_type = PixelType::half;
  const std::vector<Frame> frames = cl->render(s);
  ASSERT_EQ(frames.size(), 1u);
  const Frame& f = frames[0];
  const std::size_t np = f.pixel_count();
  ASSERT_EQ(f.rgba_half.size(), 4 * np);
  ASSERT_EQ(f.albedo_half.size(), 3 * np);
  std::vector<int> seen(std::size_t(n), 0);
  for (std::size_t i = 0; i < np; ++i) {
    ASSERT_NE(f.id[i], kEmptyId) << "pixel " << i << " uncovered: the strips tile the image";
    const std::uint32_t k = f.id[i];
    ASSERT_LT(k, std::uint32_t(n));
    ++seen[k];
    for (int c = 0; c < 3; ++c)
      ASSERT_EQ(f.rgba_half[std::size_t(c) * np + i], cases[k].bits)
          << "strip " << k << " (" << cases[k].value << ") channel " << c << " at pixel " << i;
    ASSERT_EQ(f.rgba_half[3 * np + i], 0x3C00) << "alpha 1";
    ASSERT_EQ(f.albedo_half[i], 0x0000) << "albedo kd = 0";
  }
  for (int k = 0; k < n; ++k) EXPECT_EQ(seen[std::size_t(k)], w * strip) << "strip " << k;
}

// The GPU path (driver buffers, CLSHADE_CL_NO_HOST_PTR=1): pack_planes moves the half bits into
// rows on the device, over several bands.
TEST(ClHalf, DevicePackingPathAndBands) {
  CLSHADE_NEED_OPENCL(shared);
  (void)shared;
  const std::unique_ptr<Renderer> r = make_renderer_with([](ClOptions& o) {
    o.band_pixels = 2048;
    o.no_host_ptr = true;
  });
  ASSERT_TRUE(r);
  check_half_packing(*r, "bands", scenarios::sphere_scene(100, 70, 40, 20), "no_host_ptr, bands ");
  check_half_packing(*r, "bands_odd", scenarios::sphere_scene(37, 123, 40, 20), "no_host_ptr, bands ");
  for (const Scenario& sc : scenarios::test_scenarios())
    if (sc.name == "batch_cameras" || sc.name == "image_odd_wide" || sc.name == "image_1x1")
      check_half_packing(*r, sc.name, sc.build(), "no_host_ptr, bands ");
}

TEST(ClDevices, ListAndChoose) {
  if (!opencl_available()) {
    if (require_opencl()) FAIL() << "CLSHADE_REQUIRE_OPENCL=1 but no OpenCL device";
    GTEST_SKIP() << "no OpenCL device";
  }
  const std::vector<std::string> devices = list_opencl_devices();
  ASSERT_FALSE(devices.empty());
  EXPECT_EQ(devices[0].rfind("0:0 ", 0), 0u) << devices[0];
  ClOptions bad;
  bad.device = "no-such-device-xyz";
  try {
    make_opencl_renderer(bad);
    FAIL() << "an unmatched device name must be an error";
  } catch (const ClError& e) {
    EXPECT_NE(std::string(e.what()).find("no-such-device-xyz"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("0:0"), std::string::npos) << "lists the devices: " << e.what();
  }
  ClOptions bad_index;
  bad_index.device = "7:9";
  EXPECT_THROW(make_opencl_renderer(bad_index), ClError);
}

TEST(ClDevices, KernelDirOverrideAndBuildErrors) {
  if (!opencl_available()) {
    if (require_opencl()) FAIL() << "CLSHADE_REQUIRE_OPENCL=1 but no OpenCL device";
    GTEST_SKIP() << "no OpenCL device";
  }
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "clshade_bad_kernels";
  fs::create_directories(dir);
  const fs::path src = fs::path(CLSHADE_SOURCE_DIR) / "kernels";
  for (const auto& e : fs::directory_iterator(src))
    if (e.path().extension() == ".cl")
      fs::copy_file(e.path(), dir / e.path().filename(), fs::copy_options::overwrite_existing);
  {
    std::FILE* f = std::fopen((dir / "raster.cl").string().c_str(), "a");
    ASSERT_NE(f, nullptr);
    std::fputs("\nkernel void broken(global int* p) { p[0] = undeclared_thing; }\n", f);
    std::fclose(f);
  }
  setenv("CLSHADE_KERNEL_DIR", dir.string().c_str(), 1);
  try {
    make_opencl_renderer(cl_options_from_env());  // the environment is read there, and only there
    unsetenv("CLSHADE_KERNEL_DIR");
    FAIL() << "a kernel that does not compile must fail start-up";
  } catch (const ClError& e) {
    unsetenv("CLSHADE_KERNEL_DIR");
    const std::string m = e.what();
    EXPECT_NE(m.find("raster.cl"), std::string::npos) << m;
    EXPECT_NE(m.find("-cl-fp32-correctly-rounded-divide-sqrt"), std::string::npos) << m;
    EXPECT_NE(m.find("undeclared_thing"), std::string::npos) << "the build log: " << m;
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace clshade
