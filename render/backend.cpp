#include "render/backend.h"

#include <cstdlib>
#include <stdexcept>

#include "render/cl/cl_renderer.h"

namespace clshade {

std::string user_binary_cache_dir() {
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x == '/') return std::string(x) + "/clshade/cl-binaries";
  if (const char* h = std::getenv("HOME"); h && *h) return std::string(h) + "/.cache/clshade/cl-binaries";
  return "";
}

std::unique_ptr<Renderer> make_renderer(const BackendChoice& c) {
  if (c.backend == "reference") return make_reference_renderer();
  if (c.backend != "opencl" && c.backend != "auto")
    throw std::invalid_argument("backend must be auto, reference or opencl (got \"" + c.backend + "\")");
  if (c.backend == "auto" && !opencl_available()) {
    if (c.warn) c.warn("no OpenCL device found; using the CPU reference renderer");
    return make_reference_renderer();
  }
  ClOptions base;
  base.binary_cache_dir = c.binary_cache_default;
  ClOptions options = cl_options_from_env(base);  // development switches (CLSHADE_CL_*)
  if (c.binary_cache) options.binary_cache_dir = *c.binary_cache;
  options.device = c.cl_device;
  options.defer_programs = c.defer_programs;
  options.verbose = options.verbose || c.verbose;
  return make_opencl_renderer(options);
}

}  // namespace clshade
