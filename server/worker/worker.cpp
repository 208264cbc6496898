// Worker operations (header "op"): init, mesh_import, scene_check, render, assemble, gbuffer_import,
// shade, preview. Errors become replies {ok:false, status, error, message, path}; only messages
// written for clients (RequestError, MeshError, CostError and our own) leave the process, anything
// else is logged here and answered with a generic 500.
#include "server/worker/worker.h"

#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <iostream>
#include <list>
#include <map>
#include <memory>
#include <new>
#include <thread>

#include <sys/resource.h>
#include <unistd.h>

#include "render/error.h"
#include "render/image/exr.h"
#include "render/image/preview.h"
#include "render/scene/projection.h"
#include "render/scenarios/scenarios.h"
#include "render/scene/scene_json.h"
#include "server/backend.h"
#include "server/config.h"
#include "server/worker/shade_gbuffer.h"
#include "server/store/sha256.h"
#include "server/store/store.h"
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

// An error with a status and a message written for the client.
struct Failure {
  int status;
  std::string code, message, path;
};

struct MeshCache {
  std::size_t max_bytes = 256u << 20;
  std::size_t bytes = 0;
  std::list<std::pair<std::string, std::shared_ptr<const Mesh>>> lru;  // front: newest

  std::shared_ptr<const Mesh> get(const std::string& hex) {
    for (auto it = lru.begin(); it != lru.end(); ++it)
      if (it->first == hex) {
        lru.splice(lru.begin(), lru, it);
        return it->second;
      }
    return nullptr;
  }
  void put(const std::string& hex, std::shared_ptr<const Mesh> m) {
    const std::size_t size = (m->positions.size() + m->normals.size() + m->indices.size()) * 4;
    lru.emplace_front(hex, std::move(m));
    bytes += size;
    while (bytes > max_bytes && lru.size() > 1) {
      const auto& back = lru.back().second;
      bytes -= (back->positions.size() + back->normals.size() + back->indices.size()) * 4;
      lru.pop_back();
    }
  }
};

struct Worker {
  int fd;
  std::unique_ptr<Renderer> renderer;
  Limits limits;
  std::string store;
  bool test_hooks = false;
  std::uint64_t memory_limit = 0;
  MeshCache meshes;
  std::string scene_key;  // cache of the last scene (a job renders it frame by frame)
  std::shared_ptr<Scene> scene;
};

std::vector<std::uint8_t> to_bytes(const std::string& s) { return {s.begin(), s.end()}; }
std::string to_string(const std::vector<std::uint8_t>& v) { return {v.begin(), v.end()}; }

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

