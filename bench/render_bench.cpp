// render_bench: median per-phase times and peak memory of clshade's backends on the scenes of
// render/scenarios/scenarios.h (issue 3 section 5), plus sweeps over triangles, pixels and lights.
// Phases come from Renderer::render's PhaseTimes (device profiling events; host phases for frame
// allocation and prepare); "exr" is encode_exr of the frames; "frame" is the wall time of render().
// "samples" is every colour-sample pass of outputs.samples > 1 (raster, resolve+shade and the final
// division); "first" the warm-up call's frame, which also uploads textures (later calls find them
// resident on the device).
#include <malloc.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "render/cpu_time.h"
#include "render/scenarios/scenarios.h"
#include "render/cl/cl_renderer.h"
#include "render/image/exr.h"
#include "render/renderer.h"

namespace clshade::bench {
namespace {

using namespace scenarios;

using Clock = std::chrono::steady_clock;

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

double load_average() {
  double l[1] = {0};
  return getloadavg(l, 1) == 1 ? l[0] : -1.0;
}

double peak_rss_mib() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return double(ru.ru_maxrss) / 1024.0;  // ru_maxrss is in KiB on Linux
}

struct Options {
  std::vector<std::string> scenes;  // empty = all
  std::string backend = "opencl";   // opencl | reference | both
  std::string sweep = "none";       // none | triangles | pixels | lights | all
  std::string device;
  int calls = 0;                    // 0 = per-scene default
  bool exr = true;
  PixelType pixel_type = PixelType::half;  // the contract's default: colour packed to half on the device
  std::vector<int> samples{1};             // outputs.samples to run each scene with (--samples 1,4,16)
  int texture = 0;                         // --texture N: also run each bench scene textured (N x N, trilinear)
};

// Measured medians of one scene on one backend, per frame (a batch call is divided by its frames).
struct Result {
  double frame_ms = 0;
  double frame_min_ms = 0;  // fastest call (less sensitive to other load on the machine)
  double first_ms = 0;      // the warm-up call (kernels for new sizes, buffers, texture upload)
  double cpu_ms = 0;        // process CPU time per frame (all threads), median
  std::map<std::string, double> phase_ms;
  double exr_ms = 0;
};

Result measure(Renderer& r, const Scene& scene, int calls, bool exr) {
  const double frames = double(scene.cameras.size());
  const auto w0 = Clock::now();
  r.render(scene);  // warm-up: buffers allocated and touched, kernels compiled for these sizes
  const double first_ms = std::chrono::duration<double, std::milli>(Clock::now() - w0).count() / frames;
  std::vector<double> totals, encodes, cpus;
  std::map<std::string, std::vector<double>> phases;
  for (int c = 0; c < calls; ++c) {
    PhaseTimes t;
    const double c0 = process_cpu_ms();
    const auto t0 = Clock::now();
    std::vector<Frame> out = r.render(scene, &t);
    totals.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count() / frames);
    cpus.push_back((process_cpu_ms() - c0) / frames);
    for (auto& [k, v] : t) phases[k].push_back(v / frames);
    if (exr) {
      const auto e0 = Clock::now();
      const std::vector<std::uint8_t> bytes = encode_exr(out, scene.outputs, scene.batch);
      encodes.push_back(std::chrono::duration<double, std::milli>(Clock::now() - e0).count() / frames);
      if (bytes.empty()) std::fprintf(stderr, "render_bench: empty EXR\n");
    }
  }
  Result res;
  res.frame_ms = median(totals);
  res.first_ms = first_ms;
  res.frame_min_ms = totals.empty() ? 0.0 : *std::min_element(totals.begin(), totals.end());
  res.cpu_ms = median(cpus);
  for (auto& [k, v] : phases) res.phase_ms[k] = median(v);
  res.exr_ms = median(encodes);
  return res;
}

void print_header() {
  std::printf("%-10s %-9s %6s %5s %7s %7s %7s %7s %7s %7s %7s %7s %7s %7s %7s %7s %7s %7s %7s %8s %8s\n", "scene",
              "backend", "frames", "calls", "frame", "min", "first", "cpu", "upload", "transf", "setup", "bin", "raster",
              "resolve", "shade", "res+sh", "samples", "readbk", "alloc", "exr", "peakRSS");
  std::printf("%-10s %-9s %6s %5s %7s %7s %7s %7s %7s %7s %7s %7s %7s %7s %7s %7s %7s %7s %7s %8s %8s\n", "", "", "",
              "", "ms", "ms", "ms", "ms", "ms", "ms", "ms", "ms", "ms", "ms", "ms", "fused", "ms", "ms", "ms", "ms", "MiB");
}

