// Work split into contiguous bands over threads: the calling thread takes the first band, one thread
// each takes the others; a thread that cannot be had leaves its band to the caller. Used where a
// host loop over rows is cut across cores (the readback's copies, the PNG preview).
#pragma once

#include <cstddef>
#include <system_error>
#include <thread>
#include <vector>

namespace clshade {

// fn(lo, hi) for bands [n * t / bands, n * (t + 1) / bands) of [0, n), t = 0 .. bands - 1, at once.
// fn must not throw.
template <class F>
void for_each_band(std::size_t n, std::size_t bands, const F& fn) {
  if (bands == 0) bands = 1;
  std::vector<std::thread> pool;
  for (std::size_t t = 1; t < bands; ++t) {
    const std::size_t lo = n * t / bands, hi = n * (t + 1) / bands;
    try {
      pool.emplace_back([&fn, lo, hi] { fn(lo, hi); });
    } catch (const std::system_error&) {
      fn(lo, hi);
    }
  }
  fn(std::size_t(0), n / bands);
  for (auto& th : pool) th.join();
}

}  // namespace clshade