void run_hook(Worker& w, const json& h) {
  if (!w.test_hooks) return;
  const std::string hook = h.value("hook", std::string());
  if (hook.empty()) return;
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

std::shared_ptr<const Mesh> lookup_stored(Worker& w, const MeshRef& ref) {
  if (ref.kind != MeshRef::Kind::stored) return nullptr;
  if (ref.key.rfind("sha256:", 0) != 0) return nullptr;
  const std::string hex = ref.key.substr(7);
  if (!is_sha256_hex(hex)) return nullptr;
  if (auto m = w.meshes.get(hex)) return m;
  std::string bytes;
  const std::uint64_t max = 24 + w.limits.max_vertices * 24 + w.limits.max_triangles * 12;
  if (!read_whole_file(w.store + "/meshes/" + hex + ".mesh", bytes, max)) return nullptr;
  auto m = std::make_shared<const Mesh>(deserialize_mesh(bytes, w.limits));
  w.meshes.put(hex, m);
  return m;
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

std::shared_ptr<Scene> load_scene(Worker& w, const std::string& text, const std::string& key) {
  if (!key.empty() && key == w.scene_key && w.scene) return w.scene;
  w.scene.reset();
  w.scene_key.clear();
  auto scene = std::make_shared<Scene>(parse_scene(text, w.limits));
  for (std::size_t i = 0; i < scene->objects.size(); ++i)
    if (scene->objects[i].mesh.kind == MeshRef::Kind::part)
      throw RequestError("/objects/" + std::to_string(i) + "/mesh",
                         "\"part:\" meshes are resolved by the CLI (--mesh NAME=PATH); upload the mesh to "
                         "/v1/meshes and use its \"sha256:...\" id");
  resolve_meshes(*scene, [&](const MeshRef& ref) { return lookup_stored(w, ref); }, w.limits);
  check_cost(*scene, w.limits);
  if (!key.empty()) {
    w.scene = scene;
    w.scene_key = key;
  }
  return scene;
}

json outputs_to_json(const Outputs& o) {
  static const std::map<OutputChannel, const char*> names{
      {OutputChannel::rgba, "rgba"}, {OutputChannel::z, "z"},           {OutputChannel::n, "n"},
      {OutputChannel::p, "p"},       {OutputChannel::albedo, "albedo"}, {OutputChannel::id, "id"}};
  json ch = json::array();
  for (auto c : o.channels) ch.push_back(names.at(c));
  return {{"channels", ch}, {"pixel_type", o.pixel_type == PixelType::half ? "half" : "float"},
          {"compression", o.compression}};
}

Outputs outputs_from_json(const json& j) {
  static const std::map<std::string, OutputChannel> names{
      {"rgba", OutputChannel::rgba}, {"z", OutputChannel::z},           {"n", OutputChannel::n},
      {"p", OutputChannel::p},       {"albedo", OutputChannel::albedo}, {"id", OutputChannel::id}};
  Outputs o;
  o.channels.clear();
  for (const auto& c : j.at("channels")) o.channels.push_back(names.at(c.get<std::string>()));
  o.pixel_type = j.at("pixel_type").get<std::string>() == "half" ? PixelType::half : PixelType::float32;
  o.compression = j.at("compression").get<std::string>();
  return o;
}

PreviewOptions preview_options(std::size_t frames) {
  PreviewOptions p;
  if (frames > 1) p.sheet_columns = static_cast<int>(std::ceil(std::sqrt(static_cast<double>(frames))));
  return p;
}

WireMessage op_mesh_import(Worker& w, const WireMessage& req) {
  const auto bytes = std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(req.payload.data()),
                                                   req.payload.size());
  MeshFormat format;
  const std::string name = req.header.value("format", std::string("auto"));
  if (name == "auto") format = mesh_format_sniff(bytes);
  else if (!mesh_format_from_name(name, &format)) throw Failure{400, "invalid_request", "unknown mesh format", ""};
  const Mesh mesh = import_mesh(bytes, format, w.limits);
  const Bounds b = mesh_bounds(mesh);
  WireMessage r;
  r.header = {{"ok", true},
              {"format", mesh_format_name(format)},
              {"vertices", mesh.vertex_count()},
              {"triangles", mesh.triangle_count()},
              {"bounds", {{b.min[0], b.min[1], b.min[2]}, {b.max[0], b.max[1], b.max[2]}}}};
  r.payload = serialize_mesh(mesh);
  return r;
}

json scene_stats(const Scene& s) {
  const std::uint64_t frames = s.cameras.size();
  return {{"frames", frames},
          {"width", s.width},
          {"height", s.height},
          {"batch", s.batch},
          {"triangles", scene_triangles(s)},
          {"lights", s.lights.size()},
          {"pixels", std::uint64_t(s.width) * std::uint64_t(s.height) * frames},
          {"outputs", outputs_to_json(s.outputs)}};
}

WireMessage op_scene_check(Worker& w, const WireMessage& req) {
  const auto scene = load_scene(w, req.payload, "");
  WireMessage r;
  r.header = scene_stats(*scene);
  r.header["ok"] = true;
  return r;
}

WireMessage op_render(Worker& w, const WireMessage& req) {
  const auto t0 = std::chrono::steady_clock::now();
  const auto scene = load_scene(w, req.payload, req.header.value("cache_key", std::string()));
  const auto t1 = std::chrono::steady_clock::now();
  run_hook(w, req.header);
  const long frame = req.header.value("frame", -1L);
  Scene one;
  const Scene* target = scene.get();
  if (frame >= 0) {
    if (static_cast<std::size_t>(frame) >= scene->cameras.size())
      throw Failure{404, "not_found", "no such frame", ""};
    one = *scene;
    one.cameras = {scene->cameras[static_cast<std::size_t>(frame)]};
    one.batch = false;
    target = &one;
  }
  PhaseTimes times;
  const std::vector<Frame> frames = w.renderer->render(*target, &times);
  const auto t2 = std::chrono::steady_clock::now();
  WireMessage r;
  const bool png = req.header.value("accept", std::string("exr")) == "png";
  if (png) r.payload = to_string(encode_png(make_preview(frames, preview_options(frames.size()))));
  else r.payload = to_string(encode_exr(frames, target->outputs, target->batch));
  const auto t3 = std::chrono::steady_clock::now();
  json timings = json::object();
  timings["parse"] = Ms(t1 - t0).count();
  for (const auto& [phase, ms] : times) timings[phase] = ms;
  timings["encode"] = Ms(t3 - t2).count();
  r.header = {{"ok", true},
              {"timings", timings},
              {"frames", frames.size()},
              {"triangles", scene_triangles(*target) * frames.size()},
              {"pixels", std::uint64_t(target->width) * std::uint64_t(target->height) * frames.size()},
              {"backend", w.renderer->backend_name()},
              {"device", w.renderer->device_name()},
              {"content_type", png ? "image/png" : "image/x-exr"}};
  return r;
}

std::vector<Frame> read_own_exr(const std::string& path) {
  std::string bytes;
  if (!read_whole_file(path, bytes, 16ull << 30)) throw std::runtime_error("cannot read " + path);
  return decode_exr(to_bytes(bytes), ExrReadPolicy{});
}

WireMessage op_assemble(Worker&, const WireMessage& req) {
  std::vector<Frame> frames;
  for (const auto& f : req.header.at("files")) {
    auto part = read_own_exr(f.get<std::string>());
    for (auto& p : part) frames.push_back(std::move(p));
  }
  WireMessage r;
  r.payload = to_string(encode_exr(frames, outputs_from_json(req.header.at("outputs")), true));
  r.header = {{"ok", true}};
  return r;
}

WireMessage op_preview(Worker&, const WireMessage& req) {
  const auto frames = read_own_exr(req.header.at("file").get<std::string>());
  WireMessage r;
  r.payload = to_string(encode_png(make_preview(frames, preview_options(frames.size()))));
  r.header = {{"ok", true}, {"content_type", "image/png"}};
  return r;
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
  if (f.position.empty() || f.normal.empty() || f.id.empty())
    throw Failure{422, "invalid_gbuffer", "a G-buffer needs the channels P.X/P.Y/P.Z, N.X/N.Y/N.Z and id", ""};
}

WireMessage op_gbuffer_import(Worker& w, const WireMessage& req) {
  const auto frames = decode_untrusted(to_bytes(req.payload), w.limits);
  check_gbuffer(frames);
  const Frame& f = frames[0];
  json channels = json::array({"p", "n", "id"});
  if (!f.albedo.empty()) channels.push_back("albedo");
  if (!f.z.empty()) channels.push_back("z");
  if (!f.rgba.empty()) channels.push_back("rgba");
  WireMessage r;
  r.header = {{"ok", true}, {"width", f.width}, {"height", f.height}, {"channels", channels}};
  return r;
}

WireMessage op_shade(Worker& w, const WireMessage& req) {
  const auto t0 = std::chrono::steady_clock::now();
  const json body = parse_strict_json(req.payload, w.limits);
  const std::string hex = shade_gbuffer_id(body);
  std::string bytes;
  if (!read_whole_file(w.store + "/gbuffers/" + hex + ".exr", bytes, 16ull << 30))
    throw RequestError("/gbuffer", "no G-buffer with this id (upload it to /v1/gbuffers first)");
  const auto frames = decode_untrusted(to_bytes(bytes), w.limits);
  check_gbuffer(frames);
  const ShadeRequest sr = parse_shade_request(body, frames[0].width, frames[0].height, w.limits);
  const auto t1 = std::chrono::steady_clock::now();
  run_hook(w, req.header);
  const Frame shaded = shade_gbuffer(frames[0], sr);
  const auto t2 = std::chrono::steady_clock::now();
  WireMessage r;
  const bool png = req.header.value("accept", std::string("exr")) == "png";
  if (png) r.payload = to_string(encode_png(make_preview({shaded}, PreviewOptions{})));
  else r.payload = to_string(encode_exr({shaded}, sr.scene.outputs, false));
  const auto t3 = std::chrono::steady_clock::now();
  r.header = {{"ok", true},
              {"timings", {{"parse", Ms(t1 - t0).count()}, {"shade", Ms(t2 - t1).count()},
                           {"encode", Ms(t3 - t2).count()}}},
              {"frames", 1},
              {"triangles", 0},
              {"pixels", std::uint64_t(shaded.width) * std::uint64_t(shaded.height)},
              {"backend", "reference"},
              {"device", "cpu (relight)"},
              {"content_type", png ? "image/png" : "image/x-exr"}};
  return r;
}

WireMessage error_reply(int status, const std::string& code, const std::string& message,
                        const std::string& path = "") {
  WireMessage r;
  r.header = {{"ok", false}, {"status", status}, {"error", code}, {"message", message}};
  if (!path.empty()) r.header["path"] = path;
  return r;
}

WireMessage dispatch(Worker& w, const WireMessage& req) {
  const std::string op = req.header.value("op", std::string());
  try {
    if (op == "mesh_import") return op_mesh_import(w, req);
    if (op == "scene_check") return op_scene_check(w, req);
    if (op == "render") return op_render(w, req);
    if (op == "assemble") return op_assemble(w, req);
    if (op == "preview") return op_preview(w, req);
    if (op == "gbuffer_import") return op_gbuffer_import(w, req);
    if (op == "shade") return op_shade(w, req);
    return error_reply(500, "internal_error", "unknown worker operation");
  } catch (const Failure& f) {
    return error_reply(f.status, f.code, f.message, f.path);
  } catch (const RequestError& e) {
    return error_reply(400, "invalid_request", e.what(), e.path().empty() ? "/" : e.path());
  } catch (const CostError& e) {
    return error_reply(422, "over_limit", e.what());
  } catch (const MeshError& e) {
    return error_reply(422, "invalid_mesh", e.what());
  } catch (const std::bad_alloc&) {
    WireMessage r = error_reply(500, "worker_out_of_memory",
                                "the worker ran out of memory (--worker-memory-mb) and was replaced");
    r.header["restart"] = true;
    return r;
  } catch (const std::exception& e) {
    std::cerr << "clshade-worker: " << op << " failed: " << e.what() << std::endl;
    return error_reply(500, "internal_error", "internal error (details are in the server log)");
  }
}

}  // namespace