void print_row(const std::string& scene, const std::string& backend, std::size_t frames, int calls, const Result& r) {
  auto ph = [&](const char* k) {
    auto it = r.phase_ms.find(k);
    return it == r.phase_ms.end() ? 0.0 : it->second;
  };
  std::printf(
      "%-10s %-9s %6zu %5d %7.2f %7.2f %7.2f %7.2f %7.2f %7.2f %7.2f %7.2f %7.2f %7.2f %7.2f %7.2f %7.2f %7.2f %7.2f %8.2f "
      "%8.0f\n",
      scene.c_str(), backend.c_str(), frames, calls, r.frame_ms, r.frame_min_ms, r.first_ms, r.cpu_ms, ph("upload"),
      ph("transform"), ph("setup"), ph("bin"), ph("raster"), ph("resolve"), ph("shade"), ph("resolve+shade"),
      ph("samples"), ph("readback"), ph("frame_alloc"), r.exr_ms, peak_rss_mib());
  std::string cpu;
  for (auto& [k, v] : r.phase_ms)
    if (k.rfind("cpu:", 0) == 0) cpu += " " + k.substr(4) + "=" + std::to_string(v).substr(0, 6);
  if (!cpu.empty()) std::printf("%-10s cpu ms:%s\n", "", cpu.c_str());
  std::fflush(stdout);
}

int default_calls(const std::string& name) {
  if (name == "bunny") return 15;
  if (name == "torus1m") return 7;
  if (name == "torus4m") return 3;
  if (name == "turntable") return 3;
  return 5;
}

// A torus of about n triangles (major = 2 * minor segments).
BenchScene torus_of(std::size_t n, const BenchScene& base) {
  BenchScene b = base;
  const int minor = std::max(3, int(std::lround(std::sqrt(double(n) / 4.0))));
  b.objects = {torus_spec(2 * minor, minor)};
  b.name = "torus" + std::to_string(b.triangle_count());
  return b;
}

// A bench scene with the colour pixel type asked for.
Scene scene_for(const BenchScene& b, const Options& o) {
  Scene s = build_bench_scene(b);
  s.outputs.pixel_type = o.pixel_type;
  s.outputs.samples = o.samples.front();
  return s;
}

void run_sweeps(Renderer& r, const Options& o) {
  const std::vector<BenchScene> all = bench_scenes();
  const BenchScene bunny = all[0], torus = all[1];
  const bool every = o.sweep == "all";
  if (every || o.sweep == "triangles") {
    std::printf("\nsweep: triangles (torus, 1920x1080, 8 point lights)\n%10s %10s %10s\n", "triangles", "frame ms",
                "ns/tri");
    for (std::size_t n : {10000u, 40000u, 160000u, 640000u, 1000000u, 2500000u, 4000000u}) {
      const BenchScene b = torus_of(n, torus);
      const Result res = measure(r, scene_for(b, o), 3, false);
      std::printf("%10zu %10.2f %10.1f\n", b.triangle_count(), res.frame_ms,
                  res.frame_ms * 1e6 / double(b.triangle_count()));
      std::fflush(stdout);
    }
  }
  if (every || o.sweep == "pixels") {
    std::printf("\nsweep: pixels (bunny scene, 4 mixed lights)\n%10s %10s %10s\n", "size", "frame ms", "ns/px");
    for (int side : {256, 512, 1024, 2048, 4096}) {
      BenchScene b = bunny;
      b.width = b.height = side;
      const Result res = measure(r, scene_for(b, o), 3, false);
      std::printf("%5dx%-4d %10.2f %10.2f\n", side, side, res.frame_ms, res.frame_ms * 1e6 / (double(side) * side));
      std::fflush(stdout);
    }
  }
  if (every || o.sweep == "lights") {
    std::printf("\nsweep: lights (bunny scene, 1920x1080, point lights)\n%10s %10s %10s %10s\n", "lights",
                "frame ms", "shade ms", "ms/light");  // shade = resolve+shade when fused
    for (int n : {1, 4, 16, 64, 256}) {
      BenchScene b = bunny;
      b.lights = ring_lights(n);
      const Result res = measure(r, scene_for(b, o), 3, false);
      const double shade = res.phase_ms.count("shade")           ? res.phase_ms.at("shade")
                           : res.phase_ms.count("resolve+shade") ? res.phase_ms.at("resolve+shade")
                                                                 : 0.0;
      std::printf("%10d %10.2f %10.2f %10.3f\n", n, res.frame_ms, shade, shade / n);
      std::fflush(stdout);
    }
  }
}

