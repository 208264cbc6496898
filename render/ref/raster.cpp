// CPU reference rasterizer: docs/recipe.md sections 2-8, one stage per function named as its kernel
// (transform_vertices, shade_vertices, setup_triangles, clip_triangles, raster_triangles,
// resolve_gbuffer in kernels/*.cl), single-threaded. When a kernel test fails, read this file next to
// the recipe.
#include "render/ref/reference.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <limits>

#include "render/recipe.h"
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
  V3 tint;           // the mesh's vertex colour (meshes with colours only), multiplied into kd
  float uv[2];       // the mesh's texture coordinates (0, 0 for meshes without)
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
  r.tint = mix3(a.tint, b.tint);
  r.uv[0] = mix(a.uv[0], b.uv[0]);
  r.uv[1] = mix(a.uv[1], b.uv[1]);
  return r;
}

// Recipe 2: every vertex of one object, in mesh order.
std::vector<ClipVertex> transform_vertices(const ObjectSetup& obj) {
  const Mesh& mesh = *obj.mesh;
  std::vector<ClipVertex> out(mesh.vertex_count());
  for (std::size_t v = 0; v < out.size(); ++v) {
    const float x = mesh.positions[3 * v], y = mesh.positions[3 * v + 1], z = mesh.positions[3 * v + 2];
    const float nx = mesh.normals[3 * v], ny = mesh.normals[3 * v + 1], nz = mesh.normals[3 * v + 2];
    ClipVertex& c = out[v];
    for (int r = 0; r < 4; ++r) c.q[r] = mat4_row(obj.clip_from_model, r, x, y, z);  // q = C p
    c.world = {mat4_row(obj.world_from_model, 0, x, y, z), mat4_row(obj.world_from_model, 1, x, y, z),
               mat4_row(obj.world_from_model, 2, x, y, z)};                          // P = W p
    c.eye_depth = -mat4_row(obj.eye_from_model, 2, x, y, z);                         // ze = -(E p).z
    c.normal = {mat3_row(obj.normal_from_model, 0, nx, ny, nz), mat3_row(obj.normal_from_model, 1, nx, ny, nz),
                mat3_row(obj.normal_from_model, 2, nx, ny, nz)};                     // n_w = Nm n
    c.front = c.back = {0.0f, 0.0f, 0.0f};
    c.tint = mesh.has_colors() ? V3{mesh.colors[3 * v], mesh.colors[3 * v + 1], mesh.colors[3 * v + 2]}
                               : V3{1.0f, 1.0f, 1.0f};
    c.uv[0] = mesh.has_uvs() ? mesh.uvs[2 * v] : 0.0f;
    c.uv[1] = mesh.has_uvs() ? mesh.uvs[2 * v + 1] : 0.0f;
  }
  return out;
}

