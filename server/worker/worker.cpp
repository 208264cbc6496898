// The worker's side of server/worker/protocol.h: one function per operation, typed request in,
// typed reply + payload out. Errors become protocol::ErrorReply; only messages written for clients
// (RequestError, MeshError, CostError and our own) leave the process, anything else is logged here
// and answered with a generic 500.
#include "server/worker/worker.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <iostream>
#include <limits>
#include <map>
#include <memory>
#include <new>
#include <regex>
#include <set>
#include <span>
#include <thread>

#include <sys/resource.h>
#include <unistd.h>

#include "render/error.h"
#include "render/batch_exr.h"
#include "render/image/exr.h"
#include "render/image/image_decode.h"
#include "render/image/preview.h"
#include "render/relight.h"
#include "render/scene/projection.h"
#include "render/scenarios/scenarios.h"
#include "render/scene/scene_json.h"
#include "render/scene/gltf_scene.h"
#include "render/backend.h"
#include "server/config.h"
#include "server/drake/drake_protocol.h"
#include "server/lru_cache.h"
#include "server/store/sha256.h"
#include "server/store/store.h"
#include "server/worker/protocol.h"
#include "server/worker/wire.h"

#if defined(__SANITIZE_ADDRESS__)
#define CLSHADE_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define CLSHADE_ASAN 1
#endif
#endif

