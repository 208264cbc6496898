// The OpenCL Renderer: uploads meshes once per render call, then per camera runs kernels/*.cl
// (transform -> [gouraud vertex shading] -> setup -> bin count -> clip -> scan -> fill -> per band:
// raster, resolve, shade) and reads back only the requested planes. Device twin of the CPU reference
// (render/ref/raster.cpp); docs/recipe.md is the contract between them.
//
// Memory: every device buffer is grow-only and reused across frames and calls (fresh pages cost
// ~3.6 ms/MiB on the target VM). Per frame it holds the uploaded meshes (28 B per mesh vertex, 12 B
// per triangle), 96 B per transformed vertex (72 without gouraud colours), 36 B per triangle record
// (+16 in flat mode) and 4 B for its clip-list slot, 4 B per bin entry, 12 B per screen tile, and per
// band of at most kBandPixels pixels 76 B per pixel; a clipped triangle adds up to 9 vertices and 7
// records. ClRendererInfo::device_bytes() reports the total.
#include "render/cl/cl_renderer.h"

#include <sys/mman.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstdint>
#include <cstring>
#include <ctime>
#include <map>
#include <mutex>
#include <thread>
#include <vector>

#include "render/cl/context.h"
#include "render/cl/layouts.h"
#include "render/scene/frame_setup.h"

namespace clshade {
namespace {

using namespace cl_layout;
using Clock = std::chrono::steady_clock;

// Production local sizes (the warm-up compiles exactly these).
constexpr std::size_t kLocalVertex = 8;  // work-items of SW vertices each
constexpr std::size_t kLocalTriangle = 64;
constexpr std::size_t kLocalBin = 64;
constexpr std::size_t kLocalClip = 16;
constexpr std::size_t kLocalShade = 16;
constexpr std::size_t kLocalPack = 16;

constexpr std::size_t kCanaryBytes = 4096;
constexpr std::uint8_t kCanaryByte = 0xC5;
constexpr std::size_t kBandPixels = std::size_t(4) << 20;  // pixels per band (G-buffer + outputs: 76 B each)
constexpr std::size_t kMinClipReserve = 1024;              // clipped triangles room before the first growth

std::size_t round_up(std::size_t n, std::size_t m) { return (n + m - 1) / m * m; }

// CPU time of the whole process (all PoCL worker threads included), for CLSHADE_CL_PROFILE_CPU.
double process_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) * 1e3 + double(ts.tv_nsec) * 1e-6;
}

constexpr std::size_t kCopyThreads = 2;  // host threads copying a readback (the target has 2 cores)

// The planes `outputs` asks for, sized and zeroed but not filled with the "empty" values, since the
// readback writes every value. Kept apart from init_frame because it is measurably cheaper on fresh
// memory: 4.1-4.2 ms vs 7.9-8.6 ms for the 1080p bunny frame (`render_bench --scene bunny`, A/B).
void allocate_frame(Frame& f, const FrameSetup& setup, const Outputs& outputs) {
  set_frame_header(f, setup);
  const std::size_t n = f.pixel_count();
  auto plane = [&](std::vector<float>& v, OutputChannel c, std::size_t k) {
    v.clear();
    if (outputs.has(c)) v.resize(k * n);
  };
  // Half colour is packed on the device: only the binary16 planes exist on the host.
  const bool half = outputs.pixel_type == PixelType::half;
  auto colour = [&](std::vector<float>& v, std::vector<std::uint16_t>& h, OutputChannel c, std::size_t k) {
    v.clear();
    h.clear();
    if (outputs.has(c)) half ? h.resize(k * n) : v.resize(k * n);
  };
  colour(f.rgba, f.rgba_half, OutputChannel::rgba, 4);
  plane(f.z, OutputChannel::z, 1);
  plane(f.normal, OutputChannel::n, 3);
  plane(f.position, OutputChannel::p, 3);
  colour(f.albedo, f.albedo_half, OutputChannel::albedo, 3);
  f.id.clear();
  if (outputs.has(OutputChannel::id)) f.id.resize(n);
}

// The area lights' sample table that kernels/lighting.cl reads after the light records: per area
// light (in order) {radiance / (k*k), 0}, then its k*k sample positions {x, y, z, 0}, a outer and b
// inner. The same float steps as the reference (render/ref/shade.cpp); this file is compiled with
// -ffp-contract=off and SSE floats, so each step rounds once, as on the device. Computed here once
// per frame rather than per shaded row in the kernel, where its scalar divisions shared the divider
// with the lighting.
std::vector<float> light_samples(const std::vector<LightSetup>& lights) {
  std::vector<float> out;
  for (const LightSetup& l : lights) {
    if (l.type != LightType::area) continue;
    const int k = std::max(l.samples, 1);
    const float kf = float(k), kk = float(k * k);
    out.insert(out.end(), {l.radiance[0] / kk, l.radiance[1] / kk, l.radiance[2] / kk, 0.0f});
    for (int a = 0; a < k; ++a) {
      const float fu = (float(a) + 0.5f) / kf - 0.5f;
      for (int b = 0; b < k; ++b) {
        const float fv = (float(b) + 0.5f) / kf - 0.5f;
        for (int c = 0; c < 3; ++c) out.push_back((l.position[c] + fu * l.u[c]) + fv * l.v[c]);
        out.push_back(0.0f);
      }
    }
  }
  return out;
}

double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

