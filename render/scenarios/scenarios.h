// The scenario catalogue: scenes built in code, shared by the kernel-vs-reference tests
// (tests/cl/), the benchmarks (bench/render_bench, bench/llvmpipe_bench) and the server worker's
// warm-up. One descriptor per scene (CLBlast style): the test compares both backends on it and
// checks its own expectations, the bench times it. Library clshade_scenarios (scenarios.cpp: the
// builders, test scenarios, random scenes, warm-up; bench_scenes.cpp: the benchmark scenes).
#pragma once
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "render/image/compare.h"
#include "render/mesh/mesh.h"
#include "render/scene/scene.h"

namespace clshade::scenarios {

// ---- Builders ----

// A mesh from positions and indices (smooth normals computed).
std::shared_ptr<const Mesh> make_mesh(std::vector<float> positions, std::vector<std::uint32_t> indices);
std::shared_ptr<const Mesh> share(Mesh m);
Object object(std::shared_ptr<const Mesh> mesh, const std::string& material = "default",
              glm::dmat4 model = glm::dmat4(1.0));
glm::dmat4 translate(double x, double y, double z);
Camera look_camera(glm::dvec3 eye, glm::dvec3 target, Projection p, glm::dvec3 up = {0, 1, 0});
Projection perspective_projection(double fovy, double aspect, double near = 0.1, double far = 100);
// Identity view, glOrtho(0, w, 0, h, -1, 1): world (x, y) lands at window (x, h - y) exactly for
// power-of-two sizes.
Camera pixel_camera(int w, int h);
Light point_light(glm::dvec3 pos, double intensity = 1.0);
Material material(glm::dvec3 kd, double shininess = 32, bool double_sided = false);
// `m` with a vertex colour per vertex, a smooth function of its position (each channel in [0.1, 1]).
Mesh with_vertex_colors(Mesh m);
// `m` with texture coordinates u = su * (x + 0.3 z) + ou, v = sv * (0.2 x - y) + ov (planar).
Mesh with_planar_uvs(Mesh m, float su, float sv, float ou = 0, float ov = 0);
// A w x h sRGB RGB test image, a checkerboard of `cells` cells a side with a colour gradient across
// it (so that bilinear weights and mips show), made into a texture with `sampler`.
std::shared_ptr<const Texture> test_texture(int w, int h, int cells, Sampler sampler, std::uint32_t seed = 0);
// A material with kd and a kd_texture (inline, already made).
Material textured_material(glm::dvec3 kd, std::shared_ptr<const Texture> texture, TextureTransform transform = {});
// The textured twin of a bench scene (render_bench and llvmpipe_bench --texture): planar uvs (0.5, 0.5)
// on every mesh and one side x side sRGB trilinear repeat test texture (32 cells) on every material;
// same geometry, lights and camera.
Scene textured_twin(const Scene& s, int side);
// Every output channel in float, a grey-blue background, one point light, the default material.
Scene base_scene(int w, int h);
// A sphere in front of a default perspective camera.
Scene sphere_scene(int w, int h, int segments = 32, int rings = 16);

// ---- Kernel-vs-reference scenarios ----

struct Scenario {
  std::string name;
  std::function<Scene()> build;
  CompareTolerances tolerances = default_tolerances();
  // Own expectations on camera 0 (-1: none): the number of covered pixels (id != empty).
  long long expect_covered = -1;
  long long expect_covered_min = -1;
};

// The scenario list (issue 3 section 4), the warm-up scene and small versions of the benchmark
// scenes (bench_*).
std::vector<Scenario> test_scenarios();
// The scenario named `name`; throws std::invalid_argument listing the names.
Scenario find_scenario(std::string_view name);
// A random scene for the seeded sweep: random spheres/tori/boxes/triangle soups, camera, lights.
Scene random_scene(std::uint64_t seed);
// The worker's warm-up render before /readyz: one lit triangle at 16x16 (kernels built and every
// stage run once). Also the test scenario "warmup".
Scene warmup_scene();

// ---- Benchmark scenes (issue 3 section 5), as plain data ----
// Plain data so that bench/llvmpipe_bench (Mesa llvmpipe) renders exactly the geometry, lights and
// cameras bench/render_bench gives clshade; build_bench_scene() turns one into a contract Scene.

// A generated mesh: shape and generator arguments (render/mesh/mesh.h), placed by a translation.
enum class Shape { blob, torus, plane };
struct MeshSpec {
  Shape shape = Shape::blob;
  float size_a = 1, size_b = 0;  // blob: radius; torus: major, minor radius; plane: size x, size z
  int div_a = 3, div_b = 3;      // blob: segments, rings; torus: major, minor segments; plane: divisions
  float translation[3] = {0, 0, 0};
  const char* material = "default";
  std::size_t triangle_count() const;  // what the generator will produce
};

// One light, fields as in the contract (LightType from render/scene/scene.h).
struct LightSpec {
  LightType type = LightType::point;
  float position[3] = {0, 0, 0};
  float direction[3] = {0, 0, -1};  // directional: travel direction; spot: cone axis
  float color[3] = {1, 1, 1};
  float intensity = 1;
  float attenuation[3] = {1, 0, 0};
  float exponent = 0;  // spot
  float cutoff = 90;   // spot half-angle, degrees
  float u[3] = {1, 0, 0}, v[3] = {0, 0, 1};  // area edges (emits to the side of u x v)
  int samples = 4;                           // area: k, evaluated as k*k point samples
};

struct MaterialSpec {
  const char* name = "default";
  float ka[3] = {0.1f, 0.1f, 0.1f}, kd[3] = {0.7f, 0.7f, 0.7f}, ks[3] = {0.2f, 0.2f, 0.2f};
  float shininess = 32;
};

// A look-at camera with gluPerspective(fovy, width/height, near, far). With turntable_frames > 0 the
// scene is a batch: camera i orbits `target` about the +y axis by 360 * i / turntable_frames degrees,
// keeping the eye's height and its distance from the y axis through target.
struct CameraSpec {
  float eye[3] = {0, 0, 5}, target[3] = {0, 0, 0}, up[3] = {0, 1, 0};
  float fovy = 45, near = 0.1f, far = 100;
  int turntable_frames = 0;
};

struct BenchScene {
  std::string name;         // id on command lines: bunny, torus1m, torus4m, turntable, turntable5k
  std::string description;  // one line for tables
  int width = 0, height = 0;
  float ambient[3] = {0.05f, 0.05f, 0.05f};
  ShadingMode shading = ShadingMode::phong;
  std::vector<MeshSpec> objects;
  std::vector<MaterialSpec> materials;  // "default" is always added first unless listed
  std::vector<LightSpec> lights;
  CameraSpec camera;

