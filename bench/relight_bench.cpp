// relight_bench: relighting a 1080p G-buffer vs rendering the same image from its mesh, in the same
// run on the same renderer (issue 10's goals: relight <= 0.5x the direct render, shade <= 15 ms; 64
// rigs in one call cost shade + encode per rig). Per call, medians of:
//   direct   Renderer::render of the scene (rgba), then encode_exr of the frame
//   relight  deserialize_gbuffer of the store's form (what a worker does on a cache miss; a hit
//            skips it), relight() on the same renderer (G-buffer upload, shade_gbuffer, readback),
//            then encode_exr
//   resident relight() of the same keyed G-buffer again with nothing in between (a relight job's next
//            rig on the same worker: the G-buffer is still on the device, no upload), then encode_exr
//   rigs     relight() of N rigs (different light intensities) in one call, and their multi-part EXR
// Every ratio is printed twice: whole calls (encode included, the same bytes on both sides) and the
// backend's work alone (render vs load + relight), since the encode is common to both and bounds the
// whole-call ratio from below; the process CPU time of each call is also split into its backend
// part and its encode (the comparable figures on a shared machine).

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "render/batch_exr.h"
#include "render/cl/cl_renderer.h"
#include "render/cl/layouts.h"
#include "render/image/exr.h"
#include "render/cpu_time.h"
#include "render/image/gbuffer.h"
#include "render/limits.h"
#include "render/relight.h"
#include "render/renderer.h"
#include "render/scenarios/scenarios.h"

namespace clshade::bench {
namespace {

using Clock = std::chrono::steady_clock;
// Frames handed back after each encode, as a worker does (frame_pool_bytes: 1 GiB without a memory
// limit), so that neither path pays for fresh frame memory on every call.
constexpr std::size_t kPoolBytes = std::size_t(1) << 30;

double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::string cpu_model() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("model name", 0) == 0) return line.substr(line.find(':') + 2);
  return "unknown";
}

struct Samples {
  std::map<std::string, std::vector<double>> v;
  void add(const std::string& k, double ms) { v[k].push_back(ms); }
  double med(const std::string& k) const {
    auto it = v.find(k);
    return it == v.end() ? 0.0 : median(it->second);
  }
  double min(const std::string& k) const {
    auto it = v.find(k);
    return it == v.end() || it->second.empty() ? 0.0 : *std::min_element(it->second.begin(), it->second.end());
  }
};

// The relight request equivalent to `scene` (camera 0, its lights and materials, object id k ->
// the material of object k), with `rigs` rigs whose lights are scaled by 1 + i / rigs.
RelightRequest relight_request(const Scene& scene, int rigs) {
  RelightRequest r;
  RelightRig base;
  base.scene = scene;
  base.scene.objects.clear();
  base.scene.cameras.resize(1);
  for (const Object& o : scene.objects) base.object_materials.push_back(o.material);
  base.object_materials_path = "/object_materials";
  r.batch = rigs > 1;
  for (int i = 0; i < rigs; ++i) {
    RelightRig rig = base;
    rig.name = rigs > 1 ? "rig" + std::to_string(i) : "rgba";
    for (Light& l : rig.scene.lights) l.intensity *= 1.0 + double(i) / rigs;
    r.rigs.push_back(std::move(rig));
  }
  return r;
}

