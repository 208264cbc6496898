// The reference rasterizer on its own: fill rule, coverage invariants, clipping, culling, depth and
// perspective-correct interpolation, checked against values computed by hand.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

#include <glm/gtc/matrix_transform.hpp>

#include "render/scene/frame_setup.h"
#include "render/mesh/mesh.h"
#include "render/scene/projection.h"
#include "render/ref/reference.h"

namespace clshade {
namespace {

// A scene whose orthographic camera maps world (x, y) to window pixels: x right, y up from the
// bottom edge, so that window x = world x and window row = height - world y.
Scene pixel_scene(int w, int h) {
  Scene s;
  s.width = w;
  s.height = h;
  Camera cam;
  cam.view = glm::dmat4(1.0);
  cam.eye = glm::dvec3(0.0);
  cam.projection.kind = ProjectionKind::orthographic;
  cam.projection.left = 0;
  cam.projection.right = w;
  cam.projection.bottom = 0;
  cam.projection.top = h;
  cam.projection.near = -10;  // glOrtho allows a negative near
  cam.projection.far = 10;
  s.cameras.push_back(cam);
  s.materials["default"] = Material{};
  s.outputs.channels = {OutputChannel::rgba, OutputChannel::z, OutputChannel::n, OutputChannel::p,
                        OutputChannel::id};
  s.outputs.pixel_type = PixelType::float32;
  return s;
}

std::shared_ptr<Mesh> mesh_of(std::vector<float> positions, std::vector<std::uint32_t> indices) {
  auto m = std::make_shared<Mesh>();
  m->positions = std::move(positions);
  m->indices = std::move(indices);
  m->normals.assign(m->positions.size(), 0.0f);
  for (std::size_t v = 0; v < m->vertex_count(); ++v) m->normals[3 * v + 2] = 1.0f;
  return m;
}

void add_object(Scene& s, std::shared_ptr<const Mesh> mesh, const std::string& material = "default") {
  Object o;
  o.mesh.kind = MeshRef::Kind::inline_mesh;
  o.mesh.mesh = std::move(mesh);
  o.material = material;
  s.objects.push_back(o);
}

Frame render(const Scene& s) { return ref::render_frame(prepare_frame(s, 0), s.outputs); }

float alpha(const Frame& f, int i, int j) { return f.rgba[3 * f.pixel_count() + std::size_t(j) * f.width + i]; }

int covered(const Frame& f) {
  int n = 0;
  for (std::size_t p = 0; p < f.pixel_count(); ++p) n += f.rgba[3 * f.pixel_count() + p] > 0 ? 1 : 0;
  return n;
}

TEST(RefRaster, EdgeFunctionAndTopLeft) {
  const ref::WindowVertex a{0, 0}, b{256, 0}, c{0, 256};
  EXPECT_EQ(ref::edge_function(a, b, c.x, c.y), 256 * 256);  // area2 of the y-down clockwise triangle
  EXPECT_TRUE(ref::is_top_left(a, b));    // horizontal, running right: top edge
  EXPECT_FALSE(ref::is_top_left(b, a));   // horizontal, running left: bottom edge
  EXPECT_TRUE(ref::is_top_left(c, a));    // running up (dy < 0): left edge
  EXPECT_FALSE(ref::is_top_left(a, c));   // running down: right edge
}

TEST(RefRaster, SnapRoundsToSubpixelGrid) {
  // NDC (0,0) is the window centre; y flips; 1/256 pixel rounding, half to even.
  auto v = ref::snap_to_window({0.0f, 0.0f, 0.0f, 1.0f}, 4, 2);
  EXPECT_EQ(v.x, 2 * 256);
  EXPECT_EQ(v.y, 1 * 256);
  v = ref::snap_to_window({-1.0f, 1.0f, 0.0f, 1.0f}, 4, 2);  // top-left corner of the image
  EXPECT_EQ(v.x, 0);
  EXPECT_EQ(v.y, 0);
  v = ref::snap_to_window({2.0f, -2.0f, 0.0f, 2.0f}, 4, 2);  // divided by w = 2 first
  EXPECT_EQ(v.x, 4 * 256);
  EXPECT_EQ(v.y, 2 * 256);
}

TEST(RefRaster, AxisAlignedSquareOnPixelCentresCoversHalfOpenRange) {
  // Square with corners exactly on pixel centres x = 2.5 .. 6.5, rows 1.5 .. 4.5 (window).
  // Top-left rule: left and top edges included, right and bottom excluded -> columns 2..5, rows 1..3.
  Scene s = pixel_scene(10, 8);
  const float y0 = 8 - 1.5f, y1 = 8 - 4.5f;  // world y of window rows 1.5 and 4.5
  add_object(s, mesh_of({2.5f, y1, 0, 6.5f, y1, 0, 6.5f, y0, 0, 2.5f, y0, 0}, {0, 1, 2, 0, 2, 3}));
  const Frame f = render(s);
  for (int j = 0; j < 8; ++j)
    for (int i = 0; i < 10; ++i) {
      const bool inside = i >= 2 && i <= 5 && j >= 1 && j <= 3;
      EXPECT_EQ(alpha(f, i, j), inside ? 1.0f : 0.0f) << "pixel " << i << "," << j;
    }
}

TEST(RefRaster, SharedEdgeQuadCoversEveryPixelExactlyOnce) {
  // A quad with a diagonal not aligned to anything; each half rendered alone, then both.
  const std::vector<float> pos = {1.3f, 0.7f, 0, 35.2f, 2.1f, 0, 33.9f, 21.6f, 0, 0.4f, 19.8f, 0};
  Scene a = pixel_scene(37, 23), b = pixel_scene(37, 23), both = pixel_scene(37, 23);
  add_object(a, mesh_of(pos, {0, 1, 2}));
  add_object(b, mesh_of(pos, {0, 2, 3}));
  add_object(both, mesh_of(pos, {0, 1, 2, 0, 2, 3}));
  const Frame fa = render(a), fb = render(b), fq = render(both);
  int overlap = 0, count = 0;
  for (int j = 0; j < 23; ++j)
    for (int i = 0; i < 37; ++i) {
      const float ca = alpha(fa, i, j), cb = alpha(fb, i, j);
      overlap += (ca > 0 && cb > 0) ? 1 : 0;
      EXPECT_EQ(alpha(fq, i, j), ca + cb) << "pixel " << i << "," << j;
      count += static_cast<int>(ca + cb);
    }
  EXPECT_EQ(overlap, 0);
  // The quad's area is ~ 640 px; coverage by pixel centres is within its perimeter of the area.
  EXPECT_NEAR(count, 640.0, 100.0);
}

TEST(RefRaster, FanAroundAPointHasNoHolesOrDoubleCoverage) {
  const int n = 29;  // triangles of the fan
  std::vector<float> pos = {20.3f, 15.1f, 0};
  for (int k = 0; k <= n; ++k) {
    const double a = 2 * M_PI * k / n;
    pos.insert(pos.end(), {static_cast<float>(20.3 + 13.7 * std::cos(a)), static_cast<float>(15.1 + 11.2 * std::sin(a)), 0});
  }
  std::vector<int> sum(41 * 31, 0);
  std::vector<std::uint32_t> all;
  for (int k = 0; k < n; ++k) {
    const std::vector<std::uint32_t> tri = {0, std::uint32_t(k + 1), std::uint32_t(k + 2)};
    all.insert(all.end(), tri.begin(), tri.end());
    Scene s = pixel_scene(41, 31);
    add_object(s, mesh_of(pos, tri));
    const Frame f = render(s);
    for (int p = 0; p < 41 * 31; ++p) sum[p] += static_cast<int>(f.rgba[3 * f.pixel_count() + p]);
  }
  Scene s = pixel_scene(41, 31);
  add_object(s, mesh_of(pos, all));
  const Frame whole = render(s);
  int total = 0;
  for (int p = 0; p < 41 * 31; ++p) {
    EXPECT_LE(sum[p], 1) << "pixel " << p << " covered twice";
    EXPECT_EQ(static_cast<float>(sum[p]), whole.rgba[3 * whole.pixel_count() + p]);
    total += sum[p];
  }
  const double area = 0.5 * n * 13.7 * 11.2 * std::sin(2 * M_PI / n);  // polygon area
  EXPECT_NEAR(total, area, 2 * M_PI * 13.7);                            // within the perimeter
}

TEST(RefRaster, FullScreenTriangleCostsTheScreen) {
  // A huge triangle whose vertices lie far outside the guard band: every pixel covered once,
  // finite values everywhere.
  Scene s = pixel_scene(37, 23);
  add_object(s, mesh_of({-1e7f, -1e7f, 0, 1e7f, -1e7f, 0, 0, 1e7f, 0}, {0, 1, 2}));
  const Frame f = render(s);
  EXPECT_EQ(covered(f), 37 * 23);
  for (float v : f.position) EXPECT_TRUE(std::isfinite(v));
  for (std::uint32_t id : f.id) EXPECT_EQ(id, 0u);
}

TEST(RefRaster, OnePixelImageCentreOnASharedDiagonal) {
  // The pixel centre (0.5, 0.5) lies exactly on the diagonal shared by the two halves of the
  // unit square: the fill rule gives it to exactly one of them.
  Scene a = pixel_scene(1, 1), b = pixel_scene(1, 1);
  add_object(a, mesh_of({0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 1, 2}));
  add_object(b, mesh_of({1, 0, 0, 1, 1, 0, 0, 1, 0}, {0, 1, 2}));
  const int ca = covered(render(a)), cb = covered(render(b));
  EXPECT_EQ(ca + cb, 1);
  // Window space (y down): the lower-left half has the diagonal as its right edge (excluded), the
  // upper-right half has it as its left edge (included).
  EXPECT_EQ(cb, 1);
}

TEST(RefRaster, EmptyAndDegenerateMeshesDrawNothing) {
  Scene s = pixel_scene(16, 16);
  add_object(s, mesh_of({}, {}));
  add_object(s, mesh_of({1, 1, 0, 5, 5, 0, 9, 9, 0}, {0, 1, 2}));  // collinear
  add_object(s, mesh_of({3, 3, 0}, {0, 0, 0}));                    // a point
  const Frame f = render(s);
  EXPECT_EQ(covered(f), 0);
  for (float z : f.z) EXPECT_TRUE(std::isinf(z));
  for (std::uint32_t id : f.id) EXPECT_EQ(id, kEmptyId);
}

TEST(RefRaster, BackFacesCulledUnlessDoubleSided) {
  Scene s = pixel_scene(16, 16);
  s.materials["two"] = Material{};
  s.materials["two"].double_sided = true;
  const std::vector<float> cw = {2, 2, 0, 2, 12, 0, 12, 2, 0};  // clockwise in world/NDC: a back face
  add_object(s, mesh_of(cw, {0, 1, 2}));
  EXPECT_EQ(covered(render(s)), 0);
  s.objects[0].material = "two";
  const Frame f = render(s);
  EXPECT_GT(covered(f), 30);
  // Drawn back face: the normal (0,0,1) is flipped to (0,0,-1).
  for (std::size_t p = 0; p < f.pixel_count(); ++p)
    if (f.id[p] == 0) { EXPECT_EQ(f.normal[2 * f.pixel_count() + p], -1.0f); }
}

TEST(RefRaster, NearerTriangleWinsAndTiesGoToLowerIndex) {
  Scene s = pixel_scene(8, 8);
  // Object 0 at z = -1 (farther from the eye looking down -z), object 1 at z = 0.5 (nearer).
  add_object(s, mesh_of({0, 0, -1, 8, 0, -1, 0, 8, -1}, {0, 1, 2}));
  add_object(s, mesh_of({0, 0, 0.5f, 8, 0, 0.5f, 0, 8, 0.5f}, {0, 1, 2}));
  // Objects 2 and 3: identical triangles at z = 2 in the far corner: the lower index (2) wins.
  Frame f = render(s);
  EXPECT_EQ(f.id[7 * 8 + 0], 1u);
  EXPECT_FLOAT_EQ(f.z[7 * 8 + 0], -0.5f);  // eye depth = -z_eye
  add_object(s, mesh_of({0, 0, 2, 8, 0, 2, 0, 8, 2}, {0, 1, 2}));
  add_object(s, mesh_of({0, 0, 2, 8, 0, 2, 0, 8, 2}, {0, 1, 2}));
  f = render(s);
  EXPECT_EQ(f.id[7 * 8 + 0], 2u);
}

// A perspective camera at the origin looking down -z.
Scene perspective_scene(int w, int h, double near, double far) {
  Scene s = pixel_scene(w, h);
  s.cameras[0].projection = Projection{};
  s.cameras[0].projection.kind = ProjectionKind::perspective;
  s.cameras[0].projection.fovy = 90;
  s.cameras[0].projection.aspect = double(w) / h;
  s.cameras[0].projection.near = near;
  s.cameras[0].projection.far = far;
  return s;
}

TEST(RefRaster, PerspectiveCorrectPositionAndDepthOnASlantedPlane) {
  // Plane z = -2 - x (slanted): for the ray through each pixel centre, the world position is the
  // ray-plane intersection; the reference must interpolate to it (perspective-correct).
  Scene s = perspective_scene(32, 32, 0.5, 50);
  add_object(s, mesh_of({-1.5f, -1.5f, -0.5f, 1.5f, -1.5f, -3.5f, 1.5f, 1.5f, -3.5f, -1.5f, 1.5f, -0.5f},
                        {0, 1, 2, 0, 2, 3}));
  const Frame f = render(s);
  int checked = 0;
  for (int j = 0; j < 32; ++j)
    for (int i = 0; i < 32; ++i) {
      const std::size_t p = std::size_t(j) * 32 + i;
      if (f.id[p] != 0) continue;
      // Ray direction through the pixel centre for fovy 90, aspect 1: (xn, yn, -1).
      const double xn = (i + 0.5) / 16.0 - 1.0, yn = 1.0 - (j + 0.5) / 16.0;
      const double t = 2.0 / (1.0 - xn);  // solve -t = -2 - t*xn
      const double px = t * xn, py = t * yn, pz = -t;
      EXPECT_NEAR(f.position[p], px, 2e-3 * t);
      EXPECT_NEAR(f.position[f.pixel_count() + p], py, 2e-3 * t);
      EXPECT_NEAR(f.position[2 * f.pixel_count() + p], pz, 2e-3 * t);
      EXPECT_NEAR(f.z[p], t, 2e-3 * t);  // eye depth = -z_eye
      ++checked;
    }
  EXPECT_GT(checked, 200);
}

TEST(RefRaster, TriangleCrossingTheNearPlaneIsClipped) {
  // One vertex behind the eye (z > 0), two in front: clipped, no NaN, nothing nearer than `near`.
  Scene s = perspective_scene(37, 23, 0.5, 50);
  add_object(s, mesh_of({-2, -1, -4, 2, -1, -4, 0, -1, 3}, {0, 2, 1}));  // a floor, seen from above
  const Frame f = render(s);
  int n = 0;
  for (std::size_t p = 0; p < f.pixel_count(); ++p) {
    if (f.id[p] != 0) continue;
    ++n;
    EXPECT_GE(f.z[p], 0.5f * (1 - 1e-5f));
    EXPECT_TRUE(std::isfinite(f.rgba[p]));
  }
  EXPECT_GT(n, 20);
}

TEST(RefRaster, TrianglesBehindTheEyeOrBeyondFarAreSkipped) {
  Scene s = perspective_scene(16, 16, 0.5, 10);
  add_object(s, mesh_of({-1, -1, 2, 1, -1, 2, 0, 1, 2}, {0, 1, 2}));        // behind the eye
  add_object(s, mesh_of({-9, -9, -20, 9, -9, -20, 0, 9, -20}, {0, 1, 2}));  // beyond far
  const Frame f = render(s);
  EXPECT_EQ(covered(f), 0);
}

TEST(RefRaster, NonFiniteVerticesDropTheTriangleOnly) {
  Scene s = pixel_scene(8, 8);
  const float inf = std::numeric_limits<float>::infinity();
  add_object(s, mesh_of({0, 0, 0, inf, 0, 0, 0, 8, 0}, {0, 1, 2}));
  add_object(s, mesh_of({0, 0, 0, 8, 0, 0, 0, 8, 0}, {0, 1, 2}));
  const Frame f = render(s);
  EXPECT_GT(covered(f), 20);
  for (std::size_t p = 0; p < f.pixel_count(); ++p)
    if (f.id[p] != kEmptyId) { EXPECT_EQ(f.id[p], 1u); }
}

}  // namespace
}  // namespace clshade

