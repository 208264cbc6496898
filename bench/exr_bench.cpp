// EXR encode timings: a 1920x1080 RGBA half + Z float frame (a shaded disc on an empty background,
// like a render) per compression, serial and with OpenEXR's thread pool. Prints figures, asserts nothing.
// Usage: exr_bench [repeats=5]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <string>
#include <thread>
#include <vector>

#include "render/image/exr.h"

namespace {

clshade::Frame make_render_like_frame(int w, int h) {
  clshade::Frame f;
  f.width = w;
  f.height = h;
  const std::size_t n = f.pixel_count();
  f.rgba.assign(4 * n, 0.0f);
  f.z.assign(n, std::numeric_limits<float>::infinity());
  const float cx = 0.5f * float(w), cy = 0.5f * float(h), r = 0.4f * float(h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const float dx = (float(x) + 0.5f - cx) / r, dy = (float(y) + 0.5f - cy) / r;
      const float d2 = dx * dx + dy * dy;
      if (d2 >= 1.0f) continue;
      const float nz = std::sqrt(1.0f - d2);  // sphere normal, lit from the viewer's upper left
      const float lambert = std::max(0.0f, (-0.4f * dx - 0.4f * dy + 0.8f * nz));
      const std::size_t i = std::size_t(y) * std::size_t(w) + std::size_t(x);
      f.rgba[i] = 0.05f + 0.7f * lambert;
      f.rgba[n + i] = 0.04f + 0.5f * lambert;
      f.rgba[2 * n + i] = 0.03f + 0.3f * lambert;
      f.rgba[3 * n + i] = 1.0f;
      f.z[i] = 5.0f - nz;
    }
  return f;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  const int repeats = argc > 1 ? std::max(1, std::atoi(argv[1])) : 5;
  const clshade::Frame frame = make_render_like_frame(1920, 1080);
  const unsigned hw = std::max(1u, std::thread::hardware_concurrency());
  std::printf("EXR encode, 1920x1080, R,G,B,A half + Z float, median of %d (hardware threads: %u)\n", repeats, hw);
  std::printf("%-6s %8s %12s %12s %12s\n", "comp", "MiB", "ms 1 thread", "ms threads", "ms decode");
  for (const std::string comp : {"none", "rle", "zips", "zip", "piz", "pxr24", "b44", "dwaa"}) {
    clshade::Outputs outputs;  // rgba + z, half
    outputs.compression = comp;
    double ms[2] = {0, 0};
    std::size_t bytes = 0;
    std::vector<std::uint8_t> last;
    for (int pass = 0; pass < 2; ++pass) {
      clshade::set_exr_threads(pass == 0 ? 1 : 0);  // 1 worker thread; 0: one per hardware thread
      std::vector<double> times;
      for (int r = 0; r < repeats; ++r) {
        const auto t0 = std::chrono::steady_clock::now();
        last = clshade::encode_exr({frame}, outputs, false);
        times.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
      }
      ms[pass] = median(times);
      bytes = last.size();
    }
    std::vector<double> dec;
    for (int r = 0; r < repeats; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      (void)clshade::decode_exr(last, {});
      dec.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    std::printf("%-6s %8.2f %12.1f %12.1f %12.1f\n", comp.c_str(), double(bytes) / (1024.0 * 1024.0), ms[0], ms[1],
                median(dec));
  }
  return 0;
}