int run(int argc, char** argv) {
  std::string scene_name = "armadillo346k";
  int calls = 9, rigs = 64;
  bool resident_only = false;  // only the resident row (kernel work: quick A/B runs with CLSHADE_KERNEL_DIR)
  PixelType pixel_type = PixelType::half;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string { return i + 1 < argc ? argv[++i] : ""; };
    if (a == "--scene") scene_name = next();
    else if (a == "--calls") calls = std::max(1, std::atoi(next().c_str()));
    else if (a == "--rigs") rigs = std::max(0, std::atoi(next().c_str()));
    else if (a == "--resident-only") resident_only = true;
    else if (a == "--float") pixel_type = PixelType::float32;
    else {
      std::printf("usage: relight_bench [--scene NAME] [--calls N] [--rigs N] [--float] [--resident-only]\n"
                  "  NAME: a scene of render/scenarios (default armadillo346k: 1920x1080, 4 mixed lights)\n"
                  "  --rigs 0 skips the many-rigs rows\n");
      return a == "--help" ? 0 : 2;
    }
  }
  ClOptions co = cl_options_from_env();
  const std::unique_ptr<Renderer> cl = make_opencl_renderer(co);
  Scene scene = scenarios::build_bench_scene(scenarios::find_bench_scene(scene_name));
  scene.cameras.resize(1);
  scene.batch = false;

  // The G-buffer as a user uploads it: rendered with P, N, id in float, stored in the CLSG form.
  Scene gscene = scene;
  gscene.outputs.channels = {OutputChannel::p, OutputChannel::n, OutputChannel::id};
  gscene.outputs.pixel_type = PixelType::float32;
  const GBuffer g0 = gbuffer_of(cl->render(gscene)[0]);
  const std::string stored = serialize_gbuffer(g0);
  // What the shade kernel sees: covered pixels, and its chunks of kShadeWidth pixels (one vector)
  // that are empty (skipped), full or mixed (uncovered lanes computed and discarded).
  constexpr std::size_t kSw = cl_layout::kShadeWidth;
  std::size_t covered = 0, empty_chunks = 0, full_chunks = 0, chunk_count = 0;
  for (std::size_t c0 = 0; c0 < g0.id.size(); c0 += kSw, ++chunk_count) {
    std::size_t in = 0, len = std::min(kSw, g0.id.size() - c0);
    for (std::size_t i = c0; i < c0 + len; ++i) in += g0.id[i] != kEmptyId;
    covered += in;
    empty_chunks += in == 0;
    full_chunks += in == len;
  }

  scene.outputs.channels = {OutputChannel::rgba};
  scene.outputs.pixel_type = pixel_type;
  const RelightRequest one = relight_request(scene, 1);
  const RelightRequest many = relight_request(scene, std::max(rigs, 1));
  GBuffer keyed = g0;
  keyed.key = "relight_bench";

  // Warm-up of both paths (buffers grown, kernels compiled for these sizes).
  cl->render(scene);
  {
    const GBuffer g = deserialize_gbuffer(stored, kImageSideBound);
    relight(*cl, one, g, gbuffer_facts(g));
  }
  Samples s;
  // The facts are a worker's cache entry's (computed once when the G-buffer was loaded).
  const GBufferFacts keyed_facts = gbuffer_facts(keyed);
  // Direct render, then relight after a cache miss (and the hit figure from the same call).
  auto direct_and_miss = [&] {
    double c0 = process_cpu_ms();
    auto t0 = Clock::now();
    PhaseTimes dt;
    std::vector<Frame> direct = cl->render(scene, &dt);  // as POST /v1/render does after parsing
    s.add("direct.render", ms_since(t0));
    auto t1 = Clock::now();
    double e0 = process_cpu_ms();
    const auto dbytes = encode_exr(direct, scene.outputs, false);
    s.add("direct.encode", ms_since(t1));
    s.add("direct.encode_cpu", process_cpu_ms() - e0);
    cl->recycle(std::move(direct), kPoolBytes);  // as the worker does after encoding
    s.add("direct.total", ms_since(t0));
    s.add("direct.cpu", process_cpu_ms() - c0);
    c0 = process_cpu_ms();
    // Relight, as POST /v1/shade does after parsing (cache miss: the stored form is read).
    t0 = Clock::now();
    const GBuffer g = deserialize_gbuffer(stored, kImageSideBound);
    const GBufferFacts facts = gbuffer_facts(g);
    s.add("relight.load", ms_since(t0));
    t1 = Clock::now();
    PhaseTimes rt;
    std::vector<Frame> relit = relight(*cl, one, g, facts, &rt);
    s.add("relight.shade_call", ms_since(t1));
    for (const char* k : {"prepare", "frame_alloc", "upload", "shade", "readback", "copy"})
      s.add(std::string("relight.") + k, rt[k]);
    auto t2 = Clock::now();
    const auto rbytes = encode_exr(relit, scene.outputs, false);
    s.add("relight.encode", ms_since(t2));
    cl->recycle(std::move(relit), kPoolBytes);
    s.add("relight.total", ms_since(t0));
    s.add("relight.cpu", process_cpu_ms() - c0);
    s.add("relight.hit_total", ms_since(t1));  // a cache hit: no load
    if (dbytes.empty() || rbytes.empty()) std::fprintf(stderr, "relight_bench: empty EXR\n");
  };
  // A relight job's next rig on this worker: the keyed G-buffer shaded just before is still on the
  // device (first call below uploads it, the timed second one does not).
  auto resident = [&] {
    cl->recycle(relight(*cl, one, keyed, keyed_facts), kPoolBytes);
    const double c0 = process_cpu_ms();
    const auto t0 = Clock::now();
    PhaseTimes kt;
    std::vector<Frame> again = relight(*cl, one, keyed, keyed_facts, &kt);
    s.add("resident.shade_call", ms_since(t0));
    for (const char* k : {"prepare", "frame_alloc", "upload", "shade", "readback", "copy", "cpu:shade"})
      s.add(std::string("resident.") + k, kt[k]);
    const auto t1 = Clock::now();
    const double e0 = process_cpu_ms();
    const auto kbytes = encode_exr(again, scene.outputs, false);
    s.add("resident.encode", ms_since(t1));
    s.add("resident.encode_cpu", process_cpu_ms() - e0);
    cl->recycle(std::move(again), kPoolBytes);
    s.add("resident.total", ms_since(t0));
    s.add("resident.cpu", process_cpu_ms() - c0);
    if (kbytes.empty()) std::fprintf(stderr, "relight_bench: empty EXR\n");
  };
  for (int c = 0; c < calls; ++c) {
    if (!resident_only) direct_and_miss();
    resident();
  }
  // N rigs in one call, as POST /v1/shade answers them: through the pipeline (rig i + 1 shades
  // while rig i is compressed), and in the old order (every rig shaded, then the multi-part encode).
  const int rig_calls = resident_only || rigs == 0 ? 0 : std::max(1, calls / 3);
  const GBufferFacts facts0 = gbuffer_facts(g0);
  for (int c = 0; c < rig_calls; ++c) {
    double c0 = process_cpu_ms();
    auto t0 = Clock::now();
    PhaseTimes rt;
    std::vector<Frame> relit = relight(*cl, many, g0, facts0, &rt);
    s.add("rigs.shade_call", ms_since(t0));
    s.add("rigs.shade", rt["shade"]);
    s.add("rigs.upload", rt["upload"]);
    auto t1 = Clock::now();
    const auto bytes = encode_exr(relit, scene.outputs, true);
    s.add("rigs.encode", ms_since(t1));
    cl->recycle(std::move(relit), kPoolBytes);
    s.add("rigs.total", ms_since(t0));
    s.add("rigs.cpu", process_cpu_ms() - c0);
    if (bytes.empty()) std::fprintf(stderr, "relight_bench: empty EXR\n");
    c0 = process_cpu_ms();
    t0 = Clock::now();
    PhaseTimes pt;
    BatchExrOptions bo;
    bo.recycle_bytes = kPoolBytes;
    const BatchExrResult b = relight_batch_exr(*cl, many, g0, facts0, bo, &pt);
    s.add("pipe.total", ms_since(t0));
    s.add("pipe.cpu", process_cpu_ms() - c0);
    s.add("pipe.shade", pt["shade"]);
    s.add("pipe.encode", b.encode_ms);
    s.add("pipe.tail", b.tail_ms);
    s.add("pipe.in_flight", double(b.max_in_flight));
    if (b.bytes != bytes) std::fprintf(stderr, "relight_bench: the pipeline's EXR differs from encode_exr's\n");
  }

  std::printf("relight_bench: scene %s %dx%d, %zu lights, %s colour; device: %s; CPU: %s; %d calls (rigs: %d)\n",
              scene_name.c_str(), scene.width, scene.height, scene.lights.size(),
              pixel_type == PixelType::half ? "half" : "float", cl->device_name().c_str(), cpu_model().c_str(), calls,
              rig_calls);
  std::printf("G-buffer: %.1f %% of pixels covered; chunks of %zu pixels: %.1f %% empty, %.1f %% full, %.1f %% mixed\n",
              100.0 * double(covered) / double(g0.id.size()), kSw,
              100.0 * double(empty_chunks) / double(chunk_count), 100.0 * double(full_chunks) / double(chunk_count),
              100.0 * double(chunk_count - empty_chunks - full_chunks) / double(chunk_count));
  if (!resident_only) {
  std::printf("direct render  : render %7.2f  encode %7.2f  total %7.2f ms\n", s.med("direct.render"),
              s.med("direct.encode"), s.med("direct.total"));
  std::printf("relight (miss) : load %7.2f  relight %7.2f (prepare %.2f, upload %.2f, shade %.2f, readback %.2f, "
              "copy %.2f)  encode %7.2f  total %7.2f ms\n",
              s.med("relight.load"), s.med("relight.shade_call"), s.med("relight.prepare"), s.med("relight.upload"),
              s.med("relight.shade"),
              s.med("relight.readback"), s.med("relight.copy"), s.med("relight.encode"), s.med("relight.total"));
  std::printf("relight (hit)  : total %7.2f ms (relight + encode)\n", s.med("relight.hit_total"));
  }
  const double accounted = s.med("resident.prepare") + s.med("resident.frame_alloc") + s.med("resident.upload") +
                           s.med("resident.shade") + s.med("resident.readback") + s.med("resident.copy");
  std::printf("relight (resident): relight %7.2f (prepare %.2f, frame_alloc %.2f, upload %.2f, shade %.2f, readback "
              "%.2f, copy %.2f)  encode %7.2f  total %7.2f ms\n",
              s.med("resident.shade_call"), s.med("resident.prepare"), s.med("resident.frame_alloc"),
              s.med("resident.upload"), s.med("resident.shade"), s.med("resident.readback"), s.med("resident.copy"),
              s.med("resident.encode"), s.med("resident.total"));
  std::printf("  resident relight not in a phase (queue hand-offs, host calls): %.2f ms\n",
              s.med("resident.shade_call") - accounted);
  if (s.med("resident.cpu:shade") > 0)  // CLSHADE_CL_PROFILE_CPU=1: comparable on a loaded machine
    std::printf("  resident shade kernel, process CPU time: %.2f ms (min %.2f; wall min %.2f)\n",
                s.med("resident.cpu:shade"), s.min("resident.cpu:shade"), s.min("resident.shade"));
  if (resident_only) return 0;
  std::printf("ratio relight/direct, whole calls (encode included): miss %.2fx, hit %.2fx, resident %.2fx\n",
              s.med("relight.total") / s.med("direct.total"), s.med("relight.hit_total") / s.med("direct.total"),
              s.med("resident.total") / s.med("direct.total"));
  std::printf("CPU time of the process per call (encode included): direct %.1f, relight miss %.1f, resident %.1f ms "
              "= %.2fx, %.2fx\n",
              s.med("direct.cpu"), s.med("relight.cpu"), s.med("resident.cpu"),
              s.med("relight.cpu") / s.med("direct.cpu"), s.med("resident.cpu") / s.med("direct.cpu"));
  // The same split in CPU time: (R + E) / (D + E) with the encode E on both sides.
  const double de = s.med("direct.encode_cpu"), re = s.med("resident.encode_cpu");
  std::printf("CPU split: direct render %.1f + encode %.1f ms; resident relight %.1f + encode %.1f ms (0.5x needs "
              "relight <= %.1f ms with these)\n",
              s.med("direct.cpu") - de, de, s.med("resident.cpu") - re, re, s.med("direct.cpu") / 2 - re);
  std::printf("ratio relight/direct, backend only (vs render %.2f ms): miss %.2fx, hit %.2fx, resident %.2fx\n",
              s.med("direct.render"), (s.med("relight.load") + s.med("relight.shade_call")) / s.med("direct.render"),
              s.med("relight.shade_call") / s.med("direct.render"),
              s.med("resident.shade_call") / s.med("direct.render"));
  if (rig_calls == 0) return 0;
  std::printf("%d rigs in one call, shade all then encode: relight %.2f ms (upload %.2f, shade %.2f), multi-part encode "
              "%.2f ms, total %.2f ms = %.2f ms per rig (CPU %.1f ms)\n",
              rigs, s.med("rigs.shade_call"), s.med("rigs.upload"), s.med("rigs.shade"), s.med("rigs.encode"),
              s.med("rigs.total"), s.med("rigs.total") / rigs, s.med("rigs.cpu"));
  std::printf("%d rigs in one call, pipelined (relight_batch_exr): total %.2f ms = %.2f ms per rig (shade %.2f, "
              "encoder busy %.2f, tail %.2f ms; at most %.0f frames in flight; CPU %.1f ms); vs shade all then "
              "encode %.2fx\n",
              rigs, s.med("pipe.total"), s.med("pipe.total") / rigs, s.med("pipe.shade"), s.med("pipe.encode"),
              s.med("pipe.tail"), s.med("pipe.in_flight"), s.med("pipe.cpu"), s.med("pipe.total") / s.med("rigs.total"));
  return 0;
}

}  // namespace
}  // namespace clshade::bench

int main(int argc, char** argv) {
  try {
    return clshade::bench::run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "relight_bench: %s\n", e.what());
    return 1;
  }
}
