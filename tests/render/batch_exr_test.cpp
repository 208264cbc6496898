// render_batch_exr (render/batch_exr.h): the pipelined batch writes the bytes encode_exr writes of
// render()'s frames, on the reference and (when a device exists) the OpenCL backend, for ZIP, ZIPS
// and an OpenEXR-written compression; it holds at most kMaxFramesInFlight frames beside the one
// being rendered; an error on either side stops both and comes out once.
#include "render/batch_exr.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <fstream>
#include <iterator>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <memory>
#include <stdexcept>
#include <thread>

#include <glm/gtc/matrix_transform.hpp>

#include "render/image/frame_pool.h"
#include "render/scenarios/scenarios.h"
#if CLSHADE_HAVE_CL
#include "render/cl/cl_renderer.h"
#endif

namespace clshade {
namespace {

std::vector<std::uint8_t> file_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// Four cameras around a sphere, every channel, in the given colour type and compression.
Scene batch_scene(PixelType pt, const std::string& compression) {
  Scene s = scenarios::sphere_scene(48, 40);
  const Camera c = s.cameras.at(0);
  s.cameras.clear();
  for (int i = 0; i < 4; ++i) {
    Camera ci = c;
    ci.view = glm::translate(c.view, glm::dvec3(0.15 * i, 0.0, 0.0));  // a different view per frame
    ci.eye = glm::dvec3(glm::inverse(ci.view) * glm::dvec4(0, 0, 0, 1));
    s.cameras.push_back(ci);
  }
  s.batch = true;
  s.outputs.pixel_type = pt;
  s.outputs.compression = compression;
  return s;
}

void expect_same_as_render_then_encode(Renderer& r) {
  for (const char* compression : {"zip", "zips", "piz"})
    for (PixelType pt : {PixelType::half, PixelType::float32}) {
      SCOPED_TRACE(std::string(compression) + (pt == PixelType::half ? " half" : " float"));
      const Scene s = batch_scene(pt, compression);
      const std::vector<std::uint8_t> want = encode_exr(r.render(s), s.outputs, s.batch);
      const BatchExrResult got = render_batch_exr(r, s);
      EXPECT_EQ(got.frames, 4u);
      EXPECT_LE(got.max_in_flight, kMaxFramesInFlight);
      EXPECT_GE(got.max_in_flight, 1u);
      EXPECT_TRUE(got.bytes == want) << got.bytes.size() << " vs " << want.size() << " bytes";
      BatchExrOptions old_order;
      old_order.pipelined = false;
      EXPECT_TRUE(render_batch_exr(r, s, old_order).bytes == want);
      BatchExrOptions to_file;  // as the CLI writes it: straight from the chunks into the file
      // One file per test and process: ctest runs the reference and OpenCL cases at the same time.
      const auto* info = testing::UnitTest::GetInstance()->current_test_info();
      to_file.path = testing::TempDir() + "/batch_exr_test_" + info->name() + "_" + std::to_string(::getpid()) + ".exr";
      const BatchExrResult written = render_batch_exr(r, s, to_file);
      EXPECT_TRUE(written.bytes.empty());
      EXPECT_TRUE(file_bytes(to_file.path) == want);
      // ZIP/ZIPS: every part went into the file as it was encoded (the frames' headers are alike).
      EXPECT_EQ(written.parts_written_early, std::string(compression) == "piz" ? 0u : 4u);
      Scene one = s;  // a single camera, single part
      one.cameras.resize(1);
      one.batch = false;
      EXPECT_TRUE(render_batch_exr(r, one).bytes == encode_exr(r.render(one), one.outputs, false));
      BatchExrOptions as_text;  // as a worker answers: the file written into the reply payload
      as_text.as_text = true;
      const BatchExrResult text = render_batch_exr(r, s, as_text);
      EXPECT_TRUE(text.bytes.empty());
      EXPECT_TRUE(text.text == std::string(want.begin(), want.end()));
      // A job's frames: one single-part file per camera, each what encode_exr makes of that frame
      // rendered alone (as a job rendered it when every frame was its own call).
      std::vector<std::vector<std::uint8_t>> files(s.cameras.size());
      std::vector<std::size_t> order;
      const BatchExrResult each = render_frames_exr(r, s, [&](std::size_t i, const std::vector<std::uint8_t>& exr) {
        order.push_back(i);
        files.at(i) = exr;
      });
      EXPECT_EQ(each.frames, 4u);
      EXPECT_LE(each.max_in_flight, kMaxFramesInFlight);
      EXPECT_EQ(order, (std::vector<std::size_t>{0, 1, 2, 3}));
      for (std::size_t i = 0; i < s.cameras.size(); ++i) {
        Scene alone = s;
        alone.cameras = {s.cameras[i]};
        alone.batch = false;
        EXPECT_TRUE(files[i] == encode_exr(r.render(alone), alone.outputs, false)) << "frame " << i;
      }
    }
}

TEST(BatchExr, ReferenceSameBytesAsRenderThenEncode) {
  const std::unique_ptr<Renderer> r = make_reference_renderer();
  expect_same_as_render_then_encode(*r);
}

#if CLSHADE_HAVE_CL
TEST(BatchExr, OpenClSameBytesAsRenderThenEncode) {
  if (!opencl_available()) GTEST_SKIP() << "no OpenCL platform/device on this machine";
  const std::unique_ptr<Renderer> r = make_opencl_renderer(ClOptions{});
  expect_same_as_render_then_encode(*r);
}
#endif

// A renderer whose frames are made up (constant planes) and whose every frame is counted; frame
// `bad` comes out with a wrong plane size, and a render that throws after `fail_after` frames.
class FakeRenderer final : public Renderer {
 public:
  int bad = -1, fail_after = -1;
  std::atomic<int> rendered{0}, recycled{0};
  std::string backend_name() const override { return "fake"; }
  std::string device_name() const override { return "test"; }
  std::vector<Frame> render(const Scene& s, PhaseTimes* t) override {
    std::vector<Frame> out;
    render_each(s, [&](std::size_t, Frame&& f) { out.push_back(std::move(f)); }, t);
    return out;
  }
  void render_each(const Scene& s, const FrameSink& sink, PhaseTimes*) override {
    for (std::size_t i = 0; i < s.cameras.size(); ++i) {
      if (fail_after >= 0 && int(i) == fail_after) throw std::runtime_error("device lost");
      Frame f;
      f.width = s.width;
      f.height = s.height;
      f.rgba.assign(4 * f.pixel_count(), 0.5f + float(i));
      f.z.assign(f.pixel_count(), 2.0f);
      if (int(i) == bad) f.z.pop_back();
      ++rendered;
      sink(i, std::move(f));
    }
  }
  std::vector<Frame> shade_gbuffer(const GBuffer&, const std::vector<FrameSetup>&, const Outputs&,
                                   PhaseTimes*) override {
    return {};
  }
  void recycle(std::vector<Frame>&& frames, std::size_t keep_bytes) override {
    EXPECT_GT(keep_bytes, 0u);
    recycled += int(frames.size());
    frames.clear();
  }
};

Scene fake_scene(std::size_t cameras) {
  Scene s = scenarios::sphere_scene(64, 64);
  s.cameras.assign(cameras, s.cameras.at(0));
  s.batch = true;
  s.outputs.channels = {OutputChannel::rgba, OutputChannel::z};
  return s;
}

TEST(BatchExr, EveryFrameEncodedAndRecycledWithinTheBound) {
  FakeRenderer r;
  const Scene s = fake_scene(24);
  const BatchExrResult got = render_batch_exr(r, s);
  EXPECT_EQ(r.rendered.load(), 24);
  EXPECT_EQ(r.recycled.load(), 24);  // zip: each frame back once its chunks are compressed
  EXPECT_LE(got.max_in_flight, kMaxFramesInFlight);
  EXPECT_EQ(decode_exr(got.bytes, {}).size(), 24u);
  EXPECT_GE(got.encode_ms, 0.0);
}

TEST(BatchExr, EncoderErrorStopsTheRender) {
  FakeRenderer r;
  r.bad = 1;
  const Scene s = fake_scene(200);
  try {
    render_batch_exr(r, s);
    ADD_FAILURE() << "expected invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("frame 1"), std::string::npos) << e.what();
  }
  // The render stops at the first hand-over after the failure: at most the in-flight bound more.
  EXPECT_LE(r.rendered.load(), 2 + int(kMaxFramesInFlight) + 1);
}

TEST(BatchExr, FrameFilesInOrderAndASinkErrorStopsTheRender) {
  FakeRenderer r;
  std::vector<std::size_t> stored;
  const BatchExrResult got = render_frames_exr(r, fake_scene(12), [&](std::size_t i, const std::vector<std::uint8_t>& exr) {
    EXPECT_EQ(decode_exr(exr, {}).size(), 1u);
    stored.push_back(i);
  });
  EXPECT_EQ(got.frames, 12u);
  EXPECT_EQ(stored.size(), 12u);
  EXPECT_TRUE(std::is_sorted(stored.begin(), stored.end()));
  EXPECT_EQ(r.recycled.load(), 12);  // each frame back once it is stored
  FakeRenderer r2;
  try {
    render_frames_exr(r2, fake_scene(200), [&](std::size_t i, const std::vector<std::uint8_t>&) {
      if (i == 1) throw std::runtime_error("disk full");
    });
    ADD_FAILURE() << "expected runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "disk full");
  }
  EXPECT_LE(r2.rendered.load(), 2 + int(kMaxFramesInFlight) + 1);
}

TEST(BatchExr, RenderErrorComesOutAndTheEncoderStops) {
  FakeRenderer r;
  r.fail_after = 3;
  try {
    render_batch_exr(r, fake_scene(8));
    ADD_FAILURE() << "expected runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "device lost");
  }
  EXPECT_EQ(r.rendered.load(), 3);
  // To a file (the CLI): frames 0-2 were already written into it; the failure removes it.
  FakeRenderer r2;
  r2.fail_after = 3;
  BatchExrOptions to_file;
  to_file.path = testing::TempDir() + "/batch_exr_test_failed_" + std::to_string(::getpid()) + ".exr";
  EXPECT_THROW(render_batch_exr(r2, fake_scene(8), to_file), std::runtime_error);
  EXPECT_FALSE(std::ifstream(to_file.path).good()) << to_file.path << " is left behind";
}

}  // namespace
}  // namespace clshade
