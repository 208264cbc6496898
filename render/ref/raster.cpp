// CPU reference rasterizer: docs/recipe.md sections 2-8, one step per function, single-threaded.
// CPU twin of kernels/*.cl. When a kernel test fails, read this file next to the recipe.
#include "render/ref/reference.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "render/renderer.h"

namespace clshade::ref {
namespace {

// ---- float helpers, evaluated in the order the recipe writes them --------------------------------

struct V3 {
  float x, y, z;
};

V3 sub(V3 a, V3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
float dot(V3 a, V3 b) { return (a.x * b.x + a.y * b.y) + a.z * b.z; }
V3 cross(V3 a, V3 b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
V3 normalize(V3 v) {
  const float len = std::sqrt(dot(v, v));
  if (len == 0.0f) return {0.0f, 0.0f, 0.0f};
  return {v.x / len, v.y / len, v.z / len};  // division, not multiplication by 1/len
}

// Row r of A*(x,y,z,1) for a column-major 4x4 A: ((A0r*x + A1r*y) + A2r*z) + A3r.
float mat4_row(const float a[16], int r, float x, float y, float z) {
  return ((a[0 * 4 + r] * x + a[1 * 4 + r] * y) + a[2 * 4 + r] * z) + a[3 * 4 + r];
}
// Row r of N*(x,y,z) for a column-major 3x3 N.
float mat3_row(const float n[9], int r, float x, float y, float z) {
  return (n[0 * 3 + r] * x + n[1 * 3 + r] * y) + n[2 * 3 + r] * z;
}

// ---- section 2: a transformed vertex with every attribute clipping must carry ---------------------

struct ClipVertex {
  float q[4];        // clip position x, y, z, w
  V3 world;          // world position
  float eye_depth;   // -z_eye (positive in front of the eye)
  V3 normal;         // world normal, not normalized
  V3 front, back;    // gouraud vertex colours (front face, back face with flipped normal)
};

// a + t*(b - a) for every carried value, clip xyzw first (recipe section 3).
ClipVertex lerp(const ClipVertex& a, const ClipVertex& b, float t) {
  auto mix = [t](float u, float v) { return u + t * (v - u); };
  auto mix3 = [&](V3 u, V3 v) { return V3{mix(u.x, v.x), mix(u.y, v.y), mix(u.z, v.z)}; };
  ClipVertex r;
  for (int i = 0; i < 4; ++i) r.q[i] = mix(a.q[i], b.q[i]);
  r.world = mix3(a.world, b.world);
  r.eye_depth = mix(a.eye_depth, b.eye_depth);
  r.normal = mix3(a.normal, b.normal);
  r.front = mix3(a.front, b.front);
  r.back = mix3(a.back, b.back);
  return r;
}

ClipVertex transform_vertex(const FrameSetup& setup, const ObjectSetup& obj, std::size_t v) {
  const Mesh& mesh = *obj.mesh;
  const float x = mesh.positions[3 * v], y = mesh.positions[3 * v + 1], z = mesh.positions[3 * v + 2];
  const float nx = mesh.normals[3 * v], ny = mesh.normals[3 * v + 1], nz = mesh.normals[3 * v + 2];
  ClipVertex c;
  for (int r = 0; r < 4; ++r) c.q[r] = mat4_row(obj.clip_from_model, r, x, y, z);  // q = C p
  c.world = {mat4_row(obj.world_from_model, 0, x, y, z), mat4_row(obj.world_from_model, 1, x, y, z),
             mat4_row(obj.world_from_model, 2, x, y, z)};                          // P = W p
  c.eye_depth = -mat4_row(obj.eye_from_model, 2, x, y, z);                         // ze = -(E p).z
  c.normal = {mat3_row(obj.normal_from_model, 0, nx, ny, nz), mat3_row(obj.normal_from_model, 1, nx, ny, nz),
              mat3_row(obj.normal_from_model, 2, nx, ny, nz)};                     // n_w = Nm n
  c.front = c.back = {0.0f, 0.0f, 0.0f};
  if (setup.shading == ShadingMode::gouraud) {  // per-vertex lighting, both facings
    const MaterialSetup& m = setup.materials[obj.material];
    const V3 n = normalize(c.normal);
    const glm::vec3 f = shade_sample(setup, m, {n.x, n.y, n.z}, {c.world.x, c.world.y, c.world.z});
    const glm::vec3 b = shade_sample(setup, m, {-n.x, -n.y, -n.z}, {c.world.x, c.world.y, c.world.z});
    c.front = {f.x, f.y, f.z};
    c.back = {b.x, b.y, b.z};
  }
  return c;
}

// ---- section 3: clipping against near, far and the guard band ------------------------------------

constexpr int kPlanes = 6;
constexpr int kMaxPolygon = 3 + kPlanes;  // each plane adds at most one vertex

float plane_distance(const float q[4], int plane) {
  const float g = kGuardBand;
  switch (plane) {
    case 0: return q[2] + q[3];      // near:   z >= -w
    case 1: return q[3] - q[2];      // far:    z <= w
    case 2: return q[0] + g * q[3];  // left:   x >= -G w
    case 3: return g * q[3] - q[0];  // right:  x <= G w
    case 4: return q[1] + g * q[3];  // bottom: y >= -G w
    default: return g * q[3] - q[1]; // top:    y <= G w
  }
}

// Clips triangle (a, b, c) to the six planes; returns the polygon's vertex count (0 if nothing is left).
int clip_triangle(const ClipVertex& a, const ClipVertex& b, const ClipVertex& c, ClipVertex out[kMaxPolygon]) {
  const ClipVertex* tri[3] = {&a, &b, &c};
  bool all_inside = true;
  for (int p = 0; p < kPlanes; ++p) {
    int outside = 0;
    for (const ClipVertex* v : tri) outside += plane_distance(v->q, p) < 0.0f ? 1 : 0;
    if (outside == 3) return 0;  // trivially rejected by this plane
    all_inside = all_inside && outside == 0;
  }
  out[0] = a;
  out[1] = b;
  out[2] = c;
  if (all_inside) return 3;  // the common case: unchanged

  ClipVertex tmp[kMaxPolygon];
  int n = 3;
  for (int p = 0; p < kPlanes && n > 0; ++p) {  // Sutherland-Hodgman, one plane at a time
    int m = 0;
    for (int i = 0; i < n; ++i) {
      const ClipVertex& va = out[i];
      const ClipVertex& vb = out[(i + 1) % n];
      const float da = plane_distance(va.q, p), db = plane_distance(vb.q, p);
      if (da >= 0.0f) tmp[m++] = va;                                  // keep an inside vertex
      if ((da >= 0.0f) != (db >= 0.0f)) tmp[m++] = lerp(va, vb, da / (da - db));  // edge crosses
    }
    n = m;
    std::copy(tmp, tmp + n, out);
  }
  return n;
}

// ---- sections 4-8: snap, set up, rasterize one triangle into the G-buffer -------------------------

// Per-pixel state of the visible fragment (the G-buffer before shading).
struct GBuffer {
  int width = 0, height = 0;
  std::vector<float> depth;          // interpolated NDC z of the winner (+inf: empty)
  std::vector<std::uint32_t> tri;    // winner's triangle index
  std::vector<std::uint32_t> object; // winner's object index (kEmptyId: empty)
  std::vector<V3> position, normal, colour;  // world position, unit normal, gouraud colour
  std::vector<float> eye_depth;
};

struct Projected {
  WindowVertex w;
  float zn;          // NDC z
  float inv_w;       // 1 / q.w
  const ClipVertex* v;
};

void raster_triangle(GBuffer& g, const FrameSetup& setup, const ObjectSetup& obj, std::uint32_t object_index,
                     std::uint32_t tri_index, V3 flat_normal, const ClipVertex* const in[3]) {
  Projected p[3];
  for (int k = 0; k < 3; ++k) {
    const float* q = in[k]->q;
    if (!(q[3] > 0.0f) || !std::isfinite(q[3])) return;  // recipe 4: w <= 0 never reaches the rasterizer
    p[k].w = snap_to_window({q[0], q[1], q[2], q[3]}, setup.width, setup.height);
    p[k].zn = q[2] / q[3];
    p[k].inv_w = 1.0f / q[3];
    p[k].v = in[k];
  }
  // Recipe 5: signed doubled area in 1/256-pixel units; front-facing iff negative.
  const std::int64_t area2 = edge_function(p[0].w, p[1].w, p[2].w.x, p[2].w.y);
  if (area2 == 0) return;  // degenerate after snapping
  const bool front = area2 < 0;
  const MaterialSetup& mat = setup.materials[obj.material];
  if (!front && !mat.double_sided) return;  // culled back face
  if (front) std::swap(p[1], p[2]);         // rasterize with area2 > 0
  const std::int64_t area = front ? -area2 : area2;

  // Recipe 6: bounding box of the snapped vertices in pixels, clamped to the image.
  const std::int64_t min_x = std::min({p[0].w.x, p[1].w.x, p[2].w.x});
  const std::int64_t max_x = std::max({p[0].w.x, p[1].w.x, p[2].w.x});
  const std::int64_t min_y = std::min({p[0].w.y, p[1].w.y, p[2].w.y});
  const std::int64_t max_y = std::max({p[0].w.y, p[1].w.y, p[2].w.y});
  auto first_pixel = [](std::int64_t lo) { return lo <= 128 ? 0 : (lo - 128 + 255) / 256; };  // ceil((lo-128)/256)
  auto last_pixel = [](std::int64_t hi) { return hi < 128 ? -1 : (hi - 128) / 256; };        // floor((hi-128)/256)
  const std::int64_t i0 = first_pixel(min_x), i1 = std::min<std::int64_t>(last_pixel(max_x), g.width - 1);
  const std::int64_t j0 = first_pixel(min_y), j1 = std::min<std::int64_t>(last_pixel(max_y), g.height - 1);

  // Edge k is opposite vertex k: E0 = edge(v1,v2), E1 = edge(v2,v0), E2 = edge(v0,v1).
  const WindowVertex ea[3] = {p[1].w, p[2].w, p[0].w};
  const WindowVertex eb[3] = {p[2].w, p[0].w, p[1].w};
  bool top_left[3];
  for (int k = 0; k < 3; ++k) top_left[k] = is_top_left(ea[k], eb[k]);
  const float inv_area = 1.0f / static_cast<float>(area);

  for (std::int64_t j = j0; j <= j1; ++j) {
    for (std::int64_t i = i0; i <= i1; ++i) {
      const std::int64_t sx = 256 * i + 128, sy = 256 * j + 128;  // pixel centre
      std::int64_t e[3];
      bool covered = true;
      for (int k = 0; k < 3; ++k) {
        e[k] = edge_function(ea[k], eb[k], sx, sy);
        covered = covered && (e[k] > 0 || (e[k] == 0 && top_left[k]));  // top-left fill rule
      }
      if (!covered) continue;

      // Recipe 7: screen-linear barycentrics and NDC depth; nearer wins, ties to the lower index.
      float b[3];
      for (int k = 0; k < 3; ++k) b[k] = static_cast<float>(e[k]) * inv_area;
      const float z = (b[0] * p[0].zn + b[1] * p[1].zn) + b[2] * p[2].zn;
      const std::size_t px = static_cast<std::size_t>(j) * g.width + static_cast<std::size_t>(i);
      if (!(z < g.depth[px] || (z == g.depth[px] && tri_index < g.tri[px]))) continue;

      // Recipe 8: perspective-correct weights p_k = (b_k / w_k) / sum.
      float pw[3];
      for (int k = 0; k < 3; ++k) pw[k] = b[k] * p[k].inv_w;
      const float s = (pw[0] + pw[1]) + pw[2];
      float w[3];
      for (int k = 0; k < 3; ++k) w[k] = pw[k] / s;
      auto interp = [&](float a0, float a1, float a2) { return (w[0] * a0 + w[1] * a1) + w[2] * a2; };
      auto interp3 = [&](V3 ClipVertex::*field) {
        const V3 a = p[0].v->*field, bb = p[1].v->*field, c = p[2].v->*field;
        return V3{interp(a.x, bb.x, c.x), interp(a.y, bb.y, c.y), interp(a.z, bb.z, c.z)};
      };

      V3 n;
      if (setup.shading == ShadingMode::flat) {
        n = flat_normal;
      } else {
        n = normalize(interp3(&ClipVertex::normal));
      }
      if (!front) n = {-n.x, -n.y, -n.z};  // drawn back face: flipped normal

      g.depth[px] = z;
      g.tri[px] = tri_index;
      g.object[px] = object_index;
      g.eye_depth[px] = interp(p[0].v->eye_depth, p[1].v->eye_depth, p[2].v->eye_depth);
      g.position[px] = interp3(&ClipVertex::world);
      g.normal[px] = n;
      g.colour[px] = front ? interp3(&ClipVertex::front) : interp3(&ClipVertex::back);
    }
  }
}

}  // namespace

// Recipe 6: edge(a, b, S) = (b.x-a.x)*(S.y-a.y) - (b.y-a.y)*(S.x-a.x), exact in int64.
std::int64_t edge_function(WindowVertex a, WindowVertex b, std::int64_t sx, std::int64_t sy) {
  return (b.x - a.x) * (sy - a.y) - (b.y - a.y) * (sx - a.x);
}

// Recipe 6: in y-down space with area2 > 0, top edges run right (dy == 0, dx > 0), left edges run up.
bool is_top_left(WindowVertex a, WindowVertex b) {
  const std::int64_t dx = b.x - a.x, dy = b.y - a.y;
  return (dy == 0 && dx > 0) || dy < 0;
}

// Recipe 4: divide by w, map NDC to the y-down window, snap to 1/256 pixel (round half to even).
WindowVertex snap_to_window(glm::vec4 q, int width, int height) {
  const float xn = q.x / q.w, yn = q.y / q.w;
  const float xw = (xn + 1.0f) * (0.5f * static_cast<float>(width));
  const float yw = (1.0f - yn) * (0.5f * static_cast<float>(height));
  return {static_cast<std::int64_t>(std::nearbyint(xw * 256.0f)),
          static_cast<std::int64_t>(std::nearbyint(yw * 256.0f))};
}

Frame render_frame(const FrameSetup& setup, const Outputs& outputs) {
  const std::size_t n = std::size_t(setup.width) * std::size_t(setup.height);
  GBuffer g;
  g.width = setup.width;
  g.height = setup.height;
  g.depth.assign(n, std::numeric_limits<float>::infinity());
  g.tri.assign(n, kEmptyId);
  g.object.assign(n, kEmptyId);
  g.position.assign(n, V3{0, 0, 0});
  g.normal.assign(n, V3{0, 0, 0});
  g.colour.assign(n, V3{0, 0, 0});
  g.eye_depth.assign(n, std::numeric_limits<float>::infinity());

  // Geometry: every object's vertices once, then its triangles in index order.
  std::vector<ClipVertex> verts;
  for (std::size_t o = 0; o < setup.objects.size(); ++o) {
    const ObjectSetup& obj = setup.objects[o];
    const Mesh& mesh = *obj.mesh;
    verts.resize(mesh.vertex_count());
    for (std::size_t v = 0; v < verts.size(); ++v) verts[v] = transform_vertex(setup, obj, v);

    for (std::size_t t = 0; t < mesh.triangle_count(); ++t) {
      const ClipVertex& a = verts[mesh.indices[3 * t]];
      const ClipVertex& b = verts[mesh.indices[3 * t + 1]];
      const ClipVertex& c = verts[mesh.indices[3 * t + 2]];
      bool finite = true;
      for (const ClipVertex* v : {&a, &b, &c})
        for (float x : v->q) finite = finite && std::isfinite(x);
      if (!finite) continue;  // recipe 3: non-finite clip coordinates drop the triangle

      // Flat normal from the original triangle's world positions, in mesh vertex order.
      const V3 flat = normalize(cross(sub(b.world, a.world), sub(c.world, a.world)));
      const auto tri_index = static_cast<std::uint32_t>(obj.first_triangle + t);

      ClipVertex poly[kMaxPolygon];
      const int count = clip_triangle(a, b, c, poly);
      for (int k = 1; k + 1 < count; ++k) {  // fan (v0, v_k, v_k+1)
        const ClipVertex* tri[3] = {&poly[0], &poly[k], &poly[k + 1]};
        raster_triangle(g, setup, obj, static_cast<std::uint32_t>(o), tri_index, flat, tri);
      }
    }
  }

  // Resolve the G-buffer into the requested planes, shading each covered pixel (recipe 9).
  Frame f;
  init_frame(f, setup, outputs);
  for (std::size_t px = 0; px < n; ++px) {
    const std::uint32_t o = g.object[px];
    if (o == kEmptyId) continue;  // keeps the empty values init_frame wrote
    const MaterialSetup& m = setup.materials[setup.objects[o].material];
    if (!f.rgba.empty()) {
      glm::vec3 c;
      if (setup.shading == ShadingMode::gouraud) {
        c = {g.colour[px].x, g.colour[px].y, g.colour[px].z};
      } else {
        c = shade_sample(setup, m, {g.normal[px].x, g.normal[px].y, g.normal[px].z},
                         {g.position[px].x, g.position[px].y, g.position[px].z});
      }
      f.rgba[px] = c.x;
      f.rgba[n + px] = c.y;
      f.rgba[2 * n + px] = c.z;
      f.rgba[3 * n + px] = 1.0f;  // coverage
    }
    if (!f.z.empty()) f.z[px] = g.eye_depth[px];
    const V3* planes3[] = {&g.normal[px], &g.position[px]};
    std::vector<float>* outs3[] = {&f.normal, &f.position};
    for (int k = 0; k < 2; ++k) {
      if (outs3[k]->empty()) continue;
      (*outs3[k])[px] = planes3[k]->x;
      (*outs3[k])[n + px] = planes3[k]->y;
      (*outs3[k])[2 * n + px] = planes3[k]->z;
    }
    if (!f.albedo.empty())
      for (int c = 0; c < 3; ++c) f.albedo[c * n + px] = m.kd[c];
    if (!f.id.empty()) f.id[px] = o;
  }
  return f;
}

}  // namespace clshade::ref

namespace clshade {
namespace {

class ReferenceRenderer final : public Renderer {
 public:
  std::string backend_name() const override { return "reference"; }
  std::string device_name() const override { return "cpu (clshade::ref, single-threaded)"; }
  std::vector<Frame> render(const Scene& scene, PhaseTimes* times) override {
    std::vector<Frame> frames;
    double total_ms = 0;
    for (std::size_t c = 0; c < scene.cameras.size(); ++c) {
      const auto t0 = std::chrono::steady_clock::now();
      const FrameSetup setup = prepare_frame(scene, c);
      Frame f = ref::render_frame(setup, scene.outputs);
      f.attributes["backend"] = backend_name();
      f.attributes["device"] = device_name();
      frames.push_back(std::move(f));
      total_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    }
    if (times) (*times)["render"] += total_ms;  // the reference does not split its phases
    return frames;
  }
};

}  // namespace

std::unique_ptr<Renderer> make_reference_renderer() { return std::make_unique<ReferenceRenderer>(); }

}  // namespace clshade
