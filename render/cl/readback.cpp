// Readback of band planes into the Frame (render/cl/readback.h).
#include "render/cl/readback.h"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <map>

#include "render/bands.h"

namespace clshade {
namespace {

using namespace cl_layout;

constexpr std::size_t kCopyThreads = 2;  // host threads copying a readback (the target has 2 cores)
}  // namespace

void copy_plane_rows(const PlaneCopy& c, const std::uint8_t* band, std::size_t lo, std::size_t hi) {
  const std::size_t eb = c.elem_bytes;
  for (std::size_t k = lo; k < hi; ++k) {
    const std::size_t pl = k / std::size_t(c.rows);
    const int y = c.y0 + int(k % std::size_t(c.rows));
    // The row's TILE-wide pieces, one per tile of the band's tile row y / TILE.
    const std::uint8_t* src = band + ((std::size_t(c.first_plane) + pl) * c.plane_stride +
                                      std::size_t((y / kTile - c.band_ty0) * c.tiles_x) * kTile * kTile +
                                      std::size_t(y % kTile) * kTile) * eb;
    std::uint8_t* dst = static_cast<std::uint8_t*>(c.host) +
                        (pl * std::size_t(c.width) * std::size_t(c.height) + std::size_t(y) * std::size_t(c.width)) * eb;
    const int full = c.width / kTile;  // whole tile rows: fixed-size copies the compiler inlines
    if (eb == 4)
      for (int tx = 0; tx < full; ++tx, src += kTile * kTile * 4) std::memcpy(dst + tx * kTile * 4, src, kTile * 4);
    else
      for (int tx = 0; tx < full; ++tx, src += kTile * kTile * 2) std::memcpy(dst + tx * kTile * 2, src, kTile * 2);
    if (full < c.tiles_x) std::memcpy(dst + full * kTile * eb, src, std::size_t(c.width - full * kTile) * eb);
  }
}

void Readback::read_planes(DeviceBuffer& b, const PlaneCopy& c) {
  if (c.rows <= 0) return;
  if (b.host.data()) {  // host-mapped (CPU device): de-tiled by host threads in flush
    copies_.push_back({&b, c});
    return;
  }
  // Otherwise pack on the device into [plane][row][width] and read each plane's rows at once.
  const std::size_t row_bytes = std::size_t(c.width) * c.elem_bytes;
  arena_.ensure(arena_.staging, std::size_t(c.planes) * std::size_t(c.rows) * row_bytes);
  passes_.pack_planes(b, c.elem_bytes, c.first_plane, c.planes, c.y0, c.rows, c.band_ty0, "readback");
  for (int pl = 0; pl < c.planes; ++pl) {
    cl::Event ev;
    const std::size_t w = std::size_t(c.width);
    std::uint8_t* dst = static_cast<std::uint8_t*>(c.host) +
                        (std::size_t(pl) * w * std::size_t(c.height) + std::size_t(c.y0) * w) * c.elem_bytes;
    commands_.queue().enqueueReadBuffer(arena_.staging.buffer, CL_FALSE, std::size_t(pl) * std::size_t(c.rows) * row_bytes,
                                        std::size_t(c.rows) * row_bytes, dst, nullptr, &ev);
    commands_.record("readback", ev);
  }
  // The staging buffer is reused by the next read_planes: wait for these reads first.
  commands_.queue().finish();
}

namespace {

// Every (source, copy) of `copies` on up to kCopyThreads host threads.
void run_copies(const std::vector<std::pair<const std::uint8_t*, const PlaneCopy*>>& copies) {
  std::size_t total_rows = 0, bytes = 0;
  for (const auto& [src, c] : copies) {
    total_rows += std::size_t(c->planes) * std::size_t(c->rows);
    bytes += std::size_t(c->planes) * std::size_t(c->rows) * std::size_t(c->width) * c->elem_bytes;
  }
  // Global task k = one (plane, image row) of one copy; a thread takes a contiguous range.
  auto copy_range = [&](std::size_t lo, std::size_t hi) {
    std::size_t row = 0;
    for (const auto& [src, c] : copies) {
      const std::size_t n = std::size_t(c->planes) * std::size_t(c->rows);
      const std::size_t a = std::max(lo, row), b = std::min(hi, row + n);
      if (a < b) copy_plane_rows(*c, src, a - row, b - row);
      row += n;
    }
  };
  // A second thread pays from about 1 MiB: the 512x512 half RGBA + Z readback (3 MiB) took 0.36-0.43 ms
  // with two vs 0.55-0.62 ms with one (`render_bench --scene turntable5k`, alternating builds).
  const std::size_t threads = bytes < (std::size_t(1) << 20) ? 1 : kCopyThreads;
  for_each_band(total_rows, threads, copy_range);
}

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

void Readback::flush() {
  if (copies_.empty()) return;
  cl::CommandQueue& q = commands_.queue();
  q.finish();
  const auto t0 = std::chrono::steady_clock::now();
  // Map every source buffer (zero-copy for CL_MEM_USE_HOST_PTR on a CPU device), copy the rows on
  // up to kCopyThreads host threads, unmap.
  std::map<DeviceBuffer*, const std::uint8_t*> mapped;
  for (const Queued& c : copies_)
    if (!mapped.count(c.buffer))
      mapped[c.buffer] =
          static_cast<const std::uint8_t*>(q.enqueueMapBuffer(c.buffer->buffer, CL_TRUE, CL_MAP_READ, 0, c.buffer->bytes));
  std::vector<std::pair<const std::uint8_t*, const PlaneCopy*>> copies;
  for (const Queued& c : copies_) copies.emplace_back(mapped.at(c.buffer), &c.copy);
  run_copies(copies);
  for (auto& [b, p] : mapped) q.enqueueUnmapMemObject(b->buffer, const_cast<std::uint8_t*>(p));
  copies_.clear();
  commands_.add_host_ms("readback", ms_since(t0));
}

Readback::Mapped Readback::map(const std::vector<const DeviceBuffer*>& buffers) {
  Mapped m;
  for (const DeviceBuffer* b : buffers) {
    cl::Event ev;
    m.data.push_back(static_cast<const std::uint8_t*>(
        commands_.queue().enqueueMapBuffer(b->buffer, CL_FALSE, CL_MAP_READ, 0, b->bytes, nullptr, &ev)));
    m.buffers.push_back(b->buffer);
    m.ready.push_back(ev);
  }
  return m;
}

void Readback::copy(Mapped& m, const std::vector<MappedCopy>& copies) {
  const auto t0 = std::chrono::steady_clock::now();
  if (!m.ready.empty()) cl::Event::waitForEvents(m.ready);
  std::vector<std::pair<const std::uint8_t*, const PlaneCopy*>> work;
  for (const MappedCopy& c : copies)
    if (c.copy.rows > 0) work.emplace_back(m.data.at(c.from), &c.copy);
  run_copies(work);
  unmap(m);
  commands_.add_host_ms("readback", ms_since(t0));
}

void Readback::unmap(Mapped& m) {
  for (std::size_t i = 0; i < m.buffers.size(); ++i)
    commands_.queue().enqueueUnmapMemObject(m.buffers[i], const_cast<std::uint8_t*>(m.data[i]));
  m = Mapped{};
}

}  // namespace clshade
