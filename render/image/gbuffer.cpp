// The store's binary G-buffer format (render/image/gbuffer.h): written once at upload, read by the
// workers for every relight that misses their cache.
#include "render/image/gbuffer.h"

#include <cmath>
#include <cstring>
#include <limits>

namespace clshade {
namespace {

constexpr char kMagic[4] = {'C', 'L', 'S', 'G'};
constexpr std::uint32_t kVersion = 1;
constexpr std::uint32_t kHasAlbedo = 1, kHasZ = 2;

struct Header {
  char magic[4];
  std::uint32_t version, width, height, flags;
};
static_assert(sizeof(Header) == 20);

template <class T>
void append(std::string& out, const std::vector<T>& v) {
  out.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
}

template <class T>
void take(std::string_view& in, std::vector<T>& v, std::size_t count) {
  if (in.size() < count * sizeof(T)) throw GBufferFormatError("stored G-buffer: truncated");
  v.resize(count);
  std::memcpy(v.data(), in.data(), count * sizeof(T));
  in.remove_prefix(count * sizeof(T));
}

bool all_finite(const std::vector<float>& v) {
  bool ok = true;
  for (const float x : v) ok &= std::isfinite(x);  // no early exit: the loop vectorizes
  return ok;
}

}  // namespace

GBuffer gbuffer_of(const Frame& f) {
  GBuffer g;
  g.width = f.width;
  g.height = f.height;
  g.id = f.id;
  g.normal = f.normal;
  g.position = f.position;
  g.z = f.z;
  g.albedo = f.albedo;
  return g;
}

std::string serialize_gbuffer(const GBuffer& g) {
  Header h{};
  std::memcpy(h.magic, kMagic, 4);
  h.version = kVersion;
  h.width = std::uint32_t(g.width);
  h.height = std::uint32_t(g.height);
  h.flags = (g.albedo.empty() ? 0u : kHasAlbedo) | (g.z.empty() ? 0u : kHasZ);
  std::string out(reinterpret_cast<const char*>(&h), sizeof h);
  out.reserve(sizeof h + g.pixel_count() * 4 * (7 + (g.albedo.empty() ? 0 : 3) + (g.z.empty() ? 0 : 1)));
  append(out, g.id);
  append(out, g.normal);
  append(out, g.position);
  append(out, g.z);
  append(out, g.albedo);
  return out;
}

GBuffer deserialize_gbuffer(std::string_view in, int max_side) {
  Header h{};
  if (in.size() < sizeof h) throw GBufferFormatError("stored G-buffer: truncated header");
  std::memcpy(&h, in.data(), sizeof h);
  in.remove_prefix(sizeof h);
  if (std::memcmp(h.magic, kMagic, 4) != 0 || h.version != kVersion)
    throw GBufferFormatError("stored G-buffer: not a CLSG v1 file");
  if (h.width < 1 || h.height < 1 || h.width > std::uint32_t(max_side) || h.height > std::uint32_t(max_side) ||
      (h.flags & ~(kHasAlbedo | kHasZ)) != 0)
    throw GBufferFormatError("stored G-buffer: bad header");
  GBuffer g;
  g.width = int(h.width);
  g.height = int(h.height);
  const std::size_t n = g.pixel_count();
  take(in, g.id, n);
  take(in, g.normal, 3 * n);
  take(in, g.position, 3 * n);
  if (h.flags & kHasZ) take(in, g.z, n);
  if (h.flags & kHasAlbedo) take(in, g.albedo, 3 * n);
  if (!in.empty()) throw GBufferFormatError("stored G-buffer: trailing bytes");
  bool z_ok = true;
  for (const float z : g.z) z_ok &= std::isfinite(z) || z == std::numeric_limits<float>::infinity();
  if (!all_finite(g.normal) || !all_finite(g.position) || !all_finite(g.albedo) || !z_ok)
    throw GBufferFormatError("stored G-buffer: a non-finite value");
  return g;
}

}  // namespace clshade
