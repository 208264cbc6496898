// Phase-attributed commands on the renderer's queue (render/cl/commands.h).
#include "render/cl/commands.h"

#include "render/cpu_time.h"

namespace clshade {

void ClCommands::enqueue(cl::Kernel& k, const char* kernel, const char* phase, const cl::NDRange& global,
                         const cl::NDRange& local) {
  cl::Event ev;
  const double c0 = profile_cpu_ ? process_cpu_ms() : 0.0;
  ctx_.queue().enqueueNDRangeKernel(k, cl::NullRange, global, local, nullptr, &ev);
  events_.emplace_back(phase, ev);
  if (profile_cpu_) {
    ctx_.queue().finish();
    host_ms_[std::string("cpu:") + phase] += process_cpu_ms() - c0;
  }
  if (check_canaries_) {
    arena_.check_canaries(std::string("kernel ") + kernel);
    ++canary_checks_;
  }
}

void ClCommands::write(DeviceBuffer& b, const void* data, std::size_t bytes, const char* phase) {
  if (bytes == 0) return;
  arena_.ensure(b, bytes);
  const auto* p = static_cast<const std::uint8_t*>(data);
  staging_.emplace_back(p, p + bytes);
  write_owned(b, 0, staging_.back().data(), bytes, phase);
}

void ClCommands::write_owned(DeviceBuffer& b, std::size_t offset, const void* data, std::size_t bytes,
                             const char* phase) {
  if (bytes == 0) return;
  cl::Event ev;
  ctx_.queue().enqueueWriteBuffer(b.buffer, CL_FALSE, offset, bytes, data, nullptr, &ev);
  events_.emplace_back(phase, ev);
}

void ClCommands::fill_zero(DeviceBuffer& b, std::size_t bytes, const char* phase) {
  if (bytes == 0) return;
  cl::Event ev;
  ctx_.queue().enqueueFillBuffer(b.buffer, cl_uint(0), 0, bytes, nullptr, &ev);
  events_.emplace_back(phase, ev);
}

void ClCommands::read(DeviceBuffer& b, void* out, std::size_t bytes, const char* phase) {
  cl::Event ev;
  ctx_.queue().enqueueReadBuffer(b.buffer, CL_TRUE, 0, bytes, out, nullptr, &ev);
  events_.emplace_back(phase, ev);
}

void ClCommands::collect(PhaseTimes& times) const {
  for (const auto& [phase, ev] : events_) {
    const cl_ulong a = ev.getProfilingInfo<CL_PROFILING_COMMAND_START>();
    const cl_ulong b = ev.getProfilingInfo<CL_PROFILING_COMMAND_END>();
    times[phase] += b > a ? double(b - a) * 1e-6 : 0.0;
  }
  for (const auto& [phase, ms] : host_ms_) times[phase] += ms;
}

void ClCommands::clear() {
  events_.clear();
  staging_.clear();
  host_ms_.clear();
}

}  // namespace clshade
