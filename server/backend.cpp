// make_backend: the only server file that knows the OpenCL backend exists (CLSHADE_HAVE_CL).
#include "server/backend.h"

#include <stdexcept>

#if defined(CLSHADE_HAVE_CL)
#include "render/cl/cl_renderer.h"
#endif

namespace clshade::server {

std::unique_ptr<Renderer> make_backend(const std::string& backend, const std::string& cl_device) {
  if (backend == "reference") return make_reference_renderer();
#if defined(CLSHADE_HAVE_CL)
  if (backend == "opencl" || (backend == "auto" && opencl_available())) {
    ClOptions options = cl_options_from_env();  // development switches (CLSHADE_CL_*)
    options.device = cl_device;
    return make_opencl_renderer(options);
  }
  if (backend == "auto") return make_reference_renderer();
#else
  (void)cl_device;
  if (backend == "auto") return make_reference_renderer();
  if (backend == "opencl") throw std::runtime_error("this build has no OpenCL backend (--backend reference)");
#endif
  throw std::runtime_error("unknown backend \"" + backend + "\"");
}

}  // namespace clshade::server
