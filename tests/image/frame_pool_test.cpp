// Tests of render/image/frame_pool.h: what is kept (largest first, within the byte bound), what a
// taken frame carries over (capacity only; take_for_overwrite: also sizes and values) and what it
// does not (header, attributes).
#include "render/image/frame_pool.h"

#include <gtest/gtest.h>

namespace clshade {
namespace {

Frame frame_with(std::size_t rgba_values, std::size_t z_values) {
  Frame f;
  f.width = 7;
  f.height = 3;
  f.rgba.assign(rgba_values, 1.5f);
  f.z.assign(z_values, 2.5f);
  f.attributes["backend"] = "old";
  f.world_to_camera[3][0] = 9.0f;
  return f;
}

TEST(FramePool, KeepsLargestFirstWithinTheBound) {
  FramePool pool;
  std::vector<Frame> frames;
  frames.push_back(frame_with(100, 0));   // 400 bytes
  frames.push_back(frame_with(1000, 0));  // 4000 bytes
  frames.push_back(frame_with(300, 0));   // 1200 bytes
  pool.give(std::move(frames), 5300);
  EXPECT_TRUE(frames.empty());
  EXPECT_EQ(pool.frames(), 2u);  // 4000 + 1200 fit; adding the 400-byte one would make 5600
  EXPECT_EQ(pool.bytes(), FramePool::capacity_bytes(frame_with(1000, 0)) + FramePool::capacity_bytes(frame_with(300, 0)));
  EXPECT_LE(pool.bytes(), 5300u);
  std::vector<Frame> none;
  pool.give(std::move(none), 0);  // a bound of 0 frees everything kept
  EXPECT_EQ(pool.frames(), 0u);
  EXPECT_EQ(pool.bytes(), 0u);
}

TEST(FramePool, TakenFramesKeepOnlyCapacity) {
  FramePool pool;
  EXPECT_EQ(FramePool::capacity_bytes(pool.take()), 0u);  // empty pool: a default frame
  std::vector<Frame> frames;
  frames.push_back(frame_with(64, 16));
  const float* rgba = frames[0].rgba.data();
  pool.give(std::move(frames), 1 << 20);
  Frame f = pool.take();
  EXPECT_EQ(pool.frames(), 0u);
  EXPECT_EQ(f.width, 0);
  EXPECT_EQ(f.height, 0);
  EXPECT_TRUE(f.attributes.empty());
  EXPECT_EQ(f.world_to_camera, glm::mat4(1.0f));
  EXPECT_TRUE(f.rgba.empty() && f.z.empty());
  EXPECT_GE(f.rgba.capacity(), 64u);
  EXPECT_GE(f.z.capacity(), 16u);
  f.rgba.resize(64);
  EXPECT_EQ(f.rgba.data(), rgba);  // the same memory, resized within its capacity
  EXPECT_EQ(f.rgba[5], 0.0f);      // resize value-initializes: nothing of the old frame shows
}

TEST(FramePool, TakenForOverwriteFramesKeepTheirPlanes) {
  FramePool pool;
  std::vector<Frame> frames;
  frames.push_back(frame_with(64, 16));
  const float* rgba = frames[0].rgba.data();
  pool.give(std::move(frames), 1 << 20);
  Frame f = pool.take_for_overwrite();
  EXPECT_EQ(pool.frames(), 0u);
  EXPECT_EQ(f.width, 0);
  EXPECT_TRUE(f.attributes.empty());
  EXPECT_EQ(f.world_to_camera, glm::mat4(1.0f));
  ASSERT_EQ(f.rgba.size(), 64u);  // sizes and values of the recycled frame
  EXPECT_EQ(f.z.size(), 16u);
  EXPECT_EQ(f.rgba.data(), rgba);
  f.rgba.resize(48);              // within the old size: nothing written
  EXPECT_EQ(f.rgba[47], 1.5f);
  f.rgba.resize(80);              // grown: zeroed past the old size only
  EXPECT_EQ(f.rgba[47], 1.5f);
  EXPECT_EQ(f.rgba[79], 0.0f);
  EXPECT_EQ(FramePool::capacity_bytes(pool.take_for_overwrite()), 0u);  // empty pool: a default frame
}

TEST(FramePool, NewFramesReplaceOlderOnesUnderTheBound) {
  FramePool pool;
  std::vector<Frame> a;
  a.push_back(frame_with(100, 0));
  pool.give(std::move(a), 1000);
  std::vector<Frame> b;
  b.push_back(frame_with(200, 0));  // 800 bytes: with the 400 kept it would pass 1000
  pool.give(std::move(b), 1000);
  EXPECT_EQ(pool.frames(), 1u);
  EXPECT_EQ(pool.bytes(), FramePool::capacity_bytes(frame_with(200, 0)));
}

// prefaulted: the planes the outputs ask for, sized for the pixels (half colour as binary16 planes
// only), the others empty.
TEST(FramePool, PrefaultedFrameHasThePlanesAsked) {
  Outputs half;
  half.channels = {OutputChannel::rgba, OutputChannel::z, OutputChannel::albedo};
  half.pixel_type = PixelType::half;
  const Frame h = FramePool::prefaulted(half, 6);
  EXPECT_EQ(h.rgba_half.size(), 24u);
  EXPECT_EQ(h.albedo_half.size(), 18u);
  EXPECT_EQ(h.z.size(), 6u);
  EXPECT_TRUE(h.rgba.empty() && h.albedo.empty() && h.normal.empty() && h.id.empty());
  Outputs full;
  full.channels = {OutputChannel::rgba, OutputChannel::n, OutputChannel::p, OutputChannel::id, OutputChannel::uv};
  full.pixel_type = PixelType::float32;
  const Frame f = FramePool::prefaulted(full, 5);
  EXPECT_EQ(f.rgba.size(), 20u);
  EXPECT_EQ(f.normal.size(), 15u);
  EXPECT_EQ(f.position.size(), 15u);
  EXPECT_EQ(f.id.size(), 5u);
  EXPECT_EQ(f.uv.size(), 10u);
  EXPECT_TRUE(f.rgba_half.empty() && f.z.empty() && f.albedo.empty());
}

}  // namespace
}  // namespace clshade
