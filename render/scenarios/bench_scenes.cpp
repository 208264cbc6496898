// The benchmark scenes of the scenario catalogue (render/scenarios/scenarios.h): issue 3's bunny,
// tori and turntables as plain data, and the contract Scene each becomes.
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "render/scenarios/scenarios.h"
#include "render/scene/projection.h"

namespace clshade::scenarios {

std::size_t MeshSpec::triangle_count() const {
  const std::size_t a = static_cast<std::size_t>(div_a), b = static_cast<std::size_t>(div_b);
  switch (shape) {
    case Shape::blob: return 2 * a * (b - 1);
    case Shape::torus: return 2 * a * b;
    case Shape::plane: return 2 * a * b;
  }
  return 0;
}

std::size_t BenchScene::triangle_count() const {
  std::size_t n = 0;
  for (const MeshSpec& m : objects) n += m.triangle_count();
  return n;
}

int BenchScene::light_evaluations() const {
  int n = 0;
  for (const LightSpec& l : lights) n += l.type == LightType::area ? l.samples * l.samples : 1;
  return n;
}

// The mixed set of issue 3's bunny scene: one light of each type (point, spot, directional, and an
// area light with k = 2, i.e. 4 point samples): 4 lights, 7 light evaluations per sample.
std::vector<LightSpec> mixed_lights() {
  std::vector<LightSpec> l(4);
  l[0] = {LightType::point, {2.5f, 3.0f, 2.5f}, {0, 0, -1}, {1.0f, 0.95f, 0.9f}, 8.0f, {1, 0, 0.25f}};  // warm key, front right
  l[1] = {LightType::spot, {-3.0f, 4.0f, 1.0f}, {3.0f, -4.0f, -1.0f}, {0.6f, 0.7f, 1.0f}, 10.0f, {1, 0, 0.1f},
          8.0f, 35.0f};
  l[2] = {LightType::directional, {0, 0, 0}, {-0.3f, -1.0f, -0.5f}, {0.3f, 0.3f, 0.35f}, 1.0f};
  l[3] = {LightType::area, {0.0f, 4.0f, -2.0f}, {0, 0, -1}, {1, 1, 1}, 6.0f, {1, 0, 0.2f}, 0, 90,
          {2.0f, 0, 0}, {0, 0, 2.0f}, 2};  // u x v = -y: emits downwards
  return l;
}

// `count` coloured point lights evenly on a ring of radius 3 at height 2.5 about the y axis, total
// intensity 16 whatever the count (so images stay comparable when sweeping 1 .. 256 lights).
std::vector<LightSpec> ring_lights(int count) {
  std::vector<LightSpec> out;
  for (int i = 0; i < count; ++i) {
    const double a = 2.0 * std::numbers::pi * (i + 0.5) / count;
    LightSpec l;
    l.type = LightType::point;
    l.position[0] = static_cast<float>(3.0 * std::cos(a));
    l.position[1] = 2.5f;
    l.position[2] = static_cast<float>(3.0 * std::sin(a));
    const float hue[3][3] = {{1.0f, 0.8f, 0.6f}, {0.6f, 0.8f, 1.0f}, {0.8f, 1.0f, 0.7f}};
    for (int c = 0; c < 3; ++c) l.color[c] = hue[i % 3][c];
    l.intensity = 16.0f / static_cast<float>(count);
    l.attenuation[0] = 1;
    l.attenuation[1] = 0;
    l.attenuation[2] = 0.1f;
    out.push_back(l);
  }
  return out;
}

// A major-radius-1, minor-radius-0.4 torus with 2 * major * minor triangles, major = 2 * minor.
MeshSpec torus_spec(int major_segments, int minor_segments) {
  MeshSpec m;
  m.shape = Shape::torus;
  m.size_a = 1.0f;
  m.size_b = 0.4f;
  m.div_a = major_segments;
  m.div_b = minor_segments;
  return m;
}

// The scenes of issue 3 section 5 (plus turntable5k and issue 10's armadillo346k), in the order the
// benchmarks print them.
std::vector<BenchScene> bench_scenes() {
  // The "bunny": make_blob(1, 64, 40) = 4992 triangles (|displacement| <= 0.24, so y >= -1.24),
  // standing on a 12 x 12 ground quad (2 triangles) at y = -1.25.
  const MeshSpec blob5k{Shape::blob, 1.0f, 0, 64, 40, {0, 0, 0}, "default"};
  const MeshSpec ground{Shape::plane, 12.0f, 12.0f, 1, 1, {0, -1.25f, 0}, "ground"};
  MaterialSpec ground_material;
  ground_material.name = "ground";
  ground_material.kd[0] = 0.5f, ground_material.kd[1] = 0.45f, ground_material.kd[2] = 0.4f;
  ground_material.ks[0] = ground_material.ks[1] = ground_material.ks[2] = 0.05f;
  ground_material.shininess = 8;
  CameraSpec front;  // the blob fills about 80% of the image height
  front.eye[0] = 0, front.eye[1] = 1.0f, front.eye[2] = 4.2f;
  front.target[0] = 0, front.target[1] = -0.2f, front.target[2] = 0;
  front.fovy = 40;

  std::vector<BenchScene> s;
  BenchScene bunny;
  bunny.name = "bunny";
  bunny.description = "blob 5k tris + ground quad, 1920x1080, 4 mixed lights";
  bunny.width = 1920, bunny.height = 1080;
  bunny.objects = {blob5k, ground};
  bunny.materials = {MaterialSpec{}, ground_material};
  bunny.lights = mixed_lights();
  bunny.camera = front;
  s.push_back(bunny);

  CameraSpec above;  // the torus (outer radius 1.4) seen from above at 36 degrees, filling the height
  above.eye[0] = 0, above.eye[1] = 2.0f, above.eye[2] = 2.8f;
  above.fovy = 45;
  BenchScene t1;
  t1.name = "torus1m";
  t1.description = "torus 1M tris, 1920x1080, 8 point lights";
  t1.width = 1920, t1.height = 1080;
  t1.objects = {torus_spec(1000, 500)};
  t1.materials = {MaterialSpec{}};
  t1.lights = ring_lights(8);
  t1.camera = above;
  s.push_back(t1);

  BenchScene t4 = t1;
  t4.name = "torus4m";
  t4.description = "torus 4M tris, 1920x1080, 8 point lights";
  t4.objects = {torus_spec(2000, 1000)};
  s.push_back(t4);

  // make_blob(1, 250, 201) = 100000 triangles on the same ground, 64 cameras around it.
  BenchScene tt = bunny;
  tt.name = "turntable";
  tt.description = "64 cameras around blob 100k tris + ground, 512x512, 4 mixed lights";
  tt.width = 512, tt.height = 512;
  tt.objects = {MeshSpec{Shape::blob, 1.0f, 0, 250, 201, {0, 0, 0}, "default"}, ground};
  tt.camera.turntable_frames = 64;
  s.push_back(tt);

  // Issue 9's turntable: 32 cameras around a 20k-triangle blob (make_blob(1, 128, 80) = 20224),
  // the scene of its "whole clshade render process vs llvmpipe writing the same EXR" figure.
  BenchScene t20 = tt;
  t20.name = "turntable20k";
  t20.description = "32 cameras around blob 20k tris + ground, 512x512, 4 mixed lights";
  t20.objects = {MeshSpec{Shape::blob, 1.0f, 0, 128, 80, {0, 0, 0}, "default"}, ground};
  t20.camera.turntable_frames = 32;
  s.push_back(t20);

  // The turntable of the 5k bunny itself: the scene behind the quoted llvmpipe figure
  // (10.6-10.9 ms per frame), kept so both readings of "turntable" can be compared.
  BenchScene tb = tt;
  tb.name = "turntable5k";
  tb.description = "64 cameras around blob 5k tris + ground, 512x512, 4 mixed lights";
  tb.objects = {blob5k, ground};
  s.push_back(tb);

  // Issue 10's relight goal is stated on the CGAL armadillo at 1080p with 4 lights; no scanned mesh
  // ships with the project, so this is a blob of the Stanford armadillo's triangle count
  // (make_blob(1, 465, 373) = 345960 triangles) on the bunny's ground, camera and lights.
  BenchScene arm = bunny;
  arm.name = "armadillo346k";
  arm.description = "armadillo-class: blob 346k tris + ground quad, 1920x1080, 4 mixed lights";
  arm.objects = {MeshSpec{Shape::blob, 1.0f, 0, 465, 373, {0, 0, 0}, "default"}, ground};
  s.push_back(arm);
  return s;
}

// The scene named `name` of bench_scenes(); throws std::invalid_argument listing the names.
BenchScene find_bench_scene(std::string_view name) {
  std::string names;
  for (BenchScene& s : bench_scenes()) {
    if (s.name == name) return s;
    names += (names.empty() ? "" : ", ") + s.name;
  }
  throw std::invalid_argument("unknown bench scene '" + std::string(name) + "' (known: " + names + ")");
}

// Generates one object's mesh with clshade's shape generator.
Mesh make_bench_mesh(const MeshSpec& m) {
  switch (m.shape) {
    case Shape::blob: return make_blob(m.size_a, m.div_a, m.div_b);
    case Shape::torus: return make_torus(m.size_a, m.size_b, m.div_a, m.div_b);
    case Shape::plane: return make_plane(m.size_a, m.size_b, m.div_a, m.div_b);
  }
  throw std::logic_error("make_bench_mesh: bad shape");
}

// The contract Scene for `b`: meshes generated and resolved, one camera (or turntable_frames
// cameras, batch = true), lights and materials copied, outputs rgba + z in float.
// The turntable's camera i: eye0 orbited about +y through target by 360 * i / frames degrees.
glm::dvec3 orbit_eye(const CameraSpec& c, int i, int frames) {
  const glm::dvec3 eye0(c.eye[0], c.eye[1], c.eye[2]), target(c.target[0], c.target[1], c.target[2]);
  const double a = 2.0 * std::numbers::pi * i / frames;  // orbit angle about +y through target
  const glm::dvec3 r = eye0 - target;
  return target + glm::dvec3(std::cos(a) * r.x + std::sin(a) * r.z, r.y, -std::sin(a) * r.x + std::cos(a) * r.z);
}

std::string bench_scene_json(const BenchScene& b) {
  std::string j;
  char buf[256];
  auto num = [&](double v) {
    std::snprintf(buf, sizeof buf, "%.17g", v);
    return std::string(buf);
  };
  auto vec = [&](const auto* v, int n) {
    std::string s = "[";
    for (int i = 0; i < n; ++i) s += (i ? ", " : "") + num(double(v[i]));
    return s + "]";
  };
  j += "{\n  \"width\": " + std::to_string(b.width) + ", \"height\": " + std::to_string(b.height) + ",\n";
  j += "  \"ambient\": " + vec(b.ambient, 3) + ",\n";
  for (const auto& [name, mode] : {std::pair<const char*, ShadingMode>{"phong", ShadingMode::phong},
                                   {"blinn_phong", ShadingMode::blinn_phong}, {"gouraud", ShadingMode::gouraud},
                                   {"flat", ShadingMode::flat}})
    if (mode == b.shading) j += std::string("  \"shading\": \"") + name + "\",\n";
  j += "  \"cameras\": [\n";
  const CameraSpec& c = b.camera;
  for (int i = 0; i < b.frame_count(); ++i) {
    const glm::dvec3 e = orbit_eye(c, i, b.frame_count());
    const double eye[3] = {e.x, e.y, e.z};
    j += "    {\"eye\": " + vec(eye, 3) + ", \"target\": " + vec(c.target, 3) + ", \"up\": " + vec(c.up, 3) +
         ", \"projection\": \"perspective\", \"fovy\": " + num(c.fovy) + ", \"near\": " + num(c.near) +
         ", \"far\": " + num(c.far) + "}" + (i + 1 < b.frame_count() ? ",\n" : "\n");
  }
  j += "  ],\n  \"lights\": [\n";
  for (std::size_t i = 0; i < b.lights.size(); ++i) {
    const LightSpec& l = b.lights[i];
    j += std::string("    {\"type\": \"") + light_type_name(l.type) + "\", \"color\": " + vec(l.color, 3) +
         ", \"intensity\": " + num(l.intensity);
    if (l.type != LightType::directional)
      j += ", \"position\": " + vec(l.position, 3) + ", \"attenuation\": " + vec(l.attenuation, 3);
    if (l.type == LightType::directional || l.type == LightType::spot) j += ", \"direction\": " + vec(l.direction, 3);
    if (l.type == LightType::spot) j += ", \"exponent\": " + num(l.exponent) + ", \"cutoff\": " + num(l.cutoff);
    if (l.type == LightType::area)
      j += ", \"u\": " + vec(l.u, 3) + ", \"v\": " + vec(l.v, 3) + ", \"samples\": " + std::to_string(l.samples);
    j += std::string("}") + (i + 1 < b.lights.size() ? ",\n" : "\n");
  }
  j += "  ],\n  \"materials\": {\n";
  for (std::size_t i = 0; i < b.materials.size(); ++i) {
    const MaterialSpec& m = b.materials[i];
    j += std::string("    \"") + m.name + "\": {\"ka\": " + vec(m.ka, 3) + ", \"kd\": " + vec(m.kd, 3) +
         ", \"ks\": " + vec(m.ks, 3) + ", \"shininess\": " + num(m.shininess) + "}" +
         (i + 1 < b.materials.size() ? ",\n" : "\n");
  }
  j += "  },\n  \"objects\": [\n";
  for (std::size_t i = 0; i < b.objects.size(); ++i) {
    const MeshSpec& m = b.objects[i];
    j += "    {\"mesh\": \"part:obj" + std::to_string(i) + "\", \"material\": \"" + m.material +
         "\", \"translation\": " + vec(m.translation, 3) + "}" + (i + 1 < b.objects.size() ? ",\n" : "\n");
  }
  j += "  ],\n  \"outputs\": {\"channels\": [\"rgba\", \"z\"], \"pixel_type\": \"float\", \"compression\": "
       "\"zip\"}\n}\n";
  return j;
}

Scene build_bench_scene(const BenchScene& b) {
  auto v3 = [](const float a[3]) { return glm::dvec3(a[0], a[1], a[2]); };
  Scene s;
  s.width = b.width;
  s.height = b.height;
  s.ambient = v3(b.ambient);
  s.shading = b.shading;
  s.materials["default"] = Material{};
  for (const MaterialSpec& ms : b.materials) {
    Material m;
    m.ka = v3(ms.ka);
    m.kd = v3(ms.kd);
    m.ks = v3(ms.ks);
    m.shininess = ms.shininess;
    s.materials[ms.name] = m;
  }
  for (const MeshSpec& ms : b.objects)
    s.objects.push_back(object(share(make_bench_mesh(ms)), ms.material,
                               translate(ms.translation[0], ms.translation[1], ms.translation[2])));
  for (const LightSpec& ls : b.lights) {
    Light l;
    l.type = ls.type;
    l.position = v3(ls.position);
    l.direction = v3(ls.direction);
    l.color = v3(ls.color);
    l.intensity = ls.intensity;
    l.attenuation = v3(ls.attenuation);
    l.exponent = ls.exponent;
    l.cutoff = ls.cutoff;
    l.u = v3(ls.u);
    l.v = v3(ls.v);
    l.samples = ls.samples;
    s.lights.push_back(l);
  }
  const CameraSpec& c = b.camera;
  const glm::dvec3 target = v3(c.target), up = v3(c.up);
  const Projection proj = perspective_projection(c.fovy, static_cast<double>(b.width) / static_cast<double>(b.height),
                                                 c.near, c.far);
  const int frames = b.frame_count();
  for (int i = 0; i < frames; ++i) s.cameras.push_back(look_camera(orbit_eye(c, i, frames), target, proj, up));
  s.batch = c.turntable_frames > 0;
  s.outputs.channels = {OutputChannel::rgba, OutputChannel::z};
  s.outputs.pixel_type = PixelType::float32;
  return s;
}

}  // namespace clshade::scenarios