namespace clshade::server {
namespace {

using json = nlohmann::json;
using Ms = std::chrono::duration<double, std::milli>;
namespace proto = protocol;

// A typed reply and its payload (an encoded image, a serialized mesh, ...).
template <class Reply>
struct Out {
  Reply reply;
  std::string payload;
};

// An error with a status and a message written for the client.
struct Failure {
  int status;
  std::string code, message, path;
};

// Host bytes of a mesh as the cache counts them: every array, and its textures' texels.
std::size_t mesh_bytes(const Mesh& m) {
  std::size_t b = (m.positions.size() + m.normals.size() + m.colors.size() + m.uvs.size()) * sizeof(float) +
                  (m.indices.size() + m.triangle_materials.size()) * sizeof(std::uint32_t);
  for (const MeshMaterial& mat : m.materials)
    if (mat.kd_texture) b += mat.kd_texture->bytes();
  return b;
}

// Decoded stored meshes, most recently used first, within max_bytes (mesh_bytes); a mesh larger
// than the bound is kept alone (a job renders it again frame after frame).
using MeshCache = LruCache<std::shared_ptr<const Mesh>>;

// Decoded G-buffers of /v1/shade, most recently used first, within max_bytes (an entry larger
// than the bound is not kept). A hit skips the store read and the checks of deserialize_gbuffer.
struct GBufferEntry {
  std::shared_ptr<const GBuffer> gbuffer;
  GBufferFacts facts;
};
using GBufferCache = LruCache<GBufferEntry>;

// Decoded stored textures (POST /v1/textures images), most recently used first, within max_bytes
// of samples (an image larger than the bound is decoded for its request and not kept; 0 keeps
// none). A hit skips the store read and the PNG/JPEG decode; the tenant check (holders) runs before
// the cache, as for meshes. The counters are the worker's since start; each render reply carries
// what its request added (server/metrics.cpp).
using TextureCache = LruCache<std::shared_ptr<const DecodedImage>>;

struct Worker {
  int fd;
  std::unique_ptr<Renderer> renderer;
  Limits limits;
  std::string store;
  bool test_hooks = false;
  std::uint64_t memory_limit = 0;
  MeshCache meshes{256u << 20, LruOversize::keep_alone};
  GBufferCache gbuffers{512u << 20};
  TextureCache textures{256u << 20};
  std::string scene_key;  // cache of the last scene (a job renders it frame by frame)
  std::shared_ptr<Scene> scene;
  std::unique_ptr<DrakeRenderer> drake;  // POST /render (Drake's protocol) with its scene cache
  // What lights a glTF scene without lights on /v1/render and the wrapper: the contract's headlight
  // rig, as in `clshade render` (Drake's route has its own, --drake-lights, in `drake`).
  LightRig default_rig = headlight_rig();
};

std::vector<std::uint8_t> to_bytes(const std::string& s) { return {s.begin(), s.end()}; }
std::string to_string(const std::vector<std::uint8_t>& v) { return {v.begin(), v.end()}; }

// Plane memory a worker keeps between requests for the next one's frames (Renderer::recycle): a
// quarter of its memory limit, or 1 GiB without one. The pool holds what the largest recent
// request needed, never more than this.
std::size_t frame_pool_bytes(const Worker& w) {
  return w.memory_limit > 0 ? std::size_t(w.memory_limit / 4) : std::size_t(1) << 30;
}

void apply_memory_limit(std::uint64_t bytes) {
  rlimit core{0, 0};
  ::setrlimit(RLIMIT_CORE, &core);  // crash tests and real crashes leave no core files behind
  if (bytes == 0) return;
#if defined(CLSHADE_ASAN)
  std::cerr << "clshade-worker: address-space limit not applied under AddressSanitizer" << std::endl;
#else
  rlimit lim{bytes, bytes};
  if (::setrlimit(RLIMIT_AS, &lim) != 0) std::cerr << "clshade-worker: setrlimit(RLIMIT_AS) failed" << std::endl;
#endif
}

void run_hook(Worker& w, const std::string& hook) {
  if (!w.test_hooks || hook.empty()) return;
  if (hook == "crash") std::abort();
  if (hook == "exit") ::_exit(3);
  if (hook == "hang")
    for (;;) ::pause();
  if (hook == "oom") {
    if (w.memory_limit == 0) throw Failure{400, "invalid_request", "the oom hook needs --worker-memory-mb", ""};
    std::vector<std::unique_ptr<char[]>> hog;
    for (;;) {
      hog.emplace_back(new char[64u << 20]);
      for (std::size_t i = 0; i < (64u << 20); i += 4096) hog.back()[i] = 1;
    }
  }
  if (hook.rfind("slow:", 0) == 0) {
    const int ms = std::atoi(hook.c_str() + 5);
    std::this_thread::sleep_for(std::chrono::milliseconds(std::clamp(ms, 0, 600000)));
  }
}

// The path of the stored blob (blob_path) when this request may use it, else "": held by one
// of `holders` (with a key file) and still in the store. Every lookup calls it before its cache, so
// another tenant's blob, or one DELETEd since a worker cached it, is unknown either way.
std::string usable_blob(const Worker& w, const std::vector<std::string>& holders, const char* kind,
                        const std::string& hex) {
  if (!holders.empty() && !held_by_any(w.store, holders, kind, hex)) return "";
  std::string path = blob_path(w.store, kind, hex);
  return file_exists(path) ? path : "";
}

// A stored mesh by id, or null (unknown id, or one none of `holders` holds: the same answer).
std::shared_ptr<const Mesh> lookup_stored(Worker& w, const MeshRef& ref, const std::vector<std::string>& holders) {
  if (ref.kind != MeshRef::Kind::stored) return nullptr;
  if (ref.key.rfind("sha256:", 0) != 0) return nullptr;
  const std::string hex = ref.key.substr(7);
  if (!is_sha256_hex(hex)) return nullptr;
  const std::string path = usable_blob(w, holders, "meshes", hex);
  if (path.empty()) return nullptr;
  if (const auto* m = w.meshes.get(hex)) return *m;
  std::string bytes;
  if (!read_whole_file(path, bytes, max_stored_mesh_bytes(w.limits))) return nullptr;
  auto m = std::make_shared<const Mesh>(deserialize_mesh(bytes, w.limits));
  w.meshes.put(hex, m, mesh_bytes(*m));
  return m;
}

// A stored texture image by id, decoded, or null (unknown id, or one none of `holders` holds: the
// same answer, "unknown texture" at the material's kd_texture).
std::shared_ptr<const DecodedImage> lookup_texture(Worker& w, const TextureRef& ref,
                                                   const std::vector<std::string>& holders) {
  if (ref.kind != TextureRef::Kind::stored) return nullptr;
  if (ref.key.rfind("sha256:", 0) != 0) return nullptr;
  const std::string hex = ref.key.substr(7);
  if (!is_sha256_hex(hex)) return nullptr;
  const std::string path = usable_blob(w, holders, "textures", hex);
  if (path.empty()) return nullptr;
  if (const auto* image = w.textures.get(hex)) return *image;
  std::string bytes;
  if (!read_whole_file(path, bytes, w.limits.max_texture_decoded_bytes + (1u << 20))) return nullptr;
  const auto span = std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size());
  auto image = std::make_shared<const DecodedImage>(decode_image(span, w.limits));  // checked at upload
  w.textures.put(hex, image, image->samples.size() * sizeof(std::uint16_t));  // its bytes of samples
  return image;
}

// Costs checked after parsing and before any rendering (HTTP 422).
void check_cost(const Scene& s, const Limits& l) {
  const std::uint64_t frames = s.cameras.size();
  const std::uint64_t pixels = std::uint64_t(s.width) * std::uint64_t(s.height) * frames;
  if (pixels > l.max_pixels_per_request)
    throw CostError("width x height x frames = " + std::to_string(pixels) + " pixels is over the limit of " +
                    std::to_string(l.max_pixels_per_request) + " (--max-pixels-per-request)");
  std::uint64_t triangles = 0;
  for (const Object& o : s.objects) triangles += o.mesh.mesh ? o.mesh.mesh->triangle_count() : 0;
  if (triangles > l.max_scene_triangles)
    throw CostError("the scene has " + std::to_string(triangles) + " triangles, over the limit of " +
                    std::to_string(l.max_scene_triangles) + " (--max-scene-triangles)");
  if (s.lights.size() > static_cast<std::size_t>(l.max_lights))
    throw CostError("the scene has " + std::to_string(s.lights.size()) + " lights, over the limit of " +
                    std::to_string(l.max_lights) + " (--max-lights)");
}

std::uint64_t scene_triangles(const Scene& s) {
  std::uint64_t t = 0;
  for (const Object& o : s.objects) t += o.mesh.mesh ? o.mesh.mesh->triangle_count() : 0;
  return t;
}

std::shared_ptr<Scene> load_scene(Worker& w, const std::string& text, const std::string& key,
                                  const std::vector<std::string>& holders) {
  if (!key.empty() && key == w.scene_key && w.scene) return w.scene;
  w.scene.reset();
  w.scene_key.clear();
  auto scene = std::make_shared<Scene>(parse_scene(text, w.limits));
  for (std::size_t i = 0; i < scene->objects.size(); ++i)
    if (scene->objects[i].mesh.kind == MeshRef::Kind::part)
      throw RequestError("/objects/" + std::to_string(i) + "/mesh",
                         "\"part:\" meshes are resolved by the CLI (--mesh NAME=PATH); upload the mesh to "
                         "/v1/meshes and use its \"sha256:...\" id");
  for (const auto& [name, m] : scene->materials)
    if (m.kd_texture && m.kd_texture->image.kind == TextureRef::Kind::part)
      throw RequestError(m.kd_texture->path,
                         "\"part:\" textures are resolved by the CLI (--texture NAME=PATH); upload the image to "
                         "/v1/textures and use its \"sha256:...\" id");
  resolve_meshes(*scene, [&](const MeshRef& ref) { return lookup_stored(w, ref, holders); }, w.limits);
  resolve_textures(*scene, [&](const TextureRef& ref) { return lookup_texture(w, ref, holders); }, w.limits);
  check_cost(*scene, w.limits);
  if (!key.empty()) {
    w.scene = scene;
    w.scene_key = key;
  }
  return scene;
}

PreviewOptions preview_options(std::size_t frames) {
  PreviewOptions p;
  if (frames > 1) p.sheet_columns = static_cast<int>(std::ceil(std::sqrt(static_cast<double>(frames))));
  return p;
}

Out<proto::MeshImportReply> op_mesh_import(Worker& w, const proto::MeshImportRequest& req, const std::string& payload) {
  const auto bytes = std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(payload.data()),
                                                   payload.size());
  MeshFormat format;
  if (req.format == "auto") format = mesh_format_sniff(bytes);
  else if (!mesh_format_from_name(req.format, &format))
    throw Failure{400, "invalid_request", "unknown mesh format", ""};
  const Mesh mesh = import_mesh(bytes, format, w.limits);
  const Bounds b = mesh_bounds(mesh);
  Out<proto::MeshImportReply> out;
  out.reply.format = mesh_format_name(format);
  out.reply.vertices = mesh.vertex_count();
  out.reply.triangles = mesh.triangle_count();
  out.reply.materials = mesh.materials.size();
  std::set<const std::vector<std::uint8_t>*> images;  // what the stored mesh keeps (mesh_file.h)
  for (const MeshMaterial& mm : mesh.materials)
    if (mm.kd_texture_file) images.insert(mm.kd_texture_file.get());
  out.reply.textures = images.size();
  out.reply.warnings = mesh.warnings;
  out.reply.bounds_min = {b.min[0], b.min[1], b.min[2]};
  out.reply.bounds_max = {b.max[0], b.max[1], b.max[2]};
  out.payload = serialize_mesh(mesh);
  return out;
}