// Host memory for a CPU device's buffer: an anonymous mapping advised to use transparent huge pages.
// PoCL's own allocations use 4 KiB pages; in this VM every first touch of a 4 KiB page and every
// TLB miss is expensive (~3.6 ms per fresh MiB; scattered tile writes over 4 KiB pages cost more
// than the arithmetic). With 2 MiB pages both mostly disappear.
class HugeMapping {
 public:
  HugeMapping() = default;
  explicit HugeMapping(std::size_t bytes) {
    const bool huge = bytes >= kHuge / 2;  // small buffers: plain pages (a huge page each would waste RSS)
    bytes_ = round_up(bytes, huge ? kHuge : 4096);
    mapped_ = bytes_ + (huge ? kHuge : 0);
    void* p = mmap(nullptr, mapped_, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) throw ClError("clshade: cannot map " + std::to_string(bytes_ >> 20) + " MiB of host memory");
    base_ = p;
    data_ = p;
    if (huge) {  // 2 MiB-align the start so that whole huge pages back the buffer
      const std::uintptr_t a = (reinterpret_cast<std::uintptr_t>(p) + kHuge - 1) & ~std::uintptr_t(kHuge - 1);
      data_ = reinterpret_cast<void*>(a);
      madvise(data_, bytes_, MADV_HUGEPAGE);
    }
  }
  HugeMapping(const HugeMapping&) = delete;
  HugeMapping& operator=(const HugeMapping&) = delete;
  HugeMapping(HugeMapping&& o) noexcept { *this = std::move(o); }
  HugeMapping& operator=(HugeMapping&& o) noexcept {
    std::swap(base_, o.base_);
    std::swap(data_, o.data_);
    std::swap(bytes_, o.bytes_);
    std::swap(mapped_, o.mapped_);
    return *this;
  }
  ~HugeMapping() {
    if (base_) munmap(base_, mapped_);
  }
  void* data() const { return data_; }

 private:
  static constexpr std::size_t kHuge = std::size_t(2) << 20;
  void* base_ = nullptr;
  void* data_ = nullptr;
  std::size_t bytes_ = 0, mapped_ = 0;
};

// A grow-only device buffer with kCanaryBytes of canary after its usable bytes. On a CPU device it
// lives in a HugeMapping (CL_MEM_USE_HOST_PTR); elsewhere the driver allocates it.
struct DeviceBuffer {
  explicit DeviceBuffer(const char* n) : name(n) {}
  const char* name;
  HugeMapping host;   // declared first: destroyed after the cl::Buffer that points into it
  cl::Buffer buffer;
  std::size_t bytes = 0;  // usable bytes
};

struct MeshSlot {
  std::uint32_t vertex_base = 0;  // in the uploaded positions / normals (vertices)
  std::uint32_t index_base = 0;   // in the uploaded indices
};

class ClRendererImpl final : public Renderer, public ClRendererInfo {
 public:
  explicit ClRendererImpl(const ClOptions& options);
  ~ClRendererImpl() override {
    try {
      ctx_.queue().finish();
    } catch (...) {
    }
  }

  std::string backend_name() const override { return "opencl"; }
  std::string device_name() const override { return ctx_.device().name; }
  std::vector<Frame> render(const Scene& scene, PhaseTimes* times) override;

  std::size_t device_bytes() const override { return device_bytes_; }
  std::size_t canary_checks() const override { return canary_checks_; }

 private:
  void ensure(DeviceBuffer& b, std::size_t bytes);
  void check_canaries(const std::string& after);
  template <typename... Args>
  void launch(const char* kernel, const char* phase, cl::NDRange global, cl::NDRange local, const Args&... args);
  void write(DeviceBuffer& b, const void* data, std::size_t bytes, const char* phase);
  void fill_zero(DeviceBuffer& b, std::size_t bytes);
  std::array<std::uint32_t, kCounterCount> read_counters();
  void upload_meshes(const Scene& scene);
  void render_frame(const FrameSetup& fs, const Outputs& outputs, Frame& frame);
  // Copies planes [first_plane, first_plane + planes) of band buffer `b` (elements of `elem_bytes`:
  // 4, or 2 for packed half colour) for image rows [y0, y0 + rows) into the Frame planes at `host`.
  void read_planes(DeviceBuffer& b, int first_plane, int planes, std::size_t elem_bytes, const FrameParams& fp,
                   int band_ty0, int y0, int rows, void* host);
  void flush_copies();
  void warm_up();

  // One method per kernel: its production local size and argument list, shared by render and
  // warm-up. `items` is the work-item count before rounding up to the local size.
  void run_transform(std::size_t obj, std::size_t vertices, const char* phase);
  void run_shade_vertices(std::size_t obj, std::size_t vertices, const char* phase);
  void run_setup(std::size_t obj, std::size_t triangles, const char* phase);
  void run_clip(std::size_t items, const char* phase);
  void run_bin_scan(const char* phase);
  void run_bin_fill(std::size_t items, const char* phase);
  void run_raster(const cl::NDRange& tiles, int band_ty0, const char* phase);
  void run_resolve(const cl::NDRange& tiles, int band_ty0, const char* phase);
  void run_resolve_shade(const cl::NDRange& tiles, int band_ty0, const char* phase);
  void run_shade_pixels(std::size_t chunks, std::size_t items, const char* phase);

  // A readback from a host-mapped buffer, done by host threads (flush_copies).
  struct PlaneCopy {
    DeviceBuffer* buffer;
    int first_plane, planes;
    std::size_t elem_bytes, plane_stride;
    int tiles_x, width, height, band_ty0, y0, rows;
    void* host;  // the Frame's first plane of this group
  };
  std::vector<PlaneCopy> copies_;

