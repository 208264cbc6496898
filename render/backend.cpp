#include "render/backend.h"

#include <stdexcept>

#include "render/cl/cl_renderer.h"

namespace clshade {

std::unique_ptr<Renderer> make_renderer(const BackendChoice& c) {
  if (c.backend == "reference") return make_reference_renderer();
  if (c.backend != "opencl" && c.backend != "auto")
    throw std::invalid_argument("backend must be auto, reference or opencl (got \"" + c.backend + "\")");
  if (c.backend == "auto" && !opencl_available()) {
    if (c.warn) c.warn("no OpenCL device found; using the CPU reference renderer");
    return make_reference_renderer();
  }
  ClOptions options = cl_options_from_env();  // development switches (CLSHADE_CL_*)
  options.device = c.cl_device;
  options.verbose = options.verbose || c.verbose;
  return make_opencl_renderer(options);
}

}  // namespace clshade
