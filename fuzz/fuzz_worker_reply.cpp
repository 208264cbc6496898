// libFuzzer target: request bytes -> the worker's reply, for every reply that can echo request text.
// The first byte picks what the worker does with the rest: parse a scene (render, scene_check), parse
// a relight body (shade; every G-buffer id "exists", 64x48), or import a mesh of one of the formats
// (mesh_import), or decode a texture image (texture_import). A refusal becomes the worker's own error reply (protocol::library_error), encoded the
// way the wire sends it (json_text); that text must parse back as {"ok": false, "message": string}.
// Anything else escaping, or a reply that does not encode, aborts (a bug: the worker would crash).
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <exception>
#include <span>
#include <string_view>

#include <nlohmann/json.hpp>

#include "render/image/image_decode.h"
#include "render/mesh/mesh.h"
#include "render/scene/scene_json.h"
#include "server/json_text.h"
#include "server/worker/protocol.h"

namespace {

using clshade::Limits;
namespace proto = clshade::server::protocol;

void check_reply(const clshade::server::WireMessage& reply) {
  const std::string text = clshade::server::json_text(reply.header);  // what write_message sends
  const auto back = nlohmann::json::parse(text, nullptr, false);
  if (back.is_discarded() || !back.is_object() || !back.contains("ok")) std::abort();
  if (back["ok"] == false && !(back.contains("message") && back["message"].is_string())) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::uint8_t which = data[0] % 9;
  const std::span<const std::uint8_t> bytes(data + 1, size - 1);
  const std::string_view text(reinterpret_cast<const char*>(bytes.data()), bytes.size());
  Limits limits;
  limits.max_image_side = 256;  // keeps the parsers' own allocations small; rules are unchanged
  try {
    switch (which) {
      case 0:
      case 1:
      case 2: (void)clshade::parse_scene(text, limits); break;
      case 3:
        (void)clshade::parse_relight(text, limits, [](const std::string&) { return clshade::GBufferSize{64, 48}; });
        break;
      case 8: (void)clshade::decode_image(bytes, limits); break;
      default: {
        static const clshade::MeshFormat kFormats[] = {clshade::MeshFormat::obj, clshade::MeshFormat::ply,
                                                       clshade::MeshFormat::gltf, clshade::MeshFormat::glb};
        (void)clshade::import_mesh(bytes, kFormats[which - 4], limits);
      }
    }
    proto::SceneCheckReply ok;  // a success reply carries no request text; encode one all the same
    check_reply(proto::reply_message(ok));
  } catch (const std::exception& e) {
    const auto reply = proto::library_error(e);
    if (!reply) std::abort();
    check_reply(proto::error_message(*reply));
  }
  return 0;
}
