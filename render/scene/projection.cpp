// The seed's projection math in double: simple perspective onto z = d, glFrustum / gluPerspective /
// glOrtho / gluLookAt written out element by element, and the normalizing transformation
// N_perspective = M_pt * S_xyz. Matrices are glm column-major: m[col][row].
#include "render/scene/projection.h"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace clshade {
namespace {

// Builds a matrix from its rows as written in the seed text (row-major literal -> column-major glm).
glm::dmat4 from_rows(const double r[4][4]) {
  glm::dmat4 m(0.0);
  for (int row = 0; row < 4; ++row)
    for (int col = 0; col < 4; ++col) m[col][row] = r[row][col];
  return m;
}

void require(bool ok, const char* function, const std::string& rule) {
  if (!ok) throw std::invalid_argument(std::string(function) + ": " + rule);
}

bool finite_all(std::initializer_list<double> xs) {
  for (double x : xs)
    if (!std::isfinite(x)) return false;
  return true;
}

}  // namespace

glm::dmat4 simple_perspective(double d) {
  require(std::isfinite(d) && d != 0.0, "simple_perspective", "d must be finite and non-zero");
  const double r[4][4] = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 1.0 / d, 0}};
  return from_rows(r);  // q = (x, y, z, z/d)
}

glm::dvec3 perspective_divide(const glm::dvec4& q) {
  if (q.w == 0.0 || !std::isfinite(q.w)) throw std::domain_error("perspective_divide: w must be finite and non-zero");
  return glm::dvec3(q.x / q.w, q.y / q.w, q.z / q.w);  // homogenization: divide by the fourth coordinate
}

glm::dmat4 frustum(double l, double r, double b, double t, double n, double f) {
  require(finite_all({l, r, b, t, n, f}), "frustum", "parameters must be finite");
  require(l != r && b != t && n != f, "frustum", "left != right, bottom != top, near != far required");
  // glFrustum (OpenGL 2.1 reference page), rows:
  // [2n/(r-l), 0, (r+l)/(r-l), 0; 0, 2n/(t-b), (t+b)/(t-b), 0; 0, 0, -(f+n)/(f-n), -2fn/(f-n); 0, 0, -1, 0]
  const double m[4][4] = {{2 * n / (r - l), 0, (r + l) / (r - l), 0},
                          {0, 2 * n / (t - b), (t + b) / (t - b), 0},
                          {0, 0, -(f + n) / (f - n), -2 * f * n / (f - n)},
                          {0, 0, -1, 0}};
  return from_rows(m);
}

glm::dmat4 perspective(double fovy_degrees, double aspect, double n, double f) {
  require(finite_all({fovy_degrees, aspect, n, f}), "perspective", "parameters must be finite");
  require(fovy_degrees > 0 && fovy_degrees < 180, "perspective", "fovy must be within (0, 180) degrees");
  require(aspect != 0 && n != f, "perspective", "aspect != 0 and near != far required");
  // gluPerspective: g = cot(fovy/2); rows [g/aspect,0,0,0; 0,g,0,0; 0,0,(f+n)/(n-f),2fn/(n-f); 0,0,-1,0].
  const double g = 1.0 / std::tan(fovy_degrees * (std::numbers::pi / 180.0) / 2.0);
  const double m[4][4] = {{g / aspect, 0, 0, 0},
                          {0, g, 0, 0},
                          {0, 0, (f + n) / (n - f), 2 * f * n / (n - f)},
                          {0, 0, -1, 0}};
  return from_rows(m);
}

glm::dmat4 ortho(double l, double r, double b, double t, double n, double f) {
  require(finite_all({l, r, b, t, n, f}), "ortho", "parameters must be finite");
  require(l != r && b != t && n != f, "ortho", "left != right, bottom != top, near != far required");
  // glOrtho, rows [2/(r-l),0,0,-(r+l)/(r-l); 0,2/(t-b),0,-(t+b)/(t-b); 0,0,-2/(f-n),-(f+n)/(f-n); 0,0,0,1].
  const double m[4][4] = {{2 / (r - l), 0, 0, -(r + l) / (r - l)},
                          {0, 2 / (t - b), 0, -(t + b) / (t - b)},
                          {0, 0, -2 / (f - n), -(f + n) / (f - n)},
                          {0, 0, 0, 1}};
  return from_rows(m);
}

glm::dmat4 look_at(const glm::dvec3& eye, const glm::dvec3& target, const glm::dvec3& up) {
  const glm::dvec3 d = target - eye;
  require(finite_all({d.x, d.y, d.z, up.x, up.y, up.z}), "look_at", "eye, target and up must be finite");
  require(glm::length(d) > 0, "look_at", "eye and target must differ");
  const glm::dvec3 fwd = glm::normalize(d);                // viewing direction (becomes -z of the eye)
  const glm::dvec3 side_raw = glm::cross(fwd, up);
  require(glm::length(side_raw) > 0, "look_at", "up must be non-zero and not parallel to the view direction");
  const glm::dvec3 s = glm::normalize(side_raw);           // +x of the eye
  const glm::dvec3 u = glm::cross(s, fwd);                 // +y of the eye (unit: s and fwd orthonormal)
  // Rows: [s, -s.eye; u, -u.eye; -fwd, fwd.eye; 0 0 0 1] (gluLookAt followed by the translation).
  const double m[4][4] = {{s.x, s.y, s.z, -glm::dot(s, eye)},
                          {u.x, u.y, u.z, -glm::dot(u, eye)},
                          {-fwd.x, -fwd.y, -fwd.z, glm::dot(fwd, eye)},
                          {0, 0, 0, 1}};
  return from_rows(m);
}

