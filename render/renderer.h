// The backend interface: a scene (meshes resolved) in, one Frame per camera out; or a G-buffer and
// shading setups in, one Frame per setup out (relighting, render/relight.h).
// Backends: the CPU reference (render/ref/) and the OpenCL pipeline (render/cl/cl_renderer.h).
#pragma once
#include <cstddef>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "render/image/frame.h"
#include "render/image/gbuffer.h"
#include "render/scene/frame_setup.h"
#include "render/scene/scene.h"

namespace clshade {

// Milliseconds per phase, summed over the frames of one render call. A backend reports only the
// phases it ran: the OpenCL pipeline "resolve+shade" when shading is fused into the resolve (the
// default) and "resolve" plus "shade" when CLSHADE_CL_SPLIT_PHASES splits them; the reference one
// "render" for everything.
using PhaseTimes = std::map<std::string, double>;

// The order reports list phases in (Server-Timing, the CLI): pipeline order, the request's own
// phases around the backend's; names not listed follow in name order.
inline constexpr const char* kPhaseOrder[] = {"parse",  "prepare", "upload",        "frame_alloc", "transform",
                                              "setup",  "bin",     "raster",        "resolve",     "shade",
                                              "resolve+shade",     "render",        "readback",    "encode"};

// Takes one finished frame of a render_each call: its camera index and the frame (the callee's
// to keep, encode or recycle). May throw to stop the render (the exception leaves render_each).
using FrameSink = std::function<void(std::size_t camera, Frame&& frame)>;

class Renderer {
 public:
  virtual ~Renderer() = default;
  virtual std::string backend_name() const = 0;  // "reference" or "opencl"
  virtual std::string device_name() const = 0;   // "cpu (reference)" or the OpenCL device
  // Renders every camera of `scene` (meshes resolved). Writes the backend and device into each
  // Frame's attributes. `times` (optional) receives the phase timings.
  virtual std::vector<Frame> render(const Scene& scene, PhaseTimes* times = nullptr) = 0;
  // The same frames as render(), handed to `sink` one at a time in camera order as each is done,
  // so that a caller may encode frame i while frame i + 1 renders (render/batch_exr.h). The
  // default renders everything first; both backends override it to hand frames over as they finish.
  virtual void render_each(const Scene& scene, const FrameSink& sink, PhaseTimes* times = nullptr) {
    std::vector<Frame> frames = render(scene, times);
    for (std::size_t i = 0; i < frames.size(); ++i) sink(i, std::move(frames[i]));
  }
  // Shades `gbuffer` once per setup of `setups` (each of the G-buffer's size; no geometry: object id
  // k uses setups[i].objects[k].material), the G-buffer handed to the device once for all of them
  // (and not again by the next call when gbuffer.key names the G-buffer still on the device).
  // Same rules as ref::shade_gbuffer (the twin both backends are compared against); the caller has
  // checked ids and planes (relight() does), a violation is std::invalid_argument.
  virtual std::vector<Frame> shade_gbuffer(const GBuffer& gbuffer, const std::vector<FrameSetup>& setups,
                                           const Outputs& outputs, PhaseTimes* times = nullptr) = 0;
  // The same frames as shade_gbuffer(), handed to `sink` one at a time in setup order (its first
  // argument is the setup's index), so that a caller may encode rig i while rig i + 1 shades and
  // hold only the frames in flight (render/relight.h relight_batch_exr). The default shades every
  // setup first; the OpenCL backend hands each frame over as soon as it is read back. `ids`, when
  // given, is gbuffer_ids of these planes (the caller scanned them: relight()'s GBufferFacts), so
  // the backend does not scan them again.
  virtual void shade_gbuffer_each(const GBuffer& gbuffer, const std::vector<FrameSetup>& setups,
                                  const Outputs& outputs, const FrameSink& sink, PhaseTimes* times = nullptr,
                                  const GBufferIds* ids = nullptr) {
    (void)ids;
    std::vector<Frame> frames = shade_gbuffer(gbuffer, setups, outputs, times);
    for (std::size_t i = 0; i < frames.size(); ++i) sink(i, std::move(frames[i]));
  }
  // Hands back frames the caller is done with (after encoding), so that a later render may reuse
  // their memory; the backend keeps at most `keep_bytes` of plane capacity and frees the rest.
  // The default keeps nothing. Backends allow it from another thread while render_each runs (the
  // pipeline's encoder hands frames back that way).
  virtual void recycle(std::vector<Frame>&& frames, std::size_t keep_bytes) {
    (void)keep_bytes;
    frames.clear();
  }
};

std::unique_ptr<Renderer> make_reference_renderer();

}  // namespace clshade
