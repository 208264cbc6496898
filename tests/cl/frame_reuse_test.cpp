// Renderer::recycle on the OpenCL backend: frames handed back are rendered (and relit) into again
// (the same memory, so no fresh pages to fault in, and not zeroed first), with the same values as
// a render into fresh memory, for the same scene and for other sizes and channel sets after it.
// The recycled frames are filled with a poison value first: a value the readback left unwritten
// would show as it.
#include <gtest/gtest.h>
#include <malloc.h>
#include <sys/resource.h>

#include <cmath>
#include <cstring>
#include <memory>
#include <string>
#include <utility>

#include "render/cl/cl_renderer.h"
#include "render/scenarios/scenarios.h"
#include "render/scene/frame_setup.h"

namespace clshade {
namespace {

template <class T>
bool same_bits(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

void expect_same_frame(const Frame& a, const Frame& b) {
  EXPECT_EQ(a.width, b.width);
  EXPECT_EQ(a.height, b.height);
  EXPECT_TRUE(same_bits(a.rgba, b.rgba));
  EXPECT_TRUE(same_bits(a.rgba_half, b.rgba_half));
  EXPECT_TRUE(same_bits(a.z, b.z));
  EXPECT_TRUE(same_bits(a.normal, b.normal));
  EXPECT_TRUE(same_bits(a.position, b.position));
  EXPECT_TRUE(same_bits(a.albedo, b.albedo));
  EXPECT_TRUE(same_bits(a.albedo_half, b.albedo_half));
  EXPECT_TRUE(same_bits(a.id, b.id));
  EXPECT_EQ(a.world_to_camera, b.world_to_camera);
  EXPECT_EQ(a.world_to_ndc, b.world_to_ndc);
  EXPECT_EQ(a.attributes, b.attributes);
}

Scene half_scene(int w, int h) {
  Scene s = scenarios::sphere_scene(w, h);
  s.outputs.channels = {OutputChannel::rgba, OutputChannel::z, OutputChannel::id};
  s.outputs.pixel_type = PixelType::half;
  return s;
}

// Every value of every plane of `frames` set to a NaN pattern (0x7fc1 halves, 0x7fc17fc1 floats
// and ids), none of which a render writes.
std::vector<Frame> poisoned(std::vector<Frame> frames) {
  for (Frame& f : frames) {
    for (auto* v : {&f.rgba, &f.z, &f.normal, &f.position, &f.albedo, &f.uv})
      if (!v->empty()) std::memset(v->data(), 0x7f, v->size() * sizeof(float));
    if (!f.id.empty()) std::memset(f.id.data(), 0x7f, f.id.size() * sizeof(std::uint32_t));
    for (auto* h : {&f.rgba_half, &f.albedo_half}) h->assign(h->size(), 0x7fc1);
  }
  return frames;
}

long minor_faults() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_minflt;
}

TEST(ClFrameReuse, RecycledFramesAreRenderedIntoAgain) {
  if (!opencl_available()) GTEST_SKIP() << "no OpenCL platform/device on this machine";
  const std::unique_ptr<Renderer> cl = make_opencl_renderer(ClOptions{});
  const std::unique_ptr<Renderer> fresh = make_opencl_renderer(ClOptions{});  // never recycles
  const Scene s = half_scene(160, 120);
  std::vector<Frame> first = cl->render(s);
  ASSERT_EQ(first.size(), 1u);
  const void* rgba = first[0].rgba_half.data();
  const void* z = first[0].z.data();
  cl->recycle(poisoned(std::move(first)), std::size_t(1) << 30);
  const std::vector<Frame> again = cl->render(s);
  EXPECT_EQ(static_cast<const void*>(again[0].rgba_half.data()), rgba);
  EXPECT_EQ(static_cast<const void*>(again[0].z.data()), z);
  expect_same_frame(again[0], fresh->render(s)[0]);

  // Other sizes and channel sets after a recycle still render what fresh memory gets.
  cl->recycle(poisoned(again), std::size_t(1) << 30);
  for (const Scene& other : {half_scene(20, 10), scenarios::sphere_scene(200, 130), half_scene(160, 120)}) {
    std::vector<Frame> got = cl->render(other);
    expect_same_frame(got[0], fresh->render(other)[0]);
    cl->recycle(poisoned(std::move(got)), std::size_t(1) << 30);
  }
}

// A batch of one-band frames is read back frame by frame while the next frame renders, out of two
// sets of band planes taken in turn (ClRendererImpl::render_each): each frame equals the same
// camera rendered alone (one camera: rendered, then read back), for float and half colour and
// every plane the G-buffer has, into fresh frames and into recycled, poisoned ones; no kernel
// writes past either set (canaries checked after every launch).
TEST(ClFrameReuse, BatchFramesReadBackWhileTheNextRenders) {
  if (!opencl_available()) GTEST_SKIP() << "no OpenCL platform/device on this machine";
  ClOptions checked;
  checked.check_canaries = true;
  const std::unique_ptr<Renderer> cl = make_opencl_renderer(checked);
  const auto* info = dynamic_cast<const ClRendererInfo*>(cl.get());
  ASSERT_NE(info, nullptr);
  using C = OutputChannel;
  for (PixelType type : {PixelType::float32, PixelType::half}) {
    SCOPED_TRACE(type == PixelType::half ? "half" : "float");
    Scene batch = scenarios::sphere_scene(72, 40);
    batch.outputs.channels = {C::rgba, C::albedo, C::z, C::n, C::p, C::id};
    batch.outputs.pixel_type = type;
    batch.batch = true;
    batch.cameras.clear();
    for (int i = 0; i < 5; ++i) {
      const double a = 6.283185307179586 * i / 5;
      batch.cameras.push_back(scenarios::look_camera({3.2 * std::sin(a), 0.4, 3.2 * std::cos(a)}, {0, 0, 0},
                                                     scenarios::perspective_projection(45, 72.0 / 40)));
    }
    std::vector<Frame> alone;
    for (const Camera& c : batch.cameras) {
      Scene one = batch;
      one.batch = false;
      one.cameras = {c};
      alone.push_back(cl->render(one).at(0));
    }
    const std::size_t single_bytes = info->device_bytes();
    for (int pass = 0; pass < 2; ++pass) {  // pass 1: into the frames of pass 0, poisoned
      SCOPED_TRACE(pass == 0 ? "fresh frames" : "recycled frames");
      std::vector<Frame> got = cl->render(batch);
      ASSERT_EQ(got.size(), alone.size());
      if (type == PixelType::float32) {
        EXPECT_GT(info->device_bytes(), single_bytes);  // the second set of band planes
      }
      for (std::size_t i = 0; i < got.size(); ++i) {
        SCOPED_TRACE("camera " + std::to_string(i));
        expect_same_frame(got[i], alone[i]);
      }
      cl->recycle(poisoned(std::move(got)), std::size_t(1) << 30);
    }
  }
}

// Relighting into recycled frames (shade_gbuffer: colour read back, or, for colour alone in a
// frame of a multiple of 16 pixels, written by the kernel into the frame itself; Z and id copied
// from the G-buffer), half and float colour, one rig and two, sizes with and without that multiple.
TEST(ClFrameReuse, RecycledFramesAreRelitIntoAgain) {
  if (!opencl_available()) GTEST_SKIP() << "no OpenCL platform/device on this machine";
  const std::unique_ptr<Renderer> cl = make_opencl_renderer(ClOptions{});
  const std::unique_ptr<Renderer> fresh = make_opencl_renderer(ClOptions{});  // never recycles
  for (const auto& [w, h] : {std::pair{96, 64}, std::pair{90, 61}}) {
    Scene s = scenarios::sphere_scene(w, h);
    s.outputs.channels = {OutputChannel::p, OutputChannel::n, OutputChannel::id, OutputChannel::z};
    s.outputs.pixel_type = PixelType::float32;
    const GBuffer g = gbuffer_of(cl->render(s)[0]);
    const FrameSetup setup = prepare_frame(s, 0);
    using C = OutputChannel;
    for (const std::vector<C>& channels : {std::vector<C>{C::rgba, C::albedo, C::z, C::id}, std::vector<C>{C::rgba},
                                           std::vector<C>{C::rgba, C::z}})
      for (PixelType type : {PixelType::half, PixelType::float32, PixelType::half}) {
        SCOPED_TRACE(std::to_string(w) + "x" + std::to_string(h) + ", " + std::to_string(channels.size()) +
                     " channels, " + (type == PixelType::half ? "half" : "float"));
        Outputs out;
        out.channels = channels;
        out.pixel_type = type;
        const std::vector<Frame> want = fresh->shade_gbuffer(g, {setup, setup}, out);
        cl->recycle(poisoned(cl->shade_gbuffer(g, {setup, setup}, out)), std::size_t(1) << 30);
        const std::vector<Frame> got = cl->shade_gbuffer(g, {setup, setup}, out);
        ASSERT_EQ(got.size(), 2u);
        for (std::size_t i = 0; i < got.size(); ++i) expect_same_frame(got[i], want[i]);
      }
  }
}

// The point of it: a 1080p frame rendered into recycled memory faults in far fewer pages than
// one in fresh memory (the frame alone is ~6000 pages of 4 KiB).
TEST(ClFrameReuse, RecycledFrameFaultsFewerPages) {
  if (!opencl_available()) GTEST_SKIP() << "no OpenCL platform/device on this machine";
  // Large blocks mapped afresh by malloc, as its default does until a free raises the threshold:
  // otherwise glibc may hand the first render's freed planes to the "fresh" render (seen: 0
  // faults for both, after the earlier tests' frees).
  ::mallopt(M_MMAP_THRESHOLD, 128 << 10);
  const std::unique_ptr<Renderer> cl = make_opencl_renderer(ClOptions{});
  const Scene s = half_scene(1920, 1080);
  (void)cl->render(s);  // device buffers sized, frame freed
  long f0 = minor_faults();
  std::vector<Frame> fresh = cl->render(s);  // into fresh memory
  const long fresh_faults = minor_faults() - f0;
  cl->recycle(std::move(fresh), std::size_t(1) << 30);
  f0 = minor_faults();
  const std::vector<Frame> reused = cl->render(s);
  const long reused_faults = minor_faults() - f0;
  RecordProperty("fresh_faults", int(fresh_faults));
  RecordProperty("reused_faults", int(reused_faults));
  EXPECT_LT(reused_faults * 2, fresh_faults) << "fresh " << fresh_faults << ", recycled " << reused_faults;
}

}  // namespace
}  // namespace clshade
