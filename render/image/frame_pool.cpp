// FramePool (frame_pool.h): recycled frames' planes, bounded in bytes.
#include "render/image/frame_pool.h"

#include <algorithm>
#include <utility>

namespace clshade {
namespace {

template <class T>
std::size_t cap(const std::vector<T>& v) {
  return v.capacity() * sizeof(T);
}

}  // namespace

std::size_t FramePool::capacity_bytes(const Frame& f) {
  return cap(f.rgba) + cap(f.z) + cap(f.normal) + cap(f.position) + cap(f.albedo) + cap(f.id) + cap(f.uv) +
         cap(f.rgba_half) + cap(f.albedo_half);
}

void FramePool::give(std::vector<Frame>&& frames, std::size_t max_bytes) {
  std::vector<Frame> all = std::move(frames);
  frames.clear();
  std::lock_guard<std::mutex> lock(mutex_);
  for (auto& f : kept_) all.push_back(std::move(f));
  kept_.clear();
  std::sort(all.begin(), all.end(),
            [](const Frame& a, const Frame& b) { return capacity_bytes(a) > capacity_bytes(b); });
  std::size_t total = 0;
  for (auto& f : all) {
    const std::size_t b = capacity_bytes(f);
    if (b == 0 || total + b > max_bytes) continue;  // freed with `all`
    total += b;
    kept_.push_back(std::move(f));
  }
}

Frame FramePool::take() {
  Frame out = take_for_overwrite();
  auto clear = [](auto&... planes) { (planes.clear(), ...); };  // keeps the capacity
  clear(out.rgba, out.z, out.normal, out.position, out.albedo, out.id, out.uv, out.rgba_half, out.albedo_half);
  return out;
}

Frame FramePool::take_for_overwrite() {
  Frame out;
  std::lock_guard<std::mutex> lock(mutex_);
  if (kept_.empty()) return out;
  Frame& f = kept_.back();
  out.rgba = std::move(f.rgba);
  out.z = std::move(f.z);
  out.normal = std::move(f.normal);
  out.position = std::move(f.position);
  out.albedo = std::move(f.albedo);
  out.id = std::move(f.id);
  out.uv = std::move(f.uv);
  out.rgba_half = std::move(f.rgba_half);
  out.albedo_half = std::move(f.albedo_half);
  kept_.pop_back();
  return out;
}

Frame FramePool::prefaulted(const Outputs& outputs, std::size_t pixels) {
  Frame f;
  const bool half = outputs.pixel_type == PixelType::half;
  auto plane = [&](auto& v, OutputChannel c, std::size_t k) {
    if (outputs.has(c)) v.resize(k * pixels);  // zeroed: every page written once
  };
  if (half) {
    plane(f.rgba_half, OutputChannel::rgba, 4);
    plane(f.albedo_half, OutputChannel::albedo, 3);
  } else {
    plane(f.rgba, OutputChannel::rgba, 4);
    plane(f.albedo, OutputChannel::albedo, 3);
  }
  plane(f.z, OutputChannel::z, 1);
  plane(f.normal, OutputChannel::n, 3);
  plane(f.position, OutputChannel::p, 3);
  plane(f.id, OutputChannel::id, 1);
  plane(f.uv, OutputChannel::uv, 2);
  return f;
}

std::size_t FramePool::bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::size_t total = 0;
  for (const auto& f : kept_) total += capacity_bytes(f);
  return total;
}

std::size_t FramePool::frames() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return kept_.size();
}

}  // namespace clshade
