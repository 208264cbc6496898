// The scenario catalogue (render/scenarios/scenarios.h): scene builders, the kernel-vs-reference
// scenarios, the seeded random scenes and the worker's warm-up scene.
#include "render/scenarios/scenarios.h"

#include <cmath>
#include <map>
#include <random>
#include <stdexcept>

#include <glm/gtc/matrix_transform.hpp>

#include "render/scene/projection.h"

namespace clshade::scenarios {

// A mesh from positions and indices (smooth normals computed).
std::shared_ptr<const Mesh> make_mesh(std::vector<float> positions, std::vector<std::uint32_t> indices) {
  Mesh m;
  m.positions = std::move(positions);
  m.indices = std::move(indices);
  compute_smooth_normals(m);
  return std::make_shared<const Mesh>(std::move(m));
}

std::shared_ptr<const Mesh> share(Mesh m) { return std::make_shared<const Mesh>(std::move(m)); }

// 64 triangles around the centre (16, 16), radius 40, in pixel coordinates: a disc covering a 32x32 view.
std::shared_ptr<const Mesh> fan_mesh() {
  std::vector<float> pos{16, 16, 0};
  std::vector<std::uint32_t> idx;
  const int n = 64;
  for (int i = 0; i < n; ++i) {
    const double a = 2 * 3.14159265358979 * i / n;
    pos.insert(pos.end(), {float(16 + 40 * std::cos(a)), float(16 + 40 * std::sin(a)), 0});
    idx.insert(idx.end(), {0u, std::uint32_t(1 + i), std::uint32_t(1 + (i + 1) % n)});
  }
  return make_mesh(pos, idx);
}

Object object(std::shared_ptr<const Mesh> mesh, const std::string& material, glm::dmat4 model) {
  Object o;
  o.mesh.kind = MeshRef::Kind::inline_mesh;
  o.mesh.mesh = std::move(mesh);
  o.material = material;
  o.model = model;
  return o;
}

glm::dmat4 translate(double x, double y, double z) {
  glm::dmat4 m(1.0);
  m[3] = glm::dvec4(x, y, z, 1.0);
  return m;
}

Camera look_camera(glm::dvec3 eye, glm::dvec3 target, Projection p, glm::dvec3 up) {
  Camera c;
  c.eye = eye;
  c.view = look_at(eye, target, up);
  c.projection = p;
  return c;
}

Projection perspective_projection(double fovy, double aspect, double near, double far) {
  Projection p;
  p.kind = ProjectionKind::perspective;
  p.fovy = fovy;
  p.aspect = aspect;
  p.near = near;
  p.far = far;
  return p;
}

// Identity view, glOrtho(0, w, 0, h, -1, 1): world (x, y) lands at window (x, h - y) exactly for
// power-of-two sizes.
Camera pixel_camera(int w, int h) {
  Camera c;
  c.eye = glm::dvec3(0.0);
  c.view = glm::dmat4(1.0);
  c.projection.kind = ProjectionKind::orthographic;
  c.projection.left = 0, c.projection.right = w, c.projection.bottom = 0, c.projection.top = h;
  c.projection.near = -1, c.projection.far = 1;
  return c;
}

Light point_light(glm::dvec3 pos, double intensity) {
  Light l;
  l.type = LightType::point;
  l.position = pos;
  l.intensity = intensity;
  l.attenuation = {1.0, 0.0, 0.05};
  return l;
}

// Every output channel in float, a grey-blue background, one point light, the default material.
Scene base_scene(int w, int h) {
  Scene s;
  s.width = w;
  s.height = h;
  s.background = {0.1, 0.2, 0.3, 0.0};
  s.ambient = {0.1, 0.1, 0.1};
  s.materials["default"] = Material{};
  s.lights.push_back(point_light({2, 3, 4}, 3.0));
  s.outputs.channels = {OutputChannel::rgba,   OutputChannel::z,  OutputChannel::n, OutputChannel::p,
                        OutputChannel::albedo, OutputChannel::id, OutputChannel::uv};
  s.outputs.pixel_type = PixelType::float32;
  return s;
}

// A sphere in front of a default perspective camera.
Scene sphere_scene(int w, int h, int segments, int rings) {
  Scene s = base_scene(w, h);
  s.objects.push_back(object(share(make_uv_sphere(1.0f, segments, rings))));
  s.cameras.push_back(look_camera({0.3, 0.4, 3.2}, {0, 0, 0}, perspective_projection(45, double(w) / h)));
  return s;
}


Mesh with_planar_uvs(Mesh m, float su, float sv, float ou, float ov) {
  m.uvs.resize(2 * m.vertex_count());
  for (std::size_t v = 0; v < m.vertex_count(); ++v) {
    const float x = m.positions[3 * v], y = m.positions[3 * v + 1], z = m.positions[3 * v + 2];
    m.uvs[2 * v] = su * (x + 0.3f * z) + ou;
    m.uvs[2 * v + 1] = sv * (0.2f * x - y) + ov;
  }
  return m;
}

std::shared_ptr<const Texture> test_texture(int w, int h, int cells, Sampler sampler, std::uint32_t seed) {
  DecodedImage img;
  img.width = w;
  img.height = h;
  img.channels = 3;
  img.bits = 8;
  img.samples.resize(std::size_t(w) * std::size_t(h) * 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const bool odd = ((x * cells / w) + (y * cells / h) + int(seed)) % 2 != 0;
      const std::size_t at = 3 * (std::size_t(y) * std::size_t(w) + std::size_t(x));
      img.samples[at] = std::uint16_t(odd ? 230 : 30 + (200 * x) / w);
      img.samples[at + 1] = std::uint16_t(odd ? 40 + (180 * y) / h : 200);
      img.samples[at + 2] = std::uint16_t((seed * 37 + 60 + (150 * (x + y)) / (w + h)) % 256);
    }
  Limits limits;
  limits.max_texture_side = 1 << 14;
  limits.max_scene_texels = 1ull << 30;
  return std::make_shared<const Texture>(make_texture(img, ColorSpace::srgb, sampler, limits));
}

Scene textured_twin(const Scene& s, int side) {
  Scene t = s;
  const std::shared_ptr<const Texture> tex = test_texture(side, side, 32, Sampler{});
  std::map<const Mesh*, std::shared_ptr<const Mesh>> done;  // a mesh shared by objects stays shared
  for (Object& o : t.objects) {
    auto& m = done[o.mesh.mesh.get()];
    if (!m) m = share(with_planar_uvs(*o.mesh.mesh, 0.5f, 0.5f));
    o.mesh.mesh = m;
  }
  for (auto& [name, m] : t.materials) m.kd_texture = textured_material(m.kd, tex).kd_texture;  // the rest kept
  return t;
}

Material textured_material(glm::dvec3 kd, std::shared_ptr<const Texture> texture, TextureTransform transform) {
  Material m;
  m.kd = kd;
  TextureBinding b;
  b.image.kind = TextureRef::Kind::inline_texture;
  b.sampler = texture->sampler;
  b.color_space = texture->color_space;
  b.image.texture = std::move(texture);
  b.transform = transform;
  m.kd_texture = b;
  return m;
}

// `m` with a vertex colour per vertex, a smooth function of its position (each channel in [0.1, 1]).
Mesh with_vertex_colors(Mesh m) {
  m.colors.resize(m.positions.size());
  for (std::size_t v = 0; v < m.vertex_count(); ++v)
    for (std::size_t c = 0; c < 3; ++c) {
      const double x = m.positions[3 * v + c], y = m.positions[3 * v + (c + 1) % 3];
      m.colors[3 * v + c] = static_cast<float>(0.55 + 0.45 * std::sin(2.0 * x + 1.3 * y + double(c)));
    }
  return m;
}

Material material(glm::dvec3 kd, double shininess, bool double_sided) {
  Material m;
  m.kd = kd;
  m.shininess = shininess;
  m.double_sided = double_sided;
  return m;
}

// A random scene for the seeded sweep: random spheres/tori/boxes/triangle soups, camera, lights.
Scene random_scene(std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  auto uni = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  auto pick = [&](int n) { return int(std::uniform_int_distribution<int>(0, n - 1)(rng)); };
  const int w = 8 + pick(120), h = 8 + pick(90);
  Scene s = base_scene(w, h);
  s.lights.clear();
  s.shading = static_cast<ShadingMode>(pick(4));
  s.materials["shiny"] = material({0.2, 0.5, 0.8}, uni(0, 200), pick(2) == 1);
  s.materials["matte"] = material({0.8, 0.6, 0.3}, 0, pick(2) == 1);
  const int nobj = 1 + pick(4);
  for (int i = 0; i < nobj; ++i) {
    const glm::dmat4 at = translate(uni(-1.5, 1.5), uni(-1, 1), uni(-1.5, 1.5));
    const std::string mat = pick(3) == 0 ? "default" : (pick(2) ? "shiny" : "matte");
    switch (pick(4)) {
      case 0:
        s.objects.push_back(object(share(make_uv_sphere(float(uni(0.2, 1.2)), 3 + pick(30), 2 + pick(20))), mat, at));
        break;
      case 1:
        s.objects.push_back(object(
            share(make_torus(float(uni(0.5, 1.2)), float(uni(0.1, 0.4)), 3 + pick(40), 3 + pick(20))), mat, at));
        break;
      case 2:
        s.objects.push_back(
            object(share(make_box(float(uni(0.2, 2)), float(uni(0.2, 2)), float(uni(0.2, 2)))), mat, at));
        break;
      default: {
        std::vector<float> pos;
        std::vector<std::uint32_t> idx;
        const int n = 1 + pick(60);
        for (int t = 0; t < 3 * n; ++t) {
          for (int c = 0; c < 3; ++c) pos.push_back(float(uni(-2.5, 2.5)));
          idx.push_back(std::uint32_t(t));
        }
        s.objects.push_back(object(make_mesh(pos, idx), mat));
      }
    }
  }
  const int nl = pick(6);
  for (int i = 0; i < nl; ++i) {
    Light l;
    l.type = static_cast<LightType>(pick(4));
    l.position = {uni(-4, 4), uni(-1, 5), uni(-4, 4)};
    l.direction = glm::normalize(glm::dvec3(uni(-1, 1), uni(-1, -0.1), uni(-1, 1)));
    l.color = {uni(0.2, 1), uni(0.2, 1), uni(0.2, 1)};
    l.intensity = uni(0.5, 5);
    l.attenuation = {1.0, uni(0, 0.3), uni(0, 0.2)};
    l.exponent = pick(2) ? uni(0, 40) : 0.0;
    l.cutoff = uni(5, 90);
    l.u = {uni(0.2, 2), 0, uni(-0.5, 0.5)};
    l.v = {uni(-0.5, 0.5), 0, uni(0.2, 2)};
    l.samples = 1 + pick(4);
    s.lights.push_back(l);
  }
  s.ambient = {uni(0, 0.2), uni(0, 0.2), uni(0, 0.2)};
  const double dist = uni(1.5, 8);
  const double az = uni(0, 6.283), el = uni(-1.2, 1.2);
  const glm::dvec3 eye(dist * std::cos(el) * std::cos(az), dist * std::sin(el), dist * std::cos(el) * std::sin(az));
  Projection p = perspective_projection(uni(20, 110), double(w) / h, uni(0.05, 1.5), uni(5, 50));
  if (pick(4) == 0) {
    p.kind = ProjectionKind::orthographic;
    p.left = -2.5, p.right = 2.5, p.bottom = -2, p.top = 2, p.near = 0.1, p.far = 20;
  }
  s.cameras.push_back(look_camera(eye, {uni(-0.5, 0.5), uni(-0.5, 0.5), uni(-0.5, 0.5)}, p));
  return s;
}

std::vector<Scenario> test_scenarios() {
  std::vector<Scenario> out;
  auto add = [&](std::string name, std::function<Scene()> build, long long covered = -1, long long covered_min = -1) {
    Scenario sc;
    sc.name = std::move(name);
    sc.build = std::move(build);
    sc.expect_covered = covered;
    sc.expect_covered_min = covered_min;
    // Textured scenes: trilinear blends by an LOD from log2, which OpenCL C may round differently in
    // its last bits (recipe 11.3), so their albedo is compared within 1e-6 abs or rel, not exactly.
    if (sc.name.rfind("textured_", 0) == 0) sc.tolerances.albedo = {1e-6, 1e-6};
    out.push_back(std::move(sc));
  };

  add("single_triangle", [] {
    Scene s = base_scene(64, 48);
    s.objects.push_back(object(make_mesh({-1, -1, 0, 1.2f, -0.8f, 0, 0.1f, 1.1f, 0}, {0, 1, 2})));
    s.cameras.push_back(look_camera({0, 0, 3}, {0, 0, 0}, perspective_projection(60, 64.0 / 48)));
    return s;
  }, -1, 1);

  // Two triangles sharing the diagonal of a quad wider than the view: every pixel exactly once.
  add("shared_edge_quad", [] {
    Scene s = base_scene(40, 30);
    s.objects.push_back(object(make_mesh({-5, -5, 0, 5, -5, 0, 5, 5, 0, -5, 5, 0}, {0, 1, 2, 0, 2, 3})));
    s.cameras.push_back(look_camera({0.1, 0.2, 3}, {0.1, 0.2, 0}, perspective_projection(60, 40.0 / 30)));
    return s;
  }, 40 * 30);

  // 64 triangles around a centre (a disc covering the view), in pixel coordinates.
  add("fan", [] {
    Scene s = base_scene(32, 32);
    s.objects.push_back(object(fan_mesh()));
    s.cameras.push_back(pixel_camera(32, 32));
    return s;
  }, 32 * 32);

  // A square [1.5, 10.5]^2 split along its diagonal, every edge through pixel centres: the top-left
  // rule gives exactly the 9 x 9 pixels with centres in [1.5, 10.5).
  add("pixel_centre_edges", [] {
    Scene s = base_scene(16, 16);
    auto wy = [](float y) { return 16.0f - y; };  // window y -> world y
    s.objects.push_back(object(make_mesh(
        {1.5f, wy(1.5f), 0, 1.5f, wy(10.5f), 0, 10.5f, wy(10.5f), 0, 10.5f, wy(1.5f), 0}, {0, 1, 2, 0, 2, 3})));
    s.cameras.push_back(pixel_camera(16, 16));
    return s;
  }, 81);

  // Triangles far smaller than a pixel, most covering no pixel centre.
  add("subpixel_triangles", [] {
    Scene s = base_scene(32, 24);
    std::vector<float> pos;
    std::vector<std::uint32_t> idx;
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    for (int i = 0; i < 800; ++i) {
      const float x = 32 * u(rng), y = 24 * u(rng), d = 0.2f + 0.5f * u(rng);
      pos.insert(pos.end(), {x, y, 0, x + d, y, 0, x, y + d, 0});
      const std::uint32_t b = std::uint32_t(3 * i);
      idx.insert(idx.end(), {b, b + 1, b + 2});
    }
    s.objects.push_back(object(make_mesh(pos, idx)));
    Camera c = pixel_camera(32, 32);
    c.projection.top = 24;
    s.cameras.push_back(c);
    return s;
  }, -1, 1);

  // One triangle much larger than the view (guard-band clipping), covering every pixel.
  add("full_screen_triangle", [] {
    Scene s = base_scene(48, 32);
    s.objects.push_back(object(make_mesh({-1e4f, -1e4f, -1, 1e4f, -1e4f, -1, 0, 1e4f, -1}, {0, 1, 2})));
    s.cameras.push_back(look_camera({0, 0, 1}, {0, 0, -1}, perspective_projection(70, 1.5)));
    return s;
  }, 48 * 32);

  // A ground plane reaching behind the camera (near-plane clipping, fan triangles).
  add("near_plane_crossing", [] {
    Scene s = base_scene(64, 48);
    s.objects.push_back(object(make_mesh({-3, -1, 5, 3, -1, 5, 0, 0.5f, -6}, {0, 1, 2})));
    s.objects.push_back(object(share(make_plane(20, 20, 4, 4)), "default", translate(0, -1.5, 0)));
    s.cameras.push_back(look_camera({0, 0, 2}, {0, -0.3, 0}, perspective_projection(60, 64.0 / 48, 0.5, 50)));
    return s;
  }, -1, 1);

  // Thousands of random triangles around the eye: most cross the near plane, more than the clip
  // room reserved at start-up (the renderer grows it and redoes the frame).
  add("clip_heavy", [] {
    Scene s = base_scene(64, 48);
    s.materials["two"] = material({0.5, 0.6, 0.7}, 10, true);
    std::vector<float> pos;
    std::vector<std::uint32_t> idx;
    std::mt19937 rng(11);
    std::uniform_real_distribution<float> u(-3.0f, 3.0f);
    for (int i = 0; i < 3000; ++i) {
      for (int k = 0; k < 3; ++k) pos.insert(pos.end(), {u(rng), u(rng), 2.0f + u(rng)});
      idx.insert(idx.end(), {std::uint32_t(3 * i), std::uint32_t(3 * i + 1), std::uint32_t(3 * i + 2)});
    }
    s.objects.push_back(object(make_mesh(pos, idx), "two"));
    s.cameras.push_back(look_camera({0, 0, 2}, {0, 0, 0}, perspective_projection(70, 64.0 / 48, 0.2, 30)));
    return s;
  }, -1, 1);

  add("behind_eye", [] {
    Scene s = base_scene(32, 32);
    s.objects.push_back(object(share(make_uv_sphere(1, 12, 8)), "default", translate(0, 0, 6)));
    s.objects.push_back(object(make_mesh({-1, -1, 4, 1, -1, 4, 0, 1, 4}, {0, 1, 2})));
    s.cameras.push_back(look_camera({0, 0, 3}, {0, 0, 0}, perspective_projection(60, 1)));
    return s;
  }, 0);

  // A plane seen from below: every triangle is a back face.
  for (bool ds : {false, true}) {
    add(ds ? "back_faces_double_sided" : "back_faces_culled", [ds] {
      Scene s = base_scene(40, 40);
      s.materials["two"] = material({0.6, 0.3, 0.2}, 16, ds);
      s.objects.push_back(object(share(make_plane(4, 4, 3, 3)), "two"));
      s.lights.push_back(point_light({0, -3, 0}, 4));
      s.cameras.push_back(look_camera({0.2, -2.5, 0.3}, {0, 0, 0}, perspective_projection(60, 1), {0, 0, 1}));
      return s;
    }, ds ? -1 : 0, ds ? 100 : -1);
  }

  for (ProjectionKind k : {ProjectionKind::perspective, ProjectionKind::frustum, ProjectionKind::orthographic,
                           ProjectionKind::angles}) {
    add(std::string("projection_") + projection_kind_name(k), [k] {
      Scene s = sphere_scene(48, 36);
      s.objects.push_back(object(share(make_plane(6, 6, 2, 2)), "default", translate(0, -1, 0)));
      Projection& p = s.cameras[0].projection;
      p.kind = k;
      p.left = -0.08, p.right = 0.05, p.bottom = -0.04, p.top = 0.05, p.near = 0.1, p.far = 20;
      if (k == ProjectionKind::orthographic) p.left = -2, p.right = 1.8, p.bottom = -1.4, p.top = 1.5;
      p.width_angle = 70, p.height_angle = 55;
      return s;
    }, -1, 1);
  }

  for (ShadingMode m : {ShadingMode::phong, ShadingMode::blinn_phong, ShadingMode::gouraud, ShadingMode::flat}) {
    add(std::string("shading_") + shading_mode_name(m), [m] {
      Scene s = sphere_scene(64, 48, 24, 12);
      s.shading = m;
      s.materials["default"].shininess = 20;
      s.lights.push_back(point_light({-3, 1, 2}, 2));
      return s;
    }, -1, 1);
  }

  auto light_scene = [](std::vector<Light> lights) {
    Scene s = sphere_scene(56, 40);
    s.objects.push_back(object(share(make_plane(8, 8, 3, 3)), "default", translate(0, -1, 0)));
    s.lights = std::move(lights);
    return s;
  };
  Light pl = point_light({1.5, 2.5, 2}, 4);
  Light dl;
  dl.type = LightType::directional;
  dl.direction = {-0.4, -1, -0.3};
  dl.color = {0.9, 0.8, 0.7};
  Light sl;
  sl.type = LightType::spot;
  sl.position = {-1, 3, 1};
  sl.direction = {0.3, -1, -0.2};
  sl.exponent = 12;
  sl.cutoff = 30;
  sl.intensity = 6;
  sl.attenuation = {1, 0.1, 0};
  Light al;
  al.type = LightType::area;
  al.position = {0, 3, 0.5};
  al.u = {1.5, 0, 0};
  al.v = {0, 0, 1.5};  // u x v = -y: emits down
  al.samples = 3;
  al.intensity = 8;
  add("light_point", [=] { return light_scene({pl}); }, -1, 1);
  add("light_directional", [=] { return light_scene({dl}); }, -1, 1);
  add("light_spot", [=] { return light_scene({sl}); }, -1, 1);
  add("light_area", [=] { return light_scene({al}); }, -1, 1);
  add("lights_mixed", [=] { return light_scene({pl, dl, sl, al}); }, -1, 1);
  add("lights_many", [=] {
    std::vector<Light> ls;
    for (int i = 0; i < 40; ++i) {
      Light l = i % 4 == 0 ? dl : (i % 4 == 1 ? pl : (i % 4 == 2 ? sl : al));
      l.position += glm::dvec3(0.1 * i, 0, -0.05 * i);
      l.intensity *= 0.1;
      l.samples = 1 + i % 3;
      ls.push_back(l);
    }
    return light_scene(ls);
  }, -1, 1);
  add("no_lights", [=] { return light_scene({}); }, -1, 1);

  // Two coplanar copies of one triangle in two objects: equal depth, the lower index (object 0) wins.
  add("coplanar_tie", [] {
    Scene s = base_scene(24, 24);
    auto tri = make_mesh({-2, -2, 0, 2, -2, 0, 0, 2, 0}, {0, 1, 2});
    s.materials["red"] = material({0.9, 0.1, 0.1});
    s.objects.push_back(object(tri, "red"));
    s.objects.push_back(object(tri));
    s.cameras.push_back(look_camera({0, 0, 3}, {0, 0, 0}, perspective_projection(60, 1)));
    return s;
  }, -1, 1);

  add("empty_scene", [] {
    Scene s = base_scene(20, 10);
    s.objects.push_back(object(share(Mesh{})));
    s.cameras.push_back(look_camera({0, 0, 3}, {0, 0, 0}, perspective_projection(60, 2)));
    return s;
  }, 0);

  add("image_1x1", [] { return sphere_scene(1, 1); }, 1);
  add("image_37x23", [] { return sphere_scene(37, 23); }, -1, 1);
  add("image_odd_wide", [] { return sphere_scene(301, 7); }, -1, 1);

  add("batch_cameras", [] {
    Scene s = base_scene(40, 30);
    s.objects.push_back(object(share(make_torus(1, 0.35f, 40, 20))));
    s.objects.push_back(object(share(make_box(0.5f, 0.5f, 0.5f)), "default", translate(0.2, 0.1, 0)));
    for (int i = 0; i < 5; ++i) {
      const double a = 1.3 * i;
      s.cameras.push_back(look_camera({3 * std::cos(a), 1.0 + 0.3 * i, 3 * std::sin(a)}, {0, 0, 0},
                                      perspective_projection(50, 40.0 / 30)));
    }
    s.batch = true;
    return s;
  }, -1, 1);

  add("many_tiles_sphere", [] { return sphere_scene(200, 150, 96, 48); }, -1, 1000);

  // Vertex colours (issue 13): a coloured sphere next to an uncoloured box sharing its material
  // (mixed lanes: kd * colour and kd * 1), in every shading mode; a coloured quad crossing the near
  // plane (clipping carries the colours); many small coloured triangles (resolve by pixel).
  for (ShadingMode m : {ShadingMode::phong, ShadingMode::gouraud, ShadingMode::flat}) {
    add(std::string("vertex_colors_") + shading_mode_name(m), [m] {
      Scene s = sphere_scene(64, 48, 24, 12);
      s.shading = m;
      s.objects[0].mesh.mesh = share(with_vertex_colors(*s.objects[0].mesh.mesh));
      s.objects.push_back(object(share(make_box(0.8f, 0.8f, 0.8f)), "default", translate(0.9, -0.6, 0.4)));
      s.lights.push_back(point_light({-3, 1, 2}, 2));
      return s;
    }, -1, 1);
  }
  add("vertex_colors_near_clip", [] {
    Scene s = base_scene(48, 40);
    s.objects.push_back(object(share(with_vertex_colors(make_plane(12, 12, 3, 3))), "default", translate(0, -0.5, 0)));
    s.cameras.push_back(look_camera({0, 0.2, 1.0}, {0, -0.3, -2}, perspective_projection(70, 48.0 / 40, 0.5, 50)));
    return s;
  }, -1, 1);
  add("vertex_colors_small_triangles", [] {
    Scene s = base_scene(64, 64);
    s.objects.push_back(object(share(with_vertex_colors(make_uv_sphere(1.0f, 160, 80)))));
    s.cameras.push_back(look_camera({0.2, 0.3, 3.4}, {0, 0, 0}, perspective_projection(45, 1)));
    return s;
  }, -1, 1);

  // Textures (issue 13, recipe 11): a receding checker floor (trilinear minification), the wrap modes
  // and filters side by side, 64 textures, a 4096x4096 one, NPOT sizes, UVs near 1e6, degenerate UV
  // triangles, with clipping, vertex colours, small triangles (resolve by pixel) and samples 4.
  auto sampler = [](WrapMode s, WrapMode t, TextureFilter f) {
    Sampler x;
    x.wrap_s = s;
    x.wrap_t = t;
    x.filter = f;
    return x;
  };
  add("textured_floor_trilinear", [] {
    Scene s = base_scene(64, 48);
    s.materials["floor"] = textured_material({0.9, 0.9, 0.9}, test_texture(256, 256, 8, Sampler{}));
    s.objects.push_back(object(share(with_planar_uvs(make_plane(40, 40, 4, 4), 0.25f, 0.25f)), "floor",
                               translate(0, -1, -15)));
    s.cameras.push_back(look_camera({0, 0.5, 4}, {0, -0.6, -10}, perspective_projection(60, 64.0 / 48, 0.5, 100)));
    return s;
  }, -1, 1);
  add("textured_wrap_modes", [sampler] {
    Scene s = base_scene(96, 40);
    const WrapMode modes[] = {WrapMode::repeat, WrapMode::clamp, WrapMode::mirrored_repeat};
    const TextureFilter filters[] = {TextureFilter::nearest, TextureFilter::bilinear, TextureFilter::trilinear};
    for (int i = 0; i < 3; ++i) {
      const std::string name = std::string("wrap_") + wrap_mode_name(modes[i]);
      s.materials[name] = textured_material({1, 1, 1}, test_texture(8, 8, 4, sampler(modes[i], modes[(i + 1) % 3], filters[i])));
      Mesh quad = with_planar_uvs(make_box(0.9f, 0.9f, 0.9f), 1.7f, 1.9f, -0.4f, -0.6f);  // UVs in about [-1.2, 1.3]
      s.objects.push_back(object(share(std::move(quad)), name, translate(-1.1 + 1.1 * i, 0, 0)));
    }
    s.cameras.push_back(look_camera({0.3, 0.6, 2.6}, {0, 0, 0}, perspective_projection(45, 96.0 / 40)));
    return s;
  }, -1, 1);
  // Trilinear with one wrap mode on both axes (kernels/texture.cl compiles repeat and clamp on their own)
  // and a fourth box whose uvs are near (3e9, -1.2e7), repeat x mirrored: |u| >= 2^31 (every float
  // there an integer, reduced to 0; an int conversion would overflow) and |v| in [2^23, 2^24) (an
  // integer, v * 0.5 not always, so v reduces to 0 or 1).
  add("textured_wrap_pairs_trilinear", [sampler] {
    Scene s = base_scene(96, 32);
    const WrapMode modes[] = {WrapMode::repeat, WrapMode::clamp, WrapMode::mirrored_repeat, WrapMode::repeat};
    const WrapMode modes_t[] = {WrapMode::repeat, WrapMode::clamp, WrapMode::mirrored_repeat, WrapMode::mirrored_repeat};
    const float ou[] = {-0.4f, -0.4f, -0.4f, 3e9f}, ov[] = {-0.6f, -0.6f, -0.6f, -1.2e7f};
    for (int i = 0; i < 4; ++i) {
      const std::string name = "pair_" + std::to_string(i);
      s.materials[name] = textured_material({1, 1, 1}, test_texture(16, 8, 4, sampler(modes[i], modes_t[i], TextureFilter::trilinear)));
      Mesh box = with_planar_uvs(make_box(0.8f, 0.8f, 0.8f), 1.7f, 1.9f, ou[i], ov[i]);  // UVs in about [-1.2, 1.3] + o
      s.objects.push_back(object(share(std::move(box)), name, translate(-1.5 + 1.0 * i, 0, 0)));
    }
    s.cameras.push_back(look_camera({0.3, 0.6, 3.0}, {0, 0, 0}, perspective_projection(45, 96.0 / 32)));
    return s;
  }, -1, 1);
  // Materials of a mesh (docs/scene.md): a rotated box whose faces cycle through three of its own
  // materials (one textured), a vertex-coloured sphere in two (by triangle parity: neighbours differ,
  // so a resolve-by-pixel tile mixes them), and the box again with a scene "material" overriding its
  // own. One id per object either way.
  add("textured_mesh_materials", [sampler] {
    Scene s = base_scene(80, 60);
    Mesh box = with_planar_uvs(make_box(1, 1, 1), 1.3f, 1.1f);
    box.materials.resize(3);
    box.materials[0].kd[1] = box.materials[0].kd[2] = 0.2f;
    box.materials[1].kd[0] = 0.6f;
    box.materials[1].kd_texture = test_texture(16, 12, 4, sampler(WrapMode::repeat, WrapMode::clamp, TextureFilter::bilinear));
    box.materials[2].kd[0] = box.materials[2].kd[1] = 0.3f;
    for (std::size_t t = 0; t < box.triangle_count(); ++t) box.triangle_materials.push_back(std::uint32_t((t / 2) % 3));
    const auto box_mesh = share(std::move(box));
    glm::dmat4 turn = glm::rotate(glm::dmat4(1.0), 0.6, glm::dvec3(0.3, 1, 0.2));
    s.objects.push_back(object(box_mesh, "default", translate(-0.9, 0.1, 0) * turn));
    Mesh ball = with_vertex_colors(make_uv_sphere(0.6f, 24, 12));
    ball.materials.resize(2);
    ball.materials[1].kd[0] = 0.2f;
    ball.materials[1].kd[2] = 0.4f;
    for (std::size_t t = 0; t < ball.triangle_count(); ++t) ball.triangle_materials.push_back(std::uint32_t(t % 2));
    s.objects.push_back(object(share(std::move(ball)), "default", translate(0.5, -0.3, 0.3)));
    s.objects.push_back(object(box_mesh, "override", translate(1.4, 0.6, -1) * turn));
    s.objects.back().material_given = true;
    s.materials["override"] = material({0.1, 0.8, 0.3});
    s.cameras.push_back(look_camera({0.2, 0.4, 4}, {0.2, 0, 0}, perspective_projection(50, 80.0 / 60)));
    return s;
  }, -1, 1);
  // A mesh's own Phong terms (docs/scene.md, "Which material an object uses", per field): a rotated
  // box whose faces cycle through a shiny material (Ks / Ns as an MTL gives them), an emissive one
  // (Ke, glTF emissiveFactor) and one with kd only (the rest "default"'s), and a sphere in two by
  // triangle parity, one with its own ka, ks and shininess. Not in the relight sweep's
  // relight-equals-render check: a G-buffer keeps per-pixel kd only.
  add("phong_mesh_materials", [] {
    Scene s = base_scene(64, 48);
    s.ambient = {0.3, 0.3, 0.3};
    Mesh box = make_box(1, 1, 1);
    box.materials.resize(3);
    box.materials[0].kd[1] = box.materials[0].kd[2] = 0.1f;
    box.materials[0].ks = MeshMaterial::Rgb{0.9f, 0.9f, 0.8f};
    box.materials[0].shininess = 12.0f;
    box.materials[1].kd[0] = box.materials[1].kd[1] = 0.05f;
    box.materials[1].emission = MeshMaterial::Rgb{0.0f, 0.1f, 0.6f};
    box.materials[2].kd[0] = 0.4f;
    for (std::size_t t = 0; t < box.triangle_count(); ++t) box.triangle_materials.push_back(std::uint32_t((t / 2) % 3));
    const glm::dmat4 turn = glm::rotate(glm::dmat4(1.0), 0.7, glm::dvec3(0.4, 1, 0.1));
    s.objects.push_back(object(share(std::move(box)), "default", translate(-0.7, 0.1, 0) * turn));
    Mesh ball = make_uv_sphere(0.6f, 20, 10);
    ball.materials.resize(2);
    ball.materials[1].kd[1] = 0.3f;
    ball.materials[1].ka = MeshMaterial::Rgb{0.5f, 0.0f, 0.5f};
    ball.materials[1].ks = MeshMaterial::Rgb{1.0f, 1.0f, 1.0f};
    ball.materials[1].shininess = 40.0f;
    for (std::size_t t = 0; t < ball.triangle_count(); ++t) ball.triangle_materials.push_back(std::uint32_t(t % 2));
    s.objects.push_back(object(share(std::move(ball)), "default", translate(0.8, -0.2, 0.3)));
    s.cameras.push_back(look_camera({0.1, 0.4, 3.6}, {0.1, 0, 0}, perspective_projection(50, 64.0 / 48)));
    return s;
  }, -1, 1);
  add("textured_64", [] {
    Scene s = base_scene(96, 96);
    const auto box = share(with_planar_uvs(make_box(0.2f, 0.2f, 0.2f), 3, 3));
    for (int i = 0; i < 64; ++i) {
      const std::string name = "t" + std::to_string(i);
      const int side = 4 + (i % 7) * 5;  // 4 .. 34, most of them NPOT
      s.materials[name] = textured_material({1, 1, 1}, test_texture(side, side + i % 3, 2 + i % 4, Sampler{}, std::uint32_t(i)));
      s.objects.push_back(object(box, name, translate(-0.875 + 0.25 * (i % 8), -0.875 + 0.25 * (i / 8), 0)));
    }
    s.cameras.push_back(look_camera({0.1, 0.1, 2.8}, {0, 0, 0}, perspective_projection(45, 1)));
    return s;
  }, -1, 1);
  add("textured_4096", [] {
    Scene s = base_scene(64, 64);
    s.materials["big"] = textured_material({1, 1, 1}, test_texture(4096, 4096, 64, Sampler{}));
    s.objects.push_back(object(share(with_planar_uvs(make_plane(3, 3, 2, 2), 0.4f, 0.4f)), "big", translate(0, -0.4, 0)));
    s.cameras.push_back(look_camera({0.2, 1.2, 1.6}, {0, -0.4, 0}, perspective_projection(50, 1)));
    return s;
  }, -1, 1);
  add("textured_npot", [sampler] {
    Scene s = sphere_scene(64, 48, 24, 12);
    s.objects[0].mesh.mesh = share(with_planar_uvs(*s.objects[0].mesh.mesh, 1.3f, 1.1f));
    s.materials["npot"] = textured_material({0.8, 0.9, 1}, test_texture(37, 23, 5, sampler(WrapMode::mirrored_repeat, WrapMode::repeat, TextureFilter::trilinear)));
    s.objects[0].material = "npot";
    s.objects.push_back(object(share(with_planar_uvs(make_box(0.8f, 0.8f, 0.8f), 2, 2)), "odd", translate(0.9, -0.6, 0.4)));
    s.materials["odd"] = textured_material({1, 1, 1}, test_texture(5, 3, 3, Sampler{}));
    return s;
  }, -1, 1);
  add("textured_uv_1e6", [sampler] {
    Scene s = sphere_scene(48, 40, 24, 12);
    s.objects[0].mesh.mesh = share(with_planar_uvs(*s.objects[0].mesh.mesh, 0.5f, 0.5f, 1e6f, -1e6f));
    s.materials["far"] = textured_material({1, 1, 1}, test_texture(16, 16, 4, sampler(WrapMode::repeat, WrapMode::mirrored_repeat, TextureFilter::trilinear)));
    s.objects[0].material = "far";
    return s;
  }, -1, 1);
  add("textured_degenerate_uv", [] {
    Scene s = base_scene(40, 40);
    Mesh point_uv = with_planar_uvs(make_box(0.7f, 0.7f, 0.7f), 0, 0, 0.3f, 0.6f);  // every uv (0.3, 0.6)
    Mesh line_uv = with_planar_uvs(make_box(0.7f, 0.7f, 0.7f), 1, 0, 0, 0.25f);      // v constant
    s.materials["c"] = textured_material({1, 1, 1}, test_texture(32, 32, 4, Sampler{}));
    s.objects.push_back(object(share(std::move(point_uv)), "c", translate(-0.5, 0, 0)));
    s.objects.push_back(object(share(std::move(line_uv)), "c", translate(0.5, 0, 0)));
    s.cameras.push_back(look_camera({0.4, 0.8, 2.5}, {0, 0, 0}, perspective_projection(45, 1)));
    return s;
  }, -1, 1);
  add("textured_near_clip_vertex_colors", [] {
    Scene s = base_scene(48, 40);
    TextureTransform tr;
    tr.offset[0] = 0.25;
    tr.scale[0] = 1.5;
    tr.scale[1] = 0.75;
    tr.rotation = 0.4;
    s.materials["floor"] = textured_material({1, 1, 1}, test_texture(64, 32, 8, Sampler{}), tr);
    s.objects.push_back(object(share(with_vertex_colors(with_planar_uvs(make_plane(12, 12, 3, 3), 0.5f, 0.5f))),
                               "floor", translate(0, -0.5, 0)));
    s.cameras.push_back(look_camera({0, 0.2, 1.0}, {0, -0.3, -2}, perspective_projection(70, 48.0 / 40, 0.5, 50)));
    return s;
  }, -1, 1);
  add("textured_small_triangles", [] {
    Scene s = base_scene(64, 64);
    s.materials["t"] = textured_material({1, 1, 1}, test_texture(128, 64, 16, Sampler{}));
    s.objects.push_back(object(share(with_planar_uvs(make_uv_sphere(1.0f, 160, 80), 2, 2)), "t"));
    s.cameras.push_back(look_camera({0.2, 0.3, 3.4}, {0, 0, 0}, perspective_projection(45, 1)));
    return s;
  }, -1, 1);
  add("textured_samples_4", [] {
    Scene s = sphere_scene(48, 40, 24, 12);
    s.objects[0].mesh.mesh = share(with_planar_uvs(*s.objects[0].mesh.mesh, 1, 1));
    s.materials["t"] = textured_material({1, 1, 1}, test_texture(64, 64, 8, Sampler{}));
    s.objects[0].material = "t";
    s.objects.push_back(object(share(make_plane(6, 6, 2, 2)), "default", translate(0, -1, 0)));  // untextured beside
    s.outputs.samples = 4;
    return s;
  }, -1, 1);

  // The uv output without any texture (only the uv channel makes the device carry uvs): a plane with
  // uvs crossing the near plane (clipped vertices carry them), a box without uvs (0, 0), samples 4
  // (uv stays at the pixel centre). Every scenario asks for uv (base_scene); this one alone has uvs
  // and no texture.
  add("uv_untextured_near_clip_samples_4", [] {
    Scene s = base_scene(48, 40);
    s.objects.push_back(object(share(with_planar_uvs(make_plane(12, 12, 3, 3), 0.7f, 0.4f, 0.1f, -0.2f)), "default",
                               translate(0, -0.5, 0)));
    s.objects.push_back(object(share(make_box(0.6f, 0.6f, 0.6f)), "default", translate(0.3, -0.2, -1.5)));
    s.cameras.push_back(look_camera({0, 0.2, 1.0}, {0, -0.3, -2}, perspective_projection(70, 48.0 / 40, 0.5, 50)));
    s.outputs.samples = 4;
    return s;
  }, -1, 1);

  // Anti-aliasing (issue 13): colour and albedo the mean of 4, 9 or 16 ordered-grid samples, the
  // rest at the pixel centre; in several shading modes, with clipping, vertex colours and small
  // triangles.
  add("samples_4_sphere", [] {
    Scene s = sphere_scene(64, 48, 24, 12);
    s.objects.push_back(object(share(make_plane(6, 6, 2, 2)), "default", translate(0, -1, 0)));
    s.outputs.samples = 4;
    return s;
  }, -1, 1);
  add("samples_9_vertex_colors_gouraud", [] {
    Scene s = sphere_scene(48, 40, 24, 12);
    s.shading = ShadingMode::gouraud;
    s.objects[0].mesh.mesh = share(with_vertex_colors(*s.objects[0].mesh.mesh));
    s.outputs.samples = 9;
    return s;
  }, -1, 1);
  add("samples_16_near_clip_flat", [] {
    Scene s = base_scene(40, 32);
    s.shading = ShadingMode::flat;
    s.objects.push_back(object(share(with_vertex_colors(make_plane(12, 12, 5, 5))), "default", translate(0, -0.5, 0)));
    s.objects.push_back(object(share(make_box(0.6f, 0.6f, 0.6f)), "default", translate(0.3, -0.2, -1.5)));
    s.cameras.push_back(look_camera({0, 0.2, 1.0}, {0, -0.3, -2}, perspective_projection(70, 40.0 / 32, 0.5, 50)));
    s.outputs.samples = 16;
    return s;
  }, -1, 1);
  // 64 sectors meeting at a pixel corner, vertex-coloured: the pixels around the apex see more
  // distinct triangles among their 16 (or 9) samples than the device keeps per pixel (AA_LAYERS, 4:
  // the second walk of raster_shade_samples); further out, 2-4 layers.
  for (const int samples : {9, 16})
    add("samples_" + std::to_string(samples) + "_fan_deep", [samples] {
      Scene s = base_scene(32, 32);
      s.objects.push_back(object(share(with_vertex_colors(*fan_mesh()))));
      s.cameras.push_back(pixel_camera(32, 32));
      s.outputs.samples = samples;
      return s;
    }, 32 * 32);
  add("samples_4_small_triangles", [] {
    Scene s = base_scene(48, 48);
    s.objects.push_back(object(share(make_uv_sphere(1.0f, 160, 80))));
    s.cameras.push_back(look_camera({0.2, 0.3, 3.4}, {0, 0, 0}, perspective_projection(45, 1)));
    s.outputs.samples = 4;
    return s;
  }, -1, 1);

  // The worker's warm-up scene and the benchmark scenes, small (a tenth of their side; the
  // turntables with 4 of their 64 cameras): what the bench times and the worker runs first is what
  // this list compares.
  add("warmup", [] {
    Scene s = warmup_scene();
    s.outputs = base_scene(1, 1).outputs;  // every channel, in float (the worker asks for rgba + z, half)
    return s;
  }, -1, 1);
  for (const char* name : {"bunny", "torus1m", "turntable5k"}) {
    add(std::string("bench_") + name, [name] {
      BenchScene b = find_bench_scene(name);
      b.width /= 10;
      b.height /= 10;
      if (b.camera.turntable_frames > 0) b.camera.turntable_frames = 4;
      if (b.name == "torus1m") b.objects = {torus_spec(100, 50)};  // 10k triangles
      Scene s = build_bench_scene(b);
      s.outputs = base_scene(1, 1).outputs;  // every channel, in float
      return s;
    }, -1, 1);
  }
  return out;
}

Scenario find_scenario(std::string_view name) {
  std::string names;
  for (Scenario& s : test_scenarios()) {
    if (s.name == name) return s;
    names += (names.empty() ? "" : ", ") + s.name;
  }
  throw std::invalid_argument("unknown scenario '" + std::string(name) + "' (known: " + names + ")");
}

Scene warmup_scene() {
  Mesh m;
  m.positions = {-0.5f, -0.5f, 0.0f, 0.5f, -0.5f, 0.0f, 0.0f, 0.5f, 0.0f};
  m.normals = {0, 0, 1, 0, 0, 1, 0, 0, 1};
  m.indices = {0, 1, 2};
  Scene s;
  s.width = 16;
  s.height = 16;
  s.cameras.push_back(look_camera({0, 0, 3}, {0, 0, 0}, perspective_projection(45, 1, 0.1, 10)));
  Light light;
  light.type = LightType::point;
  light.position = {1, 1, 3};
  s.lights.push_back(light);
  s.materials["default"] = Material{};
  s.objects.push_back(object(share(std::move(m))));
  return s;
}

}  // namespace clshade::scenarios
