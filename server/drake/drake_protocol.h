// Drake's glTF render-server protocol (docs/drake.md): the form a RenderEngineGltfClient posts to
// POST /render, read and checked (read_drake_form, in the server process: no glTF is parsed there),
// and the worker side (DrakeRenderer) that maps the glTF plus the form onto a scene, renders it and
// encodes the image Drake reads back. Errors are DrakeError: an HTTP status and a short plain text.
#pragma once
#include <cstdint>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "render/limits.h"
#include "render/mesh/gltf_asset.h"
#include "render/renderer.h"
#include "render/scene/scene_json.h"
#include "server/drake/drake_request.h"
#include "server/http/multipart.h"
#include "server/lru_cache.h"

namespace clshade::server {

class DrakeError : public std::runtime_error {
 public:
  DrakeError(int status, const std::string& text) : std::runtime_error(text), status_(status) {}
  int status() const { return status_; }

 private:
  int status_;
};

// Reads the form; `scene` receives the view of the scene part. Checks every field's presence and
// range and the scene's SHA-256 (400 for each broken rule, with a short text naming the field).
DrakeRequest read_drake_form(const std::vector<FormPart>& parts, const Limits& limits, std::string_view* scene);

enum class DrakeDepthFormat { tiff32, png16 };

struct DrakeOptions {
  LightRig rig;                 // lights, ambient, background, exposure for colour images
  DrakeDepthFormat depth = DrakeDepthFormat::tiff32;
  std::size_t cache_entries = 8;             // parsed scenes kept by scene_sha256
  std::uint64_t cache_bytes = 256ull << 20;  // and their mesh bytes at most
};

// The default rig: RenderEngineVtk's camera light (a directional light along the view), no
// ambient light, and its background colour (204, 229, 255) as linear RGB; docs/drake.md.
LightRig default_drake_rig();

// Parsed glTF files (import_gltf_asset, no file resources; a GLB is told by its magic) by the
// SHA-256 of their bytes, most recently used first, within `entries` files and `bytes` of mesh arrays and
// texels (a larger file is parsed for its request and not kept; 0 entries keeps none). One per
// worker, shared by Drake's POST /render (scene_sha256) and the glTF wrapper of /v1/render and
// /v1/jobs (a stored scene's id is the SHA-256 of its bytes), so a file is parsed once for both.
class GltfAssetCache {
 public:
  GltfAssetCache(std::size_t entries, std::uint64_t bytes) : lru_(bytes, LruOversize::skip, entries) {}
  // The file with SHA-256 `hex` (64 lowercase hex digits): from the cache (*hit true), else parsed
  // from what `read` returns (called only on a miss) and kept. Throws what import_gltf_asset throws.
  std::shared_ptr<const GltfAsset> get(const std::string& hex, const std::function<std::string()>& read,
                                       const Limits& limits, bool* hit);
  // The same with the file's bytes at hand (Drake's form part): parsed from them on a miss, not copied.
  std::shared_ptr<const GltfAsset> get(const std::string& hex, std::string_view file, const Limits& limits, bool* hit);
  std::size_t size() const { return lru_.size(); }
  std::uint64_t bytes() const { return lru_.bytes(); }

 private:
  // `file` parsed and kept under `hex` (a miss).
  std::shared_ptr<const GltfAsset> parse(const std::string& hex, std::string_view file, const Limits& limits);
  LruCache<std::shared_ptr<const GltfAsset>> lru_;
};

struct DrakeImage {
  std::string content_type;  // image/png or image/tiff
  std::string bytes;
  PhaseTimes times;          // parse, the renderer's phases, encode (ms)
  bool cache_hit = false;
  std::uint64_t triangles = 0;
};

// One per worker: the mapping, with the worker's GltfAssetCache (parsed scenes by scene_sha256).
class DrakeRenderer {
 public:
  DrakeRenderer(Renderer& renderer, DrakeOptions options, const Limits& limits);
  // Renders the image the request asks for. Throws DrakeError (4xx for what the client sent),
  // CostError, MeshError, RequestError (the caller maps them).
  DrakeImage render(const DrakeRequest& request, std::string_view scene);
  std::size_t cached() const { return scenes_.size(); }
  GltfAssetCache& scenes() { return scenes_; }  // also the glTF wrapper's (server/worker/worker.cpp)

 private:
  Renderer& renderer_;
  DrakeOptions options_;
  Limits limits_;
  GltfAssetCache scenes_;
};

}  // namespace clshade::server
