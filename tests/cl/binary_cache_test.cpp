// ClOptions::binary_cache_dir: a cold start writes one binary per program, the next start loads
// them all, damaged or foreign files fall back to a source build (and are rewritten), and every
// start renders the same bits; ClOptions::defer_programs builds kernels/shade.cl on first use.
// And every program builds from source without a compiler warning.
#include <gtest/gtest.h>

#include <chrono>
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

// Every program of kernels/*.cl builds from source with an empty warning list (on PoCL a warning also
// goes to stderr as "N warnings generated.", which users read as trouble). PoCL keeps a build's log
// in its own cache, so a warm POCL_CACHE_DIR still gives the lines.
TEST(ClKernelBuild, NoCompilerWarnings) {
  if (!opencl_available()) GTEST_SKIP() << "no OpenCL platform/device on this machine";
  const auto r = make_opencl_renderer(ClOptions{});  // no binary cache, no deferred programs
  const auto warnings = dynamic_cast<const ClRendererInfo&>(*r).kernel_build_warnings();
  std::string all;
  for (std::size_t i = 0; i < warnings.size() && i < 20; ++i) all += warnings[i] + "\n";
  EXPECT_TRUE(warnings.empty()) << warnings.size() << " warning lines, the first ones:\n" << all;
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

  // Deferred programs (the CLI): kernels/shade.cl and kernels/samples.cl are not built at start,
  // nor for a phong render; a gouraud render builds shade.cl, a samples-4 render samples.cl (from
  // the cache), each rendering what an eager renderer renders.
  ClOptions d = o;
  d.defer_programs = true;
  const auto deferred = make_opencl_renderer(d);
  const int at_start = cached(*deferred);
  EXPECT_EQ(at_start, int(files.size()) - 2);
  EXPECT_TRUE(same(deferred->render(s).at(0), want));
  EXPECT_EQ(cached(*deferred), at_start);
  Scene g = s;
  g.shading = ShadingMode::gouraud;
  EXPECT_TRUE(same(deferred->render(g).at(0), warm->render(g).at(0)));
  EXPECT_EQ(cached(*deferred), int(files.size()) - 1);
  Scene aa = s;
  aa.outputs.samples = 4;
  EXPECT_TRUE(same(deferred->render(aa).at(0), warm->render(aa).at(0)));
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

  // Pruning: five entries of pack.cl from older kernel versions (hours to days old) and its current
  // one removed, so the next start rebuilds and writes it: the new entry and the newest three old
  // ones stay, the two oldest go, and no other program's entry is touched.
  fs::path pack;
  for (const auto& f : binaries(dir))
    if (f.filename().string().rfind("pack.cl-", 0) == 0) pack = f;
  ASSERT_FALSE(pack.empty()) << "no pack.cl entry in " << dir;
  fs::remove(pack);
  const auto now = fs::file_time_type::clock::now();
  std::vector<fs::path> old;
  for (int i = 0; i < 5; ++i) {
    old.push_back(dir / ("pack.cl-00000000000000a" + std::to_string(i) + ".bin"));
    std::ofstream(old.back(), std::ios::binary) << "an older kernel version";
    fs::last_write_time(old.back(), now - std::chrono::hours(1 + 24 * i));
  }
  fs::path layout;  // an entry in use, written long ago: a start that reads it refreshes its time
  for (const auto& f : binaries(dir))
    if (f.filename().string().rfind("layout.cl-", 0) == 0) layout = f;
  ASSERT_FALSE(layout.empty());
  fs::last_write_time(layout, now - std::chrono::hours(1000));
  const auto others = binaries(dir).size() - old.size();
  const auto rebuilt = make_opencl_renderer(o);
  EXPECT_GT(fs::last_write_time(layout), now - std::chrono::minutes(10)) << "read, so refreshed";
  EXPECT_EQ(cached(*rebuilt), int(files.size()) - 1);
  EXPECT_TRUE(fs::exists(pack)) << "pack.cl written again";
  for (int i = 0; i < 5; ++i) EXPECT_EQ(fs::exists(old[std::size_t(i)]), i < 3) << old[std::size_t(i)];
  EXPECT_EQ(binaries(dir).size(), others + 1 + 3);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace clshade