int run_worker(int fd) {
  Worker w;
  w.fd = fd;
  WireMessage init;
  if (read_message(fd, init, 1 << 20, Clock::time_point::max()) != WireStatus::ok) return 2;
  try {
    w.limits = limits_from_json(init.header.at("limits"));
    w.store = init.header.at("store").get<std::string>();
    w.test_hooks = init.header.value("test_hooks", false);
    w.memory_limit = init.header.value("memory_limit_bytes", std::uint64_t{0});
    apply_memory_limit(w.memory_limit);
    w.renderer = make_backend(init.header.value("backend", std::string("auto")),
                              init.header.value("cl_device", std::string()));
    // Warm-up: builds the kernels and runs the whole pipeline once, so the first request pays no compile.
    const Scene scene = scenarios::warmup_scene();  // also a kernel-vs-reference test scenario
    const auto frames = w.renderer->render(scene, nullptr);
    (void)encode_exr(frames, scene.outputs, false);
  } catch (const std::exception& e) {
    WireMessage r;
    r.header = {{"ok", false}, {"message", std::string("worker start-up failed: ") + e.what()}};
    write_message(fd, r, Clock::time_point::max());
    return 2;
  }
  WireMessage ready;
  ready.header = {{"ok", true},
                  {"backend", w.renderer->backend_name()},
                  {"device", w.renderer->device_name()},
                  {"pid", ::getpid()}};
  if (write_message(fd, ready, Clock::time_point::max()) != WireStatus::ok) return 2;

  for (;;) {
    WireMessage req;
    const WireStatus st = read_message(fd, req, 16ull << 30, Clock::time_point::max());
    if (st == WireStatus::eof) return 0;
    if (st != WireStatus::ok) return 2;
    const WireMessage reply = dispatch(w, req);
    if (write_message(fd, reply, Clock::time_point::max()) != WireStatus::ok) return 2;
    if (reply.header.value("restart", false)) return 4;
  }
}

}  // namespace clshade::server
