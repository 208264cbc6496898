// OpenCL set-up shared by the backend: device enumeration and choice, the context and in-order queue,
// and the programs built from kernels/*.cl (embedded, or from ClOptions::kernel_dir). Internal header:
// with buffers.h, commands.h, passes.h and readback.h the only headers that include opencl.hpp.
#pragma once
#include <CL/opencl.hpp>

#include <map>
#include <string>
#include <vector>

#include "render/cl/cl_renderer.h"

namespace clshade {

struct ClDevice {
  cl::Device device;
  int platform_index = 0, device_index = 0;
  std::string name, platform_name;
  bool is_gpu = false, is_cpu = false;
};

// Every device of every platform, in index order (empty when none; never throws).
std::vector<ClDevice> enumerate_cl_devices();

// Picks the device for `spec` (see ClOptions::device); throws ClError listing the devices otherwise.
ClDevice choose_cl_device(const std::string& spec);

// "OpenCL error <code> (<name>) in <call>".
std::string cl_error_message(const cl::Error& e);

class ClContext {
 public:
  // Chooses the device, creates context and queue (profiling on) and builds every program.
  explicit ClContext(const ClOptions& options);

  const ClDevice& device() const { return device_; }
  cl::Context& context() { return context_; }
  cl::CommandQueue& queue() { return queue_; }
  // A kernel object by name (one per kernel, created at start-up, or when its program was deferred
  // by ClOptions::defer_programs, here on first use); throws ClError if unknown. One thread at a time.
  cl::Kernel& kernel(const std::string& name);
  // Whether `name`'s program is built (false for a deferred program not used yet).
  bool has_kernel(const std::string& name) const;
  const std::string& build_options() const { return build_options_; }
  double build_ms() const { return build_ms_; }
  int programs_from_binary_cache() const { return from_cache_; }  // of the programs built so far
  // "kernels/<file>: <line>" for each line of a source build's log that says "warning:".
  const std::vector<std::string>& build_warnings() const { return warnings_; }

 private:
  void build_program(std::size_t i);  // kPrograms[i] (context.cpp) into programs_[i] and kernels_

  ClOptions options_;
  std::string common_;  // kernels/common.cl
  ClDevice device_;
  cl::Context context_;
  cl::CommandQueue queue_;
  std::vector<cl::Program> programs_;
  std::map<std::string, cl::Kernel> kernels_;
  std::string build_options_;
  double build_ms_ = 0;
  int from_cache_ = 0;
  std::vector<std::string> warnings_;
};

}  // namespace clshade