  ClOptions options_;
  ClContext ctx_;
  DeviceBuffer positions_{"positions"}, normals_{"normals"}, indices_{"indices"};
  DeviceBuffer params_{"frame params"}, objects_{"objects"}, materials_{"materials"}, lights_{"lights"};
  DeviceBuffer vraster_{"vertex raster records"}, vattr_{"vertex attributes"}, vcolor_{"vertex colours"};
  DeviceBuffer vclip_{"vertex clip coordinates"}, records_{"triangle records"}, flat_normals_{"flat normals"};
  DeviceBuffer clip_list_{"clip list"};
  DeviceBuffer counters_{"counters"}, tile_counts_{"tile counts"}, tile_offsets_{"tile offsets"};
  DeviceBuffer tile_cursors_{"tile cursors"}, bins_{"bins"}, gplanes_{"g-buffer planes"};
  DeviceBuffer oplanes_{"output planes"}, probe_{"layout probe"}, staging_{"readback staging"};
  std::vector<DeviceBuffer*> all_buffers_;
  std::mutex mutex_;
  std::map<const Mesh*, MeshSlot> meshes_;
  std::size_t clip_reserve_ = kMinClipReserve;
  bool verbose_frame_ = false;  // print the next frame's figures (first frame of a render call)
  // CLSHADE_CL_PROFILE_CPU=1 (development): finish after every launch and add the process CPU time
  // of each phase to PhaseTimes as "cpu:<phase>" (robust against other load on a shared machine).
  bool profile_cpu_ = false;
  // CLSHADE_CL_SPLIT_PHASES=1 (diagnostics): resolve and shade as separate kernels through a global
  // G-buffer, so that PhaseTimes can tell them apart. Default: the fused resolve_shade_tiles.
  bool split_phases_ = false;
  // Buffers in our own huge-page host memory (CL_MEM_USE_HOST_PTR) on a CPU device; the host reads
  // them directly. CLSHADE_CL_NO_HOST_PTR=1 forces driver buffers and the device pack + read path
  // that GPUs take (tests use it to cover that path on a CPU device).
  bool host_mapped_ = false;
  // CLSHADE_CL_RESOLVE=record|pixel (tests): force one resolve strategy instead of choosing per tile.
  std::uint32_t resolve_mode_ = 0;
  // Pixels per band (bounds the G-buffer and output planes); CLSHADE_CL_BAND_PIXELS (tests) lowers it.
  std::size_t band_pixels_ = kBandPixels;
  std::size_t device_bytes_ = 0, canary_checks_ = 0;
  std::size_t max_alloc_ = 0;  // CL_DEVICE_MAX_MEM_ALLOC_SIZE
  std::vector<std::pair<const char*, cl::Event>> events_;
  std::vector<std::vector<std::uint8_t>> upload_staging_;  // write()'s copies, until the queue drains
  std::map<std::string, double> host_ms_;
};

ClRendererImpl::ClRendererImpl(const ClOptions& options) : options_(options), ctx_(options) {
  const char* prof = std::getenv("CLSHADE_CL_PROFILE_CPU");
  profile_cpu_ = prof && std::string(prof) == "1";
  const char* split = std::getenv("CLSHADE_CL_SPLIT_PHASES");
  split_phases_ = split && std::string(split) == "1";
  if (const char* rm = std::getenv("CLSHADE_CL_RESOLVE"))
    resolve_mode_ = std::string(rm) == "record" ? 1u : std::string(rm) == "pixel" ? 2u : 0u;
  if (const char* v = std::getenv("CLSHADE_CL_VERBOSE"); v && std::string(v) == "1") options_.verbose = true;
  if (const char* bp = std::getenv("CLSHADE_CL_BAND_PIXELS"))
    band_pixels_ = std::max<std::size_t>(std::strtoull(bp, nullptr, 10), 1);
  const char* no_host = std::getenv("CLSHADE_CL_NO_HOST_PTR");
  host_mapped_ = ctx_.device().is_cpu && !ctx_.device().is_gpu && !(no_host && std::string(no_host) == "1");
  max_alloc_ = ctx_.device().device.getInfo<CL_DEVICE_MAX_MEM_ALLOC_SIZE>();
  all_buffers_ = {&positions_, &normals_,      &indices_,      &params_,       &objects_, &materials_,
                  &lights_,    &vraster_,      &vattr_,        &vcolor_,       &vclip_,    &records_,
                  &flat_normals_, &clip_list_, &counters_,   &tile_counts_,
                  &tile_offsets_, &tile_cursors_, &bins_,       &gplanes_,      &oplanes_, &probe_,
                  &staging_};
  try {
    for (DeviceBuffer* b : all_buffers_) ensure(*b, 256);  // every kernel argument is a valid buffer
    auto t0 = Clock::now();
    warm_up();
    if (options_.verbose)
      std::fprintf(stderr, "clshade: OpenCL kernels warmed up in %.0f ms\n", ms_since(t0));
  } catch (const cl::Error& e) {
    throw ClError("clshade: OpenCL start-up failed: " + cl_error_message(e));
  }
}

void ClRendererImpl::ensure(DeviceBuffer& b, std::size_t bytes) {
  if (bytes <= b.bytes) return;
  std::size_t grown = round_up(std::max(bytes, b.bytes + b.bytes / 4), 4096);
  const std::size_t max_alloc = max_alloc_;
  if (grown + kCanaryBytes > max_alloc) grown = round_up(bytes, 4096);
  if (grown + kCanaryBytes > max_alloc)
    throw ClError("clshade: the " + std::string(b.name) + " buffer needs " + std::to_string(bytes >> 20) +
                  " MiB; the OpenCL device allows " + std::to_string(max_alloc >> 20) + " MiB per buffer");
  try {
    HugeMapping host;
    cl::Buffer nb;
    if (host_mapped_) {
      host = HugeMapping(grown + kCanaryBytes);
      nb = cl::Buffer(ctx_.context(), CL_MEM_READ_WRITE | CL_MEM_USE_HOST_PTR, grown + kCanaryBytes, host.data());
    } else {
      nb = cl::Buffer(ctx_.context(), CL_MEM_READ_WRITE, grown + kCanaryBytes);
    }
    ctx_.queue().enqueueFillBuffer(nb, kCanaryByte, grown, kCanaryBytes);
    device_bytes_ += grown + kCanaryBytes;
    device_bytes_ -= b.bytes ? b.bytes + kCanaryBytes : 0;
    // Queued commands may still use the old buffer: its host memory may only go once they are done.
    if (b.bytes) ctx_.queue().finish();
    b.buffer = nb;
    b.host = std::move(host);
    b.bytes = grown;
  } catch (const cl::Error& e) {
    throw ClError("clshade: allocating " + std::to_string(grown >> 20) + " MiB for the " + b.name +
                  " buffer failed: " + cl_error_message(e));
  }
}

void ClRendererImpl::check_canaries(const std::string& after) {
  if (!options_.check_canaries) return;
  ctx_.queue().finish();
  std::vector<std::uint8_t> tail(kCanaryBytes);
  for (DeviceBuffer* b : all_buffers_) {
    if (b->bytes == 0) continue;
    ctx_.queue().enqueueReadBuffer(b->buffer, CL_TRUE, b->bytes, kCanaryBytes, tail.data());
    for (std::size_t i = 0; i < kCanaryBytes; ++i)
      if (tail[i] != kCanaryByte)
        throw ClError("clshade: " + after + " wrote past the end of the " + b->name + " buffer (canary byte " +
                      std::to_string(i) + ")");
  }
  ++canary_checks_;
}

