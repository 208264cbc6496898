// EXR encode timings on a 1920x1080 RGBA + Z frame (a shaded disc on an empty background, like a
// render): the old ZIP path (OpenEXR's C++ writer, zlib) against clshade's (libdeflate chunks on a
// thread pool, written by OpenEXRCore) in one run, the zip level table, and every other
// compression through OpenEXR's pool, and the PNG preview's two steps. Prints medians, sizes and
// MB/s per core; asserts nothing.
// Usage: exr_bench [repeats=7]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <functional>
#include <limits>
#include <string>
#include <thread>
#include <vector>

#include "render/image/exr.h"
#include "render/image/half.h"
#include "render/image/preview.h"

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

std::string cpu_model() {
  std::ifstream in("/proc/cpuinfo");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("model name", 0) == 0) return line.substr(line.find(':') + 2);
  return "unknown";
}

struct Run {
  double ms = 0;      // wall, median
  double cpu_ms = 0;  // process CPU time (all threads), median: steadier than wall on a shared machine
  std::size_t bytes = 0;
};

double process_cpu_ms() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return double(t.tv_sec) * 1e3 + double(t.tv_nsec) / 1e6;
}

Run time_encode(const clshade::Frame& frame, const clshade::Outputs& o, const clshade::ExrEncodeOptions& opt,
                int threads, int repeats) {
  clshade::set_exr_threads(threads);
  const std::vector<clshade::Frame> f{frame};  // once: encode_exr({frame}, ...) would copy the frame every call
  std::vector<double> times, cpu;
  Run r;
  for (int i = 0; i < repeats; ++i) {
    const double c0 = process_cpu_ms();
    const auto t0 = std::chrono::steady_clock::now();
    r.bytes = clshade::encode_exr(f, o, false, opt).size();
    times.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    cpu.push_back(process_cpu_ms() - c0);
  }
  r.ms = median(times);
  r.cpu_ms = median(cpu);
  return r;
}

// Bytes of the frame as the file stores it uncompressed (what MB/s counts).
double raw_mb(const clshade::Frame& f, const clshade::Outputs& o) {
  const double colour = o.pixel_type == clshade::PixelType::half ? 2.0 : 4.0;
  return double(f.pixel_count()) * (4.0 * colour + 4.0) / 1e6;
}

}  // namespace

