// The OpenCL Renderer, the pass driver: uploads meshes once per render call, then per camera packs
// the parameters (pack.h), runs kernels/*.cl (passes.h: transform -> [gouraud vertex shading] ->
// setup -> clip -> bin -> per band: raster, resolve + shade) and reads back only the requested
// planes (readback.h). Buffers: buffers.h. Device twin of the CPU reference (render/ref/);
// docs/recipe.md is the contract between them, docs/opencl.md describes the pipeline.
#include "render/cl/cl_renderer.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <limits>
#include <mutex>
#include <optional>
#include <utility>

#include "render/cl/buffers.h"
#include "render/cl/commands.h"
#include "render/cl/context.h"
#include "render/image/frame_pool.h"
#include "render/cl/layouts.h"
#include "render/cl/pack.h"
#include "render/cl/passes.h"
#include "render/cl/readback.h"
#include "render/recipe.h"
#include "render/scene/frame_setup.h"

namespace clshade {
namespace {

using namespace cl_layout;
using Clock = std::chrono::steady_clock;

constexpr std::size_t kBandPixels = std::size_t(4) << 20;  // pixels per band (G-buffer + outputs: 76 B each)
constexpr std::size_t kMinClipReserve = 1024;              // clipped triangles room before the first growth

double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

// The planes `outputs` asks for, sized but neither zeroed nor filled with the "empty" values: the
// readback (and a relit frame's copy_gbuffer_planes) writes every value of each of them. `f` comes
// from FramePool::take_for_overwrite, so a plane sized within its recycled size is not written here
// at all (a 1080p half RGBA plane's zeroing was ~1.1 ms per frame); a plane grown, or fresh memory,
// is zeroed from its old size on (std::vector), which is where its pages fault in. Planes not asked
// for are emptied (capacity kept).
void allocate_frame(Frame& f, const FrameSetup& setup, const Outputs& outputs) {
  set_frame_header(f, setup);
  const std::size_t n = f.pixel_count();
  auto plane = [&](auto& v, OutputChannel c, std::size_t k) {
    if (outputs.has(c)) v.resize(k * n);
    else v.clear();
  };
  // Half colour is packed on the device: only the binary16 planes exist on the host.
  const bool half = outputs.pixel_type == PixelType::half;
  auto colour = [&](std::vector<float>& v, std::vector<std::uint16_t>& h, OutputChannel c, std::size_t k) {
    if (!outputs.has(c)) {
      v.clear();
      h.clear();
    } else if (half) {
      v.clear();
      h.resize(k * n);
    } else {
      h.clear();
      v.resize(k * n);
    }
  };
  colour(f.rgba, f.rgba_half, OutputChannel::rgba, 4);
  plane(f.z, OutputChannel::z, 1);
  plane(f.normal, OutputChannel::n, 3);
  plane(f.position, OutputChannel::p, 3);
  colour(f.albedo, f.albedo_half, OutputChannel::albedo, 3);
  plane(f.id, OutputChannel::id, 1);
  plane(f.uv, OutputChannel::uv, 2);
}

std::uint32_t resolve_mode(ClResolve r) {
  switch (r) {
    case ClResolve::by_record: return 1;
    case ClResolve::by_pixel: return 2;
    case ClResolve::by_winner_count: break;
  }
  return 0;
}

// One plane group a band's readback copies into a frame: from the output planes (colour, albedo)
// or the G-buffer planes (Z, N, P, id, uv).
struct BandRead {
  bool output_planes;
  PlaneCopy copy;
};

// The reads of image rows [y0, y0 + rows) of the band at tile row band_ty0 into `frame`'s planes
// (sized by allocate_frame), for the planes `fp` asks for and `outputs` has.
std::vector<BandRead> band_reads(const FrameParams& fp, const cl_pack::BandLayout& bl, const Outputs& outputs,
                                 Frame& frame, int band_ty0, int y0, int rows) {
  std::vector<BandRead> out;
  const bool half = (fp.want & kWantHalf) != 0;  // colour as the device packed it: binary16
  const std::size_t ceb = half ? 2 : 4;
  auto read = [&](bool output_planes, int first_plane, int planes, std::size_t elem_bytes, void* host) {
    out.push_back({output_planes, PlaneCopy{first_plane, planes, elem_bytes, bl.plane_stride, bl.tiles_x, fp.width,
                                            fp.height, band_ty0, y0, rows, host}});
  };
  if ((fp.want & kWantRgba) != 0)
    read(true, kOpR, 4, ceb, half ? static_cast<void*>(frame.rgba_half.data()) : frame.rgba.data());
  if ((fp.want & kWantAlbedo) != 0)
    read(true, kOpAlbedo, 3, ceb, half ? static_cast<void*>(frame.albedo_half.data()) : frame.albedo.data());
  if (outputs.has(OutputChannel::z)) read(false, kGpZe, 1, 4, frame.z.data());
  if (outputs.has(OutputChannel::n)) read(false, kGpNx, 3, 4, frame.normal.data());
  if (outputs.has(OutputChannel::p)) read(false, kGpPx, 3, 4, frame.position.data());
  if (outputs.has(OutputChannel::id)) read(false, kGpObj, 1, 4, frame.id.data());
  if (outputs.has(OutputChannel::uv)) read(false, kGpU, 2, 4, frame.uv.data());
  return out;
}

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
  void render_each(const Scene& scene, const FrameSink& sink, PhaseTimes* times) override;
  std::vector<Frame> shade_gbuffer(const GBuffer& gbuffer, const std::vector<FrameSetup>& setups,
                                   const Outputs& outputs, PhaseTimes* times) override;
  void shade_gbuffer_each(const GBuffer& gbuffer, const std::vector<FrameSetup>& setups, const Outputs& outputs,
                          const FrameSink& sink, PhaseTimes* times, const GBufferIds* ids = nullptr) override;
  void recycle(std::vector<Frame>&& frames, std::size_t keep_bytes) override {
    pool_.give(std::move(frames), keep_bytes);
  }

