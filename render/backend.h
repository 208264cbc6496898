// Choosing a renderer by name: the one home of "auto | reference | opencl" for the CLI and the
// server's workers. The only place outside render/cl/ that knows the OpenCL backend exists.
#pragma once
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "render/renderer.h"

namespace clshade {

struct BackendChoice {
  std::string backend = "auto";  // auto (OpenCL when a device exists, else the reference) | reference | opencl
  std::string cl_device;         // OpenCL device: index or name substring (empty: the default)
  bool verbose = false;          // OpenCL: print the device line (also CLSHADE_CL_VERBOSE)
  // OpenCL program-binary cache folder (docs/opencl.md, "Device choice and start-up"); "" = off.
  // A front end's flag sets `binary_cache` and wins; otherwise CLSHADE_CL_BINARY_CACHE (a folder,
  // or off), otherwise `binary_cache_default` (the CLI: user_binary_cache_dir()).
  std::optional<std::string> binary_cache;
  std::string binary_cache_default;
  bool defer_programs = false;  // OpenCL: build rarely used programs on first use (ClOptions)
  // Told when "auto" falls back to the reference (no device, or a build without OpenCL).
  std::function<void(const std::string&)> warn;
};

// The per-user program-binary cache: $XDG_CACHE_HOME/clshade/cl-binaries, else
// $HOME/.cache/clshade/cl-binaries; "" (off) when neither variable is set.
std::string user_binary_cache_dir();

// Throws std::invalid_argument for a backend name outside the list, std::runtime_error (with a
// message for the user) when the OpenCL backend is asked for and cannot start.
std::unique_ptr<Renderer> make_renderer(const BackendChoice& choice);

}  // namespace clshade
