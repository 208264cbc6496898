// Readback of a band's tile-major planes into a Frame's row-major planes. On a CPU device the band
// buffers are host-mapped and host threads de-tile them while copying (flush); elsewhere the
// pack_planes kernel de-tiles on the device into a staging buffer that is read back. Internal header.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

#include "render/cl/commands.h"
#include "render/cl/layouts.h"
#include "render/cl/passes.h"

namespace clshade {

// Which rows of which planes go where: planes [first_plane, first_plane + planes) of a band buffer
// (elements of elem_bytes: 4, or 2 for packed half colour), image rows [y0, y0 + rows) of the band
// starting at tile row band_ty0, into the Frame planes at `host` (plane k at k * width * height).
struct PlaneCopy {
  int first_plane = 0, planes = 0;
  std::size_t elem_bytes = 4, plane_stride = 0;
  int tiles_x = 0, width = 0, height = 0, band_ty0 = 0, y0 = 0, rows = 0;
  void* host = nullptr;
};

// Copies tasks [lo, hi) of `c` (task k = one (plane, image row)) from the tile-major band planes at
// `band` to c.host. Host code only: what the host threads of Readback::flush run.
void copy_plane_rows(const PlaneCopy& c, const std::uint8_t* band, std::size_t lo, std::size_t hi);

class Readback {
 public:
  Readback(ClCommands& commands, BufferArena& arena, ClPasses& passes)
      : commands_(commands), arena_(arena), passes_(passes) {}
  // Queues (host-mapped) or enqueues (device packing) the copy `c` out of band buffer `b`.
  void read_planes(DeviceBuffer& b, const PlaneCopy& c);
  // Finishes the queue and runs the queued host copies on up to kCopyThreads threads ("readback").
  // The next band reuses the planes: call it before the next band's kernels.
  void flush();
  void clear() { copies_.clear(); }

  // A frame's readback overlapped with the next frame's kernels (host-mapped buffers, one band):
  // map() queues non-blocking maps of `buffers` behind the commands queued so far; copy() waits
  // for them, runs the copies (copy k reads buffer `from` k) on up to kCopyThreads host threads and
  // queues the unmaps. The buffers must not be written by a command queued before those unmaps.
  struct Mapped {
    std::vector<cl::Buffer> buffers;
    std::vector<const std::uint8_t*> data;
    std::vector<cl::Event> ready;
  };
  struct MappedCopy {
    std::size_t from;  // index into Mapped::buffers
    PlaneCopy copy;
  };
  Mapped map(const std::vector<const DeviceBuffer*>& buffers);
  void copy(Mapped& m, const std::vector<MappedCopy>& copies);
  void unmap(Mapped& m);  // what copy() does last, alone (a render that failed before its copy)

 private:
  struct Queued {
    DeviceBuffer* buffer;
    PlaneCopy copy;
  };
  ClCommands& commands_;
  BufferArena& arena_;
  ClPasses& passes_;
  std::vector<Queued> copies_;
};

}  // namespace clshade
