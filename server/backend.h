// Creates the renderer a worker uses (reference or OpenCL). Called in worker processes only, after
// exec: the server process itself never touches OpenCL.
#pragma once
#include <memory>
#include <string>

#include "render/renderer.h"

namespace clshade::server {

// backend: "auto" (OpenCL when available, else the reference), "reference" or "opencl".
// Throws std::runtime_error with a message for the operator (e.g. OpenCL not built or no device).
std::unique_ptr<Renderer> make_backend(const std::string& backend, const std::string& cl_device);

}  // namespace clshade::server