Out<proto::SceneCheckReply> check_relight(Worker& w, const proto::SceneCheckRequest& req, const std::string& payload);
Out<proto::SceneCheckReply> check_gltf_wrapper(Worker& w, const proto::SceneCheckRequest& req,
                                               const std::string& payload);

// True when `text` is a JSON object with the top-level key `name` ("gbuffer": a /v1/shade body;
// "gltf": a wrapper naming an uploaded glTF). A SAX pass that builds nothing and stops at that key;
// malformed text is false (parse_scene then names the fault).
bool has_top_level_key(const std::string& text, const char* name) {
  struct Sniff : json::json_sax_t {
    int depth = 0;
    bool found = false;
    bool null() override { return true; }
    bool boolean(bool) override { return true; }
    bool number_integer(number_integer_t) override { return true; }
    bool number_unsigned(number_unsigned_t) override { return true; }
    bool number_float(number_float_t, const string_t&) override { return true; }
    bool string(string_t&) override { return true; }
    bool binary(binary_t&) override { return true; }
    bool start_object(std::size_t) override { return ++depth, true; }
    bool end_object() override { return --depth, true; }
    bool start_array(std::size_t) override { return ++depth, true; }
    bool end_array() override { return --depth, true; }
    bool key(string_t& k) override {
      found = depth == 1 && k == name;
      return !found;  // stop at the key
    }
    bool parse_error(std::size_t, const std::string&, const json::exception&) override { return false; }
    const char* name = nullptr;
  } sniff;
  sniff.name = name;
  json::sax_parse(text, &sniff, json::input_format_t::json, false);
  return sniff.found;
}

// What a scene check reports of a scene for the admission of a job: frames, size, triangles, lights,
// pixels, outputs (meshes and scene files held are the caller's).
void set_scene_costs(const Scene& s, proto::SceneCheckReply& r) {
  r.frames = s.cameras.size();
  r.width = s.width;
  r.height = s.height;
  r.batch = s.batch;
  r.triangles = scene_triangles(s);
  r.lights = s.lights.size();
  r.pixels = std::uint64_t(s.width) * std::uint64_t(s.height) * r.frames;
  r.outputs = s.outputs;
}

Out<proto::SceneCheckReply> op_scene_check(Worker& w, const proto::SceneCheckRequest& req, const std::string& payload) {
  if (has_top_level_key(payload, "gbuffer")) return check_relight(w, req, payload);
  if (has_top_level_key(payload, "gltf")) return check_gltf_wrapper(w, req, payload);
  const auto scene = load_scene(w, payload, "", req.holders);
  const Scene& s = *scene;
  Out<proto::SceneCheckReply> out;
  auto& r = out.reply;
  set_scene_costs(s, r);
  for (const Object& o : s.objects)
    if (o.mesh.kind == MeshRef::Kind::stored) {
      const std::string hex = o.mesh.key.substr(7);  // "sha256:" checked by lookup_stored
      if (std::find(r.meshes.begin(), r.meshes.end(), hex) == r.meshes.end()) r.meshes.push_back(hex);
    }
  return out;
}

std::string encode_image(const std::vector<Frame>& frames, const Outputs& outputs, bool batch, proto::ImageEncoding e) {
  if (e == proto::ImageEncoding::png) return to_string(encode_preview_png(make_preview(frames, preview_options(frames.size()))));
  return to_string(encode_exr(frames, outputs, batch));
}

// A glTF scene as POST /v1/render renders it (render/scene/gltf_scene.h maps the file as the CLI and
// Drake's route map it): from a glTF body, or from the stored file a JSON wrapper names (top-level
// "gltf", parse_gltf_wrapper) with the wrapper's overrides applied. A file without
// KHR_lights_punctual, and a request that gives no lights, is lit by the default rig, whose camera
// lights follow each camera (so each frame is rendered on its own then).
struct GltfRender {
  GltfScene g;
  bool rig_lit = false;
  std::string stored;  // the wrapper's glTF (64 hex), empty for a body
  std::string scene_cache;  // the wrapper's file: "hit" or "miss" of the worker's GltfAssetCache
};

void light_by_rig(const LightRig& rig, Scene& s) {
  s.ambient = rig.ambient;
  s.background = rig.background;
  s.lights = rig_lights(rig, s.cameras.at(0).view);
}

GltfRender gltf_from_body(Worker& w, const proto::RenderRequest& req, const std::string& payload) {
  GltfSceneOptions o;
  if (req.width > 0) o.width = req.width;
  if (req.height > 0) o.height = req.height;
  o.camera = static_cast<int>(std::clamp<std::int64_t>(req.camera, -1, std::numeric_limits<int>::max()));
  const auto bytes = std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(payload.data()),
                                                   payload.size());
  GltfRender r;
  r.g = load_gltf_scene(bytes, req.format == "glb", o, w.limits);
  r.rig_lit = !r.g.file_has_lights;
  if (r.rig_lit) light_by_rig(w.default_rig, r.g.scene);
  check_cost(r.g.scene, w.limits);
  return r;
}

GltfRender gltf_from_wrapper(Worker& w, const std::string& payload, const std::vector<std::string>& holders) {
  const GltfWrapper x = parse_gltf_wrapper(payload, w.limits);
  const char* unknown = "no glTF scene with this id (upload it to /v1/scenes first)";
  // Held by the caller and still stored (checked before the cache, as for every blob cache).
  const std::string path = usable_blob(w, holders, "scenes", x.gltf);
  if (path.empty()) throw RequestError("/gltf", unknown);
  GltfSceneOptions o;
  o.width = x.width;
  o.height = x.height;
  o.camera = x.gltf_camera;
  o.require_camera = x.cameras.empty();
  GltfRender r;
  r.stored = x.gltf;
  try {
    // The parsed file from the worker's cache (shared with Drake's route), else read and parsed once;
    // the mapping onto a scene (cheap) runs for every call with its options.
    bool hit = false;
    const auto asset = w.drake->scenes().get(
        x.gltf,
        [&] {
          std::string file;
          if (!read_whole_file(path, file, w.limits.max_mesh_bytes)) throw RequestError("/gltf", unknown);
          return file;
        },
        w.limits, &hit);
    r.scene_cache = hit ? "hit" : "miss";
    r.g = gltf_to_scene(*asset, o, w.limits);
  } catch (const RequestError& e) {
    if (e.path() == "/camera") throw RequestError("/gltf_camera", e.rule());  // the option's name in this body
    if (e.path() == "/cameras")
      throw RequestError("/camera", "required: the glTF places no camera in its scene (give camera or cameras)");
    throw;
  }
  Scene& s = r.g.scene;
  if (!x.cameras.empty()) {
    s.cameras = x.cameras;
    s.batch = x.batch;
  }
  r.rig_lit = !r.g.file_has_lights && !x.lights;
  if (x.lights) s.lights = *x.lights;
  if (r.rig_lit) light_by_rig(w.default_rig, s);
  if (x.ambient) s.ambient = *x.ambient;
  if (x.background) s.background = *x.background;
  if (x.shading) s.shading = *x.shading;
  if (x.outputs) s.outputs = *x.outputs;
  for (std::size_t i = 0; i < s.objects.size(); ++i) check_texture_coordinates(s, i);  // a gouraud override
  check_scene_float_ranges(s, w.limits);  // the given cameras with the file's transforms
  check_cost(s, w.limits);
  return r;
}

