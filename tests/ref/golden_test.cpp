// Golden scenes: each tests/data/golden/<name>.json is rendered by the reference and compared with
// tests/data/golden/<name>.exr. On failure out/ref/diff EXRs go to $CLSHADE_TEST_OUT/golden/.
// Regenerate (after an intended change, then look at the images):
//   CLSHADE_UPDATE_GOLDEN=1 build/ci/tests/golden_test
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "render/image/exr.h"
#include "render/mesh/mesh.h"
#include "render/ref/reference.h"
#include "render/renderer.h"
#include "render/scene/scene_json.h"

namespace clshade {
namespace {

namespace fs = std::filesystem;

const fs::path kDir = fs::path(CLSHADE_TEST_DATA) / "golden";

// The meshes the golden scenes name as "part:<name>" (small, generated, deterministic).
std::shared_ptr<const Mesh> golden_part(const std::string& name) {
  static std::map<std::string, std::shared_ptr<const Mesh>> parts = {
      {"sphere", std::make_shared<const Mesh>(make_uv_sphere(1.0f, 24, 12))},
      {"torus", std::make_shared<const Mesh>(make_torus(1.0f, 0.35f, 32, 16))},
      {"plane", std::make_shared<const Mesh>(make_plane(8.0f, 8.0f, 1, 1))},
      {"box", std::make_shared<const Mesh>(make_box(1.0f, 1.0f, 1.0f))},
      {"blob", std::make_shared<const Mesh>(make_blob(1.0f, 32, 20))},
  };
  auto it = parts.find(name);
  return it == parts.end() ? nullptr : it->second;
}

std::vector<std::string> golden_names() {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(kDir))
    if (e.path().extension() == ".json") names.push_back(e.path().stem().string());
  std::sort(names.begin(), names.end());
  return names;
}

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// |a - b| per value for the float planes; used for the diff EXR.
Frame diff_frame(const Frame& a, const Frame& b) {
  Frame d = a;
  auto absdiff = [](std::vector<float>& out, const std::vector<float>& x, const std::vector<float>& y) {
    for (std::size_t i = 0; i < out.size() && i < y.size(); ++i) {
      const bool both_inf = std::isinf(x[i]) && std::isinf(y[i]);
      out[i] = both_inf ? 0.0f : std::fabs(x[i] - y[i]);
    }
  };
  absdiff(d.rgba, a.rgba, b.rgba);
  absdiff(d.z, a.z, b.z);
  absdiff(d.normal, a.normal, b.normal);
  absdiff(d.position, a.position, b.position);
  absdiff(d.albedo, a.albedo, b.albedo);
  for (std::size_t i = 0; i < d.id.size() && i < b.id.size(); ++i) d.id[i] = a.id[i] == b.id[i] ? 0 : 1;
  return d;
}

struct PlaneCheck {
  const char* name;
  const std::vector<float>& got;
  const std::vector<float>& want;
  double tolerance;  // abs-or-rel
};

class Golden : public ::testing::TestWithParam<std::string> {};

TEST_P(Golden, MatchesStoredImage) {
  const std::string name = GetParam();
  const Limits limits;
  Scene scene = parse_scene(read_file(kDir / (name + ".json")), limits);
  resolve_meshes(scene, [](const MeshRef& r) { return r.kind == MeshRef::Kind::part ? golden_part(r.key) : nullptr; },
                 limits);
  std::vector<Frame> frames = make_reference_renderer()->render(scene, nullptr);
  // Compare what a reader of the file sees: through the encoder (half quantization included).
  const std::vector<std::uint8_t> bytes = encode_exr(frames, scene.outputs, scene.batch);
  const std::vector<Frame> got = decode_exr(bytes, ExrReadPolicy{});

  const fs::path golden_path = kDir / (name + ".exr");
  if (std::getenv("CLSHADE_UPDATE_GOLDEN")) {
    std::ofstream(golden_path, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()),
                                                       static_cast<std::streamsize>(bytes.size()));
    GTEST_SKIP() << "rewrote " << golden_path << " (CLSHADE_UPDATE_GOLDEN set): inspect it with clshade preview";
  }
  ASSERT_TRUE(fs::exists(golden_path)) << golden_path << " missing; run with CLSHADE_UPDATE_GOLDEN=1 to create it";
  const std::vector<Frame> want = read_exr_file(golden_path.string(), ExrReadPolicy{});
  ASSERT_EQ(got.size(), want.size());

  bool ok = true;
  for (std::size_t f = 0; f < got.size(); ++f) {
    const Frame &g = got[f], &w = want[f];
    ASSERT_EQ(g.width, w.width);
    ASSERT_EQ(g.height, w.height);
    EXPECT_EQ(g.id, w.id) << "frame " << f << ": id buffers differ";
    ok = ok && g.id == w.id;
    // Tolerances: the reference is deterministic on one machine; these absorb libm (pow, cos)
    // differences between machines, not rasterization changes (coverage is in A and id, exact).
    const PlaneCheck checks[] = {{"rgba", g.rgba, w.rgba, 2e-4},     {"z", g.z, w.z, 1e-5},
                                 {"normal", g.normal, w.normal, 1e-5}, {"position", g.position, w.position, 1e-5},
                                 {"albedo", g.albedo, w.albedo, 0}};
    for (const PlaneCheck& c : checks) {
      ASSERT_EQ(c.got.size(), c.want.size()) << c.name;
      int bad = 0;
      for (std::size_t i = 0; i < c.got.size(); ++i) {
        const float a = c.got[i], b = c.want[i];
        if (std::isinf(a) && std::isinf(b) && a == b) continue;
        const double err = std::fabs(double(a) - double(b));
        if (err <= c.tolerance * std::max(1.0, std::fabs(double(b)))) continue;
        if (++bad <= 5) {
          const std::size_t px = i % g.pixel_count();
          ADD_FAILURE() << name << " frame " << f << " " << c.name << " plane " << i / g.pixel_count() << " pixel ("
                        << px % g.width << "," << px / g.width << "): got " << a << ", want " << b;
        }
      }
      ok = ok && bad == 0;
      EXPECT_EQ(bad, 0) << c.name << ": values outside tolerance " << c.tolerance;
    }
  }
  if (!ok) {
    const char* out = std::getenv("CLSHADE_TEST_OUT");
    const fs::path dir = fs::path(out ? out : "test-out") / "golden";
    fs::create_directories(dir);
    std::vector<Frame> diffs;
    for (std::size_t f = 0; f < got.size(); ++f) diffs.push_back(diff_frame(got[f], want[f]));
    Outputs o = scene.outputs;
    o.pixel_type = PixelType::float32;
    write_exr_file((dir / (name + ".out.exr")).string(), got, o, scene.batch);
    write_exr_file((dir / (name + ".ref.exr")).string(), want, o, scene.batch);
    write_exr_file((dir / (name + ".diff.exr")).string(), diffs, o, scene.batch);
    ADD_FAILURE() << "wrote out/ref/diff EXRs to " << dir;
  }
}

INSTANTIATE_TEST_SUITE_P(Scenes, Golden, ::testing::ValuesIn(golden_names()),
                         [](const auto& param_info) { return param_info.param; });

}  // namespace
}  // namespace clshade
