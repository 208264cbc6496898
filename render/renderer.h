// The backend interface: a scene (meshes resolved) in, one Frame per camera out.
// Backends: the CPU reference (ref_renderer.h) and the OpenCL pipeline (cl_renderer.h).
#pragma once
#include <cstddef>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "render/image/frame.h"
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

class Renderer {
 public:
  virtual ~Renderer() = default;
  virtual std::string backend_name() const = 0;  // "reference" or "opencl"
  virtual std::string device_name() const = 0;   // "cpu (reference)" or the OpenCL device
  // Renders every camera of `scene` (meshes resolved). Writes the backend and device into each
  // Frame's attributes. `times` (optional) receives the phase timings.
  virtual std::vector<Frame> render(const Scene& scene, PhaseTimes* times = nullptr) = 0;
  // Hands back frames the caller is done with (after encoding), so that a later render may reuse
  // their memory; the backend keeps at most `keep_bytes` of plane capacity and frees the rest.
  // The default keeps nothing.
  virtual void recycle(std::vector<Frame>&& frames, std::size_t keep_bytes) {
    (void)keep_bytes;
    frames.clear();
  }
};

std::unique_ptr<Renderer> make_reference_renderer();

}  // namespace clshade