Out<proto::RenderReply> op_render_gltf(Worker& w, const proto::RenderRequest& req, const std::string& payload) {
  const auto t0 = std::chrono::steady_clock::now();
  GltfRender gr = req.format == "json" ? gltf_from_wrapper(w, payload, req.holders) : gltf_from_body(w, req, payload);
  Scene& s = gr.g.scene;
  const auto t1 = std::chrono::steady_clock::now();
  run_hook(w, req.hook);
  PhaseTimes times;
  std::vector<Frame> frames;
  if (gr.rig_lit && s.cameras.size() > 1 && !w.default_rig.camera_lights.empty()) {
    Scene one = s;
    one.batch = false;
    for (const Camera& cam : s.cameras) {
      one.cameras = {cam};
      one.lights = rig_lights(w.default_rig, cam.view);
      PhaseTimes t;
      std::vector<Frame> f = w.renderer->render(one, &t);
      for (const auto& [phase, ms] : t) times[phase] += ms;
      frames.push_back(std::move(f.at(0)));
    }
  } else {
    frames = w.renderer->render(s, &times);
  }
  const auto t2 = std::chrono::steady_clock::now();
  Out<proto::RenderReply> out;
  out.payload = encode_image(frames, s.outputs, s.batch, req.accept);
  const auto t3 = std::chrono::steady_clock::now();
  auto& r = out.reply;
  r.timings["parse"] = Ms(t1 - t0).count();
  for (const auto& [phase, ms] : times) r.timings[phase] = ms;
  r.timings["encode"] = Ms(t3 - t2).count();
  r.frames = frames.size();
  r.triangles = scene_triangles(s) * frames.size();
  r.pixels = std::uint64_t(s.width) * std::uint64_t(s.height) * frames.size();
  w.renderer->recycle(std::move(frames), frame_pool_bytes(w));
  r.backend = w.renderer->backend_name();
  r.device = w.renderer->device_name();
  r.encoding = req.accept;
  r.warnings = std::move(gr.g.warnings);
  r.scene_cache = gr.scene_cache;
  return out;
}

// POST /v1/scenes: the uploaded glTF mapped once (so a bad file is refused now); the server keeps
// the file itself.
Out<proto::SceneImportReply> op_scene_import(Worker& w, const proto::SceneImportRequest& req,
                                             const std::string& payload) {
  run_hook(w, req.hook);
  GltfSceneOptions o;
  o.require_camera = false;
  const auto bytes = std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(payload.data()),
                                                   payload.size());
  const GltfScene g = load_gltf_scene(bytes, req.format == "glb", o, w.limits);
  Out<proto::SceneImportReply> out;
  auto& r = out.reply;
  r.format = req.format;
  r.cameras = g.scene.cameras.size();
  r.lights = g.file_has_lights ? g.scene.lights.size() : 0;
  r.objects = g.scene.objects.size();
  r.triangles = scene_triangles(g.scene);
  r.warnings = g.warnings;
  return out;
}

Out<proto::RenderReply> op_render(Worker& w, const proto::RenderRequest& req, const std::string& payload) {
  if (req.format != "json" || has_top_level_key(payload, "gltf")) return op_render_gltf(w, req, payload);
  const auto t0 = std::chrono::steady_clock::now();
  const std::uint64_t hits0 = w.textures.hits(), misses0 = w.textures.misses(),
                      evictions0 = w.textures.evictions();
  const auto scene = load_scene(w, payload, req.cache_key, req.holders);
  const auto t1 = std::chrono::steady_clock::now();
  run_hook(w, req.hook);
  const Scene* target = scene.get();
  PhaseTimes times;
  Out<proto::RenderReply> out;
  auto& r = out.reply;
  std::size_t frame_count = 0;
  if (req.accept == proto::ImageEncoding::exr) {
    // Pipelined: frame i encodes while frame i + 1 renders; "encode" is the encoder's own time,
    // which overlaps the backend's phases in a batch (docs/api.md, Server-Timing).
    BatchExrOptions bo;
    bo.recycle_bytes = frame_pool_bytes(w);  // the frames go back to the pool as they are encoded
    bo.as_text = true;                       // the file is written into the payload itself
    BatchExrResult b = render_batch_exr(*w.renderer, *target, bo, &times);
    out.payload = std::move(b.text);
    r.timings["encode"] = b.encode_ms;
    frame_count = b.frames;
  } else {
    std::vector<Frame> frames = w.renderer->render(*target, &times);
    const auto t2 = std::chrono::steady_clock::now();
    out.payload = encode_image(frames, target->outputs, target->batch, req.accept);
    r.timings["encode"] = Ms(std::chrono::steady_clock::now() - t2).count();
    frame_count = frames.size();
    w.renderer->recycle(std::move(frames), frame_pool_bytes(w));  // the next request's frames reuse this memory
  }
  r.timings["parse"] = Ms(t1 - t0).count();
  for (const auto& [phase, ms] : times) r.timings[phase] = ms;
  r.frames = frame_count;
  r.triangles = scene_triangles(*target) * frame_count;
  r.pixels = std::uint64_t(target->width) * std::uint64_t(target->height) * frame_count;
  r.backend = w.renderer->backend_name();
  r.device = w.renderer->device_name();
  r.encoding = req.accept;
  r.texture_cache_hits = w.textures.hits() - hits0;  // what this request's stored textures did
  r.texture_cache_misses = w.textures.misses() - misses0;
  r.texture_cache_evictions = w.textures.evictions() - evictions0;
  return out;
}

