// Choosing a renderer by name: the one home of "auto | reference | opencl" for the CLI and the
// server's workers. The only place outside render/cl/ that knows the OpenCL backend exists.
#pragma once
#include <functional>
#include <memory>
#include <string>

#include "render/renderer.h"

namespace clshade {

struct BackendChoice {
  std::string backend = "auto";  // auto (OpenCL when a device exists, else the reference) | reference | opencl
  std::string cl_device;         // OpenCL device: index or name substring (empty: the default)
  bool verbose = false;          // OpenCL: print the device line (also CLSHADE_CL_VERBOSE)
  // Told when "auto" falls back to the reference (no device, or a build without OpenCL).
  std::function<void(const std::string&)> warn;
};

// Throws std::invalid_argument for a backend name outside the list, std::runtime_error (with a
// message for the user) when the OpenCL backend is asked for and cannot start.
std::unique_ptr<Renderer> make_renderer(const BackendChoice& choice);

}  // namespace clshade
