// The contract's output channel and pixel type names (docs/scene.md "outputs"), in one table each.
#include "render/image/outputs.h"

#include <utility>

namespace clshade {
namespace {

constexpr std::pair<const char*, OutputChannel> kChannels[] = {
    {"rgba", OutputChannel::rgba}, {"z", OutputChannel::z},           {"n", OutputChannel::n},
    {"p", OutputChannel::p},       {"albedo", OutputChannel::albedo}, {"id", OutputChannel::id},
    {"uv", OutputChannel::uv}};
constexpr std::pair<const char*, PixelType> kPixelTypes[] = {{"half", PixelType::half}, {"float", PixelType::float32}};

template <class T, std::size_t N>
const char* name_of(const std::pair<const char*, T> (&table)[N], T v) {
  for (const auto& [name, value] : table)
    if (value == v) return name;
  return "?";
}

template <class T, std::size_t N>
bool value_of(const std::pair<const char*, T> (&table)[N], std::string_view name, T* out) {
  for (const auto& [n, value] : table)
    if (name == n) {
      *out = value;
      return true;
    }
  return false;
}

}  // namespace

const char* output_channel_name(OutputChannel c) { return name_of(kChannels, c); }
bool output_channel_from_name(std::string_view name, OutputChannel* out) { return value_of(kChannels, name, out); }
const char* pixel_type_name(PixelType t) { return name_of(kPixelTypes, t); }
bool pixel_type_from_name(std::string_view name, PixelType* out) { return value_of(kPixelTypes, name, out); }

}  // namespace clshade