template <typename... Args>
void ClRendererImpl::launch(const char* kernel, const char* phase, cl::NDRange global, cl::NDRange local,
                            const Args&... args) {
  cl::Kernel& k = ctx_.kernel(kernel);
  cl_uint i = 0;
  (k.setArg(i++, args), ...);
  cl::Event ev;
  const double c0 = profile_cpu_ ? process_cpu_ms() : 0.0;
  ctx_.queue().enqueueNDRangeKernel(k, cl::NullRange, global, local, nullptr, &ev);
  events_.emplace_back(phase, ev);
  if (profile_cpu_) {
    ctx_.queue().finish();
    host_ms_[std::string("cpu:") + phase] += process_cpu_ms() - c0;
  }
  check_canaries(std::string("kernel ") + kernel);
}

// Non-blocking: the bytes go through a staging copy that lives until the queue has drained
// (render() drops the copies after its finish). A blocking write cost a host round trip to the
// PoCL worker each, four or five per frame: ~4% of a 512x512 turntable frame.
void ClRendererImpl::write(DeviceBuffer& b, const void* data, std::size_t bytes, const char* phase) {
  if (bytes == 0) return;
  ensure(b, bytes);
  const auto* p = static_cast<const std::uint8_t*>(data);
  upload_staging_.emplace_back(p, p + bytes);
  cl::Event ev;
  ctx_.queue().enqueueWriteBuffer(b.buffer, CL_FALSE, 0, bytes, upload_staging_.back().data(), nullptr, &ev);
  events_.emplace_back(phase, ev);
}

void ClRendererImpl::fill_zero(DeviceBuffer& b, std::size_t bytes) {
  if (bytes == 0) return;
  cl::Event ev;
  ctx_.queue().enqueueFillBuffer(b.buffer, cl_uint(0), 0, bytes, nullptr, &ev);
  events_.emplace_back("setup", ev);
}

std::array<std::uint32_t, kCounterCount> ClRendererImpl::read_counters() {
  std::array<std::uint32_t, kCounterCount> c{};
  cl::Event ev;
  ctx_.queue().enqueueReadBuffer(counters_.buffer, CL_TRUE, 0, sizeof(c), c.data(), nullptr, &ev);
  events_.emplace_back("bin", ev);
  return c;
}

void ClRendererImpl::read_planes(DeviceBuffer& b, int first_plane, int planes, std::size_t elem_bytes,
                                 const FrameParams& fp, int band_ty0, int y0, int rows, void* host) {
  if (rows <= 0) return;
  if (b.host.data()) {  // host-mapped (CPU device): de-tiled by host threads in flush_copies
    copies_.push_back({&b, first_plane, planes, elem_bytes, fp.plane_stride, fp.tiles_x, fp.width, fp.height,
                       band_ty0, y0, rows, host});
    return;
  }
  // Otherwise pack on the device into [plane][row][width] and read each plane's rows at once.
  const std::size_t row_bytes = std::size_t(fp.width) * elem_bytes;
  ensure(staging_, std::size_t(planes) * std::size_t(rows) * row_bytes);
  launch("pack_planes", "readback", cl::NDRange(round_up(std::size_t(planes) * std::size_t(rows), kLocalPack)),
         cl::NDRange(kLocalPack), params_.buffer, b.buffer, cl_uint(elem_bytes / 2), cl_uint(first_plane),
         cl_uint(planes), cl_int(y0), cl_int(rows), cl_int(band_ty0), staging_.buffer);
  for (int pl = 0; pl < planes; ++pl) {
    cl::Event ev;
    const std::size_t w = std::size_t(fp.width);
    std::uint8_t* dst = static_cast<std::uint8_t*>(host) +
                        (std::size_t(pl) * w * std::size_t(fp.height) + std::size_t(y0) * w) * elem_bytes;
    ctx_.queue().enqueueReadBuffer(staging_.buffer, CL_FALSE, std::size_t(pl) * std::size_t(rows) * row_bytes,
                                   std::size_t(rows) * row_bytes, dst, nullptr, &ev);
    events_.emplace_back("readback", ev);
  }
  // The staging buffer is reused by the next read_planes: wait for these reads first.
  ctx_.queue().finish();
}

void ClRendererImpl::flush_copies() {
  if (copies_.empty()) return;
  ctx_.queue().finish();
  const auto t0 = Clock::now();
  // Map every source buffer (zero-copy for CL_MEM_USE_HOST_PTR on a CPU device), copy the rows on
  // up to kCopyThreads host threads, unmap.
  std::map<DeviceBuffer*, const std::uint8_t*> mapped;
  for (const PlaneCopy& c : copies_)
    if (!mapped.count(c.buffer))
      mapped[c.buffer] = static_cast<const std::uint8_t*>(
          ctx_.queue().enqueueMapBuffer(c.buffer->buffer, CL_TRUE, CL_MAP_READ, 0, c.buffer->bytes));
  std::size_t total_rows = 0, bytes = 0;
  for (const PlaneCopy& c : copies_) {
    total_rows += std::size_t(c.planes) * std::size_t(c.rows);
    bytes += std::size_t(c.planes) * std::size_t(c.rows) * std::size_t(c.width) * c.elem_bytes;
  }
  // Task k = one (plane, image row): gather the row's TILE-wide pieces from the tile-major planes.
  auto copy_range = [&](std::size_t lo, std::size_t hi) {
    std::size_t row = 0;
    for (const PlaneCopy& c : copies_) {
      const std::size_t n = std::size_t(c.planes) * std::size_t(c.rows);
      const std::uint8_t* base = mapped.at(c.buffer);
      const std::size_t eb = c.elem_bytes;
      for (std::size_t k = std::max(lo, row); k < std::min(hi, row + n); ++k) {
        const std::size_t pl = (k - row) / std::size_t(c.rows);
        const int y = c.y0 + int((k - row) % std::size_t(c.rows));
        const std::uint8_t* src = base + ((std::size_t(c.first_plane) + pl) * c.plane_stride +
                                          std::size_t((y / kTile - c.band_ty0) * c.tiles_x) * kTile * kTile +
                                          std::size_t(y % kTile) * kTile) * eb;
        std::uint8_t* dst = static_cast<std::uint8_t*>(c.host) +
                            (pl * std::size_t(c.width) * std::size_t(c.height) + std::size_t(y) * std::size_t(c.width)) * eb;
        const int full = c.width / kTile;  // whole tile rows: fixed-size copies the compiler inlines
        if (eb == 4)
          for (int tx = 0; tx < full; ++tx, src += kTile * kTile * 4) std::memcpy(dst + tx * kTile * 4, src, kTile * 4);
        else
          for (int tx = 0; tx < full; ++tx, src += kTile * kTile * 2) std::memcpy(dst + tx * kTile * 2, src, kTile * 2);
        if (full < c.tiles_x) std::memcpy(dst + full * kTile * eb, src, std::size_t(c.width - full * kTile) * eb);
      }
      row += n;
    }
  };
  // A second thread pays from about 1 MiB: the 512x512 half RGBA + Z readback (3 MiB) took 0.36-0.43 ms
  // with two vs 0.55-0.62 ms with one (`render_bench --scene turntable5k`, alternating builds).
  const std::size_t threads = bytes < (std::size_t(1) << 20) ? 1 : kCopyThreads;
  std::vector<std::thread> pool;
  for (std::size_t t = 1; t < threads; ++t)
    pool.emplace_back(copy_range, total_rows * t / threads, total_rows * (t + 1) / threads);
  copy_range(0, total_rows / threads);
  for (auto& th : pool) th.join();
  for (auto& [b, p] : mapped) ctx_.queue().enqueueUnmapMemObject(b->buffer, const_cast<std::uint8_t*>(p));
  copies_.clear();
  host_ms_["readback"] += ms_since(t0);
}

