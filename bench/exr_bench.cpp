// EXR encode timings on 1920x1080 RGBA + Z frames, old and new in one run: the old ZIP path
// (OpenEXR's C++ writer, zlib) against clshade's (libdeflate chunks, ISA-L's for float colour, our
// own coder's for half colour's ZIP, on a thread pool, written by OpenEXRCore), the coder table
// (every deflater on every colour and compression, in turns), the coder pairs on the split's two
// halves, a profile of clshade's path by stage, the zip level table, other compressions (--all), and
// the PNG preview (tone map + PNG encode). Prints medians, sizes and MB/s per core; asserts nothing.
// Frames: "rendered" is issue 9's frame, render/scenarios' armadillo346k (346k triangles + ground,
// 4 lights) rendered by the OpenCL backend (half colour packed on the device, as a worker gets it);
// built where OpenCL is; "synthetic" is a lit disc on an empty background (no renderer needed);
// --exr FILE takes the first part of a file instead of the rendered frame.
// --save FILE writes the frame benched (float colour, zip) for later --exr runs.
// --png runs the PNG section alone; --profile the profile of the new path alone; --coders the coder
// table and the coder pairs alone; --ab PAIRS session 9's half ZIP deflater against the default,
// alternating on one thread, alone.
// Usage: exr_bench [--repeats N] [--exr FILE] [--save FILE] [--no-render] [--all] [--png] [--profile] [--coders]
//                  [--ab PAIRS]
#include <png.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csetjmp>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "render/cpu_time.h"
#include "render/image/exr.h"
#include "render/image/exr_zip.h"
#include "render/image/half.h"
#include "render/image/preview.h"
#if CLSHADE_HAVE_CL
#include "render/cl/cl_renderer.h"
#include "render/renderer.h"
#include "render/scenarios/scenarios.h"
#endif