glm::dmat4 normalizing_scale(double theta_w, double theta_h, double far) {
  require(finite_all({theta_w, theta_h, far}), "normalizing_scale", "parameters must be finite");
  require(theta_w > 0 && theta_w < std::numbers::pi && theta_h > 0 && theta_h < std::numbers::pi, "normalizing_scale",
          "field angles must be within (0, pi) radians");
  require(far > 0, "normalizing_scale", "far must be > 0");
  // S_xyz = diag(1/(far tan(theta_w/2)), 1/(far tan(theta_h/2)), 1/far, 1): the far plane becomes z = -1
  // and the side planes the 45-degree planes x = +-z, y = +-z.
  return glm::dmat4(glm::dvec4(1.0 / (far * std::tan(theta_w / 2)), 0, 0, 0),
                    glm::dvec4(0, 1.0 / (far * std::tan(theta_h / 2)), 0, 0),
                    glm::dvec4(0, 0, 1.0 / far, 0), glm::dvec4(0, 0, 0, 1));
}

glm::dmat4 unhinging(double c) {
  require(std::isfinite(c) && c < 0 && c > -1, "unhinging", "c = -near/far must be within (-1, 0)");
  // M_pt rows [1,0,0,0; 0,1,0,0; 0,0,1/(c+1),-c/(c+1); 0,0,-1,0]: maps the truncated pyramid
  // -1 <= z <= c onto the parallel volume -1 <= z <= 0 after homogenization.
  const double m[4][4] = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1 / (c + 1), -c / (c + 1)}, {0, 0, -1, 0}};
  return from_rows(m);
}

glm::dmat4 normalizing_perspective(double theta_w, double theta_h, double near, double far) {
  require(std::isfinite(near) && near > 0 && near < far, "normalizing_perspective", "0 < near < far required");
  const double c = -near / far;  // near plane of the canonical volume
  return unhinging(c) * normalizing_scale(theta_w, theta_h, far);  // N_perspective = M_pt * S_xyz
}

glm::dmat4 intrinsics_projection(double fx, double fy, double cx, double cy, int w, int h, double n, double f) {
  require(finite_all({fx, fy, cx, cy, n, f}), "intrinsics_projection", "parameters must be finite");
  require(fx > 0 && fy > 0 && w > 0 && h > 0, "intrinsics_projection", "fx, fy, width and height must be > 0");
  require(n > 0 && f > n, "intrinsics_projection", "0 < near < far required");
  // A pixel's centre (i, j) lies at u = i, v = j; the image spans u in [-0.5, w - 0.5] and v in
  // [-0.5, h - 0.5]. At eye depth n a point at pixel u has x = n (u - cx) / fx; v grows downwards
  // while the eye's y grows upwards, so y = -n (v - cy) / fy.
  const double left = -n * (cx + 0.5) / fx;                            // u = -0.5
  const double right = n * (static_cast<double>(w) - 0.5 - cx) / fx;   // u = w - 0.5
  const double top = n * (cy + 0.5) / fy;                              // v = -0.5
  const double bottom = -n * (static_cast<double>(h) - 0.5 - cy) / fy; // v = h - 0.5
  return frustum(left, right, bottom, top, n, f);
}

glm::dmat4 opencv_to_opengl() {
  glm::dmat4 m(1.0);
  m[1][1] = -1.0;  // y down -> y up
  m[2][2] = -1.0;  // z forward -> z backward (the OpenGL eye looks down -z)
  return m;
}

glm::dmat4 projection_matrix(const Projection& p) {
  switch (p.kind) {
    case ProjectionKind::perspective:
      return perspective(p.fovy, p.aspect, p.near, p.far);
    case ProjectionKind::frustum:
      return frustum(p.left, p.right, p.bottom, p.top, p.near, p.far);
    case ProjectionKind::orthographic:
      return ortho(p.left, p.right, p.bottom, p.top, p.near, p.far);
    case ProjectionKind::angles: {
      require(p.width_angle > 0 && p.width_angle < 180 && p.height_angle > 0 && p.height_angle < 180,
              "projection_matrix", "angles must be within (0, 180) degrees");
      const double hw = p.near * std::tan(p.width_angle * (std::numbers::pi / 180.0) / 2);   // n tan(theta_w/2)
      const double hh = p.near * std::tan(p.height_angle * (std::numbers::pi / 180.0) / 2);  // n tan(theta_h/2)
      return frustum(-hw, hw, -hh, hh, p.near, p.far);
    }
    case ProjectionKind::intrinsics:
      return intrinsics_projection(p.fx, p.fy, p.cx, p.cy, p.image_width, p.image_height, p.near, p.far);
  }
  throw std::invalid_argument("projection_matrix: unknown projection kind");
}

}  // namespace clshade