void ClRendererImpl::upload_meshes(const Scene& scene) {
  meshes_.clear();
  std::vector<const Mesh*> order;
  std::size_t vertices = 0, indices = 0;
  for (const Object& o : scene.objects) {
    const Mesh* m = o.mesh.mesh.get();
    if (!m) throw std::logic_error("opencl renderer: unresolved mesh reference");
    if (meshes_.count(m)) continue;
    meshes_[m] = MeshSlot{std::uint32_t(vertices), std::uint32_t(indices)};
    order.push_back(m);
    vertices += m->vertex_count();
    indices += m->indices.size();
    if (vertices > 0xFFFFFFF0u || indices > 0xFFFFFFF0u)
      throw ClError("clshade: the scene's meshes exceed 2^32 vertices or indices");
  }
  ensure(positions_, vertices * 12);
  ensure(normals_, vertices * 12);
  ensure(indices_, indices * 4);
  for (const Mesh* m : order) {
    const MeshSlot& s = meshes_[m];
    if (m->positions.size() != m->normals.size() || m->positions.size() != 3 * m->vertex_count())
      throw std::logic_error("opencl renderer: mesh without one normal per vertex");
    cl::Event e1, e2, e3;
    if (!m->positions.empty()) {
      ctx_.queue().enqueueWriteBuffer(positions_.buffer, CL_FALSE, std::size_t(s.vertex_base) * 12,
                                      m->positions.size() * 4, m->positions.data(), nullptr, &e1);
      ctx_.queue().enqueueWriteBuffer(normals_.buffer, CL_FALSE, std::size_t(s.vertex_base) * 12,
                                      m->normals.size() * 4, m->normals.data(), nullptr, &e2);
      events_.emplace_back("upload", e1);
      events_.emplace_back("upload", e2);
    }
    if (!m->indices.empty()) {
      ctx_.queue().enqueueWriteBuffer(indices_.buffer, CL_FALSE, std::size_t(s.index_base) * 4,
                                      m->indices.size() * 4, m->indices.data(), nullptr, &e3);
      events_.emplace_back("upload", e3);
    }
  }
}

void ClRendererImpl::run_transform(std::size_t obj, std::size_t vertices, const char* phase) {
  launch("transform_vertices", phase, cl::NDRange(round_up((vertices + kShadeWidth - 1) / kShadeWidth, kLocalVertex)),
         cl::NDRange(kLocalVertex), params_.buffer, objects_.buffer, cl_uint(obj), positions_.buffer, normals_.buffer,
         vraster_.buffer, vattr_.buffer, vclip_.buffer);
}

void ClRendererImpl::run_shade_vertices(std::size_t obj, std::size_t vertices, const char* phase) {
  launch("shade_vertices", phase, cl::NDRange(round_up((vertices + kShadeWidth - 1) / kShadeWidth, kLocalShade)),
         cl::NDRange(kLocalShade), params_.buffer, objects_.buffer, cl_uint(obj), materials_.buffer, lights_.buffer,
         vattr_.buffer, vcolor_.buffer);
}

void ClRendererImpl::run_setup(std::size_t obj, std::size_t triangles, const char* phase) {
  launch("setup_triangles", phase, cl::NDRange(round_up(triangles, kLocalTriangle)), cl::NDRange(kLocalTriangle),
         params_.buffer, objects_.buffer, cl_uint(obj), indices_.buffer, vraster_.buffer, vattr_.buffer,
         records_.buffer, flat_normals_.buffer, clip_list_.buffer, counters_.buffer, tile_counts_.buffer);
}

void ClRendererImpl::run_clip(std::size_t items, const char* phase) {
  launch("clip_triangles", phase, cl::NDRange(round_up(items, kLocalClip)), cl::NDRange(kLocalClip), params_.buffer,
         objects_.buffer, vraster_.buffer, vattr_.buffer, vcolor_.buffer, vclip_.buffer, records_.buffer,
         flat_normals_.buffer, clip_list_.buffer, counters_.buffer, tile_counts_.buffer);
}

void ClRendererImpl::run_bin_scan(const char* phase) {
  launch("bin_scan", phase, cl::NDRange(1), cl::NDRange(1), params_.buffer, counters_.buffer, tile_counts_.buffer,
         tile_offsets_.buffer, tile_cursors_.buffer);
}

void ClRendererImpl::run_bin_fill(std::size_t items, const char* phase) {
  launch("bin_fill", phase, cl::NDRange(round_up(items, kLocalBin)), cl::NDRange(kLocalBin), params_.buffer,
         vraster_.buffer, records_.buffer, counters_.buffer, tile_cursors_.buffer, bins_.buffer);
}

