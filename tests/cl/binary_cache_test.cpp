// ClOptions::binary_cache_dir: a cold start writes one binary per program, the next start loads
// them all, damaged or foreign files fall back to a source build (and are rewritten), and every
// start renders the same bits; ClOptions::defer_programs builds kernels/shade.cl on first use.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>

#include "render/cl/cl_renderer.h"
#include "render/scenarios/scenarios.h"

namespace clshade {
namespace {

namespace fs = std::filesystem;

int cached(const Renderer& r) { return dynamic_cast<const ClRendererInfo&>(r).programs_from_binary_cache(); }

std::vector<fs::path> binaries(const fs::path& dir) {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().extension() == ".bin") out.push_back(e.path());
  return out;
}

bool same(const Frame& a, const Frame& b) {
  return a.rgba == b.rgba && a.z == b.z && a.id == b.id && a.normal == b.normal;
}

TEST(ClBinaryCache, ColdWarmDamagedAndForeign) {
  if (!opencl_available()) GTEST_SKIP() << "no OpenCL platform/device on this machine";
  const char* out = std::getenv("CLSHADE_TEST_OUT");
  const fs::path dir = fs::path(out ? out : testing::TempDir()) / "binary_cache_test";
  fs::remove_all(dir);
  ClOptions o;
  o.binary_cache_dir = dir.string();
  const Scene s = scenarios::sphere_scene(64, 48);
  const Frame want = make_opencl_renderer(ClOptions{})->render(s).at(0);

  const auto cold = make_opencl_renderer(o);
  EXPECT_EQ(cached(*cold), 0);
  const auto files = binaries(dir);
  ASSERT_FALSE(files.empty()) << "no binaries written to " << dir;
  EXPECT_TRUE(same(cold->render(s).at(0), want));

  const auto warm = make_opencl_renderer(o);
  EXPECT_EQ(cached(*warm), int(files.size()));
  EXPECT_TRUE(same(warm->render(s).at(0), want));

  // Deferred programs (the CLI): kernels/shade.cl is not built at start, nor for a phong render;
  // a gouraud render builds it (from the cache) and renders what an eager renderer renders.
  ClOptions d = o;
  d.defer_programs = true;
  const auto deferred = make_opencl_renderer(d);
  const int at_start = cached(*deferred);
  EXPECT_EQ(at_start, int(files.size()) - 1);
  EXPECT_TRUE(same(deferred->render(s).at(0), want));
  EXPECT_EQ(cached(*deferred), at_start);
  Scene g = s;
  g.shading = ShadingMode::gouraud;
  EXPECT_TRUE(same(deferred->render(g).at(0), warm->render(g).at(0)));
  EXPECT_EQ(cached(*deferred), int(files.size()));

  // Damage every file a different way: truncated, a flipped byte in the binary, garbage.
  for (std::size_t i = 0; i < files.size(); ++i) {
    const auto size = fs::file_size(files[i]);
    if (i % 3 == 0) {
      fs::resize_file(files[i], size / 2);
    } else if (i % 3 == 1) {
      std::fstream f(files[i], std::ios::in | std::ios::out | std::ios::binary);
      f.seekg(std::streamoff(size - 5));
      char c = 0;
      f.read(&c, 1);
      c = char(c ^ 0x40);
      f.seekp(std::streamoff(size - 5));
      f.write(&c, 1);
    } else {
      std::ofstream(files[i], std::ios::binary | std::ios::trunc) << "not a program binary";
    }
  }
  const auto damaged = make_opencl_renderer(o);
  EXPECT_EQ(cached(*damaged), 0);
  EXPECT_TRUE(same(damaged->render(s).at(0), want));
  const auto rewritten = make_opencl_renderer(o);  // the source builds rewrote every file
  EXPECT_EQ(cached(*rewritten), int(files.size()));
  EXPECT_TRUE(same(rewritten->render(s).at(0), want));
  for (const auto& e : fs::directory_iterator(dir))
    EXPECT_EQ(e.path().string().find(".tmp"), std::string::npos) << "left behind: " << e.path();
  fs::remove_all(dir);
}

}  // namespace
}  // namespace clshade
