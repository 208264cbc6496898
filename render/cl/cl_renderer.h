// The OpenCL backend: device discovery and choice, and the Renderer that runs docs/recipe.md in
// kernels/*.cl (vertex -> clip -> setup -> bin -> raster -> resolve -> shade on the device).
// This header does not include opencl.hpp; only render/cl_*.cpp do.
#pragma once
#include <cstddef>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "render/renderer.h"

namespace clshade {

// Any OpenCL failure: no device, a bad device choice, a kernel build error (with kernel file, build
// options and every device's log), an API error (with the call and the error code).
class ClError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct ClOptions {
  // "" = first GPU, else the first device; otherwise "P:D" (platform:device indices as
  // list_opencl_devices prints them) or a case-insensitive substring of the device name. A choice
  // that matches nothing is an error. (CLSHADE_CL_DEVICE is read by the caller, not here.)
  std::string device;
  bool verbose = false;         // print the device choice, build and warm-up times to stderr
  bool check_canaries = false;  // tests: after every launch, verify the canary padding of every buffer
};

// Builds every program, warms every kernel at its production local size; throws ClError.
std::unique_ptr<Renderer> make_opencl_renderer(const ClOptions& options);

// "P:D name (platform)" for every device of every platform; empty when there is none.
std::vector<std::string> list_opencl_devices();

// True when at least one platform with at least one device exists (never throws).
bool opencl_available();

// Figures of an OpenCL renderer (dynamic_cast a Renderer from make_opencl_renderer).
class ClRendererInfo {
 public:
  virtual ~ClRendererInfo() = default;
  // Device bytes allocated by all buffers (grow-only and reused, so also this renderer's peak).
  virtual std::size_t device_bytes() const = 0;
  // Launches whose canaries were checked (0 unless ClOptions::check_canaries).
  virtual std::size_t canary_checks() const = 0;
};

}  // namespace clshade
