// The typed server <-> worker protocol: one request and one reply struct per operation, each with
// exactly one to_json and one from_json. Nothing else spells an operation name or a header field.
// Framing (length prefixes, deadlines) is server/worker/wire.h; this file is what the headers mean.
#pragma once
#include <array>
#include <exception>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "render/image/outputs.h"
#include "render/limits.h"
#include "server/drake/drake_request.h"
#include "server/worker/wire.h"

namespace clshade::server::protocol {

using json = nlohmann::json;

// The worker's operations; the request header's "op" is op_name(op).
enum class Op { init, mesh_import, scene_check, render, assemble, gbuffer_import, shade, preview, drake_render,
                texture_import, job_frames, scene_import };
const char* op_name(Op op);
bool op_from_name(std::string_view name, Op* out);

// Every reply header is {"ok": true, <reply fields>} or an ErrorReply {"ok": false, ...}.
struct ErrorReply {
  int status = 500;       // the HTTP status the API answers with
  std::string error;      // machine-readable code ("invalid_request", "over_limit", ...)
  std::string message;    // written for the client
  std::string path;       // JSON pointer of the offending value, or empty
  bool restart = false;   // the worker asks to be replaced (it ran out of memory)
};

enum class ImageEncoding { exr, png };
const char* image_content_type(ImageEncoding e);  // "image/x-exr", "image/png"

// Milliseconds per phase ("parse", "raster", ... "encode"), summed where a job adds frames.
using Timings = std::map<std::string, double>;

// --- init: the first message to every worker; its reply means "ready" ---------------------------
struct InitReply {
  std::string backend;  // Renderer::backend_name()
  std::string device;   // Renderer::device_name()
  std::int64_t pid = 0;
};
// How workers answer POST /render (Drake's protocol, docs/drake.md).
struct DrakeInit {
  std::string lights;  // the light rig JSON (--drake-lights), empty: the default rig
  std::string depth = "tiff32";  // tiff32 | png16
  std::uint64_t cache_entries = 8, cache_bytes = 256ull << 20;
};
struct InitRequest {
  static constexpr Op op = Op::init;
  using Reply = InitReply;
  Limits limits;
  DrakeInit drake;
  std::string store;           // absolute path of the store
  std::string backend = "auto";
  std::string cl_device;
  std::string cl_binary_cache;  // absolute folder of the program-binary cache; "" = off
  bool test_hooks = false;
  std::uint64_t memory_limit_bytes = 0;  // 0: no address-space limit
  std::uint64_t gbuffer_cache_bytes = 512ull << 20;  // decoded G-buffers a worker keeps (LRU)
  std::uint64_t texture_cache_bytes = 256ull << 20;  // decoded stored textures a worker keeps (LRU)
  int encode_threads = 0;  // EXR encoder threads (set_exr_threads; 0: every core)
};

// --- mesh_import: payload = the uploaded file; reply payload = the store's binary mesh ----------
struct MeshImportReply {
  std::string format;  // mesh_format_name() of the format read
  std::uint64_t vertices = 0, triangles = 0;
  std::array<double, 3> bounds_min{}, bounds_max{};
  std::uint64_t materials = 0, textures = 0;  // the mesh's own (glTF materials and their distinct images)
  std::vector<std::string> warnings;          // Mesh::warnings
};
struct MeshImportRequest {
  static constexpr Op op = Op::mesh_import;
  using Reply = MeshImportReply;
  std::string format = "auto";  // "auto" (sniffed) or a mesh_format_name()
  std::string hook;             // test hook (--test-hooks only), empty for none
};

// --- scene_check: payload = scene JSON or a /v1/shade body; validated and costed, not rendered --
struct SceneCheckReply {
  std::uint64_t frames = 0;
  int width = 0, height = 0;
  bool batch = false;
  std::uint64_t triangles = 0, lights = 0, pixels = 0;
  Outputs outputs;
  std::vector<std::string> meshes;  // the stored meshes the scene names (64-hex sha256 each, no repeats)
  // The payload was a /v1/shade body (a top-level "gbuffer"): a relight job, frames = its rigs.
  bool relight = false;
  std::vector<std::string> gbuffers;  // relight: the stored G-buffer the body names (64-hex sha256)
  std::vector<std::string> scenes;    // a glTF wrapper (top-level "gltf"): the stored glTF it names
};
// `holders`, here and in render and shade: the store reference holders (Store::tenant_holder,
// job_holder) of which one must hold each stored mesh / G-buffer the request names; a blob no
// listed holder holds answers as a missing one. Empty: no check (admin, or no key file).
struct SceneCheckRequest {
  static constexpr Op op = Op::scene_check;
  using Reply = SceneCheckReply;
  std::vector<std::string> holders;
};

// --- render: payload = scene JSON; reply payload = the encoded image -----------------------------
struct RenderReply {
  Timings timings;
  std::uint64_t frames = 0, triangles = 0, pixels = 0;  // triangles and pixels summed over frames
  std::string backend, device;
  ImageEncoding encoding = ImageEncoding::exr;
  std::string gbuffer_cache;  // shade: "hit" or "miss" of the worker's G-buffer cache; "" otherwise
  std::string scene_cache;    // glTF wrapper: "hit" or "miss" of the worker's parsed-glTF cache; "" otherwise
  // render: the stored textures this request found in (hits) or decoded into (misses) the worker's
  // texture cache, and the entries that pushed out
  std::uint64_t texture_cache_hits = 0, texture_cache_misses = 0, texture_cache_evictions = 0;
  std::vector<std::string> warnings;  // glTF scenes: what was skipped or approximated, one line each
  // The worker's own wall time for the call, request decoded to reply made (the server names the
  // rest of its call, the request and the image crossing between the processes, "transfer").
  double worker_ms = 0;
};
struct RenderRequest {
  static constexpr Op op = Op::render;
  using Reply = RenderReply;
  ImageEncoding accept = ImageEncoding::exr;
  std::string cache_key;     // non-empty: the parsed scene is kept for the next call with this key
  std::string hook;
  std::vector<std::string> holders;  // see SceneCheckRequest
  // The payload's form: "json" (the scene contract) or a glTF 2.0 file, "gltf" or "glb"
  // (POST /v1/render with model/gltf+json or model/gltf-binary; docs/api.md, "glTF scenes").
  std::string format = "json";
  int width = 0, height = 0;       // glTF: the image size; 0: 640x480
  std::int64_t camera = -1;        // glTF: only the file's camera n (node order); -1: all, as a batch
};

// --- job_frames: payload = a job's body; reply as for render, with an empty payload ---------------
// Renders frames `frames` of the body (cameras of a scene, or rigs of a /v1/shade body) in one call,
// a scene's through the pipeline of render/batch_exr.h (frame i encodes while i + 1 renders), and
// stores each frame's single-part EXR at files[k] (written in tmp_dir, then renamed) as soon as it
// is encoded, in the order of `frames`: the server watches the files appear for progress and
// cancels by killing the call. The "slow:N" test hook delays every frame by N ms.
struct JobFramesRequest {
  static constexpr Op op = Op::job_frames;
  using Reply = RenderReply;
  bool relight = false;              // the body is a /v1/shade body (a relight job)
  std::vector<std::uint64_t> frames;  // camera (or rig) indices, increasing, no repeats
  std::vector<std::string> files;     // one path per frame
  std::string tmp_dir;                // where each file is written before its rename (the store's tmp)
  std::string cache_key;              // the job's id: the parsed scene is kept for its next call
  std::string hook;
  std::vector<std::string> holders;   // see SceneCheckRequest
};

// --- assemble: a job's frame files -> one multi-part EXR (reply payload) -------------------------
struct AssembleReply {};
struct AssembleRequest {
  static constexpr Op op = Op::assemble;
  using Reply = AssembleReply;
  std::vector<std::string> files;  // frame EXRs written by this server
  Outputs outputs;
};

// --- gbuffer_import: payload = an uploaded EXR; reply payload = its ready-to-shade form ----------
// (render/image/gbuffer.h, serialize_gbuffer), which the server stores: a relight does no EXR decode.
struct GbufferImportReply {
  int width = 0, height = 0;
  std::vector<OutputChannel> channels;  // the passes the file holds (p, n, id first)
};
struct GbufferImportRequest {
  static constexpr Op op = Op::gbuffer_import;
  using Reply = GbufferImportReply;
  std::string hook;
};

// --- texture_import: payload = an uploaded PNG or JPEG, decoded once in full (decode_image) --------
// The server stores the file itself (the worker that renders with it decodes it again).
struct TextureImportReply {
  std::string format;  // "png" | "jpeg"
  int width = 0, height = 0, channels = 0, bits = 8;
};
struct TextureImportRequest {
  static constexpr Op op = Op::texture_import;
  using Reply = TextureImportReply;
  std::string hook;
};

// --- scene_import: payload = an uploaded glTF 2.0 file (POST /v1/scenes), mapped once as a render ---
// would map it (a camera is not required: a wrapper may bring its own). The server stores the file.
struct SceneImportReply {
  std::string format;  // "gltf" | "glb"
  std::uint64_t cameras = 0, lights = 0, objects = 0, triangles = 0;
  std::vector<std::string> warnings;  // what the mapping skipped or approximated
};
struct SceneImportRequest {
  static constexpr Op op = Op::scene_import;
  using Reply = SceneImportReply;
  std::string format;  // "gltf" | "glb"
  std::string hook;
};

// --- shade: payload = a /v1/shade body; reply as for render --------------------------------------
struct ShadeRequest {
  static constexpr Op op = Op::shade;
  using Reply = RenderReply;
  ImageEncoding accept = ImageEncoding::exr;
  std::string hook;
  std::vector<std::string> holders;  // see SceneCheckRequest
};

// --- preview: one stored EXR -> PNG (reply payload) ----------------------------------------------
struct PreviewReply {};
struct PreviewRequest {
  static constexpr Op op = Op::preview;
  using Reply = PreviewReply;
  std::string file;
};

// --- drake_render: payload = the glTF scene; reply payload = the PNG or TIFF ----------------------
struct DrakeRenderReply {
  Timings timings;
  bool cache_hit = false;  // the scene came from the worker's cache (scene_sha256)
  std::uint64_t triangles = 0, pixels = 0;
  std::string backend;
  std::string content_type;  // image/png or image/tiff
};
struct DrakeRenderRequest {
  static constexpr Op op = Op::drake_render;
  using Reply = DrakeRenderReply;
  DrakeRequest request;  // the form, checked by the server (read_drake_form)
  std::string hook;
};

// One to_json and one from_json per struct. from_json checks every field's presence and type and
// never throws: false, with `why` naming the field ("/frames: must be an unsigned integer").
json to_json(const ErrorReply& r);
json to_json(const InitRequest& r);
json to_json(const InitReply& r);
json to_json(const MeshImportRequest& r);
json to_json(const MeshImportReply& r);
json to_json(const SceneCheckRequest& r);
json to_json(const SceneCheckReply& r);
json to_json(const RenderRequest& r);
json to_json(const RenderReply& r);
json to_json(const JobFramesRequest& r);
json to_json(const AssembleRequest& r);
json to_json(const AssembleReply& r);
json to_json(const GbufferImportRequest& r);
json to_json(const GbufferImportReply& r);
json to_json(const TextureImportRequest& r);
json to_json(const TextureImportReply& r);
json to_json(const SceneImportRequest& r);
json to_json(const SceneImportReply& r);
json to_json(const ShadeRequest& r);
json to_json(const PreviewRequest& r);
json to_json(const PreviewReply& r);
json to_json(const DrakeRenderRequest& r);
json to_json(const DrakeRenderReply& r);
bool from_json(const json& j, ErrorReply& out, std::string& why);
bool from_json(const json& j, InitRequest& out, std::string& why);
bool from_json(const json& j, InitReply& out, std::string& why);
bool from_json(const json& j, MeshImportRequest& out, std::string& why);
bool from_json(const json& j, MeshImportReply& out, std::string& why);
bool from_json(const json& j, SceneCheckRequest& out, std::string& why);
bool from_json(const json& j, SceneCheckReply& out, std::string& why);
bool from_json(const json& j, RenderRequest& out, std::string& why);
bool from_json(const json& j, RenderReply& out, std::string& why);
bool from_json(const json& j, JobFramesRequest& out, std::string& why);
bool from_json(const json& j, AssembleRequest& out, std::string& why);
bool from_json(const json& j, AssembleReply& out, std::string& why);
bool from_json(const json& j, GbufferImportRequest& out, std::string& why);
bool from_json(const json& j, GbufferImportReply& out, std::string& why);
bool from_json(const json& j, TextureImportRequest& out, std::string& why);
bool from_json(const json& j, TextureImportReply& out, std::string& why);
bool from_json(const json& j, SceneImportRequest& out, std::string& why);
bool from_json(const json& j, SceneImportReply& out, std::string& why);
bool from_json(const json& j, ShadeRequest& out, std::string& why);
bool from_json(const json& j, PreviewRequest& out, std::string& why);
bool from_json(const json& j, PreviewReply& out, std::string& why);
bool from_json(const json& j, DrakeRenderRequest& out, std::string& why);
bool from_json(const json& j, DrakeRenderReply& out, std::string& why);

// Parts of the messages that also live elsewhere: the limits (also GET /v1/info's "limits") and a
// scene's outputs (also a job's job.json).
json limits_to_json(const Limits& l);
bool limits_from_json(const json& j, Limits& out, std::string& why);
json outputs_to_json(const Outputs& o);
bool outputs_from_json(const json& j, Outputs& out, std::string& why);

// --- messages -------------------------------------------------------------------------------------

// The request header {"op": ..., <fields>} with `payload`.
template <class Request>
WireMessage request_message(const Request& r, std::string payload = {}) {
  WireMessage m;
  m.header = to_json(r);
  m.header["op"] = op_name(Request::op);
  m.payload = std::move(payload);
  return m;
}

// Reads the op of a request header (false when missing or unknown).
bool request_op(const WireMessage& m, Op* out);

// {"ok": true, <fields>} with `payload`.
template <class Reply>
WireMessage reply_message(const Reply& r, std::string payload = {}) {
  WireMessage m;
  m.header = to_json(r);
  m.header["ok"] = true;
  m.payload = std::move(payload);
  return m;
}
// {"ok": false, <error fields>}.
WireMessage error_message(const ErrorReply& e);
// The reply for the library's client-facing errors (render/error.h, image_decode.h): RequestError 400
// invalid_request with its path, CostError 422 over_limit, MeshError 422 invalid_mesh, ImageError 422
// invalid_texture (over_limit for a limit). Anything else: nullopt (the worker logs it, answers 500). The one home of this mapping (the worker and fuzz_worker_reply).
std::optional<ErrorReply> library_error(const std::exception& e);

enum class ReplyKind { ok, refused, malformed };
// Splits a reply into its typed answer (ok), the worker's ErrorReply (refused), or neither (malformed,
// `why` says what is wrong).
ReplyKind reply_envelope(const WireMessage& m, std::string& why);
template <class Reply>
ReplyKind decode_reply(const WireMessage& m, Reply& reply, ErrorReply& error, std::string& why) {
  const ReplyKind k = reply_envelope(m, why);
  if (k == ReplyKind::ok) return from_json(m.header, reply, why) ? ReplyKind::ok : ReplyKind::malformed;
  if (k == ReplyKind::refused) return from_json(m.header, error, why) ? ReplyKind::refused : ReplyKind::malformed;
  return k;
}

}  // namespace clshade::server::protocol