namespace clshade {
namespace {

// ---- Vertex colours (docs/recipe.md section 8: albedo = kd * the perspective-correct colour) ----

namespace vertex_colors {

// A directional light straight onto a +z normal, no ambient, no specular: colour = albedo exactly
// up to rounding (kd * c * I * ndl with I = ndl = 1).
Scene lit_head_on(Scene s) {
  Light l;
  l.type = LightType::directional;
  l.direction = {0, 0, -1};
  s.lights.push_back(l);
  Material m;
  m.kd = {0.5, 0.6, 0.8};
  m.ka = {0, 0, 0};
  m.ks = {0, 0, 0};
  s.materials["default"] = m;
  s.outputs.channels.push_back(OutputChannel::albedo);
  return s;
}

}  // namespace vertex_colors

TEST(RefVertexColors, OrthographicTriangleByHand) {
  // World (0,0) red, (8,0) green, (0,8) blue; window x = world x, window y = 8 - world y. At the
  // centre (x, y) of a covered pixel the barycentrics are (1 - x/8 - y/8, x/8, y/8), so
  // albedo = kd * (b0, b1, b2) channel by channel.
  Scene s = vertex_colors::lit_head_on(pixel_scene(8, 8));
  auto m = mesh_of({0, 0, 0, 8, 0, 0, 0, 8, 0}, {0, 1, 2});
  m->colors = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  add_object(s, m);
  const Frame f = render(s);
  const std::size_t n = f.pixel_count();
  const double kd[3] = {0.5, 0.6, 0.8};
  int checked = 0;
  for (int j = 0; j < 8; ++j)
    for (int i = 0; i < 8; ++i) {
      const std::size_t p = std::size_t(j) * 8 + i;
      const double x = i + 0.5, y = 8 - (j + 0.5);
      const bool inside = x + y < 8;  // no centre lies on the hypotenuse (x + y is odd + 0.5 + ...)
      ASSERT_EQ(f.id[p] == 0, inside) << i << "," << j;
      if (!inside) continue;
      const double b[3] = {1 - x / 8 - y / 8, x / 8, y / 8};
      for (int c = 0; c < 3; ++c) {
        EXPECT_NEAR(f.albedo[std::size_t(c) * n + p], kd[c] * b[c], 1e-6) << "albedo " << c << " at " << i << "," << j;
        EXPECT_NEAR(f.rgba[std::size_t(c) * n + p], kd[c] * b[c], 1e-6) << "colour " << c << " at " << i << "," << j;
      }
      ++checked;
    }
  EXPECT_EQ(checked, 28);  // 7 + 6 + ... + 1 centres below the diagonal x + y = 8
}

TEST(RefVertexColors, PerspectiveCorrectOnASlantedPlane) {
  // The slanted plane z = -2 - x of the position test, coloured linearly in world space:
  // (0.5 + 0.1 x, 0.5 + 0.1 y, 0.5 + 0.1 z). The colour at a pixel is that function at the
  // ray-plane intersection; screen-linear interpolation would miss it by up to ~0.05.
  Scene s = perspective_scene(32, 32, 0.5, 50);
  s.materials["default"].kd = {1, 1, 1};
  s.outputs.channels.push_back(OutputChannel::albedo);
  const std::vector<float> pos = {-1.5f, -1.5f, -0.5f, 1.5f, -1.5f, -3.5f, 1.5f, 1.5f, -3.5f, -1.5f, 1.5f, -0.5f};
  auto m = mesh_of(pos, {0, 1, 2, 0, 2, 3});
  for (float x : pos) m->colors.push_back(0.5f + 0.1f * x);
  add_object(s, m);
  const Frame f = render(s);
  const std::size_t n = f.pixel_count();
  int checked = 0;
  for (int j = 0; j < 32; ++j)
    for (int i = 0; i < 32; ++i) {
      const std::size_t p = std::size_t(j) * 32 + i;
      if (f.id[p] != 0) continue;
      const double xn = (i + 0.5) / 16.0 - 1.0, yn = 1.0 - (j + 0.5) / 16.0;
      const double t = 2.0 / (1.0 - xn);
      const double w[3] = {t * xn, t * yn, -t};
      for (int c = 0; c < 3; ++c)
        EXPECT_NEAR(f.albedo[std::size_t(c) * n + p], 0.5 + 0.1 * w[c], 2e-4 * t) << c << " at " << i << "," << j;
      ++checked;
    }
  EXPECT_GT(checked, 200);
}

TEST(RefVertexColors, GouraudLightsEachVertexWithItsColour) {
  // One colour on every vertex: gouraud's vertex colours are kd * c * I * ndl, constant over the
  // triangle; without colours the same triangle shows kd * I * ndl.
  Scene s = vertex_colors::lit_head_on(pixel_scene(8, 8));
  s.shading = ShadingMode::gouraud;
  auto m = mesh_of({0, 0, 0, 8, 0, 0, 0, 8, 0}, {0, 1, 2});
  m->colors = {0.25f, 0.5f, 1.0f, 0.25f, 0.5f, 1.0f, 0.25f, 0.5f, 1.0f};
  add_object(s, m);
  const Frame f = render(s);
  const std::size_t n = f.pixel_count(), p = 7 * 8 + 0;  // bottom-left pixel, covered
  ASSERT_EQ(f.id[p], 0u);
  const double expect[3] = {0.5 * 0.25, 0.6 * 0.5, 0.8 * 1.0};
  for (int c = 0; c < 3; ++c) {
    EXPECT_NEAR(f.rgba[std::size_t(c) * n + p], expect[c], 1e-6) << c;
    EXPECT_NEAR(f.albedo[std::size_t(c) * n + p], expect[c], 1e-6) << c;
  }
}

TEST(RefVertexColors, AmbientLightShowsTheColours) {
  // No lights, ambient (0.5, 0.25, 1), ka (0.2, 0.4, 0.8) and kd (0.5, 0.6, 0.8): colour = ka * c *
  // ambient (recipe 9: ka * (albedo / kd), albedo = kd * c), the triangle of OrthographicTriangleByHand
  // (c = the barycentrics), phong per pixel and gouraud per vertex alike (gouraud's colour is affine
  // in c, so interpolated it is the same value).
  for (ShadingMode mode : {ShadingMode::phong, ShadingMode::gouraud}) {
    SCOPED_TRACE(int(mode));
    Scene s = vertex_colors::lit_head_on(pixel_scene(8, 8));
    s.lights.clear();
    s.shading = mode;
    s.ambient = {0.5, 0.25, 1.0};
    s.materials["default"].ka = {0.2, 0.4, 0.8};
    auto m = mesh_of({0, 0, 0, 8, 0, 0, 0, 8, 0}, {0, 1, 2});
    m->colors = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    add_object(s, m);
    const Frame f = render(s);
    const std::size_t n = f.pixel_count();
    const double ka[3] = {0.2, 0.4, 0.8}, amb[3] = {0.5, 0.25, 1.0};
    int covered = 0;
    for (int j = 0; j < 8; ++j)
      for (int i = 0; i < 8; ++i) {
        const std::size_t p = std::size_t(j) * 8 + std::size_t(i);
        if (f.id[p] != 0u) continue;
        ++covered;
        const double x = i + 0.5, y = 8 - (j + 0.5), b[3] = {1 - x / 8 - y / 8, x / 8, y / 8};
        for (int c = 0; c < 3; ++c)
          EXPECT_NEAR(f.rgba[std::size_t(c) * n + p], ka[c] * b[c] * amb[c], 1e-6) << c << " at " << i << "," << j;
      }
    EXPECT_EQ(covered, 28);  // the pixel centres under the diagonal x + y < 8
  }
}

// ---- Anti-aliasing (docs/recipe.md section 10) ----

TEST(RefSamples, HalfCoveredPixelAtFourNineAndSixteenSamples) {
  // A rectangle x in [0, 1.4], y in [0, 4] over a 4x4 image: pixel column 0 is fully covered,
  // column 1 (x in [1, 2]) has its sample columns at x = 1 + offset/256: samples 4 -> 1.25 (in),
  // 1.75 (out); 9 -> 1.168 (in), 1.5, 1.832 (out); 16 -> 1.125, 1.375 (in), 1.625, 1.875 (out).
  // Emission only (no lights, no ambient): a covered sample is exactly `emission`, an uncovered one
  // the background. Its centre (x = 1.5) is not covered: Z, N, P and id stay empty there.
  for (const auto& [samples, fraction] : {std::pair{4, 0.5}, std::pair{9, 1.0 / 3.0}, std::pair{16, 0.5}}) {
    SCOPED_TRACE(samples);
    Scene s = pixel_scene(4, 4);
    s.background = {0.1, 0.2, 0.3, 0.0};
    Material m;
    m.ka = {0, 0, 0};
    m.kd = {0.5, 0.25, 1};
    m.ks = {0, 0, 0};
    m.emission = {1, 0.5, 0.25};
    s.materials["default"] = m;
    s.outputs.channels.push_back(OutputChannel::albedo);
    s.outputs.samples = samples;
    add_object(s, mesh_of({0, 0, 0, 1.4f, 0, 0, 1.4f, 4, 0, 0, 4, 0}, {0, 1, 2, 0, 2, 3}));
    const Frame f = render(s);
    const std::size_t n = f.pixel_count();
    const double emission[3] = {1, 0.5, 0.25}, bg[4] = {0.1, 0.2, 0.3, 0.0}, kd[3] = {0.5, 0.25, 1};
    for (int j = 0; j < 4; ++j) {
      const std::size_t full = std::size_t(j) * 4, half = full + 1, empty = full + 2;
      // Column 0: every sample covered; the centre too.
      EXPECT_EQ(f.rgba[3 * n + full], 1.0f);
      EXPECT_EQ(f.id[full], 0u);
      for (int c = 0; c < 3; ++c) EXPECT_NEAR(f.rgba[std::size_t(c) * n + full], emission[c], 1e-6);
      // Column 1: A = the covered fraction (background alpha 0), colour and albedo the means.
      EXPECT_NEAR(f.rgba[3 * n + half], fraction, 1e-7);
      for (int c = 0; c < 3; ++c) {
        EXPECT_NEAR(f.rgba[std::size_t(c) * n + half], fraction * emission[c] + (1 - fraction) * bg[c], 1e-6) << c;
        EXPECT_NEAR(f.albedo[std::size_t(c) * n + half], fraction * kd[c], 1e-6) << c;
      }
      EXPECT_EQ(f.id[half], kEmptyId);  // single-sample at the centre, which is not covered
      EXPECT_TRUE(std::isinf(f.z[half]));
      EXPECT_EQ(f.normal[half], 0.0f);
      // Column 2: nothing.
      EXPECT_EQ(f.rgba[3 * n + empty], 0.0f);
      EXPECT_NEAR(f.rgba[empty], 0.1, 1e-7);
    }
  }
}

// Recipe 10 steps 2-4 by hand: a rectangle A (x in [0, 1.40625], 360/256 exactly) beside a rectangle
// B (x in [1.40625, 40], y in [-40, 44]: its diagonal stays out of the image) over a 4x4 image, two
// objects. Emission only (no lights): a sample's colour is its triangle's emission. B carries vertex
// colours c = ((world y + 40) / 84, 1, 1), affine over B, so its albedo kd_B * c depends on where B
// is shaded. Pixel column 1: sample columns 1.25 | 1.75
// (N = 4), 1.168 | 1.5, 1.832 (N = 9), 1.125, 1.375 | 1.625, 1.875 (N = 16): A wins k/2 or 1 of
// each sample row, B the rest, and B is shaded once, at its first sample (a = 1, 1, 2; b = 0), not
// at each of its samples. Column 2 (B only): shaded at sample 0.
TEST(RefSamples, EdgePixelWeighsEachTriangleBySampleCountShadedAtItsFirstSample) {
  for (const int samples : {4, 9, 16}) {
    SCOPED_TRACE(samples);
    const int k = samples == 4 ? 2 : samples == 9 ? 3 : 4;
    const int in_a = samples == 9 ? 1 : k / 2;                // sample columns of A in pixel column 1
    const double o0 = (samples == 4 ? 64 : samples == 9 ? 43 : 32) / 256.0;  // o_k(0)
    Scene s = pixel_scene(4, 4);
    s.background = {0.1, 0.2, 0.3, 0.0};
    Material ma, mb;
    for (Material* m : {&ma, &mb}) m->ka = m->ks = {0, 0, 0};
    ma.kd = {0.5, 0.25, 1};
    ma.emission = {1, 0.5, 0.25};
    mb.kd = {0.75, 0.5, 0.25};
    mb.emission = {0.25, 0.75, 0.5};
    s.materials["a"] = ma;
    s.materials["b"] = mb;
    s.outputs.channels.push_back(OutputChannel::albedo);
    s.outputs.samples = samples;
    const float e = 1.40625f;
    add_object(s, mesh_of({0, 0, 0, e, 0, 0, e, 4, 0, 0, 4, 0}, {0, 1, 2, 0, 2, 3}), "a");
    auto b = mesh_of({e, -40, 0, 40, -40, 0, 40, 44, 0, e, 44, 0}, {0, 1, 2, 0, 2, 3});
    b->colors = {0, 1, 1, 0, 1, 1, 1, 1, 1, 1, 1, 1};  // c = ((y + 40) / 84, 1, 1) at y = -40, -40, 44, 44
    add_object(s, b, "b");
    const Frame f = render(s);
    const std::size_t n = f.pixel_count();
    const double ea[3] = {1, 0.5, 0.25}, eb[3] = {0.25, 0.75, 0.5}, ka[3] = {0.5, 0.25, 1}, kb[3] = {0.75, 0.5, 0.25};
    for (int j = 0; j < 4; ++j) {
      const std::size_t edge = std::size_t(j) * 4 + 1, inside = edge + 1;
      // Column 1: per sample row, in_a samples of A then k - in_a of B (sums in sample order).
      const double wa = double(in_a) / k, wb = 1 - wa;
      const double yb = 4 - (j + o0);  // world y of B's first sample (sample row 0)
      const double cb[3] = {(yb + 40) / 84, 1, 1};
      EXPECT_EQ(f.rgba[3 * n + edge], 1.0f);  // fully covered
      EXPECT_EQ(f.id[edge], 1u);              // the centre x = 1.5 is B's
      for (int c = 0; c < 3; ++c) {
        EXPECT_NEAR(f.rgba[std::size_t(c) * n + edge], wa * ea[c] + wb * eb[c], 1e-6) << c;
        EXPECT_NEAR(f.albedo[std::size_t(c) * n + edge], wa * ka[c] + wb * kb[c] * cb[c], 1e-6) << c;
      }
      // Column 2: B alone, shaded at sample 0 (x = 2 + o0, world y = 4 - (j + o0)), so the albedo
      // is kd_B * c there, not at the centre (the mean of the samples' c would be y = 3.5 - j).
      EXPECT_NEAR(f.albedo[inside], kb[0] * cb[0], 1e-6);
      EXPECT_GT(std::abs(f.albedo[inside] - kb[0] * (3.5 - j + 40) / 84), 1e-3);
      EXPECT_NEAR(f.rgba[inside], eb[0], 1e-6);
    }
  }
}

TEST(RefSamples, OneSampleIsThePixelCentreExactly) {
  // samples 1 (the default) and a scene without "samples" give the same bits; samples 9 keeps the
  // centre-only channels bit for bit.
  Scene s = pixel_scene(8, 8);
  s.outputs.channels.push_back(OutputChannel::albedo);
  add_object(s, mesh_of({0.3f, 0.2f, 0, 7.6f, 1.1f, 0, 2.2f, 7.3f, 0}, {0, 1, 2}));
  const Frame one = render(s);
  s.outputs.samples = 9;
  const Frame nine = render(s);
  EXPECT_EQ(one.z, nine.z);
  EXPECT_EQ(one.normal, nine.normal);
  EXPECT_EQ(one.position, nine.position);
  EXPECT_EQ(one.id, nine.id);
  EXPECT_NE(one.rgba, nine.rgba);  // the edges are blended
  int partial = 0;
  for (std::size_t p = 0; p < one.pixel_count(); ++p) {
    const float a = nine.rgba[3 * nine.pixel_count() + p];
    partial += a > 0 && a < 1;
  }
  EXPECT_GT(partial, 8);
}

// Materials of a mesh (docs/scene.md): an 8x8 quad whose left half (two triangles, x in [0, 4]) uses
// mesh material 0 and right half material 1; no pixel centre lies on x = 4. Lit head-on with ka 0.2,
// ambient 0.5 and ks 0 in "default" (which supplies all but kd): colour = 0.2 * 0.5 + kd of the
// triangle, albedo = that kd, id 0 on all 64 pixels. A scene "material" overrides both halves.
TEST(RefMeshMaterials, EachTriangleInItsOwnMaterialOneId) {
  Scene s = vertex_colors::lit_head_on(pixel_scene(8, 8));
  s.materials["default"].ka = {0.2, 0.2, 0.2};
  s.ambient = {0.5, 0.5, 0.5};
  auto m = mesh_of({0, 0, 0, 4, 0, 0, 8, 0, 0, 0, 8, 0, 4, 8, 0, 8, 8, 0}, {0, 1, 4, 0, 4, 3, 1, 2, 5, 1, 5, 4});
  m->materials.resize(2);
  const float kd[2][3] = {{0.25f, 0.5f, 0.75f}, {0.9f, 0.125f, 0.375f}};
  for (int k = 0; k < 3; ++k) m->materials[0].kd[k] = kd[0][k], m->materials[1].kd[k] = kd[1][k];
  m->triangle_materials = {0, 0, 1, 1};
  add_object(s, m);
  Frame f = render(s);
  const std::size_t n = f.pixel_count();
  for (int j = 0; j < 8; ++j)
    for (int i = 0; i < 8; ++i) {
      const std::size_t p = std::size_t(j) * 8 + std::size_t(i);
      ASSERT_EQ(f.id[p], 0u) << i << "," << j;
      const float* k = kd[i < 4 ? 0 : 1];
      for (int c = 0; c < 3; ++c) {
        EXPECT_EQ(f.albedo[std::size_t(c) * n + p], k[c]) << "albedo " << c << " at " << i << "," << j;
        EXPECT_NEAR(f.rgba[std::size_t(c) * n + p], 0.1 + k[c], 1e-6) << "colour " << c << " at " << i << "," << j;
      }
    }
  s.objects[0].material_given = true;  // "material": "default" given: the mesh's materials are ignored
  f = render(s);
  for (std::size_t p = 0; p < n; ++p) {
    EXPECT_FLOAT_EQ(f.albedo[p], 0.5f);
    EXPECT_FLOAT_EQ(f.albedo[2 * n + p], 0.8f);
  }
}

// Materials of an OBJ + MTL (docs/scene.md, "Which material an object uses", per field): the 8x8 quad
// above from an OBJ written here, left half `usemtl shiny` (Kd 0.5 0 0, Ka 0, Ks 0.5, Ns 8), right
// half `usemtl glow` (Kd 0 0 0.25, Ke 0 0 0.5; no Ka, Ks, Ns: those come from "default": ka 0.2,
// ks 0.1, shininess 32). An orthographic camera at (0, 0, 10) looking down -z, a directional light
// along -z (L = N = +z, so R = +z), ambient 0.5. At the centre P = (x, y, 0) of a pixel,
// V = (E - P) / |E - P| and R.V = 10 / sqrt(x^2 + y^2 + 100), so by hand
//   colour = Ke + Ka * 0.5 + Kd * (N.L = 1) + Ks * (R.V)^Ns.
TEST(RefMeshMaterials, ObjMtlSpecularAndEmissionByHand) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("clshade-ref-mtl-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  std::ofstream(dir / "q.mtl") << "newmtl shiny\nKd 0.5 0 0\nKa 0 0 0\nKs 0.5 0.5 0.5\nNs 8\nillum 2\n"
                                  "newmtl glow\nKd 0 0 0.25\nKe 0 0 0.5\n";
  std::ofstream(dir / "q.obj") << "mtllib q.mtl\nv 0 0 0\nv 4 0 0\nv 8 0 0\nv 0 8 0\nv 4 8 0\nv 8 8 0\n"
                                  "usemtl shiny\nf 1 2 5\nf 1 5 4\nusemtl glow\nf 2 3 6\nf 2 6 5\n";
  const auto mesh = std::make_shared<const Mesh>(load_mesh_file((dir / "q.obj").string(), Limits{}));
  fs::remove_all(dir);
  ASSERT_EQ(mesh->materials.size(), 2u);

  Scene s = vertex_colors::lit_head_on(pixel_scene(8, 8));
  s.cameras[0].view = glm::translate(glm::dmat4(1.0), glm::dvec3(0, 0, -10));  // the eye at (0, 0, 10)
  s.cameras[0].eye = {0, 0, 10};
  s.cameras[0].projection.near = 1;
  s.cameras[0].projection.far = 20;
  Material& d = s.materials["default"];
  d.ka = {0.2, 0.2, 0.2};
  d.ks = {0.1, 0.1, 0.1};
  d.shininess = 32;
  s.ambient = {0.5, 0.5, 0.5};
  add_object(s, mesh);
  Frame f = render(s);
  const std::size_t n = f.pixel_count();
  for (int j = 0; j < 8; ++j)
    for (int i = 0; i < 8; ++i) {
      const std::size_t p = std::size_t(j) * 8 + std::size_t(i);
      ASSERT_EQ(f.id[p], 0u) << i << "," << j;
      const double x = i + 0.5, y = 8 - (j + 0.5);
      const double rv = 10 / std::sqrt(x * x + y * y + 100);  // R.V
      const bool shiny = i < 4;
      const double ke[3] = {0, 0, shiny ? 0 : 0.5};
      const double ka = shiny ? 0 : 0.2, ks = shiny ? 0.5 : 0.1, ns = shiny ? 8 : 32;
      const double kd[3] = {shiny ? 0.5 : 0, 0, shiny ? 0 : 0.25};
      for (int c = 0; c < 3; ++c) {
        const double want = ke[c] + ka * 0.5 + kd[c] + ks * std::pow(rv, ns);
        EXPECT_NEAR(f.rgba[std::size_t(c) * n + p], want, 2e-6) << "colour " << c << " at " << i << "," << j;
        EXPECT_EQ(f.albedo[std::size_t(c) * n + p], float(kd[c])) << "albedo " << c << " at " << i << "," << j;
      }
    }
  // The highlight is visible: at pixel (0, 7) (P = (0.5, 0.5)) shiny's specular is 0.5 * 0.995^8 ~ 0.49.
  EXPECT_GT(f.rgba[std::size_t(7) * 8], 0.98f);
  // An object "material" wins on every field: "default" everywhere (kd 0.5 0.6 0.8, ks 0.1, no Ke).
  s.objects[0].material_given = true;
  f = render(s);
  for (int i : {0, 7}) {
    const std::size_t p = std::size_t(7) * 8 + std::size_t(i);
    const double x = i + 0.5, y = 0.5;
    const double want = 0.2 * 0.5 + 0.8 + 0.1 * std::pow(10 / std::sqrt(x * x + y * y + 100), 32);
    EXPECT_NEAR(f.rgba[2 * n + p], want, 2e-6) << i;
  }
}

}  // namespace
}  // namespace clshade
