// libFuzzer target for parse_scene (render/scene/scene_json.h) with the default limits. A bad request
// may only throw RequestError or CostError; anything else escaping (or a sanitizer report) is a bug.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "render/error.h"
#include "render/scene/scene_json.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  try {
    const clshade::Scene scene = clshade::parse_scene(text, clshade::Limits{});
    (void)scene;
  } catch (const clshade::RequestError&) {
  } catch (const clshade::CostError&) {
  }
  return 0;
}
