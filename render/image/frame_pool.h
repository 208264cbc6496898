// Frames a caller has finished with, kept so that the next render reuses their memory: a plane
// resized within its old capacity touches no fresh pages (a 1080p request's frame_alloc was 23-29 ms
// of page faults, issue 9). Bounded in bytes; backends use it behind Renderer::recycle.
#pragma once
#include <cstddef>
#include <mutex>
#include <vector>

#include "render/image/frame.h"
#include "render/image/outputs.h"

namespace clshade {

class FramePool {
 public:
  // Keeps frames (largest first) while their plane capacity sums to at most `max_bytes`; the
  // rest, and any kept before, are freed. max_bytes 0 empties the pool.
  void give(std::vector<Frame>&& frames, std::size_t max_bytes);
  // A frame with no size, header or attributes whose planes are empty but keep a recycled
  // frame's capacity (a default Frame when the pool is empty).
  Frame take();
  // The same, but each plane keeps its size and the recycled frame's values: for a caller that
  // overwrites every value of each plane it sizes (the OpenCL readback), so that sizing a plane
  // within its old size zeroes nothing. A plane grown past it is zeroed from its old size on.
  Frame take_for_overwrite();
  std::size_t bytes() const;  // plane capacity held
  std::size_t frames() const;

  static std::size_t capacity_bytes(const Frame& f);
  // A frame whose planes `outputs` asks for hold `pixels` pixels, zeroed, so their pages are faulted
  // in; colour as binary16 planes for half (as the OpenCL backend packs it on the device). For a
  // thread that would otherwise wait to make before a render and hand over (Renderer::recycle).
  static Frame prefaulted(const Outputs& outputs, std::size_t pixels);

 private:
  mutable std::mutex mutex_;
  std::vector<Frame> kept_;
};

}  // namespace clshade
