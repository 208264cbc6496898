// Commands on the renderer's in-order queue, each attributed to a phase for PhaseTimes: kernel
// launches (canaries checked after each when ClOptions::check_canaries), non-blocking parameter
// writes, fills and small blocking reads; host-side phase times. Internal header.
#pragma once
#include <array>
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "render/cl/buffers.h"
#include "render/renderer.h"

namespace clshade {

class ClCommands {
 public:
  ClCommands(ClContext& ctx, BufferArena& arena, bool check_canaries, bool profile_cpu)
      : ctx_(ctx), arena_(arena), check_canaries_(check_canaries), profile_cpu_(profile_cpu) {}

  // Enqueues kernel `kernel` over global/local with `args` bound in order.
  template <typename... Args>
  void launch(const char* kernel, const char* phase, cl::NDRange global, cl::NDRange local, const Args&... args) {
    cl::Kernel& k = ctx_.kernel(kernel);
    cl_uint i = 0;
    (k.setArg(i++, args), ...);
    enqueue(k, kernel, phase, global, local);
  }
  // Non-blocking: the bytes go through a staging copy that lives until clear() (after the queue has
  // drained). A blocking write cost a host round trip to the PoCL worker each, four or five per
  // frame: ~4% of a 512x512 turntable frame.
  void write(DeviceBuffer& b, const void* data, std::size_t bytes, const char* phase);
  // Non-blocking write of caller-owned bytes that stay valid until the queue drains.
  void write_owned(DeviceBuffer& b, std::size_t offset, const void* data, std::size_t bytes, const char* phase);
  void fill_zero(DeviceBuffer& b, std::size_t bytes, const char* phase);
  // Blocking read of the first N uint32 of `b`.
  template <std::size_t N>
  std::array<std::uint32_t, N> read_words(DeviceBuffer& b, const char* phase) {
    std::array<std::uint32_t, N> c{};
    read(b, c.data(), sizeof(c), phase);
    return c;
  }
  // Records an event for `phase` (a command the caller enqueued itself).
  void record(const char* phase, const cl::Event& ev) { events_.emplace_back(phase, ev); }
  void add_host_ms(const std::string& phase, double ms) { host_ms_[phase] += ms; }

  cl::CommandQueue& queue() { return ctx_.queue(); }
  std::size_t canary_checks() const { return canary_checks_; }
  // Adds every recorded command's device time and the host phase times to `times` (queue drained).
  void collect(PhaseTimes& times) const;
  // Forgets recorded events, host times and staging copies (call after the queue has drained).
  void clear();

 private:
  void enqueue(cl::Kernel& k, const char* kernel, const char* phase, const cl::NDRange& global,
               const cl::NDRange& local);
  void read(DeviceBuffer& b, void* out, std::size_t bytes, const char* phase);

  ClContext& ctx_;
  BufferArena& arena_;
  bool check_canaries_, profile_cpu_;
  std::size_t canary_checks_ = 0;
  std::vector<std::pair<const char*, cl::Event>> events_;
  std::vector<std::vector<std::uint8_t>> staging_;  // write()'s copies, until clear()
  std::map<std::string, double> host_ms_;
};

}  // namespace clshade