// raster_tiles compacts each tile's list to its winners and counts them in tile_cursors (the fill
// cursors are spent by then); the resolve kernels read those counts.
void ClRendererImpl::run_raster(const cl::NDRange& tiles, int band_ty0, const char* phase) {
  launch("raster_tiles", phase, tiles, cl::NDRange(1, 1), params_.buffer, vraster_.buffer, records_.buffer,
         tile_counts_.buffer, tile_offsets_.buffer, bins_.buffer, cl_int(band_ty0), tile_cursors_.buffer,
         gplanes_.buffer);
}

void ClRendererImpl::run_resolve(const cl::NDRange& tiles, int band_ty0, const char* phase) {
  launch("resolve_tiles", phase, tiles, cl::NDRange(1, 1), params_.buffer, vraster_.buffer, vattr_.buffer,
         vcolor_.buffer, records_.buffer, flat_normals_.buffer, tile_cursors_.buffer, tile_offsets_.buffer,
         bins_.buffer, cl_int(band_ty0), gplanes_.buffer);
}

void ClRendererImpl::run_resolve_shade(const cl::NDRange& tiles, int band_ty0, const char* phase) {
  launch("resolve_shade_tiles", phase, tiles, cl::NDRange(1, 1), params_.buffer, vraster_.buffer, vattr_.buffer,
         vcolor_.buffer, records_.buffer, flat_normals_.buffer, tile_cursors_.buffer, tile_offsets_.buffer,
         bins_.buffer, cl_int(band_ty0), objects_.buffer, materials_.buffer, lights_.buffer, gplanes_.buffer,
         oplanes_.buffer);
}

void ClRendererImpl::run_shade_pixels(std::size_t chunks, std::size_t items, const char* phase) {
  launch("shade_pixels", phase, cl::NDRange(round_up(items, kLocalShade)), cl::NDRange(kLocalShade),
         params_.buffer, objects_.buffer, materials_.buffer, lights_.buffer, gplanes_.buffer, cl_uint(chunks),
         oplanes_.buffer);
}

std::vector<Frame> ClRendererImpl::render(const Scene& scene, PhaseTimes* times) {
  std::lock_guard<std::mutex> lock(mutex_);  // one render at a time: the buffers are shared state
  events_.clear();
  host_ms_.clear();
  copies_.clear();  // a previous call that threw may have left some
  verbose_frame_ = true;
  std::vector<Frame> frames(scene.cameras.size());
  try {
    upload_meshes(scene);
    for (std::size_t i = 0; i < scene.cameras.size(); ++i) {
      auto t0 = Clock::now();
      FrameSetup fs = prepare_frame(scene, i);
      host_ms_["prepare"] += ms_since(t0);
      render_frame(fs, scene.outputs, frames[i]);
    }
    ctx_.queue().finish();
    upload_staging_.clear();
    if (times) {
      for (auto& [phase, ev] : events_) {
        cl_ulong a = ev.getProfilingInfo<CL_PROFILING_COMMAND_START>();
        cl_ulong b = ev.getProfilingInfo<CL_PROFILING_COMMAND_END>();
        (*times)[phase] += b > a ? double(b - a) * 1e-6 : 0.0;
      }
      for (auto& [phase, ms] : host_ms_) (*times)[phase] += ms;
    }
  } catch (const cl::Error& e) {
    throw ClError("clshade: OpenCL render failed: " + cl_error_message(e));
  }
  events_.clear();
  return frames;
}