std::vector<Frame> read_own_exr(const std::string& path) {
  std::string bytes;
  if (!read_whole_file(path, bytes, 16ull << 30)) throw std::runtime_error("cannot read " + path);
  return decode_exr(to_bytes(bytes), ExrReadPolicy{});
}

// The frames' compressed chunks copied into one multi-part file (no decode, no re-encode).
Out<proto::AssembleReply> op_assemble(Worker&, const proto::AssembleRequest& req, const std::string&) {
  return {{}, to_string(assemble_exr_files(req.files, req.outputs))};
}

Out<proto::PreviewReply> op_preview(Worker&, const proto::PreviewRequest& req, const std::string&) {
  const auto frames = read_own_exr(req.file);
  return {{}, to_string(encode_preview_png(make_preview(frames, preview_options(frames.size()))))};
}

std::vector<Frame> decode_untrusted(const std::vector<std::uint8_t>& bytes, const Limits& limits) {
  ExrReadPolicy policy;
  policy.untrusted = true;
  policy.max_width = policy.max_height = limits.max_image_side;
  try {
    return decode_exr(bytes, policy);
  } catch (const std::bad_alloc&) {
    throw;
  } catch (const std::exception& e) {
    std::cerr << "clshade-worker: G-buffer rejected: " << e.what() << std::endl;
    // A non-finite value is named: the text after the part's name is ours alone (checked here).
    static const std::regex kNonFinite(
        R"re(: ((NaN|infinite) value in channel group "(rgba|z|n|p|albedo)" at pixel \([0-9]+, [0-9]+\))$)re");
    std::smatch m;
    const std::string what = e.what();
    if (std::regex_search(what, m, kNonFinite))
      throw Failure{422, "invalid_gbuffer", "the G-buffer has a " + m[1].str() + ": values must be finite", ""};
    throw Failure{422, "invalid_gbuffer",
                  "not a readable G-buffer EXR: only single-part flat scanline or tiled files with NONE, RLE, "
                  "ZIPS or ZIP compression, finite values and at most " +
                      std::to_string(limits.max_image_side) + " pixels a side are accepted",
                  ""};
  }
}

void check_gbuffer(const std::vector<Frame>& frames) {
  if (frames.size() != 1) throw Failure{422, "invalid_gbuffer", "a G-buffer must be a single-part EXR", ""};
  const Frame& f = frames[0];
  std::string missing;
  if (f.position.empty()) missing += " P (P.X, P.Y, P.Z)";
  if (f.normal.empty()) missing += " N (N.X, N.Y, N.Z)";
  if (f.id.empty()) missing += " id";
  if (!missing.empty())
    throw Failure{422, "invalid_gbuffer",
                  "a G-buffer needs the channels P.X/P.Y/P.Z, N.X/N.Y/N.Z and id; this one has no" + missing, ""};
}

// The decoded G-buffer planes of a checked single-part EXR (check_gbuffer).
GBuffer to_gbuffer(Frame&& f) {
  GBuffer g;
  g.width = f.width;
  g.height = f.height;
  g.id = std::move(f.id);
  g.normal = std::move(f.normal);
  g.position = std::move(f.position);
  g.z = std::move(f.z);
  g.albedo = std::move(f.albedo);
  return g;
}

// Decoded and checked once, at upload: the reply payload is the store's ready-to-shade form.
Out<proto::GbufferImportReply> op_gbuffer_import(Worker& w, const proto::GbufferImportRequest&,
                                                 const std::string& payload) {
  auto frames = decode_untrusted(to_bytes(payload), w.limits);
  check_gbuffer(frames);
  const Frame& f = frames[0];
  Out<proto::GbufferImportReply> out;
  out.reply.width = f.width;
  out.reply.height = f.height;
  out.reply.channels = {OutputChannel::p, OutputChannel::n, OutputChannel::id};
  if (!f.albedo.empty()) out.reply.channels.push_back(OutputChannel::albedo);
  if (!f.z.empty()) out.reply.channels.push_back(OutputChannel::z);
  if (!f.rgba.empty()) out.reply.channels.push_back(OutputChannel::rgba);
  out.payload = serialize_gbuffer(to_gbuffer(std::move(frames[0])));
  return out;
}

// Decoded in full once, at upload (a truncated or damaged file is refused now, not at render time).
Out<proto::TextureImportReply> op_texture_import(Worker& w, const proto::TextureImportRequest&,
                                                 const std::string& payload) {
  const auto bytes = std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(payload.data()),
                                                   payload.size());
  const DecodedImage image = decode_image(bytes, w.limits);  // limits checked from the header first
  ImageFormat format = ImageFormat::png;
  image_format_sniff(bytes, &format);
  Out<proto::TextureImportReply> out;
  out.reply.format = image_format_name(format);
  out.reply.width = image.width;
  out.reply.height = image.height;
  out.reply.channels = image.channels;
  out.reply.bits = image.bits;
  return out;
}

// The G-buffer `hex` from the worker's cache, else from the store (its ready-to-shade form).
GBufferEntry find_gbuffer(Worker& w, const std::string& hex, bool* hit) {
  if (const GBufferEntry* e = w.gbuffers.get(hex)) {
    *hit = true;
    return *e;
  }
  *hit = false;
  std::string bytes;
  if (!read_whole_file(blob_path(w.store, "gbuffers", hex), bytes, 16ull << 30))
    throw RequestError("/gbuffer", "no G-buffer with this id (upload it to /v1/gbuffers first)");
  GBufferEntry e;
  try {
    GBuffer g = deserialize_gbuffer(bytes, w.limits.max_image_side);
    g.key = hex;  // content-addressed: the renderer may keep it on the device for the next rig's call
    e.gbuffer = std::make_shared<const GBuffer>(std::move(g));
  } catch (const GBufferFormatError& err) {
    std::cerr << "clshade-worker: stored G-buffer " << hex << ": " << err.what() << std::endl;
    throw Failure{500, "internal_error", "the stored G-buffer is unreadable (details are in the server log)", ""};
  }
  e.facts = gbuffer_facts(*e.gbuffer);
  w.gbuffers.put(hex, e, bytes.size());
  return e;
}