  std::size_t device_bytes() const override { return arena_.device_bytes(); }
  std::size_t canary_checks() const override { return commands_.canary_checks(); }
  std::size_t texture_bytes_uploaded() const override { return texture_bytes_uploaded_; }
  int programs_from_binary_cache() const override { return ctx_.programs_from_binary_cache(); }
  std::vector<std::string> kernel_build_warnings() const override { return ctx_.build_warnings(); }

 private:
  void upload_meshes(const Scene& scene);
  // Packs frame `fs` and queues it up to its bins (transform, setup, clip, bin).
  cl_pack::PackedFrame queue_geometry(const FrameSetup& fs, const Outputs& outputs);
  void render_frame(const FrameSetup& fs, const Outputs& outputs, Frame& frame);
  // allocate_frame plus the backend's attributes, timed as the frame_alloc phase.
  void size_frame(Frame& frame, const FrameSetup& fs, const Outputs& outputs);
  // Transform (+ gouraud vertex shading) and triangle setup of every object, redone once with more
  // clip room if clipping needs more than reserved; then the clip pass. Returns the clipped count.
  std::uint32_t build_triangles(const FrameSetup& fs, cl_pack::PackedFrame& pk);
  // Bin counts -> offsets -> per-tile lists (bins grown to the exact total).
  void bin_triangles(cl_pack::PackedFrame& pk, std::uint32_t n_clip);
  // Per band: raster, resolve + shade, read back the requested planes into `frame`.
  void shade_bands(const cl_pack::PackedFrame& pk, const Outputs& outputs, Frame& frame);
  // The band planes sized for `pk` (before its first band's kernels).
  void size_bands(const cl_pack::PackedFrame& pk);
  // Queues the band at tile row band_ty0: raster (or the samples pass), resolve + shade.
  void launch_band(const cl_pack::PackedFrame& pk, int band_ty0);
  void warm_up();