void ClRendererImpl::render_frame(const FrameSetup& fs, const Outputs& outputs, Frame& frame) {
  const int W = fs.width, H = fs.height;
  if (W < 1 || H < 1 || W > 16384 || H > 16384)
    throw std::invalid_argument("opencl renderer: image size out of range");
  if (fs.triangle_count > kMaxTriangles)
    throw ClError("clshade: the OpenCL renderer takes at most " + std::to_string(kMaxTriangles) + " triangles");
  const bool want_rgba = outputs.has(OutputChannel::rgba), want_albedo = outputs.has(OutputChannel::albedo);
  const bool gouraud = fs.shading == ShadingMode::gouraud;

  // Per-object parameters.
  std::vector<ObjectParams> objs(std::max<std::size_t>(fs.objects.size(), 1));
  std::size_t V = 0;
  for (std::size_t k = 0; k < fs.objects.size(); ++k) {
    const ObjectSetup& os = fs.objects[k];
    ObjectParams& op = objs[k];
    std::memset(&op, 0, sizeof(op));
    std::memcpy(op.clip, os.clip_from_model, sizeof(op.clip));
    std::memcpy(op.eye, os.eye_from_model, sizeof(op.eye));
    std::memcpy(op.world, os.world_from_model, sizeof(op.world));
    std::memcpy(op.normal, os.normal_from_model, sizeof(float) * 9);
    const MeshSlot& slot = meshes_.at(os.mesh);
    op.mesh_vertex_base = slot.vertex_base;
    op.mesh_index_base = slot.index_base;
    op.vertex_base = std::uint32_t(V);
    op.vertex_count = std::uint32_t(os.mesh->vertex_count());
    op.triangle_count = std::uint32_t(os.mesh->triangle_count());
    op.first_triangle = os.first_triangle;
    op.material = os.material;
    op.double_sided = fs.materials.at(os.material).double_sided ? 1u : 0u;
    V += os.mesh->vertex_count();
  }
  if (V > 0x7FFFFFFFu) throw ClError("clshade: the OpenCL renderer takes at most 2^31 transformed vertices");
  std::vector<MaterialParams> mats(std::max<std::size_t>(fs.materials.size(), 1));
  for (std::size_t k = 0; k < fs.materials.size(); ++k) {
    const MaterialSetup& m = fs.materials[k];
    MaterialParams& mp = mats[k];
    std::memset(&mp, 0, sizeof(mp));
    for (int c = 0; c < 3; ++c) {
      mp.ka[c] = m.ka[c];
      mp.kd[c] = m.kd[c];
      mp.ks[c] = m.ks[c];
      mp.emission[c] = m.emission[c];
    }
    mp.shininess = m.shininess;
    mp.double_sided = m.double_sided ? 1u : 0u;
  }
  std::vector<LightParams> lights(std::max<std::size_t>(fs.lights.size(), 1));
  for (std::size_t k = 0; k < fs.lights.size(); ++k) {
    const LightSetup& l = fs.lights[k];
    LightParams& lp = lights[k];
    std::memset(&lp, 0, sizeof(lp));
    lp.type = std::int32_t(l.type);
    lp.samples = l.samples;
    lp.exponent = l.exponent;
    lp.cos_cutoff = l.cos_cutoff;
    for (int c = 0; c < 3; ++c) {
      lp.position[c] = l.position[c];
      lp.direction[c] = l.direction[c];
      lp.radiance[c] = l.radiance[c];
      lp.attenuation[c] = l.attenuation[c];
      lp.u[c] = l.u[c];
      lp.v[c] = l.v[c];
      lp.emit_normal[c] = l.emit_normal[c];
    }
  }

  const std::size_t T = fs.triangle_count;
  const int tiles_x = (W + kTile - 1) / kTile, tiles_y = (H + kTile - 1) / kTile;
  const int padded_width = tiles_x * kTile;
  const std::size_t n_tiles = std::size_t(tiles_x) * std::size_t(tiles_y);
  const int band_tiles = std::clamp(int(std::min<std::size_t>(band_pixels_ / (std::size_t(padded_width) * kTile),
                                                                 std::size_t(tiles_y))),
                                    1, tiles_y);
  const int band_rows = band_tiles * kTile;
  const std::size_t plane_stride = std::size_t(padded_width) * std::size_t(band_rows);

  FrameParams fp;
  std::memset(&fp, 0, sizeof(fp));
  fp.width = W;
  fp.height = H;
  fp.padded_width = padded_width;
  fp.band_rows = band_rows;
  fp.tiles_x = tiles_x;
  fp.tiles_y = tiles_y;
  fp.shading = std::int32_t(fs.shading);
  fp.light_count = std::uint32_t(fs.lights.size());
  for (int c = 0; c < 3; ++c) {
    fp.eye[c] = fs.eye[c];
    fp.ambient[c] = fs.ambient[c];
  }
  for (int c = 0; c < 4; ++c) fp.background[c] = fs.background[c];
  fp.want = (want_rgba ? kWantRgba : 0u) | (want_albedo ? kWantAlbedo : 0u) |
            (outputs.has(OutputChannel::z) ? kWantZ : 0u) | (outputs.has(OutputChannel::n) ? kWantN : 0u) |
            (outputs.has(OutputChannel::p) ? kWantP : 0u) | (outputs.has(OutputChannel::id) ? kWantId : 0u) |
            (outputs.pixel_type == PixelType::half ? kWantHalf : 0u);
  fp.plane_stride = std::uint32_t(plane_stride);
  fp.triangle_count = std::uint32_t(T);
  fp.vertex_count = std::uint32_t(V);
  fp.resolve_mode = resolve_mode_;

  const std::size_t nobj = fs.objects.size();
  write(objects_, objs.data(), objs.size() * sizeof(ObjectParams), "upload");
  write(materials_, mats.data(), mats.size() * sizeof(MaterialParams), "upload");
  {  // the light records, then the area lights' samples (none without lights: records >= 1 either way)
    const std::vector<float> samples = light_samples(fs.lights);
    const std::size_t record_bytes = lights.size() * sizeof(LightParams);
    std::vector<std::uint8_t> blob(record_bytes + samples.size() * sizeof(float));
    std::memcpy(blob.data(), lights.data(), record_bytes);
    if (!samples.empty()) std::memcpy(blob.data() + record_bytes, samples.data(), samples.size() * sizeof(float));
    write(lights_, blob.data(), blob.size(), "upload");
  }

  // Transform, setup and bin count; redone once with more room if clipping needs more than reserved.
  std::uint32_t n_clip = 0;
  for (int attempt = 0;; ++attempt) {
    const std::size_t clip_vcap = 9 * clip_reserve_, clip_rcap = 7 * clip_reserve_;
    const std::size_t vcap = V + clip_vcap + kShadeWidth, rcap = T + clip_rcap + 1;
    fp.vertex_capacity = std::uint32_t(vcap);
    fp.record_capacity = std::uint32_t(rcap);
    fp.clip_vertex_capacity = std::uint32_t(clip_vcap);
    fp.clip_record_capacity = std::uint32_t(clip_rcap);
    ensure(vraster_, vcap * 16);
    ensure(vattr_, vcap * 32);
    ensure(vclip_, vcap * 16);
    if (gouraud) ensure(vcolor_, vcap * 32);
    ensure(records_, rcap * 32);
    if (fs.shading == ShadingMode::flat) ensure(flat_normals_, rcap * 16);
    ensure(clip_list_, std::max<std::size_t>(T, 1) * 4);
    ensure(tile_counts_, n_tiles * 4);
    ensure(tile_offsets_, n_tiles * 4);
    ensure(tile_cursors_, n_tiles * 4);
    fp.bin_capacity = std::uint32_t(std::min<std::size_t>(bins_.bytes / 4, 0xFFFFFFFFu));
    write(params_, &fp, sizeof(fp), "upload");
    fill_zero(counters_, kCounterCount * 4);
    fill_zero(tile_counts_, n_tiles * 4);

    for (std::size_t k = 0; k < nobj; ++k)
      if (objs[k].vertex_count > 0) run_transform(k, objs[k].vertex_count, "transform");
    if (gouraud)
      for (std::size_t k = 0; k < nobj; ++k)
        if (objs[k].vertex_count > 0) run_shade_vertices(k, objs[k].vertex_count, "transform");
    for (std::size_t k = 0; k < nobj; ++k)
      if (objs[k].triangle_count > 0) run_setup(k, objs[k].triangle_count, "setup");
    n_clip = T > 0 ? read_counters()[kCtClip] : 0;
    if (n_clip <= clip_reserve_ || attempt > 0) break;
    clip_reserve_ = n_clip + n_clip / 4 + 64;
  }
  if (n_clip > 0) run_clip(n_clip, "setup");
  run_bin_scan("bin");
  const std::uint32_t bin_total = read_counters()[kCtBinTotal];
  if (options_.verbose && verbose_frame_)
    std::fprintf(stderr, "clshade: frame %dx%d: %zu triangles, %u clipped, %u bin entries over %zu tiles\n", W, H, T,
                 n_clip, bin_total, n_tiles);
  verbose_frame_ = false;
  if (std::size_t(bin_total) * 4 > bins_.bytes) {
    ensure(bins_, std::size_t(bin_total) * 4);
    fp.bin_capacity = std::uint32_t(std::min<std::size_t>(bins_.bytes / 4, 0xFFFFFFFFu));
    write(params_, &fp, sizeof(fp), "upload");
  }
  if (T > 0) run_bin_fill(T + 7 * std::size_t(n_clip), "bin");

  // Per band: raster, resolve + shade, read back the requested planes.
  auto t_alloc = Clock::now();
  allocate_frame(frame, fs, outputs);
  frame.attributes["backend"] = "opencl";
  frame.attributes["device"] = ctx_.device().name;
  host_ms_["frame_alloc"] += ms_since(t_alloc);
  ensure(gplanes_, std::size_t(kGbufferPlanes) * plane_stride * 4);
  ensure(oplanes_, std::size_t(kOutputPlanes) * plane_stride * 4);
  for (int band_ty0 = 0; band_ty0 < tiles_y; band_ty0 += band_tiles) {
    const int rows_tiles = std::min(band_tiles, tiles_y - band_ty0);
    const cl::NDRange tiles{std::size_t(tiles_x), std::size_t(rows_tiles)};
    run_raster(tiles, band_ty0, "raster");
    if (split_phases_) {
      run_resolve(tiles, band_ty0, "resolve");
      if (want_rgba || want_albedo)
        run_shade_pixels(std::size_t(tiles_x) * std::size_t(rows_tiles) * kTile * kTile / kShadeWidth,
                         std::size_t(tiles_x) * std::size_t(rows_tiles) * kTile * kTile / kShadeWidth, "shade");
    } else {
      run_resolve_shade(tiles, band_ty0, "resolve+shade");
    }
    const int y0 = band_ty0 * kTile;
    const int rows = std::min(H - y0, rows_tiles * kTile);
    // Colour comes back as the device packed it (binary16 for pixel_type half), the rest as float/uint.
    const bool half = (fp.want & kWantHalf) != 0;
    const std::size_t ceb = half ? 2 : 4;
    if (want_rgba)
      read_planes(oplanes_, kOpR, 4, ceb, fp, band_ty0, y0, rows,
                  half ? static_cast<void*>(frame.rgba_half.data()) : frame.rgba.data());
    if (want_albedo)
      read_planes(oplanes_, kOpAlbedo, 3, ceb, fp, band_ty0, y0, rows,
                  half ? static_cast<void*>(frame.albedo_half.data()) : frame.albedo.data());
    if (outputs.has(OutputChannel::z))
      read_planes(gplanes_, kGpZe, 1, 4, fp, band_ty0, y0, rows, frame.z.data());
    if (outputs.has(OutputChannel::n))
      read_planes(gplanes_, kGpNx, 3, 4, fp, band_ty0, y0, rows, frame.normal.data());
    if (outputs.has(OutputChannel::p))
      read_planes(gplanes_, kGpPx, 3, 4, fp, band_ty0, y0, rows, frame.position.data());
    if (outputs.has(OutputChannel::id))
      read_planes(gplanes_, kGpObj, 1, 4, fp, band_ty0, y0, rows, frame.id.data());
    // The next band reuses the planes: host copies must be done before its kernels run.
    flush_copies();
  }
}

