// Shape generator (sphere, torus, plane, box, lumpy blob) with analytic normals and CCW front faces
// seen from outside, plus the PLY (binary little-endian) and OBJ writers used by tools and tests.
#include <bit>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <stdexcept>
#include <string>

#include "render/mesh/mesh.h"

namespace clshade {

namespace {

constexpr double kPi = std::numbers::pi;
constexpr long long kMaxGenVertices = 1ll << 26;  // keeps every generator count far from uint32 overflow

void check_counts(const char* what, long long a, int min_a, long long b, int min_b) {
  if (a < min_a || b < min_b || (a + 1) * (b + 1) > kMaxGenVertices)
    throw std::invalid_argument(std::string(what) + ": subdivision counts out of range (" + std::to_string(a) +
                                ", " + std::to_string(b) + ")");
}

void push3(std::vector<float>& v, double x, double y, double z) {
  v.push_back(static_cast<float>(x));
  v.push_back(static_cast<float>(y));
  v.push_back(static_cast<float>(z));
}

void push_tri(Mesh& m, std::size_t a, std::size_t b, std::size_t c) {
  m.indices.push_back(static_cast<std::uint32_t>(a));
  m.indices.push_back(static_cast<std::uint32_t>(b));
  m.indices.push_back(static_cast<std::uint32_t>(c));
}

// Unit direction at polar angle phi (from +y) and azimuth lambda.
void sphere_dir(double phi, double lambda, double d[3]) {
  d[0] = std::sin(phi) * std::cos(lambda);
  d[1] = std::cos(phi);
  d[2] = std::sin(phi) * std::sin(lambda);
}

// A closed UV sphere topology: one vertex per pole, no seam duplicates, so every edge is shared by
// exactly two triangles. `vertex(d)` appends the position and normal for unit direction d.
template <class VertexFn>
Mesh sphere_topology(int segments, int rings, VertexFn vertex) {
  Mesh m;
  const std::size_t seg = static_cast<std::size_t>(segments);
  const std::size_t inner = static_cast<std::size_t>(rings - 1);  // rings of vertices between the poles
  m.positions.reserve(3 * (2 + seg * inner));
  m.normals.reserve(3 * (2 + seg * inner));
  double d[3];
  sphere_dir(0.0, 0.0, d);
  vertex(m, d);  // north pole: vertex 0
  for (std::size_t r = 1; r <= inner; ++r)
    for (std::size_t s = 0; s < seg; ++s) {
      sphere_dir(kPi * static_cast<double>(r) / rings, 2.0 * kPi * static_cast<double>(s) / segments, d);
      vertex(m, d);
    }
  sphere_dir(kPi, 0.0, d);
  vertex(m, d);  // south pole: last vertex
  const std::size_t north = 0, south = 1 + seg * inner;
  auto at = [&](std::size_t r, std::size_t s) { return 1 + (r - 1) * seg + s % seg; };
  // d/dlambda x d/dphi points outward, so (r,s) -> (r,s+1) -> (r+1,...) is counter-clockwise outside.
  for (std::size_t s = 0; s < seg; ++s) push_tri(m, north, at(1, s + 1), at(1, s));
  for (std::size_t r = 1; r < inner; ++r)
    for (std::size_t s = 0; s < seg; ++s) {
      push_tri(m, at(r, s), at(r, s + 1), at(r + 1, s + 1));
      push_tri(m, at(r, s), at(r + 1, s + 1), at(r + 1, s));
    }
  for (std::size_t s = 0; s < seg; ++s) push_tri(m, south, at(inner, s), at(inner, s + 1));
  return m;
}

// The blob's displacement f(d) on the unit sphere (a fixed sum of sinusoids) and its 3D gradient.
double blob_f(const double d[3], double grad[3]) {
  const double x = d[0], y = d[1], z = d[2];
  const double a1 = 0.10, a2 = 0.06, a3 = 0.08;
  const double s1 = std::sin(5 * x + 0.3), c1 = std::cos(5 * x + 0.3), c4 = std::cos(4 * y), s4 = std::sin(4 * y);
  const double ph3 = 3 * x + 5 * y - 2 * z;
  const double f = a1 * s1 * c4 + a2 * std::sin(7 * z + 1.1) + a3 * std::cos(ph3);
  grad[0] = a1 * 5 * c1 * c4 - a3 * 3 * std::sin(ph3);
  grad[1] = -a1 * 4 * s1 * s4 - a3 * 5 * std::sin(ph3);
  grad[2] = a2 * 7 * std::cos(7 * z + 1.1) + a3 * 2 * std::sin(ph3);
  return f;
}

void put_le32(std::vector<std::uint8_t>& out, std::uint32_t v) {
  for (int k = 0; k < 4; ++k) out.push_back(static_cast<std::uint8_t>(v >> (8 * k)));
}

}  // namespace

Mesh make_uv_sphere(float radius, int segments, int rings) {
  check_counts("make_uv_sphere", segments, 3, rings, 2);
  return sphere_topology(segments, rings, [radius](Mesh& m, const double d[3]) {
    push3(m.positions, radius * d[0], radius * d[1], radius * d[2]);  // p = radius * d
    push3(m.normals, d[0], d[1], d[2]);                                // n = d
  });
}

Mesh make_blob(float radius, int segments, int rings) {
  check_counts("make_blob", segments, 3, rings, 2);
  return sphere_topology(segments, rings, [radius](Mesh& m, const double d[3]) {
    double g[3];
    const double r = radius * (1.0 + blob_f(d, g));  // |f| <= 0.24, so r > 0 (star-shaped)
    push3(m.positions, r * d[0], r * d[1], r * d[2]);
    // Surface p = r(d) d: normal ~ r d - radius * grad_S f, grad_S = tangential part of the 3D gradient.
    const double gd = g[0] * d[0] + g[1] * d[1] + g[2] * d[2];
    double n[3];
    for (int k = 0; k < 3; ++k) n[k] = r * d[k] - radius * (g[k] - gd * d[k]);
    const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    push3(m.normals, n[0] / len, n[1] / len, n[2] / len);
  });
}

Mesh make_torus(float major_radius, float minor_radius, int major_segments, int minor_segments) {
  check_counts("make_torus", major_segments, 3, minor_segments, 3);
  Mesh m;
  const std::size_t nu = static_cast<std::size_t>(major_segments), nv = static_cast<std::size_t>(minor_segments);
  for (std::size_t i = 0; i < nu; ++i)
    for (std::size_t j = 0; j < nv; ++j) {
      const double u = 2.0 * kPi * static_cast<double>(i) / major_segments;  // around the y axis
      const double v = 2.0 * kPi * static_cast<double>(j) / minor_segments;  // around the tube
      const double n[3] = {std::cos(v) * std::cos(u), std::sin(v), std::cos(v) * std::sin(u)};
      const double ring = major_radius + minor_radius * std::cos(v);  // distance from the y axis
      push3(m.positions, ring * std::cos(u), minor_radius * std::sin(v), ring * std::sin(u));
      push3(m.normals, n[0], n[1], n[2]);
    }
  auto at = [&](std::size_t i, std::size_t j) { return (i % nu) * nv + j % nv; };
  // d/dv x d/du points outward: (i,j) -> (i,j+1) -> (i+1,j+1) is counter-clockwise from outside.
  for (std::size_t i = 0; i < nu; ++i)
    for (std::size_t j = 0; j < nv; ++j) {
      push_tri(m, at(i, j), at(i, j + 1), at(i + 1, j + 1));
      push_tri(m, at(i, j), at(i + 1, j + 1), at(i + 1, j));
    }
  return m;
}

Mesh make_plane(float size_x, float size_z, int div_x, int div_z) {
  check_counts("make_plane", div_x, 1, div_z, 1);
  Mesh m;
  const std::size_t nx = static_cast<std::size_t>(div_x) + 1, nz = static_cast<std::size_t>(div_z) + 1;
  for (std::size_t i = 0; i < nx; ++i)
    for (std::size_t j = 0; j < nz; ++j) {
      const double x = size_x * (static_cast<double>(i) / div_x - 0.5);
      const double z = size_z * (static_cast<double>(j) / div_z - 0.5);
      push3(m.positions, x, 0.0, z);
      push3(m.normals, 0.0, 1.0, 0.0);
    }
  auto at = [&](std::size_t i, std::size_t j) { return i * nz + j; };
  // e_z x e_x = +y: (i,j) -> (i,j+1) -> (i+1,j+1) is counter-clockwise seen from above.
  for (std::size_t i = 0; i + 1 < nx; ++i)
    for (std::size_t j = 0; j + 1 < nz; ++j) {
      push_tri(m, at(i, j), at(i, j + 1), at(i + 1, j + 1));
      push_tri(m, at(i, j), at(i + 1, j + 1), at(i + 1, j));
    }
  return m;
}

Mesh make_box(float sx, float sy, float sz) {
  Mesh m;
  const double h[3] = {0.5 * sx, 0.5 * sy, 0.5 * sz};
  // Each face: normal axis n (with sign) and tangent axes a, b with a x b = n.
  struct Face { int n, a, b; double sign; };
  static constexpr Face kFaces[6] = {{0, 1, 2, 1}, {0, 2, 1, -1}, {1, 2, 0, 1},
                                     {1, 0, 2, -1}, {2, 0, 1, 1}, {2, 1, 0, -1}};
  for (const Face& f : kFaces) {
    const std::size_t base = m.vertex_count();
    static constexpr double kCorner[4][2] = {{-1, -1}, {1, -1}, {1, 1}, {-1, 1}};  // (a, b) signs, CCW
    for (const auto& c : kCorner) {
      double p[3] = {0, 0, 0}, n[3] = {0, 0, 0};
      p[f.n] = f.sign * h[f.n];
      p[f.a] = c[0] * h[f.a];
      p[f.b] = c[1] * h[f.b];
      n[f.n] = f.sign;
      push3(m.positions, p[0], p[1], p[2]);
      push3(m.normals, n[0], n[1], n[2]);
    }
    push_tri(m, base, base + 1, base + 2);
    push_tri(m, base, base + 2, base + 3);
  }
  return m;
}

std::vector<std::uint8_t> write_ply(const Mesh& mesh) {
  const std::string header = "ply\nformat binary_little_endian 1.0\ncomment written by clshade\nelement vertex " +
                             std::to_string(mesh.vertex_count()) +
                             "\nproperty float x\nproperty float y\nproperty float z\n"
                             "property float nx\nproperty float ny\nproperty float nz\n" +
                             std::string(mesh.has_colors() ? "property float red\nproperty float green\nproperty float blue\n" : "") +
                             "element face " + std::to_string(mesh.triangle_count()) +
                             "\nproperty list uchar uint vertex_indices\nend_header\n";
  std::vector<std::uint8_t> out(header.begin(), header.end());
  out.reserve(out.size() + mesh.vertex_count() * 24 + mesh.triangle_count() * 13);
  const bool has_normals = mesh.normals.size() == mesh.positions.size();
  for (std::size_t v = 0; v < mesh.vertex_count(); ++v) {
    for (std::size_t k = 0; k < 3; ++k) put_le32(out, std::bit_cast<std::uint32_t>(mesh.positions[3 * v + k]));
    for (std::size_t k = 0; k < 3; ++k)
      put_le32(out, std::bit_cast<std::uint32_t>(has_normals ? mesh.normals[3 * v + k] : 0.0f));
    if (mesh.has_colors())
      for (std::size_t k = 0; k < 3; ++k) put_le32(out, std::bit_cast<std::uint32_t>(mesh.colors[3 * v + k]));
  }
  for (std::size_t t = 0; t < mesh.triangle_count(); ++t) {
    out.push_back(3);
    for (std::size_t k = 0; k < 3; ++k) put_le32(out, mesh.indices[3 * t + k]);
  }
  return out;
}

std::string write_obj(const Mesh& mesh) {
  std::string out = "# written by clshade\n";
  char line[128];
  const bool has_normals = mesh.normals.size() == mesh.positions.size();
  // %.9g round-trips every float exactly.
  for (std::size_t v = 0; v < mesh.vertex_count(); ++v) {
    if (mesh.has_colors())  // the common "v x y z r g b" extension
      std::snprintf(line, sizeof line, "v %.9g %.9g %.9g %.9g %.9g %.9g\n", double{mesh.positions[3 * v]},
                    double{mesh.positions[3 * v + 1]}, double{mesh.positions[3 * v + 2]}, double{mesh.colors[3 * v]},
                    double{mesh.colors[3 * v + 1]}, double{mesh.colors[3 * v + 2]});
    else
      std::snprintf(line, sizeof line, "v %.9g %.9g %.9g\n", double{mesh.positions[3 * v]},
                    double{mesh.positions[3 * v + 1]}, double{mesh.positions[3 * v + 2]});
    out += line;
  }
  if (has_normals)
    for (std::size_t v = 0; v < mesh.vertex_count(); ++v) {
      std::snprintf(line, sizeof line, "vn %.9g %.9g %.9g\n", double{mesh.normals[3 * v]},
                    double{mesh.normals[3 * v + 1]}, double{mesh.normals[3 * v + 2]});
      out += line;
    }
  for (std::size_t t = 0; t < mesh.triangle_count(); ++t) {
    const unsigned long a = mesh.indices[3 * t] + 1ul, b = mesh.indices[3 * t + 1] + 1ul,
                        c = mesh.indices[3 * t + 2] + 1ul;
    if (has_normals)
      std::snprintf(line, sizeof line, "f %lu//%lu %lu//%lu %lu//%lu\n", a, a, b, b, c, c);
    else
      std::snprintf(line, sizeof line, "f %lu %lu %lu\n", a, b, c);
    out += line;
  }
  return out;
}

}  // namespace clshade