// A /v1/shade body parsed once with the contract's rules, and its G-buffer: the size comes from the
// cache or the store (no EXR decode: it was decoded at upload).
struct ParsedRelight {
  RelightRequest request;
  std::shared_ptr<const GBuffer> gbuffer;
  GBufferFacts facts;
  bool hit = false;  // the G-buffer came from the worker's cache
};
ParsedRelight parse_relight_body(Worker& w, const std::string& payload, const std::vector<std::string>& holders) {
  ParsedRelight p;
  p.request = parse_relight(payload, w.limits, [&](const std::string& hex) {
    // Before the cache: a G-buffer in this worker's memory is still only for the tenants holding it,
    // and only while it is stored.
    if (usable_blob(w, holders, "gbuffers", hex).empty())
      throw RequestError("/gbuffer", "no G-buffer with this id (upload it to /v1/gbuffers first)");
    const GBufferEntry e = find_gbuffer(w, hex, &p.hit);
    p.gbuffer = e.gbuffer;
    p.facts = e.facts;
    return GBufferSize{p.gbuffer->width, p.gbuffer->height};
  });
  return p;
}

// A relight job's submission: the body checked as /v1/shade checks it (relight_setups included), not shaded.
Out<proto::SceneCheckReply> check_relight(Worker& w, const proto::SceneCheckRequest& req, const std::string& payload) {
  const ParsedRelight p = parse_relight_body(w, payload, req.holders);
  (void)relight_setups(p.request, p.facts);  // object_materials vs the G-buffer's ids, channels it lacks
  Out<proto::SceneCheckReply> out;
  auto& r = out.reply;
  r.frames = p.request.rigs.size();
  r.width = p.gbuffer->width;
  r.height = p.gbuffer->height;
  r.batch = p.request.batch;
  for (const RelightRig& rig : p.request.rigs) r.lights = std::max<std::uint64_t>(r.lights, rig.scene.lights.size());
  r.pixels = std::uint64_t(r.width) * std::uint64_t(r.height) * r.frames;
  r.outputs = p.request.rigs.at(0).scene.outputs;
  r.relight = true;
  r.gbuffers = {p.request.gbuffer};
  return out;
}

// A render job whose body is a glTF wrapper: checked and costed as POST /v1/render would, not rendered.
Out<proto::SceneCheckReply> check_gltf_wrapper(Worker& w, const proto::SceneCheckRequest& req,
                                               const std::string& payload) {
  const GltfRender gr = gltf_from_wrapper(w, payload, req.holders);
  const Scene& s = gr.g.scene;
  Out<proto::SceneCheckReply> out;
  auto& r = out.reply;
  set_scene_costs(s, r);
  r.scenes = {gr.stored};
  return out;
}

Out<proto::RenderReply> op_shade(Worker& w, const proto::ShadeRequest& req, const std::string& payload) {
  const auto t0 = std::chrono::steady_clock::now();
  ParsedRelight p = parse_relight_body(w, payload, req.holders);
  RelightRequest& rr = p.request;
  const bool hit = p.hit;
  const GBufferFacts& facts = p.facts;
  const GBuffer& g = *p.gbuffer;
  const auto t1 = std::chrono::steady_clock::now();
  run_hook(w, req.hook);
  PhaseTimes times;
  Out<proto::RenderReply> out;
  double encode_ms = 0;
  if (req.accept == proto::ImageEncoding::png) {
    std::vector<Frame> shaded = relight(*w.renderer, rr, g, facts, &times);
    const auto t2 = std::chrono::steady_clock::now();
    out.payload = to_string(encode_preview_png(make_preview(shaded, PreviewOptions{})));
    encode_ms = Ms(std::chrono::steady_clock::now() - t2).count();
    w.renderer->recycle(std::move(shaded), frame_pool_bytes(w));  // the next request's frames reuse this memory
  } else {
    // Rig i + 1 shades while rig i is compressed (render/relight.h): a few frames in memory, not one per rig.
    BatchExrOptions bo;
    bo.recycle_bytes = frame_pool_bytes(w);
    bo.as_text = true;  // the file is written into the payload itself
    BatchExrResult b = relight_batch_exr(*w.renderer, rr, g, facts, bo, &times);
    out.payload = std::move(b.text);
    encode_ms = b.encode_ms;  // the encoder thread's busy time, beside the shading
  }
  const auto t2 = std::chrono::steady_clock::now();
  auto& r = out.reply;
  r.timings = {{"parse", Ms(t1 - t0).count()}, {"encode", encode_ms}};
  for (const auto& [phase, ms] : times) r.timings[phase] += ms;
  if (!times.count("shade")) r.timings["shade"] = Ms(t2 - t1).count();
  r.frames = rr.rigs.size();
  r.triangles = 0;
  r.pixels = std::uint64_t(g.width) * std::uint64_t(g.height) * r.frames;
  r.backend = w.renderer->backend_name();
  r.device = w.renderer->device_name();
  r.encoding = req.accept;
  r.gbuffer_cache = hit ? "hit" : "miss";
  return out;
}

// The "slow:MS" hook of a job_frames call delays each frame by MS (a job's frames then take known
// time, as they did when every frame was its own call); other hooks run once, first.
int job_hook(Worker& w, const std::string& hook) {
  if (w.test_hooks && hook.rfind("slow:", 0) == 0) return std::clamp(std::atoi(hook.c_str() + 5), 0, 600000);
  run_hook(w, hook);
  return 0;
}

void store_job_frame(const proto::JobFramesRequest& req, std::size_t k, const std::vector<std::uint8_t>& exr,
                     int slow_ms) {
  if (slow_ms > 0) std::this_thread::sleep_for(std::chrono::milliseconds(slow_ms));
  write_file_atomic(req.files.at(k), std::string_view(reinterpret_cast<const char*>(exr.data()), exr.size()),
                    req.tmp_dir);
}

