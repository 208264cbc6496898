// cl_options_from_env (render/cl/cl_options.cpp), the one reader of the OpenCL backend's environment
// switches, without a device: each variable, unset variables keeping the caller's values, and
// malformed values as errors that name the variable.
#include <gtest/gtest.h>

#include <cstdlib>
#include <initializer_list>
#include <string>
#include <utility>

#include "render/cl/cl_renderer.h"

namespace clshade {
namespace {

constexpr const char* kVars[] = {"CLSHADE_CL_VERBOSE",     "CLSHADE_CL_SPLIT_PHASES", "CLSHADE_CL_PROFILE_CPU",
                                 "CLSHADE_CL_NO_HOST_PTR", "CLSHADE_CL_RESOLVE",      "CLSHADE_CL_BAND_PIXELS",
                                 "CLSHADE_KERNEL_DIR",     "CLSHADE_CL_BINARY_CACHE", "CLSHADE_CL_SERIAL_READBACK"};

// Sets `env` (every other switch unset) for the lifetime of the guard.
class EnvGuard {
 public:
  explicit EnvGuard(std::initializer_list<std::pair<const char*, const char*>> env) {
    for (const char* v : kVars) unsetenv(v);
    for (const auto& [name, value] : env) setenv(name, value, 1);
  }
  ~EnvGuard() {
    for (const char* v : kVars) unsetenv(v);
  }
};

TEST(ClOptionsFromEnv, UnsetKeepsTheCallersValues) {
  EnvGuard g({});
  ClOptions base;
  base.device = "1:0";
  base.verbose = true;
  base.band_pixels = 77;
  base.resolve = ClResolve::by_pixel;
  const ClOptions o = cl_options_from_env(base);
  EXPECT_EQ(o.device, "1:0");
  EXPECT_TRUE(o.verbose);
  EXPECT_EQ(o.band_pixels, 77u);
  EXPECT_EQ(o.resolve, ClResolve::by_pixel);
  EXPECT_FALSE(o.split_phases);
  EXPECT_TRUE(o.kernel_dir.empty());
}

// The front ends put their default folder (the CLI's per-user one, the server's in its store) in
// base; the variable names another folder or turns the cache off.
TEST(ClOptionsFromEnv, BinaryCacheFolderOrOff) {
  ClOptions base;
  base.binary_cache_dir = "/home/u/.cache/clshade/cl-binaries";
  {
    EnvGuard g({});
    EXPECT_EQ(cl_options_from_env(base).binary_cache_dir, base.binary_cache_dir);
  }
  {
    EnvGuard g({{"CLSHADE_CL_BINARY_CACHE", "/var/cache/clshade/cl-binaries"}});
    EXPECT_EQ(cl_options_from_env(base).binary_cache_dir, "/var/cache/clshade/cl-binaries");
  }
  for (const char* off : {"off", "0"}) {
    EnvGuard g({{"CLSHADE_CL_BINARY_CACHE", off}});
    EXPECT_EQ(cl_options_from_env(base).binary_cache_dir, "") << "CLSHADE_CL_BINARY_CACHE=" << off;
  }
  {
    EnvGuard g({{"CLSHADE_CL_BINARY_CACHE", ""}});  // empty, as for every text switch: the default
    EXPECT_EQ(cl_options_from_env(base).binary_cache_dir, base.binary_cache_dir);
  }
}

TEST(ClOptionsFromEnv, EverySwitch) {
  EnvGuard g({{"CLSHADE_CL_VERBOSE", "1"},
              {"CLSHADE_CL_SPLIT_PHASES", "1"},
              {"CLSHADE_CL_PROFILE_CPU", "1"},
              {"CLSHADE_CL_NO_HOST_PTR", "1"},
              {"CLSHADE_CL_SERIAL_READBACK", "1"},
              {"CLSHADE_CL_RESOLVE", "record"},
              {"CLSHADE_CL_BAND_PIXELS", "2048"},
              {"CLSHADE_KERNEL_DIR", "/tmp/k"}});
  const ClOptions o = cl_options_from_env();
  EXPECT_TRUE(o.verbose);
  EXPECT_TRUE(o.split_phases);
  EXPECT_TRUE(o.profile_cpu);
  EXPECT_TRUE(o.no_host_ptr);
  EXPECT_TRUE(o.serial_readback);
  EXPECT_EQ(o.resolve, ClResolve::by_record);
  EXPECT_EQ(o.band_pixels, 2048u);
  EXPECT_EQ(o.kernel_dir, "/tmp/k");
  EXPECT_FALSE(o.check_canaries) << "not a switch of the environment";
}

TEST(ClOptionsFromEnv, ZeroAndAutoTurnSwitchesOff) {
  EnvGuard g({{"CLSHADE_CL_VERBOSE", "0"}, {"CLSHADE_CL_NO_HOST_PTR", "0"}, {"CLSHADE_CL_RESOLVE", "auto"}});
  ClOptions base;
  base.verbose = base.no_host_ptr = true;
  base.resolve = ClResolve::by_pixel;
  const ClOptions o = cl_options_from_env(base);
  EXPECT_FALSE(o.verbose);
  EXPECT_FALSE(o.no_host_ptr);
  EXPECT_EQ(o.resolve, ClResolve::by_winner_count);
}

TEST(ClOptionsFromEnv, MalformedValuesNameTheVariable) {
  for (const auto& [name, value] : std::initializer_list<std::pair<const char*, const char*>>{
           {"CLSHADE_CL_VERBOSE", "yes"},
           {"CLSHADE_CL_RESOLVE", "tile"},
           {"CLSHADE_CL_BAND_PIXELS", "0"},
           {"CLSHADE_CL_BAND_PIXELS", "-5"},
           {"CLSHADE_CL_BAND_PIXELS", "12x"},
           {"CLSHADE_CL_BAND_PIXELS", "99999999999999999999999"}}) {
    EnvGuard g({{name, value}});
    try {
      cl_options_from_env();
      ADD_FAILURE() << name << "=" << value << " must be refused";
    } catch (const ClError& e) {
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(value), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace clshade
