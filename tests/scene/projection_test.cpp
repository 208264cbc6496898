// Tests of render/projection.h: the seed's worked numbers, agreement with glm's reference matrices,
// and the properties of the normalizing transformation (x, y agreement, depth order, unhinging).
#include "render/scene/projection.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <random>
#include <stdexcept>
#include <vector>

#include <glm/gtc/matrix_transform.hpp>

namespace clshade {
namespace {

constexpr double kPi = std::numbers::pi;

double deg(double radians) { return radians * 180.0 / kPi; }
double rad(double degrees) { return degrees * kPi / 180.0; }

// Expects every element of a and b to agree within tol (prints the first differing element).
void expect_mat_near(const glm::dmat4& a, const glm::dmat4& b, double tol) {
  for (int c = 0; c < 4; ++c)
    for (int r = 0; r < 4; ++r) ASSERT_NEAR(a[c][r], b[c][r], tol) << "row " << r << ", column " << c;
}

// Row-major literal as written in the seed text.
glm::dmat4 rows(std::initializer_list<std::initializer_list<double>> rs) {
  glm::dmat4 m(0.0);
  int r = 0;
  for (const auto& row : rs) {
    int c = 0;
    for (double v : row) m[c++][r] = v;
    ++r;
  }
  return m;
}

glm::dvec3 project(const glm::dmat4& m, const glm::dvec3& p) {
  return perspective_divide(m * glm::dvec4(p, 1.0));
}

TEST(SimplePerspective, MatrixAndDivision) {
  const double d = 2.5;
  const glm::dmat4 m = simple_perspective(d);
  expect_mat_near(m, rows({{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 1 / d, 0}}), 0.0);
  const glm::dvec4 p(3.0, -4.0, 10.0, 1.0);
  const glm::dvec4 q = m * p;
  EXPECT_EQ(q, glm::dvec4(3.0, -4.0, 10.0, 10.0 / d));  // q = (x, y, z, z/d)
  const glm::dvec3 s = perspective_divide(q);
  EXPECT_DOUBLE_EQ(s.x, 3.0 / (10.0 / d));  // x_p = x / (z/d)
  EXPECT_DOUBLE_EQ(s.y, -4.0 / (10.0 / d));
  EXPECT_DOUBLE_EQ(s.z, d);                 // z_p = d: every point lands on the plane
  EXPECT_THROW(simple_perspective(0.0), std::invalid_argument);
  EXPECT_THROW(perspective_divide(glm::dvec4(1, 2, 3, 0)), std::domain_error);
}

TEST(GlMatrices, FrustumEqualsGlm) {
  const double sets[][6] = {{-1, 1, -1, 1, 0.1, 100}, {-2, 3, -0.5, 1.5, 1, 10}, {0.2, 0.9, -0.3, -0.1, 0.01, 5000}};
  for (const auto& s : sets)
    expect_mat_near(frustum(s[0], s[1], s[2], s[3], s[4], s[5]), glm::frustum(s[0], s[1], s[2], s[3], s[4], s[5]),
                    1e-6);
  EXPECT_THROW(frustum(1, 1, -1, 1, 1, 2), std::invalid_argument);
}

TEST(GlMatrices, PerspectiveEqualsGlm) {
  const double sets[][4] = {{60, 16.0 / 9.0, 0.1, 100}, {90, 1, 1, 2}, {10, 0.5, 0.01, 1e4}, {170, 2.35, 3, 7}};
  for (const auto& s : sets)
    expect_mat_near(perspective(s[0], s[1], s[2], s[3]), glm::perspective(rad(s[0]), s[1], s[2], s[3]), 1e-6);
  EXPECT_THROW(perspective(180, 1, 1, 2), std::invalid_argument);
  EXPECT_THROW(perspective(0, 1, 1, 2), std::invalid_argument);
}

TEST(GlMatrices, OrthoEqualsGlm) {
  const double sets[][6] = {{-1, 1, -1, 1, -1, 1}, {0, 640, 480, 0, 0.5, 20}, {-3, -1, 2, 5, -10, 10}};
  for (const auto& s : sets)
    expect_mat_near(ortho(s[0], s[1], s[2], s[3], s[4], s[5]), glm::ortho(s[0], s[1], s[2], s[3], s[4], s[5]), 1e-6);
}

TEST(GlMatrices, LookAtEqualsGlm) {
  const glm::dvec3 sets[][3] = {{{0, 0, 5}, {0, 0, 0}, {0, 1, 0}},
                                {{3, 4, -2}, {-1, 0.5, 2}, {0, 1, 0}},
                                {{1, 2, 3}, {1, -5, 3.1}, {0, 0, 1}},
                                {{-7, 0.1, 0.2}, {2, 2, 2}, {0.3, 1, -0.2}}};
  for (const auto& s : sets) expect_mat_near(look_at(s[0], s[1], s[2]), glm::lookAt(s[0], s[1], s[2]), 1e-6);
  EXPECT_THROW(look_at({1, 1, 1}, {1, 1, 1}, {0, 1, 0}), std::invalid_argument);
  EXPECT_THROW(look_at({0, 0, 0}, {0, 5, 0}, {0, 1, 0}), std::invalid_argument);
  EXPECT_THROW(look_at({0, 0, 0}, {0, 0, -1}, {0, 0, 0}), std::invalid_argument);
}

TEST(Normalizing, UnhingingMatrixForCMinusHalf) {
  expect_mat_near(unhinging(-0.5), rows({{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 2, 1}, {0, 0, -1, 0}}), 0.0);
  EXPECT_THROW(unhinging(0.0), std::invalid_argument);
  EXPECT_THROW(unhinging(-1.0), std::invalid_argument);
}

TEST(Normalizing, WorkedExampleCorners) {
  const glm::dmat4 m = unhinging(-0.5);
  // Far-plane corners map to themselves (w stays 1).
  EXPECT_EQ(m * glm::dvec4(-1, 1, -1, 1), glm::dvec4(-1, 1, -1, 1));
  EXPECT_EQ(m * glm::dvec4(1, -1, -1, 1), glm::dvec4(1, -1, -1, 1));
  // Near-plane corners (-c, c, c, 1) -> (-1/2, 1/2, 0, 1/2) -> (-1, 1, 0) after homogenizing.
  const glm::dvec4 q = m * glm::dvec4(-0.5, 0.5, -0.5, 1);
  EXPECT_EQ(q, glm::dvec4(-0.5, 0.5, 0, 0.5));
  EXPECT_EQ(perspective_divide(q), glm::dvec3(-1, 1, 0));
  EXPECT_EQ(perspective_divide(m * glm::dvec4(0.5, -0.5, -0.5, 1)), glm::dvec3(1, -1, 0));
}

TEST(Normalizing, ScaleMatrix) {
  const double tw = rad(70), th = rad(40), f = 25;
  const glm::dmat4 s = normalizing_scale(tw, th, f);
  EXPECT_DOUBLE_EQ(s[0][0], 1 / (f * std::tan(tw / 2)));
  EXPECT_DOUBLE_EQ(s[1][1], 1 / (f * std::tan(th / 2)));
  EXPECT_DOUBLE_EQ(s[2][2], 1 / f);
  EXPECT_DOUBLE_EQ(s[3][3], 1);
  // A far-plane corner of the frustum goes to (1, 1, -1).
  const glm::dvec4 corner = s * glm::dvec4(f * std::tan(tw / 2), f * std::tan(th / 2), -f, 1);
  EXPECT_NEAR(corner.x, 1, 1e-12);
  EXPECT_NEAR(corner.y, 1, 1e-12);
  EXPECT_NEAR(corner.z, -1, 1e-12);
  // Composite: the near plane goes to z = 0, the far plane to z = -1.
  const glm::dmat4 n = normalizing_perspective(tw, th, 5, f);
  EXPECT_NEAR(project(n, {0.3, 0.2, -5}).z, 0, 1e-12);
  EXPECT_NEAR(project(n, {0.3, 0.2, -f}).z, -1, 1e-12);
}

// Random points inside a frustum (eye space, -far <= z <= -near, inside the side planes).
std::vector<glm::dvec3> random_frustum_points(double tan_w, double tan_h, double n, double f, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u01(0.0, 1.0), u11(-1.0, 1.0);
  std::vector<glm::dvec3> pts;
  for (int i = 0; i < 200; ++i) {
    const double depth = n + (f - n) * u01(rng);
    pts.push_back({u11(rng) * depth * tan_w, u11(rng) * depth * tan_h, -depth});
  }
  return pts;
}

TEST(Normalizing, AgreesWithGluPerspectiveAndKeepsDepthOrder) {
  const double params[][4] = {{60, 16.0 / 9.0, 0.1, 100}, {45, 1, 2, 3}, {100, 0.75, 0.5, 50}};
  unsigned seed = 1;
  for (const auto& pr : params) {
    const double fovy = pr[0], aspect = pr[1], n = pr[2], f = pr[3];
    const double tan_h = std::tan(rad(fovy) / 2);
    const double tan_w = aspect * tan_h;  // tan(theta_w/2) = aspect * tan(fovy/2)
    const glm::dmat4 norm = normalizing_perspective(2 * std::atan(tan_w), rad(fovy), n, f);
    const glm::dmat4 glu = perspective(fovy, aspect, n, f);
    auto pts = random_frustum_points(tan_w, tan_h, n, f, seed++);
    std::sort(pts.begin(), pts.end(), [](const auto& a, const auto& b) { return a.z > b.z; });  // near first
    double prev_norm = 1, prev_glu = -2;
    for (const auto& p : pts) {
      const glm::dvec3 a = project(norm, p), b = project(glu, p);
      EXPECT_NEAR(a.x, b.x, 1e-9);
      EXPECT_NEAR(a.y, b.y, 1e-9);
      EXPECT_LE(std::abs(a.x), 1 + 1e-12);
      EXPECT_LE(std::abs(a.y), 1 + 1e-12);
      // Depth order: farther points get smaller canonical z (0 near, -1 far) and larger GL NDC z.
      EXPECT_LT(a.z, prev_norm);
      EXPECT_GT(b.z, prev_glu);
      EXPECT_GE(a.z, -1 - 1e-12);
      EXPECT_LE(a.z, 1e-12);
      prev_norm = a.z;
      prev_glu = b.z;
    }
  }
}

TEST(Normalizing, NearerPointsAreEnlargedMore) {
  const double tw = rad(80), th = rad(60), n = 1, f = 10;
  const glm::dmat4 s = normalizing_scale(tw, th, f);
  const glm::dmat4 m = normalizing_perspective(tw, th, n, f);
  // The same lateral offset at decreasing distance: the enlargement x_ndc / x_S (after S_xyz) grows
  // as the point approaches the near plane, and equals 1 on the far plane and 1/|c| on the near plane.
  double prev = 0;
  for (double depth = f; depth >= n; depth -= 0.5) {
    const glm::dvec4 p(0.4, 0.3, -depth, 1);
    const double xs = (s * p).x;
    const double factor = project(m, glm::dvec3(p)).x / xs;
    EXPECT_GT(factor, prev) << "depth " << depth;
    prev = factor;
  }
  const glm::dvec4 far_p(0.4, 0.3, -f, 1), near_p(0.4, 0.3, -n, 1);
  EXPECT_NEAR(project(m, glm::dvec3(far_p)).x / (s * far_p).x, 1.0, 1e-12);
  EXPECT_NEAR(project(m, glm::dvec3(near_p)).x / (s * near_p).x, f / n, 1e-9);
}

TEST(ProjectionMatrix, EachKind) {
  Projection p;
  p.kind = ProjectionKind::perspective;
  p.fovy = 50;
  p.aspect = 1.5;
  p.near = 0.5;
  p.far = 40;
  expect_mat_near(projection_matrix(p), glm::perspective(rad(50.0), 1.5, 0.5, 40.0), 1e-12);
  p.kind = ProjectionKind::frustum;
  p.left = -0.3, p.right = 0.5, p.bottom = -0.2, p.top = 0.25;
  expect_mat_near(projection_matrix(p), glm::frustum(-0.3, 0.5, -0.2, 0.25, 0.5, 40.0), 1e-12);
  p.kind = ProjectionKind::orthographic;
  expect_mat_near(projection_matrix(p), glm::ortho(-0.3, 0.5, -0.2, 0.25, 0.5, 40.0), 1e-12);
  p.kind = ProjectionKind::angles;
  p.width_angle = 70;
  p.height_angle = 45;
  const double hw = 0.5 * std::tan(rad(35)), hh = 0.5 * std::tan(rad(22.5));
  expect_mat_near(projection_matrix(p), glm::frustum(-hw, hw, -hh, hh, 0.5, 40.0), 1e-12);
  p.width_angle = 180;
  EXPECT_THROW(projection_matrix(p), std::invalid_argument);
}

TEST(ProjectionMatrix, AnglesAgreesWithNormalizingTransform) {
  Projection p;
  p.kind = ProjectionKind::angles;
  p.width_angle = 75;
  p.height_angle = 50;
  p.near = 0.25;
  p.far = 30;
  const glm::dmat4 gl = projection_matrix(p);
  const glm::dmat4 norm = normalizing_perspective(rad(p.width_angle), rad(p.height_angle), p.near, p.far);
  auto pts = random_frustum_points(std::tan(rad(75) / 2), std::tan(rad(50) / 2), p.near, p.far, 42);
  std::sort(pts.begin(), pts.end(), [](const auto& a, const auto& b) { return a.z > b.z; });
  double prev_gl = -2, prev_norm = 1;
  for (const auto& q : pts) {
    const glm::dvec3 a = project(gl, q), b = project(norm, q);
    EXPECT_NEAR(a.x, b.x, 1e-9);
    EXPECT_NEAR(a.y, b.y, 1e-9);
    EXPECT_GT(a.z, prev_gl);
    EXPECT_LT(b.z, prev_norm);
    prev_gl = a.z;
    prev_norm = b.z;
  }
  EXPECT_NEAR(deg(2 * std::atan(1 / gl[0][0])), 75, 1e-9);  // glFrustum's x scale is n / (n tan(tw/2))
}

// The pinhole matrix by hand: fx = 500, fy = 400, cx = 300.25, cy = 190.75, 640 x 480, n = 0.5, f = 50.
// Rows (OpenGL eye): [2fx/w, 0, (w - 1 - 2cx)/w, 0; 0, 2fy/h, -(h - 1 - 2cy)/h, 0; 0, 0, -(f+n)/(f-n),
// -2fn/(f-n); 0, 0, -1, 0]: (639 - 600.5)/640 = 0.06015625, -(479 - 381.5)/480 = -0.203125.
TEST(IntrinsicsProjection, MatrixByHand) {
  const glm::dmat4 m = intrinsics_projection(500, 400, 300.25, 190.75, 640, 480, 0.5, 50);
  expect_mat_near(m,
                  rows({{1000.0 / 640, 0, 0.06015625, 0},
                        {0, 800.0 / 480, -0.203125, 0},
                        {0, 0, -50.5 / 49.5, -50.0 / 49.5},
                        {0, 0, -1, 0}}),
                  1e-12);
  EXPECT_THROW(intrinsics_projection(0, 400, 1, 1, 640, 480, 0.5, 50), std::invalid_argument);
  EXPECT_THROW(intrinsics_projection(500, 400, 1, 1, 640, 480, 0, 50), std::invalid_argument);
}

// OpenCV pixel (u, v) of an OpenCV camera point (x, y, z): u = fx x / z + cx, v = fy y / z + cy; the
// window coordinate of docs/recipe.md (0 at the image's left / top edge) is u + 0.5, v + 0.5.
TEST(IntrinsicsProjection, PointsLandOnTheirPixelCentres) {
  const double fx = 500, fy = 400, cx = 300.25, cy = 190.75;
  const int w = 640, h = 480;
  const glm::dmat4 m = intrinsics_projection(fx, fy, cx, cy, w, h, 0.5, 50);
  struct Case { double x, y, z, u, v; };
  // (u, v) by hand: u = 500 x / z + 300.25, v = 400 y / z + 190.75.
  const Case cases[] = {
      {0, 0, 2, 300.25, 190.75},         // the principal point
      {-0.801, -0.70375, 2, 100, 50},    // (100 - 300.25) * 2 / 500, (50 - 190.75) * 2 / 400
      {1.2, 0.6, 3, 500.25, 270.75},     // 500 * 0.4 + 300.25, 400 * 0.2 + 190.75
      {-1.202, -0.955, 2, -0.25, -0.25},  // (-0.25 - 300.25) * 2 / 500, (-0.25 - 190.75) * 2 / 400: near the corner
  };
  for (const Case& c : cases) {
    const glm::dvec3 ndc = project(m * opencv_to_opengl(), glm::dvec3(c.x, c.y, c.z));
    const double xw = (ndc.x + 1) * 0.5 * w, yw = (1 - ndc.y) * 0.5 * h;  // docs/recipe.md step 4
    EXPECT_NEAR(xw, c.u + 0.5, 1e-9) << c.x << " " << c.y << " " << c.z;
    EXPECT_NEAR(yw, c.v + 0.5, 1e-9) << c.x << " " << c.y << " " << c.z;
  }
}

}  // namespace
}  // namespace clshade