// A relight job's rigs: shaded in one call (the G-buffer goes to the device once) as a pipeline,
// each rig encoded and stored on the encoder thread while the next one shades.
Out<proto::RenderReply> job_rigs(Worker& w, const proto::JobFramesRequest& req, const std::string& payload) {
  const auto t0 = std::chrono::steady_clock::now();
  ParsedRelight p = parse_relight_body(w, payload, req.holders);
  RelightRequest& rr = p.request;
  std::vector<RelightRig> some;
  for (const std::uint64_t n : req.frames) {
    if (n >= rr.rigs.size()) throw Failure{404, "not_found", "no such rig", ""};
    some.push_back(std::move(rr.rigs[static_cast<std::size_t>(n)]));  // `frames` has no repeats
  }
  rr.rigs = std::move(some);
  rr.batch = false;
  const int slow_ms = job_hook(w, req.hook);
  const auto t1 = std::chrono::steady_clock::now();
  PhaseTimes times;
  BatchExrOptions bo;
  bo.recycle_bytes = frame_pool_bytes(w);
  const BatchExrResult b = relight_frames_exr(
      *w.renderer, rr, *p.gbuffer, p.facts,
      [&](std::size_t k, const std::vector<std::uint8_t>& exr) { store_job_frame(req, k, exr, slow_ms); }, bo, &times);
  const auto t2 = std::chrono::steady_clock::now();
  Out<proto::RenderReply> out;
  auto& r = out.reply;
  r.timings = {{"parse", Ms(t1 - t0).count()}, {"encode", b.encode_ms}};
  for (const auto& [phase, ms] : times) r.timings[phase] += ms;
  if (!times.count("shade")) r.timings["shade"] = Ms(t2 - t1).count();
  r.frames = rr.rigs.size();
  r.pixels = std::uint64_t(p.gbuffer->width) * std::uint64_t(p.gbuffer->height) * r.frames;
  r.backend = w.renderer->backend_name();
  r.device = w.renderer->device_name();
  r.gbuffer_cache = p.hit ? "hit" : "miss";
  return out;
}

// A render job whose body is a glTF wrapper (a top-level "gltf"): the stored file's parse from the
// worker's cache (parsed on the job's first call there), mapped once per call, then each asked camera rendered on its own (the default rig's camera lights follow each
// camera, as POST /v1/render lights them), encoded and stored in turn.
Out<proto::RenderReply> job_gltf_frames(Worker& w, const proto::JobFramesRequest& req, const std::string& payload) {
  const auto t0 = std::chrono::steady_clock::now();
  const GltfRender gr = gltf_from_wrapper(w, payload, req.holders);
  const Scene& s = gr.g.scene;
  for (const std::uint64_t n : req.frames)
    if (n >= s.cameras.size()) throw Failure{404, "not_found", "no such frame", ""};
  const int slow_ms = job_hook(w, req.hook);
  const auto t1 = std::chrono::steady_clock::now();
  PhaseTimes times;
  double encode_ms = 0;
  Scene one = s;
  one.batch = false;
  for (std::size_t k = 0; k < req.frames.size(); ++k) {
    one.cameras = {s.cameras[static_cast<std::size_t>(req.frames[k])]};
    if (gr.rig_lit) one.lights = rig_lights(w.default_rig, one.cameras[0].view);
    PhaseTimes t;
    std::vector<Frame> f = w.renderer->render(one, &t);
    for (const auto& [phase, ms] : t) times[phase] += ms;
    const auto a = std::chrono::steady_clock::now();
    const std::vector<std::uint8_t> exr = encode_exr(f, one.outputs, false);
    encode_ms += Ms(std::chrono::steady_clock::now() - a).count();
    store_job_frame(req, k, exr, slow_ms);
    w.renderer->recycle(std::move(f), frame_pool_bytes(w));
  }
  Out<proto::RenderReply> out;
  auto& r = out.reply;
  r.timings["parse"] = Ms(t1 - t0).count();
  for (const auto& [phase, ms] : times) r.timings[phase] = ms;
  r.timings["encode"] = encode_ms;
  r.frames = req.frames.size();
  r.triangles = scene_triangles(s) * r.frames;
  r.pixels = std::uint64_t(s.width) * std::uint64_t(s.height) * r.frames;
  r.backend = w.renderer->backend_name();
  r.device = w.renderer->device_name();
  r.scene_cache = gr.scene_cache;
  return out;
}

// A job's frames (protocol::JobFramesRequest): a scene's cameras through the pipeline, each frame
// stored by rename as soon as it is encoded while the next one renders.
Out<proto::RenderReply> op_job_frames(Worker& w, const proto::JobFramesRequest& req, const std::string& payload) {
  if (req.frames.empty()) throw Failure{500, "internal_error", "a job_frames call without frames", ""};
  if (req.relight) return job_rigs(w, req, payload);
  if (has_top_level_key(payload, "gltf")) return job_gltf_frames(w, req, payload);
  const auto t0 = std::chrono::steady_clock::now();
  const auto scene = load_scene(w, payload, req.cache_key, req.holders);
  Scene some = *scene;
  some.cameras.clear();
  for (const std::uint64_t n : req.frames) {
    if (n >= scene->cameras.size()) throw Failure{404, "not_found", "no such frame", ""};
    some.cameras.push_back(scene->cameras[static_cast<std::size_t>(n)]);
  }
  some.batch = false;
  const int slow_ms = job_hook(w, req.hook);
  const auto t1 = std::chrono::steady_clock::now();
  PhaseTimes times;
  BatchExrOptions bo;
  bo.recycle_bytes = frame_pool_bytes(w);
  const BatchExrResult b = render_frames_exr(
      *w.renderer, some,
      [&](std::size_t k, const std::vector<std::uint8_t>& exr) { store_job_frame(req, k, exr, slow_ms); }, bo, &times);
  Out<proto::RenderReply> out;
  auto& r = out.reply;
  r.timings["parse"] = Ms(t1 - t0).count();
  for (const auto& [phase, ms] : times) r.timings[phase] = ms;
  r.timings["encode"] = b.encode_ms;  // the encoder thread's time (with the stores), beside the render
  r.frames = b.frames;
  r.triangles = scene_triangles(some) * b.frames;
  r.pixels = std::uint64_t(some.width) * std::uint64_t(some.height) * b.frames;
  r.backend = w.renderer->backend_name();
  r.device = w.renderer->device_name();
  return out;
}

Out<proto::DrakeRenderReply> op_drake_render(Worker& w, const proto::DrakeRenderRequest& req,
                                             const std::string& payload) {
  run_hook(w, req.hook);
  DrakeImage img = w.drake->render(req.request, payload);
  Out<proto::DrakeRenderReply> out;
  auto& r = out.reply;
  r.timings = img.times;
  r.cache_hit = img.cache_hit;
  r.triangles = img.triangles;
  r.pixels = std::uint64_t(req.request.width) * std::uint64_t(req.request.height);
  r.backend = w.renderer->backend_name();
  r.content_type = img.content_type;
  out.payload = std::move(img.bytes);
  return out;
}

WireMessage error_reply(int status, const std::string& code, const std::string& message, const std::string& path = "",
                        bool restart = false) {
  return proto::error_message(proto::ErrorReply{status, code, message, path, restart});
}

