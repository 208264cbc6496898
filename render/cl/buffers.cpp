// The buffer arena (render/cl/buffers.h): huge-page host mappings, grow-only buffers, canaries.
#include "render/cl/buffers.h"

#include <sys/mman.h>

#include <algorithm>
#include <utility>

namespace clshade {
namespace {

std::size_t round_up(std::size_t n, std::size_t m) { return (n + m - 1) / m * m; }

}  // namespace

HugeMapping::HugeMapping(std::size_t bytes) {
  const bool huge = bytes >= kHuge / 2;  // small buffers: plain pages (a huge page each would waste RSS)
  bytes_ = round_up(bytes, huge ? kHuge : 4096);
  mapped_ = bytes_ + (huge ? kHuge : 0);
  void* p = mmap(nullptr, mapped_, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (p == MAP_FAILED) throw ClError("clshade: cannot map " + std::to_string(bytes_ >> 20) + " MiB of host memory");
  base_ = p;
  data_ = p;
  if (huge) {  // 2 MiB-align the start so that whole huge pages back the buffer
    const std::uintptr_t a = (reinterpret_cast<std::uintptr_t>(p) + kHuge - 1) & ~std::uintptr_t(kHuge - 1);
    data_ = reinterpret_cast<void*>(a);
    madvise(data_, bytes_, MADV_HUGEPAGE);
  }
}

HugeMapping& HugeMapping::operator=(HugeMapping&& o) noexcept {
  std::swap(base_, o.base_);
  std::swap(data_, o.data_);
  std::swap(bytes_, o.bytes_);
  std::swap(mapped_, o.mapped_);
  return *this;
}

HugeMapping::~HugeMapping() {
  if (base_) munmap(base_, mapped_);
}

BufferArena::BufferArena(ClContext& ctx, bool host_mapped)
    : ctx_(ctx),
      host_mapped_(host_mapped),
      max_alloc_(ctx.device().device.getInfo<CL_DEVICE_MAX_MEM_ALLOC_SIZE>()),
      all_{&positions, &normals,      &indices,   &colors,   &params,      &objects,      &materials,
           &lights,    &vraster,      &vattr,     &vcolor,   &vclip,       &vtint,        &records,
           &flat_normals, &clip_list,
           &counters,  &tile_counts,  &tile_offsets, &tile_cursors, &bins, &gplanes,      &oplanes, &gplanes_next, &oplanes_next,
           &probe,     &staging, &uvs, &vuv, &textures, &texels, &tri_materials} {
  for (DeviceBuffer* b : all_) ensure(*b, 256);  // every kernel argument is a valid buffer
}

void BufferArena::ensure(DeviceBuffer& b, std::size_t bytes) {
  if (bytes <= b.bytes) return;
  std::size_t grown = round_up(std::max(bytes, b.bytes + b.bytes / 4), 4096);
  if (grown + kCanaryBytes > max_alloc_) grown = round_up(bytes, 4096);
  if (grown + kCanaryBytes > max_alloc_)
    throw ClError("clshade: the " + std::string(b.name) + " buffer needs " + std::to_string(bytes >> 20) +
                  " MiB; the OpenCL device allows " + std::to_string(max_alloc_ >> 20) + " MiB per buffer");
  try {
    HugeMapping host;
    cl::Buffer nb;
    if (host_mapped_) {
      host = HugeMapping(grown + kCanaryBytes);
      nb = cl::Buffer(ctx_.context(), CL_MEM_READ_WRITE | CL_MEM_USE_HOST_PTR, grown + kCanaryBytes, host.data());
    } else {
      nb = cl::Buffer(ctx_.context(), CL_MEM_READ_WRITE, grown + kCanaryBytes);
    }
    ctx_.queue().enqueueFillBuffer(nb, kCanaryByte, grown, kCanaryBytes);
    device_bytes_ += grown + kCanaryBytes;
    device_bytes_ -= b.bytes ? b.bytes + kCanaryBytes : 0;
    // Queued commands may still use the old buffer: its host memory may only go once they are done.
    if (b.bytes) ctx_.queue().finish();
    b.buffer = nb;
    b.host = std::move(host);
    b.bytes = grown;
  } catch (const cl::Error& e) {
    throw ClError("clshade: allocating " + std::to_string(grown >> 20) + " MiB for the " + b.name +
                  " buffer failed: " + cl_error_message(e));
  }
}

void BufferArena::check_canaries(const std::string& after) {
  ctx_.queue().finish();
  std::vector<std::uint8_t> tail(kCanaryBytes);
  for (DeviceBuffer* b : all_) {
    if (b->bytes == 0) continue;
    ctx_.queue().enqueueReadBuffer(b->buffer, CL_TRUE, b->bytes, kCanaryBytes, tail.data());
    for (std::size_t i = 0; i < kCanaryBytes; ++i)
      if (tail[i] != kCanaryByte)
        throw ClError("clshade: " + after + " wrote past the end of the " + b->name + " buffer (canary byte " +
                      std::to_string(i) + ")");
  }
}

}  // namespace clshade
