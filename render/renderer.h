// The backend interface: a scene (meshes resolved) in, one Frame per camera out.
// Backends: the CPU reference (ref_renderer.h) and the OpenCL pipeline (cl_renderer.h).
#pragma once
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "render/image/frame.h"
#include "render/scene/scene.h"

namespace clshade {

// Milliseconds per phase ("upload", "transform", "setup", "raster", "resolve", "shade",
// "readback"), summed over the frames of one render call.
using PhaseTimes = std::map<std::string, double>;

class Renderer {
 public:
  virtual ~Renderer() = default;
  virtual std::string backend_name() const = 0;  // "reference" or "opencl"
  virtual std::string device_name() const = 0;   // "cpu (reference)" or the OpenCL device
  // Renders every camera of `scene` (meshes resolved). Writes the backend and device into each
  // Frame's attributes. `times` (optional) receives the phase timings.
  virtual std::vector<Frame> render(const Scene& scene, PhaseTimes* times = nullptr) = 0;
};

std::unique_ptr<Renderer> make_reference_renderer();

}  // namespace clshade