int run(const Options& o) {
  std::unique_ptr<Renderer> cl, ref;
  if (o.backend == "opencl" || o.backend == "both" || o.sweep != "none") {
    ClOptions co = cl_options_from_env();  // development switches (CLSHADE_CL_*)
    co.device = o.device;
    co.verbose = co.verbose || std::getenv("CLSHADE_BENCH_VERBOSE") != nullptr;
    cl = make_opencl_renderer(co);
  }
  if (o.backend == "reference" || o.backend == "both") ref = make_reference_renderer();
  std::printf("render_bench: per-frame medians; device: %s; %s colour; load average at start %.2f\n",
              cl ? cl->device_name().c_str() : "-", o.pixel_type == PixelType::half ? "half" : "float",
              load_average());
  print_header();
  for (const BenchScene& b : bench_scenes()) {
    if (!o.scenes.empty() && std::find(o.scenes.begin(), o.scenes.end(), b.name) == o.scenes.end()) continue;
    for (int samples : o.samples) {
      Scene scene = scene_for(b, o);
      scene.outputs.samples = samples;
      const std::string name = samples == 1 ? b.name : b.name + "@s" + std::to_string(samples);
      const int calls = o.calls > 0 ? o.calls : default_calls(b.name);
      if (cl) print_row(name, "opencl", scene.cameras.size(), calls, measure(*cl, scene, calls, o.exr));
      // The reference is single-threaded: one call, and not on the 4M scene unless asked for by name.
      if (ref && (b.name != "torus4m" || !o.scenes.empty()))
        print_row(name, "reference", scene.cameras.size(), 1, measure(*ref, scene, 1, o.exr));
      if (o.texture > 0) {  // the same scene textured, in the same run
        const Scene ts = textured_twin(scene, o.texture);
        const std::string tname = name + "+tex" + std::to_string(o.texture);
        if (cl) print_row(tname, "opencl", ts.cameras.size(), calls, measure(*cl, ts, calls, o.exr));
        if (ref && (b.name != "torus4m" || !o.scenes.empty()))
          print_row(tname, "reference", ts.cameras.size(), 1, measure(*ref, ts, 1, o.exr));
      }
    }
  }
  // Names that are no benchmark scene: the catalogue's test scenarios (render/scenarios/scenarios.h).
  for (const std::string& name : o.scenes) {
    bool bench = false;
    for (const BenchScene& b : bench_scenes()) bench = bench || b.name == name;
    if (bench) continue;
    Scene scene = find_scenario(name).build();
    scene.outputs.pixel_type = o.pixel_type;
    const int calls = o.calls > 0 ? o.calls : 5;
    if (cl) print_row(name, "opencl", scene.cameras.size(), calls, measure(*cl, scene, calls, o.exr));
    if (ref) print_row(name, "reference", scene.cameras.size(), 1, measure(*ref, scene, 1, o.exr));
  }
  if (cl) {
    if (auto* info = dynamic_cast<ClRendererInfo*>(cl.get()))
      std::printf("opencl device memory: %.1f MiB allocated (grow-only, reused)\n",
                  double(info->device_bytes()) / 1048576.0);
    if (o.sweep != "none") run_sweeps(*cl, o);
  }
  return 0;
}

}  // namespace
}  // namespace clshade::bench

int main(int argc, char** argv) {
  // Keep large frames on the heap so that freed frame memory is reused instead of being unmapped and
  // faulted in again (fresh pages cost ~0.7-3.6 ms/MiB in this VM). A server would do the same.
  mallopt(M_MMAP_THRESHOLD, 1 << 30);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  clshade::bench::Options o;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "render_bench: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--scene") o.scenes.push_back(next());
    else if (a == "--texture") o.texture = std::atoi(next().c_str());
    else if (a == "--backend") o.backend = next();
    else if (a == "--sweep") o.sweep = next();
    else if (a == "--device") o.device = next();
    else if (a == "--calls") o.calls = std::atoi(next().c_str());
    else if (a == "--no-exr") o.exr = false;
    else if (a == "--samples") {  // comma-separated list of outputs.samples values
      o.samples.clear();
      const std::string list = next();
      for (std::size_t p = 0; p <= list.size();) {
        const std::size_t q = std::min(list.find(',', p), list.size());
        const int n = std::atoi(list.substr(p, q - p).c_str());
        if (n != 1 && n != 4 && n != 9 && n != 16) {
          std::fprintf(stderr, "render_bench: --samples takes 1, 4, 9 or 16 (comma-separated)\n");
          return 2;
        }
        o.samples.push_back(n);
        p = q + 1;
      }
    }
    else if (a == "--pixel-type") {
      const std::string t = next();
      if (t != "half" && t != "float") {
        std::fprintf(stderr, "render_bench: --pixel-type must be half or float\n");
        return 2;
      }
      o.pixel_type = t == "half" ? clshade::PixelType::half : clshade::PixelType::float32;
    }
    else {
      std::printf(
          "usage: render_bench [--scene bunny|torus1m|torus4m|turntable|turntable5k|SCENARIO]...\n"
          "                    [--backend opencl|reference|both]\n"
          "                    [--sweep none|triangles|pixels|lights|all] [--calls N] [--no-exr] [--device SPEC]\n"
          "                    [--pixel-type half|float]   (colour type, default half as in the contract)\n"
          "                    [--samples 1,4,16]   (outputs.samples per run of each bench scene, default 1)\n"
          "                    [--texture N]        (also each bench scene with an N x N trilinear texture, same run)\n"
          "Prints per-frame medians of every phase, the EXR encode and peak RSS per scene and backend.\n"
          "SCENARIO: any test scenario of render/scenarios/scenarios.h (e.g. lights_many, clip_heavy).\n");
      return a == "--help" || a == "-h" ? 0 : 2;
    }
  }
  try {
    return clshade::bench::run(o);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "render_bench: %s\n", e.what());
    return 1;
  }
}