int main(int argc, char** argv) {
  const int repeats = argc > 1 ? std::max(1, std::atoi(argv[1])) : 7;
  const clshade::Frame frame = make_render_like_frame(1920, 1080);
  clshade::Frame packed = frame;  // half colour as the OpenCL backend delivers it (packed on the device)
  packed.rgba_half.resize(packed.rgba.size());
  for (std::size_t i = 0; i < packed.rgba.size(); ++i) packed.rgba_half[i] = clshade::float_to_half(packed.rgba[i]);
  packed.rgba.clear();
  const int hw = int(std::max(1u, std::thread::hardware_concurrency()));
  std::printf("EXR encode, 1920x1080 R,G,B,A + Z float, median of %d; CPU: %s, %d hardware threads\n", repeats,
              cpu_model().c_str(), hw);
  std::printf("half colour comes device-packed (Frame::rgba_half), as from the OpenCL backend\n");
  std::printf("MB/s/core = uncompressed MB / CPU seconds of the process (all its threads)\n\n");

  clshade::ExrEncodeOptions old_path;
  old_path.openexr_zip = true;
  const clshade::ExrEncodeOptions new_path;  // the default
  std::printf("%-6s %-5s %-20s %7s %8s %9s %9s %10s\n", "colour", "comp", "encoder", "threads", "MiB", "wall ms",
              "CPU ms", "MB/s/core");
  for (const auto pt : {clshade::PixelType::half, clshade::PixelType::float32}) {
    for (const std::string comp : {"zip", "zips"}) {
      clshade::Outputs o;
      o.pixel_type = pt;
      o.compression = comp;
      double old_ms = 0, new_ms = 0;
      for (int pass = 0; pass < 4; ++pass) {
        const bool ours = pass >= 2;
        const int threads = pass % 2 == 0 ? 1 : hw;
        const Run r =
            time_encode(pt == clshade::PixelType::half ? packed : frame, o, ours ? new_path : old_path, threads, repeats);
        if (threads == hw) (ours ? new_ms : old_ms) = r.ms;
        std::printf("%-6s %-5s %-20s %7d %8.3f %9.1f %9.1f %10.1f\n", clshade::pixel_type_name(pt), comp.c_str(),
                    ours ? "libdeflate (new)" : "OpenEXR zlib (old)", threads, double(r.bytes) / (1024.0 * 1024.0),
                    r.ms, r.cpu_ms, raw_mb(frame, o) / (r.cpu_ms / 1000.0));
      }
      std::printf("%-6s %-5s old/new at %d threads: %.2fx\n", clshade::pixel_type_name(pt), comp.c_str(), hw,
                  old_ms / new_ms);
    }
  }

  std::printf("\nzip levels (RGBA half + Z, zip): libdeflate level, size, wall at 1 and %d threads, CPU at %d\n", hw,
              hw);
  clshade::Outputs zo;  // rgba + z, half, zip
  const Run zlib_ref = time_encode(packed, zo, old_path, hw, repeats);
  std::printf("%-18s %8s %8s %9s %9s %9s %10s\n", "level", "MiB", "vs old", "ms 1 th", "ms all", "CPU ms",
              "MB/s/core");
  std::printf("%-18s %8.3f %8s %9s %9.1f %9.1f %10.1f\n", "OpenEXR zlib (old)",
              double(zlib_ref.bytes) / (1024.0 * 1024.0), "1.000", "-", zlib_ref.ms, zlib_ref.cpu_ms,
              raw_mb(packed, zo) / (zlib_ref.cpu_ms / 1000.0));
  for (int level : {1, 2, 3, 4, 5, 6, 7, 8, 9, 12}) {
    clshade::ExrEncodeOptions opt;
    opt.zip_level = level;
    const int n = level > 9 ? std::min(repeats, 2) : repeats;  // 12 takes seconds
    const Run one = time_encode(packed, zo, opt, 1, n), all = time_encode(packed, zo, opt, hw, n);
    std::printf("%-18d %8.3f %8.3f %9.1f %9.1f %9.1f %10.1f%s\n", level, double(all.bytes) / (1024.0 * 1024.0),
                double(all.bytes) / double(zlib_ref.bytes), one.ms, all.ms, all.cpu_ms,
                raw_mb(packed, zo) / (all.cpu_ms / 1000.0), level == clshade::kDefaultExrZipLevel ? "  (default)" : "");
  }

  std::printf("\nother compressions (OpenEXR's writer and pool; RGBA half + Z)\n");
  std::printf("%-6s %8s %12s %12s %12s\n", "comp", "MiB", "ms 1 thread", "ms threads", "ms decode");
  for (const std::string comp : {"none", "rle", "piz", "pxr24", "b44", "dwaa"}) {
    clshade::Outputs outputs;
    outputs.compression = comp;
    const Run one = time_encode(packed, outputs, {}, 1, repeats), all = time_encode(packed, outputs, {}, hw, repeats);
    const std::vector<std::uint8_t> last = clshade::encode_exr({packed}, outputs, false);
    std::vector<double> dec;
    for (int r = 0; r < repeats; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      (void)clshade::decode_exr(last, {});
      dec.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    std::printf("%-6s %8.2f %12.1f %12.1f %12.1f\n", comp.c_str(), double(all.bytes) / (1024.0 * 1024.0), one.ms,
                all.ms, median(dec));
  }

  // The PNG preview (Accept: image/png, clshade preview): the tone map and libpng's encode, one thread.
  std::printf("\nPNG preview of the frame (make_preview + encode_png, one thread)\n");
  std::printf("%-22s %9s %9s %9s\n", "colour", "map ms", "png ms", "KiB");
  const clshade::Frame* const previewed[] = {&frame, &packed};
  for (const clshade::Frame* f : previewed) {
    std::vector<double> map_ms, png_ms;
    std::size_t png_bytes = 0;
    const std::vector<clshade::Frame> one{*f};
    for (int r = 0; r < repeats; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      const clshade::Rgba8Image img = clshade::make_preview(one, {});
      const auto t1 = std::chrono::steady_clock::now();
      png_bytes = clshade::encode_png(img).size();
      const auto t2 = std::chrono::steady_clock::now();
      map_ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
      png_ms.push_back(std::chrono::duration<double, std::milli>(t2 - t1).count());
    }
    std::printf("%-22s %9.1f %9.1f %9.1f\n", f == &frame ? "float" : "half (device-packed)", median(map_ms),
                median(png_ms), double(png_bytes) / 1024.0);
  }
  return 0;
}
