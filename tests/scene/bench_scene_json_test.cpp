// bench_scene_json (render/scenarios/scenarios.h): the JSON that `clshade render` gets for a
// benchmark scene is the scene build_bench_scene makes (bench/turntable_exr.py compares a
// `clshade render` process with llvmpipe on it): parsed, with the meshes as written to OBJ and
// read back, the reference renders the same bits for every camera.
#include <gtest/gtest.h>

#include <cstring>
#include <map>
#include <memory>

#include "render/mesh/mesh.h"
#include "render/renderer.h"
#include "render/scenarios/scenarios.h"
#include "render/scene/scene_json.h"

namespace clshade {
namespace {

template <class T>
bool same_bits(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

TEST(BenchSceneJson, RendersLikeTheBuiltScene) {
  scenarios::BenchScene b = scenarios::find_bench_scene("turntable20k");
  EXPECT_EQ(b.frame_count(), 32);
  EXPECT_GT(b.triangle_count(), 20000u);
  EXPECT_LT(b.triangle_count(), 21000u);
  b.width = 48, b.height = 40;  // small, and three cameras: the test stays quick
  b.camera.turntable_frames = 3;
  b.objects[0].div_a = 16, b.objects[0].div_b = 10;
  const Limits limits;
  Scene parsed = parse_scene(scenarios::bench_scene_json(b), limits);
  std::map<std::string, std::shared_ptr<const Mesh>> meshes;
  for (std::size_t i = 0; i < b.objects.size(); ++i) {
    const std::string obj = write_obj(scenarios::make_bench_mesh(b.objects[i]));
    const auto* bytes = reinterpret_cast<const std::uint8_t*>(obj.data());
    meshes["obj" + std::to_string(i)] = std::make_shared<const Mesh>(import_obj({bytes, obj.size()}, limits));
  }
  resolve_meshes(parsed, [&](const MeshRef& ref) -> std::shared_ptr<const Mesh> {
    auto it = meshes.find(ref.key);
    return it == meshes.end() ? nullptr : it->second;
  }, limits);
  const Scene built = scenarios::build_bench_scene(b);
  ASSERT_EQ(parsed.cameras.size(), 3u);
  EXPECT_EQ(parsed.outputs.compression, "zip");
  const std::unique_ptr<Renderer> r = make_reference_renderer();
  const std::vector<Frame> a = r->render(parsed), want = r->render(built);
  ASSERT_EQ(a.size(), want.size());
  std::size_t covered = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    SCOPED_TRACE("camera " + std::to_string(i));
    EXPECT_TRUE(same_bits(a[i].rgba, want[i].rgba));
    EXPECT_TRUE(same_bits(a[i].z, want[i].z));
    for (float z : a[i].z) covered += z < 1e30f;
  }
  EXPECT_GT(covered, 100u);  // the blob is in view: the comparison is not of empty images
}

}  // namespace
}  // namespace clshade