  std::size_t triangle_count() const;
  // Point evaluations per shaded sample: an area light counts k*k, every other light 1.
  int light_evaluations() const;
  int frame_count() const { return camera.turntable_frames > 0 ? camera.turntable_frames : 1; }
};

// The mixed set of issue 3's bunny scene: one light of each type (point, spot, directional, and an
// area light with k = 2, i.e. 4 point samples): 4 lights, 7 light evaluations per sample.
std::vector<LightSpec> mixed_lights();
// `count` coloured point lights evenly on a ring of radius 3 at height 2.5 about the y axis, total
// intensity 16 whatever the count (so images stay comparable when sweeping 1 .. 256 lights).
std::vector<LightSpec> ring_lights(int count);
// A major-radius-1, minor-radius-0.4 torus with 2 * major * minor triangles, major = 2 * minor.
MeshSpec torus_spec(int major_segments, int minor_segments);
// The scenes of issue 3 section 5 (plus turntable5k), in the order the benchmarks print them.
std::vector<BenchScene> bench_scenes();
// The scene named `name` of bench_scenes(); throws std::invalid_argument listing the names.
BenchScene find_bench_scene(std::string_view name);
// Generates one object's mesh with clshade's shape generator.
Mesh make_bench_mesh(const MeshSpec& m);
// The contract Scene for `b`: meshes generated and resolved, one camera (or turntable_frames
// cameras, batch = true), lights and materials copied, outputs rgba + z in float.
Scene build_bench_scene(const BenchScene& b);
// The same scene as contract JSON (docs/scene.md) for `clshade render`, always a batch of
// "cameras" (a one-camera scene is a one-part file), object i's mesh as
// "part:obj<i>" (give --mesh obj<i>=FILE with write_obj(make_bench_mesh(b.objects[i]))), outputs
// rgba + z, float, zip. The turntable's eyes are printed with 17 digits: the same doubles.
std::string bench_scene_json(const BenchScene& b);

}  // namespace clshade::scenarios
