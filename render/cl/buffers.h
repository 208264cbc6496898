// The buffer arena of the OpenCL pipeline: every device buffer by name, grow-only and reused across
// frames and calls (fresh pages cost ~3.6 ms/MiB on the target VM), each with kCanaryBytes of canary
// after its usable bytes that check_canaries verifies (tests). On a CPU device a buffer lives in our
// own huge-page host mapping (CL_MEM_USE_HOST_PTR), which the host reads directly. Internal header.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "render/cl/context.h"

namespace clshade {

constexpr std::size_t kCanaryBytes = 4096;
constexpr std::uint8_t kCanaryByte = 0xC5;

// Host memory for a CPU device's buffer: an anonymous mapping advised to use transparent huge pages.
// PoCL's own allocations use 4 KiB pages; in this VM every first touch of a 4 KiB page and every
// TLB miss is expensive (~3.6 ms per fresh MiB; scattered tile writes over 4 KiB pages cost more
// than the arithmetic). With 2 MiB pages both mostly disappear.
class HugeMapping {
 public:
  HugeMapping() = default;
  explicit HugeMapping(std::size_t bytes);
  HugeMapping(const HugeMapping&) = delete;
  HugeMapping& operator=(const HugeMapping&) = delete;
  HugeMapping(HugeMapping&& o) noexcept { *this = std::move(o); }
  HugeMapping& operator=(HugeMapping&& o) noexcept;
  ~HugeMapping();
  void* data() const { return data_; }

 private:
  static constexpr std::size_t kHuge = std::size_t(2) << 20;
  void* base_ = nullptr;
  void* data_ = nullptr;
  std::size_t bytes_ = 0, mapped_ = 0;
};

// A grow-only device buffer (BufferArena::ensure sizes it).
struct DeviceBuffer {
  explicit DeviceBuffer(const char* n) : name(n) {}
  const char* name;
  HugeMapping host;       // declared first: destroyed after the cl::Buffer that points into it
  cl::Buffer buffer;
  std::size_t bytes = 0;  // usable bytes (the canary follows)
};

// Every buffer of the pipeline; the kernels' argument lists are in render/cl/passes.cpp.
class BufferArena {
 public:
  // host_mapped: CL_MEM_USE_HOST_PTR over HugeMappings (CPU devices); else driver buffers.
  BufferArena(ClContext& ctx, bool host_mapped);

  // Grows `b` to at least `bytes` (by at least a quarter, 4 KiB-rounded; exactly when that would
  // pass the device's per-buffer limit) and writes its canary. Contents are not kept. Throws ClError.
  void ensure(DeviceBuffer& b, std::size_t bytes);
  // Verifies every buffer's canary (finishes the queue first); throws ClError naming the buffer and
  // `after` (the command that ran last).
  void check_canaries(const std::string& after);
  std::size_t device_bytes() const { return device_bytes_; }
  bool host_mapped() const { return host_mapped_; }

  // Meshes (uploaded once per render call): 28 B per vertex, 12 B per triangle; +12 B per vertex of
  // meshes with vertex colours.
  DeviceBuffer positions{"positions"}, normals{"normals"}, indices{"indices"}, colors{"vertex colours (mesh)"};
  // Per triangle of the meshes with several materials: its entry in the object's material table (4 B).
  DeviceBuffer tri_materials{"triangle materials (mesh)"};
  // Per-frame tables: FrameParams, ObjectParams, MaterialParams, LightParams + area samples.
  DeviceBuffer params{"frame params"}, objects{"objects"}, materials{"materials"}, lights{"lights"};
  // Transformed vertices (AoS records, kernels/common.cl): 96 B each with gouraud colours, else 72.
  DeviceBuffer vraster{"vertex raster records"}, vattr{"vertex attributes"}, vcolor{"vertex colours"};
  DeviceBuffer vclip{"vertex clip coordinates"};
  DeviceBuffer vtint{"vertex tint records"};  // 16 B per vertex, frames with vertex colours or textures only
  // Textures (recipe 11): the meshes' uvs (8 B per vertex of meshes with uvs), the vuv records (8 B
  // per vertex, frames with textures only), the TextureParams table and every texel of the request
  // (8 B each, all levels; uploaded once per render call).
  DeviceBuffer uvs{"texture coordinates (mesh)"}, vuv{"vertex uv records"}, textures{"texture params"};
  DeviceBuffer texels{"texels"};
  // Triangle records (36 B, +16 flat normal) and the clip list (4 B per triangle).
  DeviceBuffer records{"triangle records"}, flat_normals{"flat normals"}, clip_list{"clip list"};
  // Counters, per-tile counts / offsets / cursors (12 B per tile), bin entries (4 B each).
  DeviceBuffer counters{"counters"}, tile_counts{"tile counts"}, tile_offsets{"tile offsets"};
  DeviceBuffer tile_cursors{"tile cursors"}, bins{"bins"};
  // Per band: G-buffer planes (48 B per pixel) and output planes (28 B per pixel). A batch of
  // one-band frames alternates between these and the second set (ClRendererImpl::render_each swaps
  // them), so frame i is read back while frame i + 1 renders.
  DeviceBuffer gplanes{"g-buffer planes"}, oplanes{"output planes"};
  DeviceBuffer gplanes_next{"g-buffer planes (second set)"}, oplanes_next{"output planes (second set)"};
  // Anti-aliasing: float sums of the colour samples (28 B per band pixel, outputs.samples > 1 only).
  // Start-up layout probe; readback staging of the device packing path.
  DeviceBuffer probe{"layout probe"}, staging{"readback staging"};

 private:
  ClContext& ctx_;
  bool host_mapped_;
  std::size_t max_alloc_;  // CL_DEVICE_MAX_MEM_ALLOC_SIZE
  std::size_t device_bytes_ = 0;
  std::vector<DeviceBuffer*> all_;
};

}  // namespace clshade