// Recipe 9 per vertex (gouraud): both facings' colours, lit with the normalized world normal; a
// mesh with vertex colours lights each vertex with kd * colour (recipe 8).
void shade_vertices(const FrameSetup& setup, const ObjectSetup& obj, std::vector<ClipVertex>& verts) {
  const bool tinted = obj.mesh->has_colors();
  for (ClipVertex& c : verts) {
    MaterialSetup m = setup.materials[obj.material];
    if (tinted) {
      const float albedo[3] = {m.kd[0] * c.tint.x, m.kd[1] * c.tint.y, m.kd[2] * c.tint.z};  // kd * vertex colour
      m = with_albedo(m, albedo);
    }
    const V3 n = normalize(c.normal);
    const glm::vec3 f = shade_sample(setup, m, {n.x, n.y, n.z}, {c.world.x, c.world.y, c.world.z});
    const glm::vec3 b = shade_sample(setup, m, {-n.x, -n.y, -n.z}, {c.world.x, c.world.y, c.world.z});
    c.front = {f.x, f.y, f.z};
    c.back = {b.x, b.y, b.z};
  }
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

// ---- sections 4-5: project, snap, set up one triangle --------------------------------------------

struct Projected {
  WindowVertex w;
  float zn;          // NDC z
  float inv_w;       // 1 / q.w
  const ClipVertex* v;
};

// A triangle ready to rasterize: vertices in rasterization order (area2 > 0), the original
// triangle's index (the depth tie-break) and flat normal, its object and facing.
struct Triangle {
  Projected p[3];
  std::int64_t area;        // area2 of the rasterized order, > 0
  std::uint32_t tri_index;  // first_triangle + index in the mesh
  std::uint32_t object;
  std::uint32_t material;   // index into FrameSetup::materials: the object's, or its table's entry for this triangle
  bool front;
  V3 flat_normal;           // of the original triangle, mesh vertex order
};

// Everything the stages of one frame produce before the raster: the transformed vertices of every
// object (one vector each) and the clip vertices (a deque: triangles point into both).
struct Geometry {
  std::vector<std::vector<ClipVertex>> vertices;
  std::deque<ClipVertex> clip_vertices;
  std::vector<Triangle> triangles;  // per object: unclipped in mesh order, then the clipped fans
};

// Recipes 4-5 for one (possibly clipped) triangle: drops it when a w <= 0 or not finite, when its
// snapped area is 0 or when it is a culled back face; else appends it in rasterization order.
void setup_triangle(Geometry& geo, const FrameSetup& setup, const ObjectSetup& obj, std::uint32_t object_index,
                    std::uint32_t tri_index, V3 flat_normal, const ClipVertex* const in[3]) {
  Triangle t;
  for (int k = 0; k < 3; ++k) {
    const float* q = in[k]->q;
    if (!(q[3] > 0.0f) || !std::isfinite(q[3])) return;  // recipe 4: w <= 0 never reaches the rasterizer
    t.p[k].w = snap_to_window({q[0], q[1], q[2], q[3]}, setup.width, setup.height);
    t.p[k].zn = q[2] / q[3];
    t.p[k].inv_w = 1.0f / q[3];
    t.p[k].v = in[k];
  }
  // Recipe 5: signed doubled area in 1/256-pixel units; front-facing iff negative.
  const std::int64_t area2 = edge_function(t.p[0].w, t.p[1].w, t.p[2].w.x, t.p[2].w.y);
  if (area2 == 0) return;  // degenerate after snapping
  t.front = area2 < 0;
  const MaterialSetup& mat = setup.materials[obj.material];  // culling: the object's first material decides
  if (!t.front && !mat.double_sided) return;  // culled back face
  if (t.front) std::swap(t.p[1], t.p[2]);     // rasterize with area2 > 0
  t.area = t.front ? -area2 : area2;
  t.tri_index = tri_index;
  t.object = object_index;
  // The triangle's material: entry triangle_materials[t] of the object's table when it has several.
  const std::uint32_t local = tri_index - obj.first_triangle;  // the triangle's index in its mesh
  t.material = obj.material_count > 1 ? obj.material + obj.mesh->triangle_materials[local] : obj.material;
  t.flat_normal = flat_normal;
  geo.triangles.push_back(t);
}

// Flat normal from the original triangle's world positions, in mesh vertex order.
V3 flat_normal_of(const ClipVertex& a, const ClipVertex& b, const ClipVertex& c) {
  return normalize(cross(sub(b.world, a.world), sub(c.world, a.world)));
}

// Recipes 3-5 for every triangle of object `o` (vertices geo.vertices[o]): non-finite ones and those
// entirely outside one plane are dropped, those inside every plane are set up, the rest go to
// `clip_list` (their index in the mesh) for clip_triangles.
void setup_triangles(Geometry& geo, const FrameSetup& setup, std::size_t o, std::vector<std::uint32_t>& clip_list) {
  const ObjectSetup& obj = setup.objects[o];
  const Mesh& mesh = *obj.mesh;
  const std::vector<ClipVertex>& verts = geo.vertices[o];
  for (std::size_t t = 0; t < mesh.triangle_count(); ++t) {
    const ClipVertex* tri[3] = {&verts[mesh.indices[3 * t]], &verts[mesh.indices[3 * t + 1]],
                                &verts[mesh.indices[3 * t + 2]]};
    bool finite = true;
    for (const ClipVertex* v : tri)
      for (float x : v->q) finite = finite && std::isfinite(x);
    if (!finite) continue;  // recipe 3: non-finite clip coordinates drop the triangle
    bool all_inside = true, rejected = false;
    for (int p = 0; p < kPlanes; ++p) {
      int outside = 0;
      for (const ClipVertex* v : tri) outside += plane_distance(v->q, p) < 0.0f ? 1 : 0;
      rejected = rejected || outside == 3;  // trivially rejected by this plane
      all_inside = all_inside && outside == 0;
    }
    if (rejected) continue;
    if (!all_inside) {
      clip_list.push_back(std::uint32_t(t));
      continue;
    }
    setup_triangle(geo, setup, obj, std::uint32_t(o), std::uint32_t(obj.first_triangle + t),
                   flat_normal_of(*tri[0], *tri[1], *tri[2]), tri);  // the common case: unchanged
  }
}

// Recipe 3 for the listed triangles of object `o`: each polygon clipped by the six planes in turn
// (Sutherland-Hodgman), fanned into (v0, v_k, v_k+1), each fan triangle set up (recipes 4-5).
void clip_triangles(Geometry& geo, const FrameSetup& setup, std::size_t o, const std::vector<std::uint32_t>& clip_list) {
  const ObjectSetup& obj = setup.objects[o];
  const Mesh& mesh = *obj.mesh;
  const std::vector<ClipVertex>& verts = geo.vertices[o];
  for (const std::uint32_t t : clip_list) {
    const ClipVertex& a = verts[mesh.indices[3 * t]];
    const ClipVertex& b = verts[mesh.indices[3 * t + 1]];
    const ClipVertex& c = verts[mesh.indices[3 * t + 2]];
    ClipVertex poly[kMaxPolygon] = {a, b, c}, tmp[kMaxPolygon];
    int n = 3;
    for (int p = 0; p < kPlanes && n > 0; ++p) {  // one plane at a time
      int m = 0;
      for (int i = 0; i < n; ++i) {
        const ClipVertex& va = poly[i];
        const ClipVertex& vb = poly[(i + 1) % n];
        const float da = plane_distance(va.q, p), db = plane_distance(vb.q, p);
        if (da >= 0.0f) tmp[m++] = va;                                             // keep an inside vertex
        if ((da >= 0.0f) != (db >= 0.0f)) tmp[m++] = lerp(va, vb, da / (da - db));  // edge crosses
      }
      n = m;
      std::copy(tmp, tmp + n, poly);
    }
    if (n < 3) continue;
    const std::size_t first = geo.clip_vertices.size();
    geo.clip_vertices.insert(geo.clip_vertices.end(), poly, poly + n);
    const V3 flat = flat_normal_of(a, b, c);
    for (int k = 1; k + 1 < n; ++k) {  // fan (v0, v_k, v_k+1)
      const ClipVertex* tri[3] = {&geo.clip_vertices[first], &geo.clip_vertices[first + std::size_t(k)],
                                  &geo.clip_vertices[first + std::size_t(k) + 1]};
      setup_triangle(geo, setup, obj, std::uint32_t(o), std::uint32_t(obj.first_triangle + t), flat, tri);
    }
  }
}

// ---- sections 6-7: coverage and depth ------------------------------------------------------------

constexpr std::uint32_t kNoTriangle = 0xFFFFFFFFu;

// Per pixel the visible fragment: its NDC depth and the index of its triangle in Geometry::triangles.
struct Visibility {
  std::vector<float> depth;            // +inf: empty
  std::vector<std::uint32_t> winner;   // kNoTriangle: empty
};

// Edge k is opposite vertex k: E0 = edge(v1,v2), E1 = edge(v2,v0), E2 = edge(v0,v1).
void edge_values(const Triangle& t, std::int64_t sx, std::int64_t sy, std::int64_t e[3]) {
  e[0] = edge_function(t.p[1].w, t.p[2].w, sx, sy);
  e[1] = edge_function(t.p[2].w, t.p[0].w, sx, sy);
  e[2] = edge_function(t.p[0].w, t.p[1].w, sx, sy);
}

// Recipes 6-7 for every triangle in order: the pixels whose sample it covers (top-left rule) take it
// when it is nearer, or as near with a lower triangle index. The sample of pixel (i, j) is at
// (256*i + ox, 256*j + oy): (128, 128), the centre, except for the colour samples of section 10.
void raster_triangles(Visibility& vis, const FrameSetup& setup, const Geometry& geo, std::int64_t ox,
                      std::int64_t oy) {
  for (std::size_t ti = 0; ti < geo.triangles.size(); ++ti) {
    const Triangle& t = geo.triangles[ti];
    // Recipe 6: bounding box of the snapped vertices in pixels, clamped to the image.
    const std::int64_t min_x = std::min({t.p[0].w.x, t.p[1].w.x, t.p[2].w.x});
    const std::int64_t max_x = std::max({t.p[0].w.x, t.p[1].w.x, t.p[2].w.x});
    const std::int64_t min_y = std::min({t.p[0].w.y, t.p[1].w.y, t.p[2].w.y});
    const std::int64_t max_y = std::max({t.p[0].w.y, t.p[1].w.y, t.p[2].w.y});
    auto first_pixel = [](std::int64_t lo, std::int64_t o) { return lo <= o ? 0 : (lo - o + 255) / 256; };  // ceil((lo-o)/256)
    auto last_pixel = [](std::int64_t hi, std::int64_t o) { return hi < o ? -1 : (hi - o) / 256; };       // floor((hi-o)/256)
    const std::int64_t i0 = first_pixel(min_x, ox), i1 = std::min<std::int64_t>(last_pixel(max_x, ox), setup.width - 1);
    const std::int64_t j0 = first_pixel(min_y, oy), j1 = std::min<std::int64_t>(last_pixel(max_y, oy), setup.height - 1);
    bool top_left[3];
    top_left[0] = is_top_left(t.p[1].w, t.p[2].w);
    top_left[1] = is_top_left(t.p[2].w, t.p[0].w);
    top_left[2] = is_top_left(t.p[0].w, t.p[1].w);
    const float inv_area = 1.0f / static_cast<float>(t.area);
    for (std::int64_t j = j0; j <= j1; ++j) {
      for (std::int64_t i = i0; i <= i1; ++i) {
        std::int64_t e[3];
        edge_values(t, 256 * i + ox, 256 * j + oy, e);  // at the pixel's sample
        bool covered = true;
        for (int k = 0; k < 3; ++k) covered = covered && (e[k] > 0 || (e[k] == 0 && top_left[k]));  // top-left rule
        if (!covered) continue;
        // Recipe 7: screen-linear barycentrics and NDC depth; nearer wins, ties to the lower index.
        float b[3];
        for (int k = 0; k < 3; ++k) b[k] = static_cast<float>(e[k]) * inv_area;
        const float z = (b[0] * t.p[0].zn + b[1] * t.p[1].zn) + b[2] * t.p[2].zn;
        const std::size_t px = static_cast<std::size_t>(j) * std::size_t(setup.width) + static_cast<std::size_t>(i);
        const std::uint32_t w = vis.winner[px];
        const std::uint32_t held = w == kNoTriangle ? kEmptyId : geo.triangles[w].tri_index;  // empty: +inf, ~0
        const bool wins = z < vis.depth[px] || (z == vis.depth[px] && t.tri_index < held);
        if (!wins) continue;
        vis.depth[px] = z;
        vis.winner[px] = std::uint32_t(ti);
      }
    }
  }
}

// ---- section 8: attribute resolve ------------------------------------------------------------------

// Recipe 11.1-11.2 for the winning triangle at one sample: the interpolated uv (the same weights w_k
// as every attribute), its analytic screen derivatives, both through the material's UV transform,
// then the texture's filter (render/ref/texture.cpp). s: the sum of pw_k; inv_area: 1 / area2.
glm::vec3 texel_colour(const FrameSetup& setup, const MaterialSetup& mat, const Triangle& t, const float w[3],
                       float s, float inv_area) {
  const Texture& tex = *setup.textures[static_cast<std::size_t>(mat.texture)];
  float uk[3], vk[3], gx[3], gy[3];
  for (int k = 0; k < 3; ++k) {
    uk[k] = t.p[k].v->uv[0];
    vk[k] = t.p[k].v->uv[1];
  }
  // Edge k runs a -> b (E0: v1 -> v2, E1: v2 -> v0, E2: v0 -> v1); one pixel step changes E_k by
  // -(b.y - a.y) * 256 in x and (b.x - a.x) * 256 in y, so b_k by that times inv_area.
  const int ea[3] = {1, 2, 0}, eb[3] = {2, 0, 1};
  for (int k = 0; k < 3; ++k) {
    const WindowVertex a = t.p[ea[k]].w, b = t.p[eb[k]].w;
    gx[k] = static_cast<float>(-(b.y - a.y) * 256) * inv_area;  // d b_k / dx
    gy[k] = static_cast<float>((b.x - a.x) * 256) * inv_area;   // d b_k / dy
  }
  const float u = (w[0] * uk[0] + w[1] * uk[1]) + w[2] * uk[2];  // perspective-correct uv
  const float v = (w[0] * vk[0] + w[1] * vk[1]) + w[2] * vk[2];
  float qx[3], qy[3];
  for (int k = 0; k < 3; ++k) {
    qx[k] = gx[k] * t.p[k].inv_w;  // d pw_k / dx
    qy[k] = gy[k] * t.p[k].inv_w;
  }
  const float sx = (qx[0] + qx[1]) + qx[2], sy = (qy[0] + qy[1]) + qy[2];  // d s / dx, d s / dy
  // d(N/s) = (dN - (N/s) ds) / s with N = sum pw_k A_k: the numerators dN - u ds here; the LOD divides
  // by s^2 once (recipe 11.3).
  const float nux = ((qx[0] * uk[0] + qx[1] * uk[1]) + qx[2] * uk[2]) - u * sx;  // du/dx * s
  const float nvx = ((qx[0] * vk[0] + qx[1] * vk[1]) + qx[2] * vk[2]) - v * sx;
  const float nuy = ((qy[0] * uk[0] + qy[1] * uk[1]) + qy[2] * uk[2]) - u * sy;
  const float nvy = ((qy[0] * vk[0] + qy[1] * vk[1]) + qy[2] * vk[2]) - v * sy;
  const float* m = mat.uv_transform;  // u' = (m0 u + m1 v) + m2, v' = (m3 u + m4 v) + m5
  UvDerivatives d;  // the transformed numerators: d(u')/dx * s, ...
  d.nux = m[0] * nux + m[1] * nvx;
  d.nvx = m[3] * nux + m[4] * nvx;
  d.nuy = m[0] * nuy + m[1] * nvy;
  d.nvy = m[3] * nuy + m[4] * nvy;
  d.s = s;
  const float ut = (m[0] * u + m[1] * v) + m[2];
  const float vt = (m[3] * u + m[4] * v) + m[5];
  return sample_texture(tex, ut, vt, d);
}


// Recipe 8 for every covered pixel: the winner's perspective-correct attributes, p_k = (b_k / w_k) /
// sum; the unit normal (flat: the triangle's), negated for a drawn back face; gouraud: the facing's
// vertex colour. When some object's mesh has vertex colours, an albedo plane: kd * the interpolated
// colour for those objects, kd for the others (shade_gbuffer shades with it).
GBuffer resolve_gbuffer(const FrameSetup& setup, const Geometry& geo, const Visibility& vis, std::int64_t ox,
                        std::int64_t oy) {
  GBuffer g;
  g.width = setup.width;
  g.height = setup.height;
  const std::size_t n = g.pixel_count();
  const bool gouraud = setup.shading == ShadingMode::gouraud;
  bool any_tint = false;   // an albedo plane: some object has vertex colours or a texture
  bool any_table = false;  // a material plane: some object has a table of several materials
  for (const ObjectSetup& o : setup.objects) {
    any_tint = any_tint || o.mesh->has_colors();
    for (std::uint32_t k = 0; k < o.material_count; ++k)
      any_tint = any_tint || setup.materials[o.material + k].texture >= 0;
    any_table = any_table || o.material_count > 1;
  }
  if (any_tint) g.albedo.assign(3 * n, 0.0f);
  if (any_table) g.material.assign(n, kEmptyId);
  g.id.assign(n, kEmptyId);
  g.z.assign(n, std::numeric_limits<float>::infinity());
  g.normal.assign(3 * n, 0.0f);
  g.position.assign(3 * n, 0.0f);
  g.uv.assign(2 * n, 0.0f);
  if (gouraud) g.colour.assign(3 * n, 0.0f);
  for (std::size_t px = 0; px < n; ++px) {
    if (vis.winner[px] == kNoTriangle) continue;
    const Triangle& t = geo.triangles[vis.winner[px]];
    const std::int64_t i = std::int64_t(px % std::size_t(g.width)), j = std::int64_t(px / std::size_t(g.width));
    std::int64_t e[3];
    edge_values(t, 256 * i + ox, 256 * j + oy, e);  // the sample the raster tested
    const float inv_area = 1.0f / static_cast<float>(t.area);
    float b[3], pw[3], w[3];
    for (int k = 0; k < 3; ++k) b[k] = static_cast<float>(e[k]) * inv_area;  // as the raster computed them
    for (int k = 0; k < 3; ++k) pw[k] = b[k] * t.p[k].inv_w;
    const float s = (pw[0] + pw[1]) + pw[2];
    for (int k = 0; k < 3; ++k) w[k] = pw[k] / s;
    auto interp = [&](float a0, float a1, float a2) { return (w[0] * a0 + w[1] * a1) + w[2] * a2; };
    auto interp3 = [&](V3 ClipVertex::*field) {
      const V3 a = t.p[0].v->*field, bb = t.p[1].v->*field, c = t.p[2].v->*field;
      return V3{interp(a.x, bb.x, c.x), interp(a.y, bb.y, c.y), interp(a.z, bb.z, c.z)};
    };
    V3 nrm = setup.shading == ShadingMode::flat ? t.flat_normal : normalize(interp3(&ClipVertex::normal));
    if (!t.front) nrm = {-nrm.x, -nrm.y, -nrm.z};  // drawn back face: flipped normal
    const V3 pos = interp3(&ClipVertex::world);
    g.id[px] = t.object;
    if (any_table) g.material[px] = t.material;
    g.z[px] = interp(t.p[0].v->eye_depth, t.p[1].v->eye_depth, t.p[2].v->eye_depth);
    g.uv[px] = interp(t.p[0].v->uv[0], t.p[1].v->uv[0], t.p[2].v->uv[0]);      // perspective-correct u (0: no uvs)
    g.uv[n + px] = interp(t.p[0].v->uv[1], t.p[1].v->uv[1], t.p[2].v->uv[1]);  // and v, before the uv transform
    const V3* planes[] = {&nrm, &pos};
    std::vector<float>* outs[] = {&g.normal, &g.position};
    for (int k = 0; k < 2; ++k) {
      (*outs[k])[px] = planes[k]->x;
      (*outs[k])[n + px] = planes[k]->y;
      (*outs[k])[2 * n + px] = planes[k]->z;
    }
    if (gouraud) {
      const V3 c = t.front ? interp3(&ClipVertex::front) : interp3(&ClipVertex::back);
      g.colour[px] = c.x;
      g.colour[n + px] = c.y;
      g.colour[2 * n + px] = c.z;
    }
    if (any_tint) {
      const ObjectSetup& obj = setup.objects[t.object];
      const MaterialSetup& mat = setup.materials[t.material];
      const float* kd = mat.kd;
      V3 a{kd[0], kd[1], kd[2]};
      V3 c{1.0f, 1.0f, 1.0f};
      if (obj.mesh->has_colors()) c = interp3(&ClipVertex::tint);  // perspective-correct vertex colour
      if (mat.texture >= 0) {
        const glm::vec3 tex = texel_colour(setup, mat, t, w, s, inv_area);
        c = {c.x * tex.x, c.y * tex.y, c.z * tex.z};  // C * T
      }
      if (obj.mesh->has_colors() || mat.texture >= 0) {
        a = {kd[0] * c.x, kd[1] * c.y, kd[2] * c.z};  // albedo = kd * (C * T)
      }
      g.albedo[px] = a.x;
      g.albedo[n + px] = a.y;
      g.albedo[2 * n + px] = a.z;
    }
  }
  return g;
}

// Recipe 10 (anti-aliasing), outputs.samples = N = k*k > 1, one sample of the ordered grid at a time
// (s = b*k + a): visibility at sample s; the pixels whose triangle there is new to them are resolved
// and shaded at sample s (its first sample), and the value kept for the pixel's later samples; per
// channel acc = acc + v_s (v_s: the value of the triangle visible at sample s, the background where
// none; albedo 0 there), then mean = acc / N. Z, N, P, uv and id stay those of the pixel-centre
// pass. Memory: one visibility buffer and one colour frame at a time, the sums, and per pixel the
// values of its distinct triangles so far.
void average_samples(Frame& f, const FrameSetup& setup, const Geometry& geo, const Outputs& outputs) {
  Outputs colour;
  colour.pixel_type = PixelType::float32;
  colour.channels.clear();
  if (outputs.has(OutputChannel::rgba)) colour.channels.push_back(OutputChannel::rgba);
  if (outputs.has(OutputChannel::albedo)) colour.channels.push_back(OutputChannel::albedo);
  if (colour.channels.empty()) return;
  const bool rgba = colour.has(OutputChannel::rgba), albedo = colour.has(OutputChannel::albedo);
  const int k = sample_grid(outputs.samples);
  const std::size_t count = std::size_t(k * k);
  const std::size_t n = std::size_t(setup.width) * std::size_t(setup.height);
  struct Seen {
    std::uint32_t triangle;  // index in geo.triangles
    float value[7];          // R, G, B, A, albedo R, G, B shaded at the triangle's first sample
  };
  std::vector<std::vector<Seen>> seen(n);     // per pixel, in first-sample order
  std::vector<float> acc(7 * n, 0.0f);        // [channel][pixel]
  for (std::size_t s = 0; s < count; ++s) {
    const std::int64_t ox = kSampleOffsets[k - 1][s % std::size_t(k)], oy = kSampleOffsets[k - 1][s / std::size_t(k)];
    Visibility vis;  // step 1: the triangle visible at sample s
    vis.depth.assign(n, std::numeric_limits<float>::infinity());
    vis.winner.assign(n, kNoTriangle);
    raster_triangles(vis, setup, geo, ox, oy);
    Visibility fresh = vis;  // steps 2-3: only the pixels whose triangle is first seen here
    for (std::size_t px = 0; px < n; ++px)
      for (const Seen& e : seen[px])
        if (e.triangle == vis.winner[px]) fresh.winner[px] = kNoTriangle;
    const Frame shaded = shade_gbuffer(setup, resolve_gbuffer(setup, geo, fresh, ox, oy), colour);
    for (std::size_t px = 0; px < n; ++px) {  // step 4: v_s, in sample order
      float v[7];
      for (std::size_t c = 0; c < 4; ++c) v[c] = rgba ? shaded.rgba[c * n + px] : 0.0f;  // background if empty
      for (std::size_t c = 0; c < 3; ++c) v[4 + c] = albedo ? shaded.albedo[c * n + px] : 0.0f;
      if (fresh.winner[px] != kNoTriangle) {
        Seen e{fresh.winner[px], {}};
        std::copy(v, v + 7, e.value);
        seen[px].push_back(e);
      } else if (vis.winner[px] != kNoTriangle) {
        for (const Seen& e : seen[px])
          if (e.triangle == vis.winner[px]) std::copy(e.value, e.value + 7, v);  // its first sample's value
      }
      for (std::size_t c = 0; c < 7; ++c) acc[c * n + px] = acc[c * n + px] + v[c];
    }
  }
  const float div = static_cast<float>(count);
  for (std::size_t px = 0; px < n; ++px) {
    for (std::size_t c = 0; c < 4 && rgba; ++c) f.rgba[c * n + px] = acc[c * n + px] / div;  // mean (a division)
    for (std::size_t c = 0; c < 3 && albedo; ++c) f.albedo[c * n + px] = acc[(4 + c) * n + px] / div;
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

// The stages in the kernels' order (kernels/*.cl, same names): transform_vertices, shade_vertices
// (gouraud), setup_triangles, clip_triangles per object; raster_triangles; resolve_gbuffer;
// shade_gbuffer. (The device's binning has no twin: the reference visits every pixel of a box.)
Frame render_frame(const FrameSetup& setup, const Outputs& outputs) {
  Geometry geo;
  geo.vertices.reserve(setup.objects.size());
  for (std::size_t o = 0; o < setup.objects.size(); ++o) {
    geo.vertices.push_back(transform_vertices(setup.objects[o]));
    if (setup.shading == ShadingMode::gouraud) shade_vertices(setup, setup.objects[o], geo.vertices.back());
    std::vector<std::uint32_t> clip_list;
    setup_triangles(geo, setup, o, clip_list);
    clip_triangles(geo, setup, o, clip_list);
  }
  const std::size_t n = std::size_t(setup.width) * std::size_t(setup.height);
  Visibility vis;
  vis.depth.assign(n, std::numeric_limits<float>::infinity());
  vis.winner.assign(n, kNoTriangle);
  raster_triangles(vis, setup, geo, 128, 128);  // the pixel centres
  Frame f = shade_gbuffer(setup, resolve_gbuffer(setup, geo, vis, 128, 128), outputs);
  if (outputs.samples > 1) average_samples(f, setup, geo, outputs);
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
    render_each(scene, [&](std::size_t, Frame&& f) { frames.push_back(std::move(f)); }, times);
    return frames;
  }
  void render_each(const Scene& scene, const FrameSink& sink, PhaseTimes* times) override {
    double total_ms = 0;
    for (std::size_t c = 0; c < scene.cameras.size(); ++c) {
      const auto t0 = std::chrono::steady_clock::now();
      const FrameSetup setup = prepare_frame(scene, c);
      Frame f = ref::render_frame(setup, scene.outputs);
      f.attributes["backend"] = backend_name();
      f.attributes["device"] = device_name();
      total_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      sink(c, std::move(f));
    }
    if (times) (*times)["render"] += total_ms;  // the reference does not split its phases
  }
  std::vector<Frame> shade_gbuffer(const GBuffer& gbuffer, const std::vector<FrameSetup>& setups,
                                   const Outputs& outputs, PhaseTimes* times) override {
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<Frame> frames;
    for (const FrameSetup& setup : setups) {
      Frame f = ref::shade_gbuffer(setup, gbuffer, outputs);
      f.attributes["backend"] = backend_name();
      f.attributes["device"] = device_name();
      frames.push_back(std::move(f));
    }
    if (times) (*times)["shade"] += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return frames;
  }
};

}  // namespace

std::unique_ptr<Renderer> make_reference_renderer() { return std::make_unique<ReferenceRenderer>(); }

}  // namespace clshade
