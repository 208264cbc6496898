// Point-projection round trip of the "intrinsics" camera with an OpenCV pose through both backends:
// tiny squares placed at hand-computed camera-frame points must cover exactly the pixel whose
// centre docs/scene.md says they project to (fx != fy, principal point off centre, a rotated pose).
// A half-pixel error in the convention leaves a square covering no pixel at all.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <glm/glm.hpp>

#include "render/image/frame.h"
#include "render/renderer.h"
#include "render/scene/scene_json.h"
#ifdef CLSHADE_HAVE_CL
#include "render/cl/cl_renderer.h"
#endif

namespace clshade {
namespace {

constexpr int kW = 160, kH = 120;
constexpr double kFx = 150, kFy = 110, kCx = 70.3, kCy = 50.6;
constexpr double kHalf = 0.3;  // half the square's side, in pixels

struct Target { int i, j; double z; };
// Pixels (column i, row j) by hand; each square is centred on that pixel's centre (u = i, v = j).
const Target kTargets[] = {{5, 7, 2.0}, {80, 60, 3.5}, {150, 110, 2.5}, {70, 50, 1.0}, {0, 0, 4.0}, {159, 119, 2.0}};

// The camera pose (camera -> world, OpenCV axes): a rotation of 30 degrees about world y, then a
// translation; world = R * p_cv + t.
glm::dmat3 pose_rotation() {
  const double a = 30.0 * 3.14159265358979323846 / 180.0;
  return glm::dmat3(glm::dvec3(std::cos(a), 0, -std::sin(a)), glm::dvec3(0, 1, 0), glm::dvec3(std::sin(a), 0, std::cos(a)));
}
const glm::dvec3 kPoseT(0.5, -0.2, 1.0);

// The OpenCV camera point that projects to (u, v) at depth z: x = (u - cx) z / fx, y = (v - cy) z / fy.
glm::dvec3 world_of(double u, double v, double z) {
  const glm::dvec3 pc((u - kCx) * z / kFx, (v - kCy) * z / kFy, z);
  return pose_rotation() * pc + kPoseT;
}

std::string scene_json(double cx_shift) {
  std::ostringstream os;
  os.precision(17);
  const glm::dmat3 r = pose_rotation();
  os << R"({"width":)" << kW << R"(,"height":)" << kH << R"(,"camera":{"projection":"intrinsics","fx":)" << kFx
     << R"(,"fy":)" << kFy << R"(,"cx":)" << kCx + cx_shift << R"(,"cy":)" << kCy
     << R"(,"near":0.1,"far":100,"convention":"opencv","pose":[)";
  for (int c = 0; c < 3; ++c) os << r[c][0] << "," << r[c][1] << "," << r[c][2] << ",0,";
  os << kPoseT.x << "," << kPoseT.y << "," << kPoseT.z << R"(,1]},)";
  os << R"("materials":{"default":{"double_sided":true}},"outputs":{"channels":["id","z"],"pixel_type":"float"},"objects":[)";
  bool first = true;
  for (const Target& t : kTargets) {
    os << (first ? "" : ",") << R"({"mesh":{"positions":[)";
    first = false;
    const glm::dvec3 q[4] = {world_of(t.i - kHalf, t.j - kHalf, t.z), world_of(t.i + kHalf, t.j - kHalf, t.z),
                             world_of(t.i + kHalf, t.j + kHalf, t.z), world_of(t.i - kHalf, t.j + kHalf, t.z)};
    for (int k = 0; k < 4; ++k) os << (k ? "," : "") << q[k].x << "," << q[k].y << "," << q[k].z;
    os << R"(],"indices":[0,1,2,0,2,3]}})";
  }
  os << "]}";
  return os.str();
}

// For each object: the pixels it covers, as "i,j" strings.
std::vector<std::vector<std::string>> coverage(const Frame& f, std::size_t objects) {
  std::vector<std::vector<std::string>> out(objects);
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x) {
      const std::uint32_t id = f.id[std::size_t(y) * std::size_t(f.width) + std::size_t(x)];
      if (id != kEmptyId) out.at(id).push_back(std::to_string(x) + "," + std::to_string(y));
    }
  return out;
}

void check_round_trip(Renderer& r) {
  const Scene scene = parse_scene(scene_json(0.0), Limits{});
  const std::vector<Frame> frames = r.render(scene);
  ASSERT_EQ(frames.size(), 1u);
  const auto cov = coverage(frames[0], std::size(kTargets));
  for (std::size_t k = 0; k < std::size(kTargets); ++k) {
    const Target& t = kTargets[k];
    ASSERT_EQ(cov[k].size(), 1u) << r.backend_name() << ": square " << k << " at pixel (" << t.i << ", " << t.j
                                 << ") covers " << cov[k].size() << " pixels";
    EXPECT_EQ(cov[k][0], std::to_string(t.i) + "," + std::to_string(t.j)) << r.backend_name() << ": square " << k;
    // Z is the eye depth: the camera-frame z of the square.
    const float z = frames[0].z[std::size_t(t.j) * kW + std::size_t(t.i)];
    EXPECT_NEAR(z, t.z, 1e-5 * t.z) << r.backend_name() << ": square " << k;
  }
  // Control: cx half a pixel off moves every square between pixel centres, so none covers a pixel.
  const std::vector<Frame> shifted = r.render(parse_scene(scene_json(0.5), Limits{}));
  const auto cov2 = coverage(shifted[0], std::size(kTargets));
  for (std::size_t k = 0; k < std::size(kTargets); ++k)
    EXPECT_EQ(cov2[k].size(), 0u) << r.backend_name() << ": square " << k << " with cx + 0.5";
}

TEST(IntrinsicsRender, ReferencePixelsMatchHandComputed) {
  const std::unique_ptr<Renderer> r = make_reference_renderer();
  check_round_trip(*r);
}

#ifdef CLSHADE_HAVE_CL
TEST(IntrinsicsRender, OpenClPixelsMatchHandComputed) {
  const char* req = std::getenv("CLSHADE_REQUIRE_OPENCL");
  if (!opencl_available()) {
    if (req && std::string(req) == "1") FAIL() << "no OpenCL device (CLSHADE_REQUIRE_OPENCL=1)";
    GTEST_SKIP() << "no OpenCL platform/device on this machine";
  }
  const std::unique_ptr<Renderer> r = make_opencl_renderer(ClOptions{});
  check_round_trip(*r);
}
#endif

}  // namespace
}  // namespace clshade