  ClOptions options_;
  ClContext ctx_;
  BufferArena arena_;
  ClCommands commands_;
  ClPasses passes_;
  Readback readback_;
  std::mutex mutex_;
  cl_pack::MeshUpload meshes_;
  cl_pack::TextureUpload textures_;
  std::vector<std::weak_ptr<const Texture>> resident_textures_;  // in arena_.texels (upload_meshes)
  std::size_t texture_bytes_uploaded_ = 0;
  std::vector<std::vector<std::uint16_t>> texel_staging_;  // padded texels until the first frame's finish
  std::size_t clip_reserve_ = kMinClipReserve;
  FramePool pool_;  // frames handed back by recycle(); render() sizes its frames inside their memory
  // The keyed G-buffer (GBuffer::key) that shade_gbuffer left whole (one band) in arena_.gplanes: a
  // later call with the same key, band stride and albedo planes skips its upload (a relight job's
  // rigs, one call each). Anything else that writes gplanes (a render, the warm-up) or regrows it
  // clears it; so does a failed call.
  struct ResidentGbuffer {
    std::string key;
    std::size_t band = 0;
    bool kd = false;
    cl_mem buffer = nullptr;
    GBufferIds ids;  // gbuffer_ids of its planes, scanned when it was uploaded
  } resident_;
  bool verbose_frame_ = false;  // print the next frame's figures (first frame of a render call)
};

ClRendererImpl::ClRendererImpl(const ClOptions& options)
    : options_(options),
      ctx_(options),
      arena_(ctx_, ctx_.device().is_cpu && !ctx_.device().is_gpu && !options.no_host_ptr),
      commands_(ctx_, arena_, options.check_canaries, options.profile_cpu),
      passes_(commands_, arena_),
      readback_(commands_, arena_, passes_) {
  if (options_.band_pixels == 0) options_.band_pixels = kBandPixels;
  try {
    auto t0 = Clock::now();
    warm_up();
    if (options_.verbose)
      std::fprintf(stderr, "clshade: OpenCL kernels warmed up in %.0f ms\n", ms_since(t0));
  } catch (const cl::Error& e) {
    throw ClError("clshade: OpenCL start-up failed: " + cl_error_message(e));
  }
}

void ClRendererImpl::upload_meshes(const Scene& scene) {
  meshes_ = cl_pack::plan_mesh_upload(scene);
  arena_.ensure(arena_.positions, meshes_.vertices * 12);
  arena_.ensure(arena_.normals, meshes_.vertices * 12);
  arena_.ensure(arena_.indices, meshes_.indices * 4);
  arena_.ensure(arena_.colors, meshes_.colored_vertices * 12);
  arena_.ensure(arena_.uvs, meshes_.uv_vertices * 8);
  arena_.ensure(arena_.tri_materials, meshes_.material_triangles * 4);
  // Every texture of the request in one buffer, once (recipe 11; no launch per texture).
  // They stay there between calls: a call whose textures are the same objects in the same order
  // (so at the same offsets) as the last completed call's skips their upload (a job's frames, a
  // worker's cached texture; measured 6-10 ms of the 2048^2 bench texture's 43 MiB). A texture that
  // its weak_ptr still reaches is that same immutable object; regrowing the buffer forgets them.
  if (!texel_staging_.empty()) {  // a failed call's: its writes may still have been queued
    ctx_.queue().finish();
    texel_staging_.clear();
  }
  textures_ = cl_pack::plan_texture_upload(scene);
  const std::size_t texel_bytes = arena_.texels.bytes;
  arena_.ensure(arena_.texels, textures_.texels * 6);  // 16-bit R, G interleaved, then B (cl_pack)
  bool resident = arena_.texels.bytes == texel_bytes && resident_textures_.size() == textures_.order.size();
  for (std::size_t i = 0; resident && i < textures_.order.size(); ++i)
    resident = resident_textures_[i].lock().get() == textures_.order[i];
  if (!resident) {
    resident_textures_.clear();  // until this call's uploads have run (render_each)
    for (const Texture* t : textures_.order) {  // in the device layout (rows padded, cl_pack)
      auto t0 = Clock::now();
      const std::size_t n = cl_pack::device_texel_count(*t);
      texel_staging_.emplace_back(3 * n);
      cl_pack::pad_texture_rows(*t, texel_staging_.back().data());
      commands_.add_host_ms("upload", ms_since(t0));
      // R, G interleaved at ushort 2 * offset (the RG plane), B at 2 * texels + offset (the B plane)
      commands_.write_owned(arena_.texels, std::size_t(textures_.offsets[t]) * 4, texel_staging_.back().data(), n * 4,
                            "upload");
      commands_.write_owned(arena_.texels, (2 * textures_.texels + textures_.offsets[t]) * 2,
                            texel_staging_.back().data() + 2 * n, n * 2, "upload");
      texture_bytes_uploaded_ += 6 * n;
    }
  }
  for (const Mesh* m : meshes_.order) {  // the scene outlives the queue's use of its bytes
    const cl_pack::MeshSlot& s = meshes_.slots[m];
    if (m->materials.size() > 1)
      commands_.write_owned(arena_.tri_materials, std::size_t(s.material_base) * 4, m->triangle_materials.data(),
                            m->triangle_materials.size() * 4, "upload");
    if (m->has_uvs())
      commands_.write_owned(arena_.uvs, std::size_t(s.uv_base) * 8, m->uvs.data(), m->uvs.size() * 4, "upload");
    if (m->has_colors())
      commands_.write_owned(arena_.colors, std::size_t(s.color_base) * 12, m->colors.data(), m->colors.size() * 4,
                            "upload");
    commands_.write_owned(arena_.positions, std::size_t(s.vertex_base) * 12, m->positions.data(),
                          m->positions.size() * 4, "upload");
    commands_.write_owned(arena_.normals, std::size_t(s.vertex_base) * 12, m->normals.data(), m->normals.size() * 4,
                          "upload");
    commands_.write_owned(arena_.indices, std::size_t(s.index_base) * 4, m->indices.data(), m->indices.size() * 4,
                          "upload");
  }
}

std::vector<Frame> ClRendererImpl::render(const Scene& scene, PhaseTimes* times) {
  std::vector<Frame> frames;
  frames.reserve(scene.cameras.size());
  render_each(scene, [&](std::size_t, Frame&& f) { frames.push_back(std::move(f)); }, times);
  return frames;
}

// A frame is handed to the sink as soon as it is read back; the sink runs with the renderer locked.
// A batch of one-band frames on a host-mapped device is a two-stage pipeline over two sets of band
// planes: frame i's kernels are queued, then frame i - 1 (whose kernels, queued before, are done
// once frame i's bin counts are read) is copied out of the other set and handed over while the
// device rasters and shades frame i. Frame i - 1's host frame is taken from the pool only then, so
// the frames held on the host stay as many as before (the sink's in flight plus one). Otherwise
// (one camera, several bands, a device with its own memory) each frame is rendered, read back
// (Readback::flush finishes the queue after each band) and handed over in turn.
void ClRendererImpl::render_each(const Scene& scene, const FrameSink& sink, PhaseTimes* times) {
  std::lock_guard<std::mutex> lock(mutex_);  // one render at a time: the buffers are shared state
  commands_.clear();
  readback_.clear();  // a previous call that threw may have left some
  verbose_frame_ = true;
  const Outputs& outputs = scene.outputs;
  auto uploads_ran = [&](std::size_t i) {
    if (i != 0) return;
    resident_textures_ = textures_.owners;
    texel_staging_.clear();
  };
  struct Pending {  // a frame whose kernels are queued and whose planes are not read back yet
    std::size_t index = 0;
    FrameSetup setup;
    FrameParams params;
    cl_pack::BandLayout bands;
    Readback::Mapped planes;  // [0] its output planes, [1] its G-buffer planes
  };
  std::optional<Pending> pending;
  auto hand_over = [&](Pending& p) {
    Frame frame = pool_.take_for_overwrite();
    size_frame(frame, p.setup, outputs);
    std::vector<Readback::MappedCopy> copies;
    for (const BandRead& r : band_reads(p.params, p.bands, outputs, frame, 0, 0, p.params.height))
      copies.push_back({r.output_planes ? std::size_t(0) : std::size_t(1), r.copy});
    readback_.copy(p.planes, copies);
    uploads_ran(p.index);
    const std::size_t index = p.index;
    pending.reset();
    sink(index, std::move(frame));
  };
  const bool pipelined = arena_.host_mapped() && scene.cameras.size() > 1 && !options_.serial_readback;
  try {
    upload_meshes(scene);
    for (std::size_t i = 0; i < scene.cameras.size(); ++i) {
      auto t0 = Clock::now();
      FrameSetup fs = prepare_frame(scene, i);
      commands_.add_host_ms("prepare", ms_since(t0));
      if (pipelined) {
        cl_pack::PackedFrame pk = queue_geometry(fs, outputs);
        if (pk.bands.band_tiles >= pk.bands.tiles_y) {  // one band
          size_bands(pk);
          launch_band(pk, 0);
          ctx_.queue().flush();
          Readback::Mapped planes = readback_.map({&arena_.oplanes, &arena_.gplanes});
          if (pending) hand_over(*pending);
          pending = Pending{i, std::move(fs), pk.params, pk.bands, std::move(planes)};
          std::swap(arena_.gplanes, arena_.gplanes_next);  // frame i + 1 renders into the other set
          std::swap(arena_.oplanes, arena_.oplanes_next);
          continue;
        }
        if (pending) hand_over(*pending);
        Frame frame = pool_.take_for_overwrite();
        size_frame(frame, fs, outputs);
        shade_bands(pk, outputs, frame);
        ctx_.queue().finish();
        uploads_ran(i);
        sink(i, std::move(frame));
        continue;
      }
      Frame frame = pool_.take_for_overwrite();
      render_frame(fs, outputs, frame);
      ctx_.queue().finish();
      uploads_ran(i);
      sink(i, std::move(frame));
    }
    if (pending) hand_over(*pending);
    ctx_.queue().finish();  // the last unmaps
    if (times) commands_.collect(*times);
  } catch (const cl::Error& e) {
    if (pending) {  // its planes must not stay mapped under the next call's kernels
      try {
        readback_.unmap(pending->planes);
        ctx_.queue().finish();
      } catch (...) {
      }
    }
    throw ClError("clshade: OpenCL render failed: " + cl_error_message(e));
  } catch (...) {
    if (pending) {
      try {
        readback_.unmap(pending->planes);
        ctx_.queue().finish();
      } catch (...) {
      }
    }
    throw;
  }
  commands_.clear();
}

// The pass-through planes of a relit frame (Z, N, P, id as the G-buffer has them; the "empty"
// values where it is uncovered), as ref::shade_gbuffer writes them.
void copy_gbuffer_planes(const GBuffer& g, const Outputs& outputs, Frame& f) {
  const std::size_t n = g.pixel_count();
  const bool z = outputs.has(OutputChannel::z), nrm = outputs.has(OutputChannel::n),
             pos = outputs.has(OutputChannel::p), id = outputs.has(OutputChannel::id);
  if (!z && !nrm && !pos && !id) return;
  for (std::size_t i = 0; i < n; ++i) {
    const bool cov = g.id[i] != kEmptyId;
    if (z) f.z[i] = cov ? g.z[i] : std::numeric_limits<float>::infinity();
    if (id) f.id[i] = g.id[i];
    for (std::size_t c = 0; c < 3; ++c) {
      if (nrm) f.normal[c * n + i] = cov ? g.normal[c * n + i] : 0.0f;
      if (pos) f.position[c * n + i] = cov ? g.position[c * n + i] : 0.0f;
    }
  }
}

// Relighting: the G-buffer's planes go to the device row-major (the kernel does not care where a
// pixel sits), in bands of at most band_pixels, each band once for every setup; per setup the
// shade_gbuffer kernel writes the colour (and albedo) planes, which are read back straight into the
// frames. Z, N, P and id are the G-buffer's own, copied on the host.
std::vector<Frame> ClRendererImpl::shade_gbuffer(const GBuffer& g, const std::vector<FrameSetup>& setups,
                                                 const Outputs& outputs, PhaseTimes* times) {
  std::vector<Frame> frames(setups.size());
  shade_gbuffer_each(g, setups, outputs, [&](std::size_t i, Frame&& f) { frames[i] = std::move(f); }, times);
  return frames;
}

// One band holds the whole G-buffer (every 1080p one): the rigs are a pipeline on the in-order
// queue. Rig i + 1's parameters, shade and reads are queued before the host waits for rig i's reads
// and hands rig i's frame to the sink, so the device shades the next rig while the sink (an
// encoder's queue) takes this one; one output buffer serves both, the queue's order keeping rig
// i + 1's shade behind rig i's reads. The renderer holds two frames at a time, whatever the rig
// count. A larger G-buffer goes band by band, each band uploaded once and shaded under every rig,
// so every frame is held until the last band, then handed over in order.
void ClRendererImpl::shade_gbuffer_each(const GBuffer& g, const std::vector<FrameSetup>& setups,
                                        const Outputs& outputs, const FrameSink& sink, PhaseTimes* times,
                                        const GBufferIds* given_ids) {
  std::lock_guard<std::mutex> lock(mutex_);
  const std::size_t n = g.pixel_count();
  const bool kd = !g.albedo.empty();
  const std::size_t sw = kShadeWidth;
  const std::size_t band = std::min((n + sw - 1) / sw * sw, std::max(options_.band_pixels / sw, std::size_t(1)) * sw);
  const bool whole = band >= n;
  // The ids of a keyed G-buffer still on the device were scanned by the call that uploaded it (the
  // key names exactly these planes), and a caller may hand over its own scan: the checks need no
  // pass over the pixels again.
  const bool resident = whole && !g.key.empty() && resident_.key == g.key && resident_.band == band &&
                        resident_.kd == kd && resident_.buffer == arena_.gplanes.buffer();
  auto tc = Clock::now();
  const GBufferIds ids = resident ? resident_.ids : given_ids ? *given_ids : gbuffer_ids(g);
  check_gbuffer_setups(g, setups, outputs, ids);
  const double check_ms = ms_since(tc);
  commands_.clear();
  readback_.clear();
  if (setups.empty()) return;
  const std::uint32_t want = cl_pack::want_bits(outputs);
  const bool want_rgba = (want & kWantRgba) != 0, want_albedo = (want & kWantAlbedo) != 0;
  const std::size_t ceb = (want & kWantHalf) != 0 ? 2 : 4;
  std::vector<Frame> frames(setups.size());  // the frames taken and not yet handed to the sink
  try {
    commands_.add_host_ms("prepare", check_ms);
    auto t0 = Clock::now();
    std::vector<cl_pack::PackedFrame> packed;
    packed.reserve(setups.size());
    std::size_t object_bytes = 0, material_bytes = 0, light_bytes = 0;
    for (const FrameSetup& fs : setups) {
      packed.push_back(cl_pack::pack_shade(fs, outputs, band, kd));
      object_bytes = std::max(object_bytes, packed.back().objects.size() * sizeof(ObjectParams));
      material_bytes = std::max(material_bytes, packed.back().materials.size() * sizeof(MaterialParams));
      light_bytes = std::max(light_bytes, packed.back().lights.size());
    }
    // Sized before the first launch: a buffer that grew later would not keep its contents.
    arena_.ensure(arena_.params, sizeof(FrameParams));
    arena_.ensure(arena_.objects, object_bytes);
    arena_.ensure(arena_.materials, material_bytes);
    arena_.ensure(arena_.lights, light_bytes);
    arena_.ensure(arena_.gplanes, std::size_t(kGbufferPlanes + (kd ? kGbufferTintPlanes : 0)) * band * 4);
    arena_.ensure(arena_.oplanes, std::size_t(kOutputPlanes) * band * 4);
    commands_.add_host_ms("prepare", ms_since(t0));
    // Still resident unless the ensure above regrew the planes' buffer.
    const bool still = resident && resident_.buffer == arena_.gplanes.buffer();
    resident_ = {};  // until this call's uploads and launches are queued
    const std::array<std::uint32_t, kShadeWidth> empty_ids = [] {
      std::array<std::uint32_t, kShadeWidth> e{};
      e.fill(kEmptyId);
      return e;
    }();
    // Band [b0, b0 + len) of the G-buffer to the device.
    auto upload_band = [&](std::size_t b0, std::size_t len) {
      auto upload = [&](int plane, const void* src) {
        commands_.write_owned(arena_.gplanes, std::size_t(plane) * band * 4, src, len * 4, "upload");
      };
      for (std::size_t c = 0; c < 3; ++c) {
        upload(kGpNx + int(c), g.normal.data() + c * n + b0);
        upload(kGpPx + int(c), g.position.data() + c * n + b0);
        if (kd) upload(kGpKr + int(c), g.albedo.data() + c * n + b0);
      }
      upload(kGpObj, g.id.data() + b0);
      if (len % sw != 0)  // the last chunk's tail: uncovered
        commands_.write_owned(arena_.gplanes, (std::size_t(kGpObj) * band + len) * 4, empty_ids.data(),
                              (sw - len % sw) * 4, "upload");
    };
    // A frame for setup i, its planes sized (from the pool's memory when it has some).
    auto take_frame = [&](std::size_t i) {
      frames[i] = pool_.take_for_overwrite();
      size_frame(frames[i], setups[i], outputs);
    };
    // Colour only, in one band whose planes are the frame's (n a multiple of kShadeWidth), on a
    // host-mapped device: the kernel writes straight into the frame's memory (CL_MEM_USE_HOST_PTR
    // over it, mapped and unmapped once), so the 16 MB copy of a 1080p half RGBA readback goes.
    // frame_out[i] lives until frame i is handed over.
    const bool in_frame = arena_.host_mapped() && whole && band == n && want_rgba && !want_albedo;
    std::vector<cl::Buffer> frame_out(setups.size());
    // Setup i's parameters, shade and reads of band [b0, b0 + len) into frames[i]; returns the last
    // read's event (a default event when nothing is read).
    auto shade_rig = [&](std::size_t i, std::size_t b0, std::size_t len) {
      const cl_pack::PackedFrame& pk = packed[i];
      commands_.write(arena_.params, &pk.params, sizeof(pk.params), "upload");
      commands_.write(arena_.objects, pk.objects.data(), pk.objects.size() * sizeof(ObjectParams), "upload");
      commands_.write(arena_.materials, pk.materials.data(), pk.materials.size() * sizeof(MaterialParams), "upload");
      commands_.write(arena_.lights, pk.lights.data(), pk.lights.size(), "upload");
      const std::size_t chunks = (len + sw - 1) / sw;
      Frame& f = frames[i];
      cl::Event last;
      if (in_frame) {  // the kernel writes the frame's colour planes itself
        const std::size_t bytes = 4 * n * ceb;
        void* host = ceb == 2 ? static_cast<void*>(f.rgba_half.data()) : f.rgba.data();
        frame_out[i] = cl::Buffer(ctx_.context(), CL_MEM_WRITE_ONLY | CL_MEM_USE_HOST_PTR, bytes, host);
        passes_.shade_gbuffer(chunks, chunks, "shade", &frame_out[i]);
        // Mapping it is what makes the device's writes the host's (no copy on a CPU device).
        cl::Event ev;
        void* mapped = ctx_.queue().enqueueMapBuffer(frame_out[i], CL_FALSE, CL_MAP_READ, 0, bytes, nullptr, &ev);
        commands_.record("readback", ev);
        ctx_.queue().enqueueUnmapMemObject(frame_out[i], mapped, nullptr, &last);
        commands_.record("readback", last);
        return last;
      }
      if (want_rgba || want_albedo) passes_.shade_gbuffer(chunks, chunks, "shade");
      auto read = [&](int first_plane, int planes, void* host) {
        for (int c = 0; c < planes; ++c) {
          cl::Event ev;
          ctx_.queue().enqueueReadBuffer(arena_.oplanes.buffer, CL_FALSE, (std::size_t(first_plane + c) * band) * ceb,
                                         len * ceb, static_cast<std::uint8_t*>(host) + (std::size_t(c) * n + b0) * ceb,
                                         nullptr, &ev);
          commands_.record("readback", ev);
          last = ev;
        }
      };
      if (want_rgba) read(kOpR, 4, ceb == 2 ? static_cast<void*>(f.rgba_half.data()) : f.rgba.data());
      if (want_albedo) read(kOpAlbedo, 3, ceb == 2 ? static_cast<void*>(f.albedo_half.data()) : f.albedo.data());
      return last;
    };
    // Frame i is complete once `done` has: the pass-through planes, then the sink.
    auto hand_over = [&](std::size_t i, cl::Event& done) {
      const auto t1 = Clock::now();
      copy_gbuffer_planes(g, outputs, frames[i]);
      commands_.add_host_ms("copy", ms_since(t1));
      if (done()) done.wait();
      frame_out[i] = cl::Buffer();
      sink(i, std::move(frames[i]));
    };
    if (whole) {
      if (!still) upload_band(0, n);
      take_frame(0);
      cl::Event pending = shade_rig(0, 0, n);
      for (std::size_t i = 0; i < setups.size(); ++i) {
        cl::Event next;
        if (i + 1 < setups.size()) {
          take_frame(i + 1);
          next = shade_rig(i + 1, 0, n);
        }
        ctx_.queue().flush();
        hand_over(i, pending);
        pending = next;
      }
    } else {
      for (std::size_t i = 0; i < setups.size(); ++i) take_frame(i);
      for (std::size_t b0 = 0; b0 < n; b0 += band) {
        const std::size_t len = std::min(band, n - b0);
        upload_band(b0, len);
        for (std::size_t i = 0; i < setups.size(); ++i) shade_rig(i, b0, len);
      }
      ctx_.queue().finish();
      cl::Event none;
      for (std::size_t i = 0; i < setups.size(); ++i) hand_over(i, none);
    }
    ctx_.queue().finish();
    if (whole && !g.key.empty()) resident_ = {g.key, band, kd, arena_.gplanes.buffer(), ids};
    if (times) commands_.collect(*times);
  } catch (...) {
    try {
      ctx_.queue().finish();  // reads into the frames not handed over may be pending
    } catch (...) {
    }
    commands_.clear();
    try {
      throw;
    } catch (const cl::Error& e) {
      throw ClError("clshade: OpenCL shade_gbuffer failed: " + cl_error_message(e));
    }
  }
  commands_.clear();
}

cl_pack::PackedFrame ClRendererImpl::queue_geometry(const FrameSetup& fs, const Outputs& outputs) {
  cl_pack::PackedFrame pk =
      cl_pack::pack_frame(fs, outputs, meshes_.slots, {options_.band_pixels, resolve_mode(options_.resolve)}, &textures_);
  commands_.write(arena_.objects, pk.objects.data(), pk.objects.size() * sizeof(ObjectParams), "upload");
  commands_.write(arena_.materials, pk.materials.data(), pk.materials.size() * sizeof(MaterialParams), "upload");
  arena_.ensure(arena_.textures, pk.textures.size() * sizeof(TextureParams));
  commands_.write(arena_.textures, pk.textures.data(), pk.textures.size() * sizeof(TextureParams), "upload");
  commands_.write(arena_.lights, pk.lights.data(), pk.lights.size(), "upload");
  const std::uint32_t n_clip = build_triangles(fs, pk);
  bin_triangles(pk, n_clip);
  return pk;
}

void ClRendererImpl::render_frame(const FrameSetup& fs, const Outputs& outputs, Frame& frame) {
  const cl_pack::PackedFrame pk = queue_geometry(fs, outputs);
  size_frame(frame, fs, outputs);
  shade_bands(pk, outputs, frame);
}

void ClRendererImpl::size_frame(Frame& frame, const FrameSetup& fs, const Outputs& outputs) {
  const auto t0 = Clock::now();
  allocate_frame(frame, fs, outputs);
  frame.attributes["backend"] = "opencl";
  frame.attributes["device"] = ctx_.device().name;
  commands_.add_host_ms("frame_alloc", ms_since(t0));
}

std::uint32_t ClRendererImpl::build_triangles(const FrameSetup& fs, cl_pack::PackedFrame& pk) {
  FrameParams& fp = pk.params;
  const std::size_t T = fs.triangle_count, V = pk.vertex_count, n_tiles = pk.bands.tile_count();
  const bool gouraud = fs.shading == ShadingMode::gouraud;
  const std::size_t nobj = fs.objects.size();
  std::uint32_t n_clip = 0;
  for (int attempt = 0;; ++attempt) {
    const std::size_t clip_vcap = 9 * clip_reserve_, clip_rcap = 7 * clip_reserve_;
    const std::size_t vcap = V + clip_vcap + kShadeWidth, rcap = T + clip_rcap + 1;
    fp.vertex_capacity = std::uint32_t(vcap);
    fp.record_capacity = std::uint32_t(rcap);
    fp.clip_vertex_capacity = std::uint32_t(clip_vcap);
    fp.clip_record_capacity = std::uint32_t(clip_rcap);
    arena_.ensure(arena_.vraster, vcap * 16);
    arena_.ensure(arena_.vattr, vcap * 32);
    arena_.ensure(arena_.vclip, vcap * 16);
    if (gouraud) arena_.ensure(arena_.vcolor, vcap * 32);
    if (fp.any_color) arena_.ensure(arena_.vtint, vcap * 16);
    if (fp.any_uv) arena_.ensure(arena_.vuv, vcap * 8);
    arena_.ensure(arena_.records, rcap * 32);
    if (fs.shading == ShadingMode::flat) arena_.ensure(arena_.flat_normals, rcap * 16);
    arena_.ensure(arena_.clip_list, std::max<std::size_t>(T, 1) * 4);
    arena_.ensure(arena_.tile_counts, n_tiles * 4);
    arena_.ensure(arena_.tile_offsets, n_tiles * 4);
    arena_.ensure(arena_.tile_cursors, n_tiles * 4);
    fp.bin_capacity = std::uint32_t(std::min<std::size_t>(arena_.bins.bytes / 4, 0xFFFFFFFFu));
    commands_.write(arena_.params, &fp, sizeof(fp), "upload");
    commands_.fill_zero(arena_.counters, kCounterCount * 4, "setup");
    commands_.fill_zero(arena_.tile_counts, n_tiles * 4, "setup");

    for (std::size_t k = 0; k < nobj; ++k)
      if (pk.objects[k].vertex_count > 0) passes_.transform_vertices(k, pk.objects[k].vertex_count, "transform");
    if (gouraud)
      for (std::size_t k = 0; k < nobj; ++k)
        if (pk.objects[k].vertex_count > 0) passes_.shade_vertices(k, pk.objects[k].vertex_count, "transform");
    for (std::size_t k = 0; k < nobj; ++k)
      if (pk.objects[k].triangle_count > 0) passes_.setup_triangles(k, pk.objects[k].triangle_count, "setup");
    n_clip = T > 0 ? commands_.read_words<kCounterCount>(arena_.counters, "bin")[kCtClip] : 0;
    if (n_clip <= clip_reserve_ || attempt > 0) break;
    clip_reserve_ = n_clip + n_clip / 4 + 64;
  }
  if (n_clip > 0) passes_.clip_triangles(n_clip, "setup");
  return n_clip;
}

void ClRendererImpl::bin_triangles(cl_pack::PackedFrame& pk, std::uint32_t n_clip) {
  FrameParams& fp = pk.params;
  passes_.bin_scan("bin");
  const std::uint32_t bin_total = commands_.read_words<kCounterCount>(arena_.counters, "bin")[kCtBinTotal];
  if (options_.verbose && verbose_frame_)
    std::fprintf(stderr, "clshade: frame %dx%d: %u triangles, %u clipped, %u bin entries over %zu tiles\n",
                 fp.width, fp.height, fp.triangle_count, n_clip, bin_total, pk.bands.tile_count());
  verbose_frame_ = false;
  if (std::size_t(bin_total) * 4 > arena_.bins.bytes) {
    arena_.ensure(arena_.bins, std::size_t(bin_total) * 4);
    fp.bin_capacity = std::uint32_t(std::min<std::size_t>(arena_.bins.bytes / 4, 0xFFFFFFFFu));
    commands_.write(arena_.params, &fp, sizeof(fp), "upload");
  }
  if (fp.triangle_count > 0) passes_.bin_fill(fp.triangle_count + 7 * std::size_t(n_clip), "bin");
}

void ClRendererImpl::size_bands(const cl_pack::PackedFrame& pk) {
  resident_ = {};  // the render's G-buffer planes overwrite a resident relit one
  const FrameParams& fp = pk.params;
  // Frames with vertex colours: the split path's kd multiplier planes follow the others.
  // The uv output's planes GP_U, GP_V come after those.
  const std::size_t gplane_count = (fp.want & kWantUv) != 0 ? std::size_t(kGbufferUvPlanes)
                                   : std::size_t(kGbufferPlanes) + (fp.any_color ? kGbufferTintPlanes : 0);
  arena_.ensure(arena_.gplanes, gplane_count * pk.bands.plane_stride * 4);
  arena_.ensure(arena_.oplanes, std::size_t(kOutputPlanes) * pk.bands.plane_stride * 4);
}

void ClRendererImpl::launch_band(const cl_pack::PackedFrame& pk, int band_ty0) {
  const FrameParams& fp = pk.params;
  const cl_pack::BandLayout& bl = pk.bands;
  const bool want_rgba = (fp.want & kWantRgba) != 0, want_albedo = (fp.want & kWantAlbedo) != 0;
  // Anti-aliasing (recipe 10): per band, raster_shade_samples writes the colour planes from the
  // tiles' whole bin lists and rasters the pixel centres (as raster_triangles), then the centre
  // resolve writes Z, N, P, id, uv only. Each pass gets its own copy of the parameters.
  const int k = sample_grid(int(fp.samples));
  const bool aa = k > 1 && (want_rgba || want_albedo);
  FrameParams centre = fp, sample = fp;
  if (aa) {
    centre.want &= ~(kWantRgba | kWantAlbedo);
    sample.want &= kWantRgba | kWantAlbedo | kWantHalf;
  }
  const int rows_tiles = std::min(bl.band_tiles, bl.tiles_y - band_ty0);
  const cl::NDRange tiles{std::size_t(bl.tiles_x), std::size_t(rows_tiles)};
  const std::size_t chunks = std::size_t(bl.tiles_x) * std::size_t(rows_tiles) * kTile * kTile / kShadeWidth;
  if (aa) {  // colour, and the centre raster
    commands_.write(arena_.params, &sample, sizeof(sample), "upload");
    passes_.raster_shade_samples(tiles, band_ty0, "samples");
    commands_.write(arena_.params, &centre, sizeof(centre), "upload");
  } else {
    passes_.raster_triangles(tiles, band_ty0, "raster");
  }
  if (options_.split_phases) {
    passes_.resolve_gbuffer(tiles, band_ty0, "resolve");
    if ((want_rgba || want_albedo) && !aa) passes_.shade_gbuffer(chunks, chunks, "shade");
  } else {
    passes_.resolve_shade_gbuffer(tiles, band_ty0, "resolve+shade");
  }
}

void ClRendererImpl::shade_bands(const cl_pack::PackedFrame& pk, const Outputs& outputs, Frame& frame) {
  size_bands(pk);
  const FrameParams& fp = pk.params;
  const cl_pack::BandLayout& bl = pk.bands;
  for (int band_ty0 = 0; band_ty0 < bl.tiles_y; band_ty0 += bl.band_tiles) {
    launch_band(pk, band_ty0);
    const int rows_tiles = std::min(bl.band_tiles, bl.tiles_y - band_ty0);
    const int y0 = band_ty0 * kTile;
    const int rows = std::min(fp.height - y0, rows_tiles * kTile);
    for (const BandRead& r : band_reads(fp, bl, outputs, frame, band_ty0, y0, rows))
      readback_.read_planes(r.output_planes ? arena_.oplanes : arena_.gplanes, r.copy);
    // The next band reuses the planes: host copies must be done before its kernels run.
    readback_.flush();
  }
}

void ClRendererImpl::warm_up() {
  resident_ = {};
  // Layout probe first: a mismatch would make every later result meaningless.
  passes_.layout_probe("warmup");
  std::uint32_t probe[std::size(kLayoutProbe)] = {};
  ctx_.queue().enqueueReadBuffer(arena_.probe.buffer, CL_TRUE, 0, sizeof(probe), probe);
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
  commands_.write(arena_.params, &fp, sizeof(fp), "warmup");
  commands_.write(arena_.objects, &op, sizeof(op), "warmup");
  commands_.fill_zero(arena_.counters, kCounterCount * 4, "warmup");
  for (std::size_t items : {std::size_t(1), std::size_t(65536) * kShadeWidth}) {
    const std::size_t flat_items = items == 1 ? 1 : 65536;
    passes_.transform_vertices(0, items, "warmup");
    if (ctx_.has_kernel("shade_vertices")) passes_.shade_vertices(0, items, "warmup");  // else deferred
    passes_.setup_triangles(0, flat_items, "warmup");
    passes_.clip_triangles(flat_items, "warmup");
    passes_.bin_fill(flat_items, "warmup");
    const std::size_t side = items == 1 ? 1 : 256;
    passes_.raster_triangles(cl::NDRange(side, side), 0, "warmup");
    passes_.resolve_gbuffer(cl::NDRange(side, side), 0, "warmup");
    passes_.resolve_shade_gbuffer(cl::NDRange(side, side), 0, "warmup");
    if (ctx_.has_kernel("raster_shade_samples")) passes_.raster_shade_samples(cl::NDRange(side, side), 0, "warmup");
    if (ctx_.has_kernel("shade_gbuffer")) passes_.shade_gbuffer(0, flat_items, "warmup");
    passes_.pack_planes(arena_.oplanes, 4, 0, 1, 0, int(flat_items), 0, "warmup");  // tiles_x = 0: no-op
  }
  passes_.bin_scan("warmup");
  ctx_.queue().finish();
  commands_.clear();
}

}  // namespace

std::unique_ptr<Renderer> make_opencl_renderer(const ClOptions& options) {
  return std::make_unique<ClRendererImpl>(options);
}

}  // namespace clshade
