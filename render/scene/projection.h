// The projection math of the seed text: the simple perspective projection onto z = d, the OpenGL
// matrices (glFrustum, gluPerspective, glOrtho, gluLookAt) and the normalizing transformation of the
// perspective view volume to the canonical one. All in double; column-major glm matrices (m[col][row]).
#pragma once
#include <glm/glm.hpp>

#include "render/scene/scene.h"

namespace clshade {

// M = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,1/d,0]] (rows): q = M p = (x, y, z, z/d).
glm::dmat4 simple_perspective(double d);
// Perspective division of q: (x/w, y/w, z/w). For q = simple_perspective(d) * p this is (x d/z, y d/z, d).
glm::dvec3 perspective_divide(const glm::dvec4& q);

glm::dmat4 frustum(double left, double right, double bottom, double top, double near, double far);
glm::dmat4 perspective(double fovy_degrees, double aspect, double near, double far);
glm::dmat4 ortho(double left, double right, double bottom, double top, double near, double far);
glm::dmat4 look_at(const glm::dvec3& eye, const glm::dvec3& target, const glm::dvec3& up);

// Normalizing transformation (canonical volume: eye at origin looking down -z, far plane z = -1,
// near plane z = c = -near/far). theta_w, theta_h are the full field angles in radians.
glm::dmat4 normalizing_scale(double theta_w, double theta_h, double far);  // S_xyz
glm::dmat4 unhinging(double c);                                            // M_pt
glm::dmat4 normalizing_perspective(double theta_w, double theta_h, double near, double far);  // M_pt * S_xyz

// The pinhole camera K = [fx 0 cx; 0 fy cy; 0 0 1] (OpenCV's convention: the centre of the top-left
// pixel is (0, 0), u right, v down) of a w x h image as the equivalent glFrustum, for an OpenGL eye
// (looking down -z, +y up): the image edges u = -0.5, u = w - 0.5, v = -0.5, v = h - 0.5 become
// left = -n (cx + 0.5) / fx, right = n (w - 0.5 - cx) / fx, top = n (cy + 0.5) / fy,
// bottom = -n (h - 0.5 - cy) / fy.
glm::dmat4 intrinsics_projection(double fx, double fy, double cx, double cy, int width, int height, double near,
                                 double far);

// The OpenCV camera frame (x right, y down, z forward) -> the OpenGL eye frame (x right, y up, z
// backward): diag(1, -1, -1, 1). view_gl = opencv_to_opengl() * view_cv.
glm::dmat4 opencv_to_opengl();

// The matrix a camera's projection stands for (the "angles" and "intrinsics" kinds as the
// equivalent glFrustum).
glm::dmat4 projection_matrix(const Projection& p);

}  // namespace clshade
