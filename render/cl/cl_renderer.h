// The OpenCL backend: device discovery and choice, and the Renderer that runs docs/recipe.md in
// kernels/*.cl (vertex -> clip -> setup -> bin -> raster -> resolve -> shade on the device).
// This header does not include opencl.hpp; only render/cl/*.cpp do.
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

// How an OpenCL renderer runs. The development switches below are plain fields; the environment
// (CLSHADE_CL_*, CLSHADE_KERNEL_DIR) is read in one place only, cl_options_from_env(), which the
// front ends (CLI, server worker, benchmarks) call. make_opencl_renderer reads no environment.
enum class ClResolve { by_winner_count, by_record, by_pixel };

struct ClOptions {
  // "" = first GPU, else the first device; otherwise "P:D" (platform:device indices as
  // list_opencl_devices prints them) or a case-insensitive substring of the device name. A choice
  // that matches nothing is an error. (CLSHADE_CL_DEVICE is read by the caller, not here.)
  std::string device;
  bool verbose = false;         // print the device choice, build and warm-up times, per-call frame figures
  bool check_canaries = false;  // tests: after every launch, verify the canary padding of every buffer
  // Development switches (docs/opencl.md).
  bool split_phases = false;  // resolve and shade as separate kernels through a global G-buffer
  bool profile_cpu = false;   // finish after every launch; PhaseTimes gets "cpu:<phase>" process CPU ms
  ClResolve resolve = ClResolve::by_winner_count;  // force one resolve strategy (tests)
  bool no_host_ptr = false;   // driver buffers + device packing (the GPU path) on a CPU device too
  // A batch renders, reads back and hands over frame by frame, with one set of band planes, instead
  // of reading frame i back while frame i + 1 renders (render_each): for measuring the two.
  bool serial_readback = false;
  std::size_t band_pixels = 0;  // pixels per band of the G-buffer and output planes; 0: 4 Mi
  std::string kernel_dir;       // load <dir>/*.cl instead of the embedded kernels
  // Program binaries of earlier starts (CL_PROGRAM_BINARIES), keyed by source, build options and
  // device/driver versions; "" = off (the default here; the CLI and the server turn it on). A missing, stale or damaged file falls back to building from
  // source and is rewritten (temporary file + rename). docs/opencl.md, "Device choice and start-up".
  std::string binary_cache_dir;
  // Build the programs a plain render does not launch (kernels/shade.cl: gouraud vertex shading,
  // samples, the split path, relighting) when first used instead of at start-up, unwarmed: the
  // CLI's one render skips their build (35-40 ms here). Long-lived workers build everything.
  bool defer_programs = false;
};

// `base` with the switches the environment sets: CLSHADE_CL_VERBOSE, _SPLIT_PHASES, _PROFILE_CPU,
// _NO_HOST_PTR, _SERIAL_READBACK (0 or 1), CLSHADE_CL_RESOLVE (record | pixel | auto), CLSHADE_CL_BAND_PIXELS (a
// positive integer), CLSHADE_KERNEL_DIR, CLSHADE_CL_BINARY_CACHE (a directory, or "off" / "0":
// no cache). Unset variables keep base's values; a malformed value is a ClError naming the
// variable. Needs no device.
ClOptions cl_options_from_env(ClOptions base = {});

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
  // Programs this renderer's start loaded from ClOptions::binary_cache_dir (0 when off or cold).
  virtual int programs_from_binary_cache() const = 0;
  // Texel bytes this renderer has uploaded (textures already resident from the last call are not).
  virtual std::size_t texture_bytes_uploaded() const = 0;
  // The device compiler's warning lines from the build logs of the programs built from source so far
  // (none from binaries): kernels/*.cl are kept warning-free, and a test holds them to it.
  virtual std::vector<std::string> kernel_build_warnings() const = 0;
};

}  // namespace clshade
