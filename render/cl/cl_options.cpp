// cl_options_from_env: the one place that reads the OpenCL backend's environment switches
// (docs/opencl.md, "Development switches"). No OpenCL calls: tests/cl/cl_options_test.cpp runs it
// without a device.
#include <cerrno>
#include <cstdlib>
#include <string>

#include "render/cl/cl_renderer.h"

namespace clshade {
namespace {

// The value of `name`, or nullptr when it is unset.
const char* env(const char* name) { return std::getenv(name); }

void read_flag(const char* name, bool& out) {
  const char* v = env(name);
  if (!v) return;
  const std::string s = v;
  if (s == "1") out = true;
  else if (s == "0" || s.empty()) out = false;
  else throw ClError(std::string("clshade: ") + name + "=" + s + ": must be 0 or 1");
}

}  // namespace

ClOptions cl_options_from_env(ClOptions o) {
  read_flag("CLSHADE_CL_VERBOSE", o.verbose);
  read_flag("CLSHADE_CL_SPLIT_PHASES", o.split_phases);
  read_flag("CLSHADE_CL_PROFILE_CPU", o.profile_cpu);
  read_flag("CLSHADE_CL_NO_HOST_PTR", o.no_host_ptr);
  read_flag("CLSHADE_CL_SERIAL_READBACK", o.serial_readback);
  if (const char* v = env("CLSHADE_CL_RESOLVE")) {
    const std::string s = v;
    if (s == "record") o.resolve = ClResolve::by_record;
    else if (s == "pixel") o.resolve = ClResolve::by_pixel;
    else if (s == "auto" || s.empty()) o.resolve = ClResolve::by_winner_count;
    else throw ClError("clshade: CLSHADE_CL_RESOLVE=" + s + ": must be record, pixel or auto");
  }
  if (const char* v = env("CLSHADE_CL_BAND_PIXELS"); v && *v) {
    char* end = nullptr;
    errno = 0;
    const unsigned long long n = std::strtoull(v, &end, 10);
    if (*end != '\0' || errno != 0 || n == 0 || v[0] == '-')
      throw ClError(std::string("clshade: CLSHADE_CL_BAND_PIXELS=") + v + ": must be a positive integer");
    o.band_pixels = static_cast<std::size_t>(n);
  }
  if (const char* v = env("CLSHADE_KERNEL_DIR"); v && *v) o.kernel_dir = v;
  if (const char* v = env("CLSHADE_CL_BINARY_CACHE"); v && *v) {  // a folder, or off (empty: the default)
    const std::string s = v;
    o.binary_cache_dir = (s == "off" || s == "0") ? std::string() : s;
  }
  return o;
}

}  // namespace clshade