namespace {

using Clock = std::chrono::steady_clock;
using clshade::process_cpu_ms;
using clshade::thread_cpu_ms;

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

// The frame with its colour as the OpenCL backend delivers half output (packed on the device).
clshade::Frame packed_half(const clshade::Frame& frame) {
  clshade::Frame packed = frame;
  if (!packed.rgba_half.empty()) return packed;
  packed.rgba_half.resize(packed.rgba.size());
  for (std::size_t i = 0; i < packed.rgba.size(); ++i) packed.rgba_half[i] = clshade::float_to_half(packed.rgba[i]);
  packed.rgba.clear();
  return packed;
}

clshade::Frame widened(clshade::Frame f) {
  clshade::widen_halves(f);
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

std::string load_average() {
  std::ifstream in("/proc/loadavg");
  std::string a, b, c;
  in >> a >> b >> c;
  return a + " " + b + " " + c;
}

struct Run {
  double ms = 0;      // wall, median
  double cpu_ms = 0;  // process CPU time (all threads), median: steadier than wall on a shared machine
  std::size_t bytes = 0;
};

double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

Run time_encode(const std::vector<clshade::Frame>& f, const clshade::Outputs& o, const clshade::ExrEncodeOptions& opt,
                int threads, int repeats) {
  clshade::set_exr_threads(threads);
  std::vector<double> times, cpu;
  Run r;
  for (int i = 0; i < repeats; ++i) {
    const double c0 = process_cpu_ms();
    const auto t0 = Clock::now();
    r.bytes = clshade::encode_exr(f, o, false, opt).size();
    times.push_back(ms_since(t0));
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

clshade::Outputs outputs_of(clshade::PixelType pt, const std::string& comp = "zip") {
  clshade::Outputs o;  // rgba + z
  o.pixel_type = pt;
  o.compression = comp;
  return o;
}

struct BenchFrame {
  std::string name;
  std::vector<clshade::Frame> half, flt;  // one frame each: half colour device-packed, float colour
};

#if CLSHADE_HAVE_CL
// Issue 9's frame: armadillo346k rendered by the OpenCL backend, RGBA + Z.
BenchFrame rendered_frame() {
  using namespace clshade;
  const std::unique_ptr<Renderer> cl = make_opencl_renderer(cl_options_from_env());
  Scene scene = scenarios::build_bench_scene(scenarios::find_bench_scene("armadillo346k"));
  scene.cameras.resize(1);
  scene.batch = false;
  scene.outputs.channels = {OutputChannel::rgba, OutputChannel::z};
  BenchFrame b;
  b.name = "rendered armadillo346k (OpenCL: " + cl->device_name() + ")";
  scene.outputs.pixel_type = PixelType::half;
  b.half = cl->render(scene);
  scene.outputs.pixel_type = PixelType::float32;
  b.flt = cl->render(scene);
  return b;
}
#endif

BenchFrame file_frame(const std::string& path) {
  std::vector<clshade::Frame> frames = clshade::read_exr_file(path, {});
  clshade::Frame f = std::move(frames.at(0));
  if (f.rgba.empty() || f.z.empty()) throw std::runtime_error(path + ": the bench needs rgba and z");
  f.normal.clear(), f.position.clear(), f.albedo.clear(), f.id.clear(), f.uv.clear();
  BenchFrame b;
  b.name = "file " + path;
  b.half = {packed_half(f)};
  b.flt = {f};
  return b;
}

BenchFrame synthetic_frame() {
  BenchFrame b;
  b.name = "synthetic disc";
  const clshade::Frame f = make_render_like_frame(1920, 1080);
  b.half = {packed_half(f)};
  b.flt = {f};
  return b;
}

// Share of the frame's pixels that hold geometry (finite Z): how "busy" the frame is.
double covered(const clshade::Frame& f) {
  std::size_t n = 0;
  for (float z : f.z) n += std::isfinite(z) ? 1 : 0;
  return f.z.empty() ? 0.0 : double(n) / double(f.z.size());
}

void old_vs_new(const BenchFrame& b, int hw, int repeats) {
  std::printf("\n== %s: %dx%d, %.0f %% covered\n", b.name.c_str(), b.half[0].width, b.half[0].height,
              100.0 * covered(b.half[0]));
  clshade::ExrEncodeOptions old_path;
  old_path.openexr_zip = true;
  const clshade::ExrEncodeOptions new_path;  // the default
  std::printf("%-6s %-5s %-22s %7s %8s %9s %9s %10s\n", "colour", "comp", "encoder", "threads", "MiB", "wall ms",
              "CPU ms", "MB/s/core");
  for (const auto pt : {clshade::PixelType::half, clshade::PixelType::float32}) {
    const std::vector<clshade::Frame>& f = pt == clshade::PixelType::half ? b.half : b.flt;
    for (const std::string comp : {"zip", "zips"}) {
      const clshade::Outputs o = outputs_of(pt, comp);
      double old_ms = 0, new_ms = 0, old_cpu = 0, new_cpu = 0;
      // The default's deflater (exr.cpp's zip_source): ISA-L for float colour, our own coder (greedy)
      // for half's ZIP; "before": libdeflate 1 for float, session 9's halves for half's ZIP.
      const bool isal = clshade::exr_zip::isal_available() && pt == clshade::PixelType::float32;
      const bool greedy = pt == clshade::PixelType::half && comp == "zip";
      clshade::ExrEncodeOptions before_path;
      before_path.deflater = greedy && clshade::exr_zip::isal_available() ? clshade::ExrEncodeOptions::Deflater::halves
                                                                          : clshade::ExrEncodeOptions::Deflater::libdeflate;
      for (int pass = 0; pass < (isal || greedy ? 4 : 3); ++pass) {
        const bool ours = pass >= 1;
        const int threads = pass == 1 ? 1 : hw;
        if (pass == 3) {
          const Run r = time_encode(f, o, before_path, hw, repeats);
          std::printf("%-6s %-5s %-22s %7d %8.3f %9.1f %9.1f %10.1f\n", clshade::pixel_type_name(pt), comp.c_str(),
                      before_path.deflater == clshade::ExrEncodeOptions::Deflater::halves ? "halves (before)"
                                                                                         : "libdeflate 1 (before)",
                      hw, double(r.bytes) / (1024.0 * 1024.0), r.ms, r.cpu_ms, raw_mb(f[0], o) / (r.cpu_ms / 1000.0));
          break;
        }
        const Run r = time_encode(f, o, ours ? new_path : old_path, threads, repeats);
        if (threads == hw) (ours ? new_ms : old_ms) = r.ms, (ours ? new_cpu : old_cpu) = r.cpu_ms;
        char label[64];
        std::snprintf(label, sizeof label, "%s",
                      !ours ? "OpenEXR zlib (old)" : isal ? "ISA-L 2 (new)" : greedy ? "greedy (new)" : "libdeflate 1 (new)");
        std::printf("%-6s %-5s %-22s %7d %8.3f %9.1f %9.1f %10.1f\n", clshade::pixel_type_name(pt), comp.c_str(),
                    label, threads, double(r.bytes) / (1024.0 * 1024.0), r.ms, r.cpu_ms,
                    raw_mb(f[0], o) / (r.cpu_ms / 1000.0));
      }
      std::printf("%-6s %-5s old/new at %d threads: wall %.2fx, CPU %.2fx\n", clshade::pixel_type_name(pt),
                  comp.c_str(), hw, old_ms / new_ms, old_cpu / new_cpu);
    }
  }
}

// Where clshade's ZIP path spends a frame's encode, in CPU time (steady under load): its stages
// summed over chunks at 1 thread, the rest of encode_exr (headers, OpenEXRCore's chunk writes, the
// file's bytes), wall and CPU at hw threads, and the hand-off between threads (CPU at hw threads
// minus CPU at 1). "half<-f" is half colour rounded from float planes on the host (what the CPU
// backend hands over; the OpenCL backend packs halves).
void profile(const BenchFrame& b, int hw, int repeats) {
  std::printf("\nprofile of the ZIP path, %s, zip, default level %d (medians; stage sums over %s)\n", b.name.c_str(),
              clshade::kDefaultExrZipLevel, "every chunk");
  std::printf("%-8s %8s %8s %7s %10s %9s %11s %10s %9s\n", "colour", "prep ms", "deflate", "copy",
              "rest(Core)", "CPU 1 th", "wall at hw", "CPU at hw", "hand-off");
  struct Case {
    const char* name;
    const std::vector<clshade::Frame>* f;
    clshade::PixelType pt;
  };
  for (const Case& k : {Case{"half", &b.half, clshade::PixelType::half}, Case{"half<-f", &b.flt, clshade::PixelType::half},
                        Case{"float", &b.flt, clshade::PixelType::float32}}) {
    const clshade::Outputs o = outputs_of(k.pt);
    struct Acc {
      std::vector<double> prep, defl, copy, rest, total, one_cpu, all_ms, all_cpu;
    } a;
    for (int r = 0; r < repeats; ++r) {
      clshade::set_exr_threads(1);
      clshade::exr_zip::ZipProfile p;
      clshade::ExrEncodeOptions opt;
      opt.profile = &p;
      const double t0 = thread_cpu_ms();  // one thread: the whole encode runs on this one
      (void)clshade::encode_exr(*k.f, o, false, opt);
      const double ms = thread_cpu_ms() - t0;
      a.prep.push_back(p.prepare_ms);
      a.defl.push_back(p.deflate_ms);
      a.copy.push_back(p.copy_ms);
      a.rest.push_back(ms - p.prepare_ms - p.deflate_ms - p.copy_ms);
      a.total.push_back(ms);
      a.one_cpu.push_back(time_encode(*k.f, o, {}, 1, 1).cpu_ms);
      const Run all = time_encode(*k.f, o, {}, hw, 1);
      a.all_ms.push_back(all.ms);
      a.all_cpu.push_back(all.cpu_ms);
    }
    std::printf("%-8s %8.1f %8.1f %7.1f %10.1f %9.1f %11.1f %10.1f %9.1f\n", k.name, median(a.prep),
                median(a.defl), median(a.copy), median(a.rest), median(a.total), median(a.all_ms), median(a.all_cpu),
                median(a.all_cpu) - median(a.one_cpu));
    std::printf("%-8s prepare: %.0f MB/s on one core; %s alone: %.1f MB/s on one core (%.1f uncompressed MB in %.1f ms)\n",
                k.name, raw_mb((*k.f)[0], o) / (median(a.prep) / 1000.0),
                k.pt != clshade::PixelType::float32 ? "our greedy coder"
                : clshade::exr_zip::isal_available() ? "ISA-L"
                                                     : "libdeflate",
                raw_mb((*k.f)[0], o) / (median(a.defl) / 1000.0), raw_mb((*k.f)[0], o), median(a.defl));
  }
}

void level_table(const BenchFrame& b, int hw, int repeats, bool all_levels) {
  std::printf("\nzip levels, %s, RGBA + Z, zip: libdeflate level, size against the old path's (OpenEXR zlib), wall "
              "at 1 and %d threads, CPU at %d\n",
              b.name.c_str(), hw, hw);
  clshade::ExrEncodeOptions old_path;
  old_path.openexr_zip = true;
  std::printf("%-6s %-18s %8s %8s %9s %9s %9s %10s\n", "colour", "level", "MiB", "vs old", "ms 1 th", "ms all",
              "CPU ms", "MB/s/core");
  for (const auto pt : {clshade::PixelType::half, clshade::PixelType::float32}) {
    const std::vector<clshade::Frame>& f = pt == clshade::PixelType::half ? b.half : b.flt;
    const clshade::Outputs zo = outputs_of(pt);
    const Run ref = time_encode(f, zo, old_path, hw, repeats);
    std::printf("%-6s %-18s %8.3f %8s %9s %9.1f %9.1f %10.1f\n", clshade::pixel_type_name(pt), "OpenEXR zlib (old)",
                double(ref.bytes) / (1024.0 * 1024.0), "1.000", "-", ref.ms, ref.cpu_ms,
                raw_mb(f[0], zo) / (ref.cpu_ms / 1000.0));
    std::vector<int> levels{1, 2, 3, 4, 5, 6};
    if (all_levels) levels.insert(levels.end(), {7, 8, 9, 12});
    {  // ISA-L at its level 2 (float's default), halves (session 9's half default), greedy (half's)
      using D = clshade::ExrEncodeOptions::Deflater;
      for (const auto d : {D::isal, D::halves, D::greedy}) {
        if (d != D::greedy && !clshade::exr_zip::isal_available()) continue;
        clshade::ExrEncodeOptions opt;
        opt.deflater = d;
        const Run one = time_encode(f, zo, opt, 1, repeats), all = time_encode(f, zo, opt, hw, repeats);
        const bool is_default = pt == clshade::PixelType::float32 ? d == D::isal : d == D::greedy;
        std::printf("%-6s %-18s %8.3f %8.3f %9.1f %9.1f %9.1f %10.1f%s\n", clshade::pixel_type_name(pt),
                    d == D::isal ? "ISA-L 2" : d == D::halves ? "halves ld1+ISA-L2" : "greedy (ours)",
                    double(all.bytes) / (1024.0 * 1024.0), double(all.bytes) / double(ref.bytes), one.ms, all.ms,
                    all.cpu_ms, raw_mb(f[0], zo) / (all.cpu_ms / 1000.0), is_default ? "  (default)" : "");
      }
    }
    for (int level : levels) {
      clshade::ExrEncodeOptions opt;
      opt.zip_level = level;
      opt.deflater = clshade::ExrEncodeOptions::Deflater::libdeflate;  // libdeflate's levels, both colour types
      const int n = level > 9 ? std::min(repeats, 2) : repeats;  // 12 takes seconds
      const Run one = time_encode(f, zo, opt, 1, n), all = time_encode(f, zo, opt, hw, n);
      std::printf("%-6s %-18d %8.3f %8.3f %9.1f %9.1f %9.1f %10.1f%s\n", clshade::pixel_type_name(pt), level,
                  double(all.bytes) / (1024.0 * 1024.0), double(all.bytes) / double(ref.bytes), one.ms, all.ms,
                  all.cpu_ms, raw_mb(f[0], zo) / (all.cpu_ms / 1000.0),
                  level == clshade::kDefaultExrZipLevel && !clshade::exr_zip::isal_available() ? "  (default)" : "");
    }
  }
}

// Every deflater on the frame, half and float colour, ZIP and ZIPS: size against OpenEXR's own writer
// (zlib) and the encode's CPU and wall time at hw threads. The deflaters take turns within each
// repeat (old and new alternate), so a loaded minute weighs on all of them alike.
void coder_table(const BenchFrame& b, int hw, int repeats) {
  using D = clshade::ExrEncodeOptions::Deflater;
  struct Coder {
    const char* name;
    D d;
    bool openexr;
  };
  std::vector<Coder> coders = {{"OpenEXR zlib (old)", D::automatic, true}, {"libdeflate 1", D::libdeflate, false}};
  if (clshade::exr_zip::isal_available()) {
    coders.push_back({"ISA-L 2", D::isal, false});
    coders.push_back({"halves ld1+ISA-L2", D::halves, false});
  }
  coders.push_back({"greedy (ours)", D::greedy, false});
  coders.push_back({"greedy+ISA-L2", D::greedy_halves, false});
  std::printf("\ncoder table, %s, RGBA + Z, %d threads (medians of %d, the coders in turn): size vs OpenEXR's writer\n",
              b.name.c_str(), hw, repeats);
  std::printf("%-6s %-5s %-20s %8s %8s %9s %9s %10s\n", "colour", "comp", "deflater", "MiB", "vs old", "CPU ms", "wall ms",
              "MB/s/core");
  clshade::set_exr_threads(hw);
  for (const auto pt : {clshade::PixelType::half, clshade::PixelType::float32}) {
    const std::vector<clshade::Frame>& f = pt == clshade::PixelType::half ? b.half : b.flt;
    for (const std::string comp : {"zip", "zips"}) {
      const clshade::Outputs o = outputs_of(pt, comp);
      std::vector<std::vector<double>> cpu(coders.size()), wall(coders.size());
      std::vector<std::size_t> bytes(coders.size());
      for (int r = 0; r < repeats; ++r)
        for (std::size_t c = 0; c < coders.size(); ++c) {
          clshade::ExrEncodeOptions opt;
          opt.openexr_zip = coders[c].openexr;
          opt.deflater = coders[c].d;
          const double c0 = process_cpu_ms();
          const auto t0 = Clock::now();
          bytes[c] = clshade::encode_exr(f, o, false, opt).size();
          wall[c].push_back(ms_since(t0));
          cpu[c].push_back(process_cpu_ms() - c0);
        }
      for (std::size_t c = 0; c < coders.size(); ++c) {
        clshade::ExrEncodeOptions opt;
        opt.deflater = coders[c].d;
        const bool is_default = !coders[c].openexr && coders[c].d != D::automatic &&
                                clshade::encode_exr(f, o, false, opt) == clshade::encode_exr(f, o, false);
        std::printf("%-6s %-5s %-20s %8.3f %8.3f %9.1f %9.1f %10.1f%s\n", clshade::pixel_type_name(pt), comp.c_str(),
                    coders[c].name, double(bytes[c]) / 1048576.0, double(bytes[c]) / double(bytes[0]), median(cpu[c]),
                    median(wall[c]), raw_mb(f[0], o) / (median(cpu[c]) / 1000.0), is_default ? "  (default)" : "");
      }
    }
  }
}

// Session 9's half ZIP deflater (halves) against the default (greedy) on one thread: `pairs`
// encode_exr calls of each, alternating, thread CPU time (steadier than wall on a loaded machine).
void ab_half_zip(const BenchFrame& b, int pairs) {
  using D = clshade::ExrEncodeOptions::Deflater;
  const clshade::Outputs o = outputs_of(clshade::PixelType::half);
  clshade::set_exr_threads(1);
  std::vector<double> before, after, ratio;
  std::size_t before_bytes = 0, after_bytes = 0;
  for (int i = 0; i < pairs; ++i) {
    for (const D d : {D::halves, D::greedy}) {
      clshade::ExrEncodeOptions opt;
      opt.deflater = d;
      const double t0 = thread_cpu_ms();
      const std::size_t bytes = clshade::encode_exr(b.half, o, false, opt).size();
      (d == D::halves ? before : after).push_back(thread_cpu_ms() - t0);
      (d == D::halves ? before_bytes : after_bytes) = bytes;
    }
    ratio.push_back(after.back() / before.back());
  }
  std::printf("\nA/B, %s, half colour + Z, zip, 1 thread, %d alternating pairs, thread CPU ms: halves %.1f median "
              "(%.1f min), %.3f MiB; greedy %.1f (%.1f), %.3f MiB; greedy/halves %.2fx (median of the pairs' ratios)\n",
              b.name.c_str(), pairs, median(before), *std::min_element(before.begin(), before.end()),
              double(before_bytes) / 1048576.0, median(after), *std::min_element(after.begin(), after.end()),
              double(after_bytes) / 1048576.0, median(ratio));
}

// Half colour's ZIP chunks split in two (the spec's low bytes, then high bytes, after the predictor):
// what each coder makes of each half, and so what each pair would make of a chunk as one zlib stream
// (sum + ~11 bytes a chunk: zlib's header and Adler-32, the empty stored block that byte-aligns the
// first coder's end). Only a first coder that can end non-final makes one stream: ISA-L (a flush),
// or libdeflate with its last block found by reading its stream back (Deflater::halves).
void coder_pairs(const BenchFrame& b, int repeats) {
  using clshade::exr_zip::Deflater;
  const clshade::Frame& f = b.half[0];
  const std::size_t n = f.pixel_count();
  clshade::exr_zip::PartSource part;  // the file's channel order: A, B, G, R, Z
  part.width = f.width;
  part.height = f.height;
  for (int c : {3, 2, 1, 0}) part.channels.push_back({clshade::exr_zip::Sample::half_bits, f.rgba_half.data() + std::size_t(c) * n});
  part.channels.push_back({clshade::exr_zip::Sample::float_bits, f.z.data()});
  clshade::ExrEncodeOptions old_path;
  old_path.openexr_zip = true;
  const double old_bytes = double(time_encode(b.half, outputs_of(clshade::PixelType::half), old_path, 1, 1).bytes);
  struct Coder {
    const char* name;
    Deflater d;
    clshade::exr_zip::HalvesMeasure m;
  };
  std::vector<Coder> coders = {{"libdeflate 1", Deflater::libdeflate, {}}};
  if (clshade::exr_zip::isal_available()) coders.push_back({"ISA-L 2", Deflater::isal, {}});
  coders.push_back({"greedy (ours)", Deflater::greedy, {}});
  for (Coder& c : coders) {
    std::vector<double> a, z;
    for (int r = 0; r < repeats; ++r) {
      c.m = clshade::exr_zip::measure_halves(part, clshade::exr_zip::kZipLines, c.d, 1);
      a.push_back(c.m.first_ms);
      z.push_back(c.m.second_ms);
    }
    c.m.first_ms = median(a), c.m.second_ms = median(z);
  }
  std::printf("\ncoder pairs on the split, %s, half colour + Z, zip (%d chunks; CPU ms on one thread, medians)\n",
              b.name.c_str(), coders[0].m.chunks);
  std::printf("%-14s %-14s %12s %10s %12s %10s %9s %8s %8s  %s\n", "first half", "second half", "1st MiB", "1st ms",
              "2nd MiB", "2nd ms", "~MiB", "vs old", "CPU ms", "one stream by");
  for (const Coder& x : coders)
    for (const Coder& y : coders) {
      const double bytes = double(x.m.first_bytes + y.m.second_bytes) + 11.0 * x.m.chunks;
      const bool same = x.d == y.d;
      std::printf("%-14s %-14s %12.3f %10.1f %12.3f %10.1f %9.3f %8.3f %8.1f  %s\n", x.name, y.name,
                  double(x.m.first_bytes) / 1048576.0, x.m.first_ms, double(y.m.second_bytes) / 1048576.0,
                  y.m.second_ms, bytes / 1048576.0, bytes / old_bytes, x.m.first_ms + y.m.second_ms,
                  same ? "the coder alone (as one stream: the level table)"
                  : x.d == Deflater::isal   ? "ISA-L's flush"
                  : x.d == Deflater::greedy ? "our coder's sync flush (Deflater::greedy_halves)"
                                            : "reading libdeflate's stream back (Deflater::halves)");
    }
}

void other_compressions(const BenchFrame& b, int hw, int repeats) {
  std::printf("\nother compressions (OpenEXR's writer and pool; %s, RGBA half + Z)\n", b.name.c_str());
  std::printf("%-6s %8s %12s %12s %12s\n", "comp", "MiB", "ms 1 thread", "ms threads", "ms decode");
  for (const std::string comp : {"none", "rle", "piz", "pxr24", "b44", "dwaa"}) {
    const clshade::Outputs outputs = outputs_of(clshade::PixelType::half, comp);
    const Run one = time_encode(b.half, outputs, {}, 1, repeats), all = time_encode(b.half, outputs, {}, hw, repeats);
    const std::vector<std::uint8_t> last = clshade::encode_exr(b.half, outputs, false);
    std::vector<double> dec;
    for (int r = 0; r < repeats; ++r) {
      const auto t0 = Clock::now();
      (void)clshade::decode_exr(last, {});
      dec.push_back(ms_since(t0));
    }
    std::printf("%-6s %8.2f %12.1f %12.1f %12.1f\n", comp.c_str(), double(all.bytes) / (1024.0 * 1024.0), one.ms,
                all.ms, median(dec));
  }
}

// ---- The PNG preview: the old way, kept here to be measured against ----

// The old colour view: per channel, a double pow per pixel (linear_to_srgb) and a rounding, on one
// thread, after widening device-packed halves on a copy of the frame.
clshade::Rgba8Image old_color_view(const clshade::Frame& packed) {
  const clshade::Frame f = packed.rgba.empty() ? widened(packed) : packed;
  clshade::Rgba8Image img;
  img.width = f.width;
  img.height = f.height;
  img.pixels.assign(f.pixel_count() * 4, 255);
  const std::size_t n = f.pixel_count();
  for (int y = 0; y < f.height; ++y)
    for (int x = 0; x < f.width; ++x) {
      const std::size_t i = std::size_t(y) * std::size_t(f.width) + std::size_t(x);
      const bool light = ((x / 8) + (y / 8)) % 2 == 0;
      const float a = f.rgba[3 * n + i];
      const float behind = (1.0f - (a > 0.0f ? std::min(a, 1.0f) : 0.0f)) * (light ? 0.30f : 0.15f);
      for (int k = 0; k < 3; ++k) {
        float v = f.rgba[std::size_t(k) * n + i];
        if (std::isnan(v)) v = 0.0f;
        const float s = clshade::linear_to_srgb(v + behind);
        img.pixels[4 * i + std::size_t(k)] = !(s > 0.0f) ? 0 : s >= 1.0f ? 255 : std::uint8_t(std::lround(s * 255.0f));
      }
    }
  return img;
}

struct LibpngOut {
  std::vector<std::uint8_t> bytes;
};
void libpng_write(png_structp png, png_bytep data, png_size_t n) {
  auto* out = static_cast<LibpngOut*>(png_get_io_ptr(png));
  out->bytes.insert(out->bytes.end(), data, data + n);
}
void libpng_flush(png_structp) {}

// The old encoder: libpng at its defaults (adaptive filters, zlib level 6), with the sRGB chunk.
std::size_t libpng_encode(const clshade::Rgba8Image& img) {
  LibpngOut out;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png_create_info_struct(png);
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return 0;
  }
  png_set_write_fn(png, &out, libpng_write, libpng_flush);
  png_set_IHDR(png, info, png_uint_32(img.width), png_uint_32(img.height), 8, PNG_COLOR_TYPE_RGBA, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_set_sRGB(png, info, PNG_sRGB_INTENT_PERCEPTUAL);
  png_write_info(png, info);
  for (int y = 0; y < img.height; ++y)
    png_write_row(png, img.pixels.data() + std::size_t(y) * std::size_t(img.width) * 4);
  png_write_end(png, info);
  png_destroy_write_struct(&png, &info);
  return out.bytes.size();
}

void png_section(const BenchFrame& b, int hw, int repeats) {
  std::printf("\nPNG preview, %s (colour view): tone map and PNG encode, old (one thread) and new (%d threads)\n",
              b.name.c_str(), hw);
  std::printf("%-22s %-34s %9s %9s %9s\n", "colour", "step", "wall ms", "CPU ms", "KiB");
  for (const bool half : {false, true}) {
    const std::vector<clshade::Frame>& f = half ? b.half : b.flt;
    const char* colour = half ? "half (device-packed)" : "float";
    auto row = [&](const char* step, const std::function<std::size_t()>& fn) {
      std::vector<double> wall, cpu;
      std::size_t bytes = 0;
      for (int r = 0; r < repeats; ++r) {
        const double c0 = process_cpu_ms();
        const auto t0 = Clock::now();
        bytes = fn();
        wall.push_back(ms_since(t0));
        cpu.push_back(process_cpu_ms() - c0);
      }
      if (bytes)
        std::printf("%-22s %-34s %9.1f %9.1f %9.1f\n", colour, step, median(wall), median(cpu), double(bytes) / 1024.0);
      else
        std::printf("%-22s %-34s %9.1f %9.1f %9s\n", colour, step, median(wall), median(cpu), "-");
    };
    const clshade::Rgba8Image img = clshade::make_preview(f, {});
    const clshade::Rgba8Image old_img = old_color_view(f[0]);
    std::printf("%-22s new tone map equals the old per-pixel pow: %s\n", colour,
                img.pixels == old_img.pixels ? "yes" : "NO");
    row("old map (pow per pixel)", [&] { return old_color_view(f[0]).pixels.empty() ? 1 : 0; });
    row("new map (make_preview)", [&] { return clshade::make_preview(f, {}).pixels.empty() ? 1 : 0; });
    row("old png (libpng defaults)", [&] { return libpng_encode(img); });
    row("new png RGBA (encode_png)", [&] { return clshade::encode_png(img).size(); });
    row("new png RGB (encode_preview_png)", [&] { return clshade::encode_preview_png(img).size(); });
  }
}

}  // namespace

int main(int argc, char** argv) {
  int repeats = 7;
  std::string exr_path, save_path;
  bool render = true, all = false, png_only = false, profile_only = false, coders_only = false;
  int ab_pairs = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--repeats" && i + 1 < argc) repeats = std::max(1, std::atoi(argv[++i]));
    else if (a == "--exr" && i + 1 < argc) exr_path = argv[++i];
    else if (a == "--save" && i + 1 < argc) save_path = argv[++i];
    else if (a == "--no-render") render = false;
    else if (a == "--all") all = true;
    else if (a == "--png") png_only = true;
    else if (a == "--profile") profile_only = true;
    else if (a == "--coders") coders_only = true;
    else if (a == "--ab" && i + 1 < argc) ab_pairs = std::max(1, std::atoi(argv[++i]));
    else {
      std::printf("usage: exr_bench [--repeats N] [--exr FILE] [--save FILE] [--no-render] [--all] [--png] [--profile] "
                  "[--coders] [--ab PAIRS]\n");
      return a == "--help" ? 0 : 2;
    }
  }
  const int hw = int(std::max(1u, std::thread::hardware_concurrency()));
  std::printf("EXR encode, 1920x1080 R,G,B,A + Z, median of %d; CPU: %s, %d hardware threads; load average %s\n",
              repeats, cpu_model().c_str(), hw, load_average().c_str());
  std::printf("half colour comes device-packed (Frame::rgba_half), as from the OpenCL backend\n");
  std::printf("MB/s/core = uncompressed MB / CPU seconds of the process (all its threads)\n");

  std::vector<BenchFrame> frames;
  try {
    if (!exr_path.empty()) frames.push_back(file_frame(exr_path));
#if CLSHADE_HAVE_CL
    else if (render) frames.push_back(rendered_frame());
#else
    else if (render) std::printf("(no rendered frame: built without OpenCL; --exr FILE benches a file)\n");
#endif
  } catch (const std::exception& e) {
    std::printf("(no rendered frame: %s)\n", e.what());
  }
  frames.push_back(synthetic_frame());
  const BenchFrame& main_frame = frames.front();  // the rendered one when there is one
  if (!save_path.empty()) {
    clshade::Outputs o = outputs_of(clshade::PixelType::float32);
    clshade::write_exr_bytes(save_path, clshade::encode_exr(main_frame.flt, o, false));
    std::printf("wrote %s (%s, float colour)\n", save_path.c_str(), main_frame.name.c_str());
  }

  if (ab_pairs > 0) {
    for (const BenchFrame& b : frames) ab_half_zip(b, ab_pairs);
    std::printf("\nload average at the end: %s\n", load_average().c_str());
    return 0;
  }
  if (coders_only) {
    for (const BenchFrame& b : frames) coder_table(b, hw, repeats);
    for (const BenchFrame& b : frames) coder_pairs(b, repeats);
    std::printf("\nload average at the end: %s\n", load_average().c_str());
    return 0;
  }
  if (profile_only) {
    profile(main_frame, hw, repeats);
  } else if (!png_only) {
    for (const BenchFrame& b : frames) old_vs_new(b, hw, repeats);
    for (const BenchFrame& b : frames) coder_table(b, hw, repeats);
    for (const BenchFrame& b : frames) coder_pairs(b, repeats);
    profile(main_frame, hw, repeats);
    level_table(main_frame, hw, repeats, all);
    if (all) other_compressions(main_frame, hw, repeats);
  }
  if (!profile_only) png_section(main_frame, hw, repeats);
  std::printf("\nload average at the end: %s\n", load_average().c_str());
  return 0;
}