void ClRendererImpl::warm_up() {
  // Layout probe first: a mismatch would make every later result meaningless.
  launch("layout_probe", "warmup", cl::NDRange(1), cl::NDRange(1), probe_.buffer);
  std::uint32_t probe[std::size(kLayoutProbe)] = {};
  ctx_.queue().enqueueReadBuffer(probe_.buffer, CL_TRUE, 0, sizeof(probe), probe);
  for (std::size_t i = 0; i < std::size(kLayoutProbe); ++i)
    if (probe[i] != kLayoutProbe[i])
      throw ClError("clshade: device struct layout differs from render/cl/layouts.h (probe " + std::to_string(i) +
                    ": device " + std::to_string(probe[i]) + ", host " + std::to_string(kLayoutProbe[i]) + ")");

  // Every kernel at its production local size with nothing to do, for a small and a large grid
  // (PoCL compiles a separate work-group function for grids under 65536 items).
  FrameParams fp;
  std::memset(&fp, 0, sizeof(fp));
  ObjectParams op;
  std::memset(&op, 0, sizeof(op));
  write(params_, &fp, sizeof(fp), "warmup");
  write(objects_, &op, sizeof(op), "warmup");
  fill_zero(counters_, kCounterCount * 4);
  for (std::size_t items : {std::size_t(1), std::size_t(65536) * kShadeWidth}) {
    const std::size_t flat_items = items == 1 ? 1 : 65536;
    run_transform(0, items, "warmup");
    run_shade_vertices(0, items, "warmup");
    run_setup(0, flat_items, "warmup");
    run_clip(flat_items, "warmup");
    run_bin_fill(flat_items, "warmup");
    const std::size_t side = items == 1 ? 1 : 256;
    run_raster(cl::NDRange(side, side), 0, "warmup");
    run_resolve(cl::NDRange(side, side), 0, "warmup");
    run_resolve_shade(cl::NDRange(side, side), 0, "warmup");
    run_shade_pixels(0, flat_items, "warmup");
    launch("pack_planes", "warmup", cl::NDRange(round_up(flat_items, kLocalPack)), cl::NDRange(kLocalPack),
           params_.buffer, oplanes_.buffer, cl_uint(2), cl_uint(0), cl_uint(0), cl_int(0), cl_int(0), cl_int(0),
           staging_.buffer);
  }
  run_bin_scan("warmup");
  ctx_.queue().finish();
  events_.clear();
  upload_staging_.clear();
}

}  // namespace

std::unique_ptr<Renderer> make_opencl_renderer(const ClOptions& options) {
  return std::make_unique<ClRendererImpl>(options);
}

}  // namespace clshade