// Decodes the typed request of `req`'s operation, runs `fn`, encodes its reply. Client-facing
// errors become error replies here.
template <class Request, class Fn>
WireMessage serve(Worker& w, const WireMessage& req, Fn fn) {
  Request typed;
  std::string why;
  if (!proto::from_json(req.header, typed, why)) {
    std::cerr << "clshade-worker: malformed " << proto::op_name(Request::op) << " request: " << why << std::endl;
    return error_reply(500, "internal_error", "internal error (details are in the server log)");
  }
  if constexpr (requires { typed.hook; }) {
    // Test hook: a reply the parent cannot decode (a string where a count belongs).
    if (w.test_hooks && typed.hook == "bad_reply") {
      WireMessage bad;
      bad.header = {{"ok", true}, {"frames", "three"}};
      return bad;
    }
  }
  const auto t0 = std::chrono::steady_clock::now();
  auto out = fn(w, typed, req.payload);
  if constexpr (requires { out.reply.worker_ms; }) out.reply.worker_ms = Ms(std::chrono::steady_clock::now() - t0).count();
  return proto::reply_message(out.reply, std::move(out.payload));
}

// `restart` is set when the worker must exit after this reply (it ran out of memory).
WireMessage dispatch(Worker& w, const WireMessage& req, bool* restart) {
  proto::Op op;
  if (!proto::request_op(req, &op)) {
    std::cerr << "clshade-worker: request without a known \"op\"" << std::endl;
    return error_reply(500, "internal_error", "unknown worker operation");
  }
  try {
    switch (op) {
      case proto::Op::mesh_import: return serve<proto::MeshImportRequest>(w, req, op_mesh_import);
      case proto::Op::scene_check: return serve<proto::SceneCheckRequest>(w, req, op_scene_check);
      case proto::Op::render: return serve<proto::RenderRequest>(w, req, op_render);
      case proto::Op::assemble: return serve<proto::AssembleRequest>(w, req, op_assemble);
      case proto::Op::preview: return serve<proto::PreviewRequest>(w, req, op_preview);
      case proto::Op::gbuffer_import: return serve<proto::GbufferImportRequest>(w, req, op_gbuffer_import);
      case proto::Op::shade: return serve<proto::ShadeRequest>(w, req, op_shade);
      case proto::Op::drake_render: return serve<proto::DrakeRenderRequest>(w, req, op_drake_render);
      case proto::Op::texture_import: return serve<proto::TextureImportRequest>(w, req, op_texture_import);
      case proto::Op::job_frames: return serve<proto::JobFramesRequest>(w, req, op_job_frames);
      case proto::Op::scene_import: return serve<proto::SceneImportRequest>(w, req, op_scene_import);
      case proto::Op::init: break;  // only the first message
    }
    return error_reply(500, "internal_error", "unexpected worker operation");
  } catch (const DrakeError& e) {
    return error_reply(e.status(), "invalid_request", e.what());
  } catch (const Failure& f) {
    return error_reply(f.status, f.code, f.message, f.path);
  } catch (const std::bad_alloc&) {
    *restart = true;
    return error_reply(500, "worker_out_of_memory", "the worker ran out of memory (--worker-memory-mb) and was replaced",
                       "", true);
  } catch (const std::exception& e) {
    if (const auto reply = proto::library_error(e)) return proto::error_message(*reply);
    std::cerr << "clshade-worker: " << proto::op_name(op) << " failed: " << e.what() << std::endl;
    return error_reply(500, "internal_error", "internal error (details are in the server log)");
  }
}

// Reads the init request, applies it, builds the renderer and warms it up. Throws on failure.
void start(Worker& w, const WireMessage& message) {
  proto::InitRequest init;
  std::string why;
  proto::Op op;
  if (!proto::request_op(message, &op) || op != proto::Op::init)
    throw std::runtime_error("the first message is not \"init\"");
  if (!proto::from_json(message.header, init, why)) throw std::runtime_error("malformed init request: " + why);
  w.limits = init.limits;
  w.store = init.store;
  w.test_hooks = init.test_hooks;
  w.memory_limit = init.memory_limit_bytes;
  w.gbuffers.set_max_bytes(init.gbuffer_cache_bytes);
  w.textures.set_max_bytes(init.texture_cache_bytes);
  apply_memory_limit(w.memory_limit);
  set_exr_threads(init.encode_threads);  // the server's default: max(1, CPUs / workers)
  BackendChoice backend;
  backend.backend = init.backend;
  backend.cl_device = init.cl_device;
  backend.binary_cache = init.cl_binary_cache;  // the server's --cl-binary-cache, resolved
  w.renderer = make_renderer(backend);
  DrakeOptions drake;
  drake.rig = init.drake.lights.empty() ? default_drake_rig() : parse_light_rig(init.drake.lights, w.limits);
  drake.depth = init.drake.depth == "png16" ? DrakeDepthFormat::png16 : DrakeDepthFormat::tiff32;
  drake.cache_entries = static_cast<std::size_t>(init.drake.cache_entries);
  drake.cache_bytes = init.drake.cache_bytes;
  w.drake = std::make_unique<DrakeRenderer>(*w.renderer, drake, w.limits);
  // Warm-up: builds the kernels and runs the whole pipeline once, so the first request pays no compile.
  const Scene scene = scenarios::warmup_scene();  // also a kernel-vs-reference test scenario
  const auto frames = w.renderer->render(scene, nullptr);
  (void)encode_exr(frames, scene.outputs, false);
}
}  // namespace

int run_worker(int fd) {
  Worker w;
  w.fd = fd;
  WireMessage init;
  if (read_message(fd, init, 1 << 20, Clock::time_point::max()) != WireStatus::ok) return 2;
  try {
    start(w, init);
  } catch (const std::exception& e) {
    write_message(fd, error_reply(500, "startup_failed", std::string("worker start-up failed: ") + e.what()),
                  Clock::time_point::max());
    return 2;
  }
  const proto::InitReply ready{w.renderer->backend_name(), w.renderer->device_name(), ::getpid()};
  if (write_message(fd, proto::reply_message(ready), Clock::time_point::max()) != WireStatus::ok) return 2;

  for (;;) {
    WireMessage req;
    const WireStatus st = read_message(fd, req, 16ull << 30, Clock::time_point::max());
    if (st == WireStatus::eof) return 0;
    if (st != WireStatus::ok) return 2;
    bool restart = false;
    const WireMessage reply = dispatch(w, req, &restart);
    if (write_message(fd, reply, Clock::time_point::max()) != WireStatus::ok) return 2;
    if (restart) return 4;
  }
}

}  // namespace clshade::server
