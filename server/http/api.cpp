// Api: the route table (each route names its handler), content-type and accept negotiation,
// admission (drain, queue) and the mapping of typed worker answers to HTTP statuses. Messages sent to clients are written here or by the parsers'
// own error types; exception texts are logged, never returned.
#include "server/http/api.h"
#include "server/json_text.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <iostream>
#include <sstream>
#include <thread>

#include "render/renderer.h"
#include "server/drake/drake_protocol.h"
#include "server/http/multipart.h"
#include "server/store/sha256.h"

#ifndef CLSHADE_VERSION
#define CLSHADE_VERSION "0.0.0"
#endif

namespace clshade::server {
namespace {

using json = nlohmann::json;

std::vector<std::string> split_path(const std::string& path) {
  std::vector<std::string> out;
  if (path.empty() || path[0] != '/') return out;
  std::size_t start = 1;
  for (;;) {
    const std::size_t slash = path.find('/', start);
    out.push_back(path.substr(start, slash == std::string::npos ? std::string::npos : slash - start));
    if (slash == std::string::npos) break;
    start = slash + 1;
  }
  return out;
}

bool segments_match(const std::vector<std::string>& pattern, const std::vector<std::string>& path,
                    std::vector<std::string>* params) {
  if (pattern.size() != path.size()) return false;
  std::vector<std::string> p;
  for (std::size_t i = 0; i < pattern.size(); ++i) {
    if (!pattern[i].empty() && pattern[i].front() == '{') {
      if (path[i].empty()) return false;
      p.push_back(path[i]);
    } else if (pattern[i] != path[i]) {
      return false;
    }
  }
  if (params) *params = std::move(p);
  return true;
}

// "Application/JSON; charset=utf-8" -> "application/json".
std::string media_type(const std::string& value) {
  std::string t = value.substr(0, value.find(';'));
  t.erase(std::remove_if(t.begin(), t.end(), [](unsigned char c) { return std::isspace(c); }), t.end());
  std::transform(t.begin(), t.end(), t.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return t;
}

bool json_media_type(const std::string& t) {
  // curl -d sends application/x-www-form-urlencoded; it is accepted so a curl one-liner works.
  return t.empty() || t == "application/json" || t == "text/plain" || t == "application/x-www-form-urlencoded" ||
         (t.size() > 5 && t.compare(t.size() - 5, 5, "+json") == 0);
}

// A glTF 2.0 file as the body of POST /v1/render.
bool gltf_media_type(const std::string& t) { return t == "model/gltf+json" || t == "model/gltf-binary"; }

bool wants_png(const ApiRequest& req) {
  const std::string accept = req.header("accept");
  const auto png = accept.find("image/png");
  if (png == std::string::npos) return false;
  const auto exr = accept.find("image/x-exr");
  return exr == std::string::npos || png < exr;
}

// One entry per phase that ran (nothing is filled in for a phase a backend did not report), in
// kPhaseOrder (render/renderer.h), then any others by name. A name that is not an RFC 9110 token
// (tchar) is dropped rather than sent malformed.
std::string server_timing(const protocol::Timings& timings) {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(3);
  bool first = true;
  auto emit = [&](const std::string& name, double ms) {
    static const std::string kTchar = "!#$%&'*+-.^_`|~";
    bool token = !name.empty();
    for (char c : name)
      token = token && (std::isalnum(static_cast<unsigned char>(c)) || kTchar.find(c) != std::string::npos);
    if (!token) return;
    os << (first ? "" : ", ") << name << ";dur=" << ms;
    first = false;
  };
  auto listed = [](const std::string& k) {
    return std::find_if(std::begin(kPhaseOrder), std::end(kPhaseOrder), [&](const char* o) { return k == o; }) !=
           std::end(kPhaseOrder);
  };
  for (const char* k : kPhaseOrder)
    if (const auto it = timings.find(k); it != timings.end()) emit(k, it->second);
  for (const auto& [k, ms] : timings)
    if (!listed(k)) emit(k, ms);
  return os.str();
}

ApiResponse json_response(int status, const json& body) {
  ApiResponse r;
  r.status = status;
  r.body = json_text(body);
  return r;
}

// "sha256:<hex>" -> hex, or "" when malformed.
std::string blob_hex(const std::string& id) {
  if (id.rfind("sha256:", 0) != 0) return "";
  const std::string hex = id.substr(7);
  return is_sha256_hex(hex) ? hex : "";
}

}  // namespace

std::string ApiRequest::header(const std::string& lower_name) const {
  const auto it = headers.find(lower_name);
  return it == headers.end() ? std::string() : it->second;
}

std::string ApiRequest::query_value(const std::string& name) const {
  const auto it = query.find(name);
  return it == query.end() ? std::string() : it->second;
}

ApiResponse error_response(int status, const std::string& code, const std::string& message, const std::string& path) {
  json j = {{"error", code}, {"message", message}};
  if (!path.empty()) j["path"] = path;
  return json_response(status, j);
}

const std::vector<Route>& api_routes() {
  using B = Route::Body;
  static const std::vector<Route> routes{
      {"GET", "/healthz", B::none, &Api::get_healthz, Access::open},
      {"GET", "/readyz", B::none, &Api::get_readyz, Access::open},
      {"GET", "/metrics", B::none, &Api::get_metrics},
      {"GET", "/openapi.json", B::none, &Api::get_openapi, Access::open},
      {"GET", "/v1/info", B::none, &Api::get_info},
      {"POST", "/v1/meshes", B::mesh, &Api::post_mesh},
      {"GET", "/v1/meshes/{id}", B::none, &Api::get_mesh},
      {"DELETE", "/v1/meshes/{id}", B::none, &Api::delete_mesh},
      {"POST", "/v1/render", B::json, &Api::post_render},
      {"POST", "/v1/jobs", B::json, &Api::post_job},
      {"GET", "/v1/jobs", B::none, &Api::list_jobs},
      {"GET", "/v1/jobs/{id}", B::none, &Api::get_job},
      {"DELETE", "/v1/jobs/{id}", B::none, &Api::delete_job},
      {"GET", "/v1/jobs/{id}/result", B::none, &Api::get_job_result},
      {"GET", "/v1/jobs/{id}/frames/{n}", B::none, &Api::get_job_frame},
      {"POST", "/v1/gbuffers", B::gbuffer, &Api::post_gbuffer},
      {"GET", "/v1/gbuffers/{id}", B::none, &Api::get_gbuffer},
      {"DELETE", "/v1/gbuffers/{id}", B::none, &Api::delete_gbuffer},
      {"POST", "/v1/textures", B::texture, &Api::post_texture},
      {"GET", "/v1/textures/{id}", B::none, &Api::get_texture},
      {"DELETE", "/v1/textures/{id}", B::none, &Api::delete_texture},
      {"POST", "/v1/scenes", B::mesh, &Api::post_scene},
      {"GET", "/v1/scenes/{id}", B::none, &Api::get_scene},
      {"DELETE", "/v1/scenes/{id}", B::none, &Api::delete_scene},
      {"POST", "/v1/shade", B::json, &Api::post_shade},
      {"POST", "/render", B::form, &Api::post_drake},
  };
  return routes;
}

RouteMatch match_route(const std::string& method_in, const std::string& path) {
  const std::string method = method_in == "HEAD" ? "GET" : method_in;
  RouteMatch m;
  const auto segs = split_path(path);
  std::vector<std::string> allow;
  for (const Route& r : api_routes()) {
    std::vector<std::string> params;
    if (!segments_match(split_path(r.pattern), segs, &params)) continue;
    if (r.method == method) {
      m.route = &r;
      m.params = std::move(params);
      return m;
    }
    allow.push_back(r.method);
  }
  if (allow.empty()) {
    m.status = 404;
    return m;
  }
  if (std::find(allow.begin(), allow.end(), "GET") != allow.end()) allow.push_back("HEAD");
  m.status = 405;
  for (std::size_t i = 0; i < allow.size(); ++i) m.allow += (i ? ", " : "") + allow[i];
  return m;
}

Api::Api(const ServerConfig& config, Store& store, WorkerPool& pool, Jobs& jobs, Metrics& metrics,
         Authenticator& auth)
    : config_(config), store_(store), pool_(pool), jobs_(jobs), metrics_(metrics), auth_(auth),
      proxies_(config.trusted_proxies) {}

std::uint64_t Api::body_limit(const Route& route) const {
  switch (route.body) {
    case Route::Body::none: return 0;
    case Route::Body::json: return std::min(config_.max_body_bytes, config_.limits.max_json_bytes);
    case Route::Body::mesh: return std::min(config_.max_body_bytes, config_.limits.max_mesh_bytes);
    case Route::Body::gbuffer: return std::min(config_.max_body_bytes, config_.max_gbuffer_bytes);
    // A PNG or JPEG is smaller than its decoded samples (stored uncompressed, a little larger).
    case Route::Body::texture:
      return std::min(config_.max_body_bytes, config_.limits.max_texture_decoded_bytes + (1u << 20));
    case Route::Body::form: return std::min(config_.max_body_bytes, config_.limits.max_mesh_bytes + (1u << 20));
  }
  return 0;
}

ApiResponse Api::handle(const ApiRequest& req) {
  const RouteMatch m = match_route(req.method, req.path);
  if (m.status == 404) return error_response(404, "not_found", "no such route");
  if (m.status == 405) {
    ApiResponse r = error_response(405, "method_not_allowed", "allowed: " + m.allow);
    r.headers.emplace_back("Allow", m.allow);
    return r;
  }
  ApiRequest authed;
  const ApiRequest* r = &req;
  if (!req.principal) {
    authed = req;
    if (auto denied = authenticate(authed, *m.route)) return *denied;
    r = &authed;
  }
  if (auto limited = over_rate(*r, *m.route)) return *limited;
  struct InFlight {
    std::atomic<int>& n;
    explicit InFlight(std::atomic<int>& c) : n(c) { ++n; }
    ~InFlight() { --n; }
  } guard(in_flight_);
  try {
    return dispatch(*r, m);
  } catch (const JobsUnavailable& e) {  // --queue: Redis unreachable; the jobs' state is there
    return busy("queue_unavailable", std::string("the job queue is unreachable: ") + e.what() + "; retry later");
  } catch (const std::exception& e) {
    std::cerr << "clshade-server: " << req.method << " " << m.route->pattern << " failed: " << e.what() << std::endl;
  } catch (...) {
    std::cerr << "clshade-server: " << req.method << " " << m.route->pattern << " failed" << std::endl;
  }
  return error_response(500, "internal_error", "internal error (details are in the server log)");
}

std::optional<ApiResponse> Api::authenticate(ApiRequest& req, const Route& route) {
  const auto auth = req.headers.find("authorization");
  // Several Authorization headers arrive joined by ", " (httplib keeps the last; either way a
  // Bearer or Basic value holds no comma), so a comma is a second header: refused as malformed.
  const std::string value = auth == req.headers.end() ? "" : auth->second;
  const std::string client = proxies_.client_address(req.peer, req.header("x-forwarded-for"));
  AuthResult a = auth_.check(route.access, value, value.find(',') != std::string::npos, client, route.pattern);
  if (a.ok) {
    req.principal = std::move(a.principal);
    return std::nullopt;
  }
  metrics_.count_auth_failure(a.reason);
  ApiResponse r = error_response(a.status, a.code, a.message);
  if (route.body == Route::Body::form) {  // Drake's client reads plain-text errors
    r.content_type = "text/plain; charset=utf-8";
    r.body = a.message + "\n";
  }
  r.headers = std::move(a.headers);
  return r;
}

// requests_per_minute: counted for every route that takes a key (not /healthz, /readyz,
// /openapi.json), per replica, before the request costs anything.
std::optional<ApiResponse> Api::over_rate(const ApiRequest& req, const Route& route) {
  if (auth_.anonymous() || route.access == Access::open || !req.principal) return std::nullopt;
  const std::string& tenant = req.principal->tenant;
  const std::uint64_t limit = auth_.quotas(tenant).requests_per_minute;
  const double wait = rate_.take(tenant, limit, TenantRate::Clock::now());
  if (wait <= 0) return std::nullopt;
  const int retry = std::max(1, static_cast<int>(std::ceil(wait)));
  const std::string message = "this tenant sent more requests than its requests_per_minute quota of " +
                              std::to_string(limit) + " allows; retry in " + std::to_string(retry) + " s";
  ApiResponse r = over_quota(tenant, "requests_per_minute", 429, message, retry);
  if (route.body == Route::Body::form) {  // Drake's client reads plain-text errors
    r.content_type = "text/plain; charset=utf-8";
    r.body = message + "\n";
  }
  return r;
}

ApiResponse Api::busy(const std::string& code, const std::string& message) const {
  ApiResponse r = error_response(503, code, message);
  r.headers.emplace_back("Retry-After", std::to_string(config_.retry_after_s));
  return r;
}

ApiResponse Api::from_worker(CallError error, const std::optional<protocol::ErrorReply>& refused) const {
  switch (error) {
    case CallError::none: {
      if (!refused) return error_response(500, "internal_error", "internal error");
      int status = refused->status;
      if (status < 400 || status > 599) status = 500;
      ApiResponse r = error_response(status, refused->error.empty() ? "internal_error" : refused->error,
                                     refused->message.empty() ? "internal error" : refused->message, refused->path);
      if (status == 503) r.headers.emplace_back("Retry-After", std::to_string(config_.retry_after_s));
      return r;
    }
    case CallError::busy:
      return busy("busy", "every worker is busy and the queue is full; retry later");
    case CallError::unavailable:
      return busy("unavailable", "no worker is available (starting or shutting down)");
    case CallError::timeout: {
      std::ostringstream os;
      os << "the request ran past the render timeout of " << config_.render_timeout_s
         << " s; its worker was stopped and replaced";
      return busy("render_timeout", os.str());
    }
    case CallError::crashed:
      return error_response(500, "worker_crashed", "the worker handling this request crashed and was replaced");
    case CallError::oom:
      return error_response(500, "worker_out_of_memory",
                            "the worker ran out of memory (limit --worker-memory-mb) and was replaced");
    case CallError::cancelled:
      return busy("cancelled", "the request was cancelled");
    case CallError::protocol:
      return error_response(500, "worker_protocol_error", "the worker sent a malformed answer and was replaced");
  }
  return error_response(500, "internal_error", "internal error");
}

std::string Api::test_hook(const ApiRequest& req) const {
  return config_.test_hooks ? req.header("x-clshade-test-hook") : std::string();
}

ApiResponse Api::dispatch(const ApiRequest& req, const RouteMatch& m) {
  if (m.route->body == Route::Body::form) return (this->*m.route->handler)(req, m.params);  // its own checks
  // Body checks shared by every route that takes a JSON, mesh or EXR body.
  if (m.route->body != Route::Body::none) {
    if (draining_) return busy("draining", "the server is shutting down; retry on another replica");
    const std::string type = media_type(req.header("content-type"));
    if (m.route->body == Route::Body::json && gltf_media_type(type) && m.route->handler != &Api::post_render)
      return error_response(415, "unsupported_media_type",
                            "glTF scenes are taken by POST /v1/render; this route takes JSON (Content-Type: "
                            "application/json)");
    if (m.route->body == Route::Body::json && !json_media_type(type) && !gltf_media_type(type))
      return error_response(415, "unsupported_media_type", "the body must be JSON (Content-Type: application/json)");
    if (m.route->body == Route::Body::gbuffer && !type.empty() && type != "image/x-exr" &&
        type != "application/octet-stream" && type != "application/x-www-form-urlencoded")
      return error_response(415, "unsupported_media_type", "the body must be an EXR (Content-Type: image/x-exr)");
    if (m.route->body == Route::Body::texture && !type.empty() && type != "image/png" && type != "image/jpeg" &&
        type != "application/octet-stream" && type != "application/x-www-form-urlencoded")
      return error_response(415, "unsupported_media_type",
                            "the body must be a PNG or JPEG (Content-Type: image/png or image/jpeg)");
    if (req.body.empty()) return error_response(400, "invalid_request", "the request body is empty", "/");
  }
  return (this->*m.route->handler)(req, m.params);
}

ApiResponse Api::get_healthz(const ApiRequest&, const Params&) { return json_response(200, {{"status", "ok"}}); }

ApiResponse Api::get_readyz(const ApiRequest&, const Params&) {
  const std::string queue_down = jobs_.unavailable();
  if (!draining_ && pool_.ready() && !queue_down.empty())
    return busy("not_ready", "the job queue is unreachable: " + queue_down);
  if (!draining_ && pool_.ready())
    return json_response(200, {{"status", "ready"}, {"backend", pool_.backend()}, {"device", pool_.device()},
                               {"workers", pool_.alive()}});
  return busy("not_ready", draining_ ? "draining: the server is shutting down"
                                     : "warming up: " + std::to_string(pool_.alive()) + " of " +
                                           std::to_string(pool_.count()) + " workers ready");
}

ApiResponse Api::get_openapi(const ApiRequest&, const Params&) {
  ApiResponse r;
  r.body = openapi_document();
  return r;
}

ApiResponse Api::post_mesh(const ApiRequest& req, const Params&) {
  std::string format = req.query_value("format");
  if (!format.empty()) {
    MeshFormat f;
    if (!mesh_format_from_name(format, &f))
      return error_response(400, "invalid_request", "format must be one of obj, ply, stl, gltf, glb");
  } else {
    static const std::map<std::string, std::string> kTypes{
        {"model/obj", "obj"},          {"model/stl", "stl"},          {"application/sla", "stl"},
        {"model/x.stl-ascii", "stl"},  {"model/x.stl-binary", "stl"}, {"model/gltf+json", "gltf"},
        {"model/gltf-binary", "glb"},  {"application/ply", "ply"},    {"model/ply", "ply"},
        {"text/plain", "auto"},        {"application/octet-stream", "auto"}, {"", "auto"},
        {"application/x-www-form-urlencoded", "auto"}};  // curl --data-binary's default: "unspecified"
    const auto it = kTypes.find(media_type(req.header("content-type")));
    if (it == kTypes.end())
      return error_response(415, "unsupported_media_type",
                            "unknown mesh media type; use ?format=obj|ply|stl|gltf|glb or application/octet-stream");
    format = it->second;
  }
  const std::string hex = sha256_hex(req.body);
  // A caller who already holds these bytes gets them back at once. Anyone else pays the import even
  // when another tenant stored the same bytes, so neither the status nor the time tells them so.
  const std::string holder = tenant_holder(req.principal->tenant);
  if (auto meta = visible("meshes", hex, *req.principal)) {
    store_.hold(holder, "meshes", hex);
    return json_response(200, *meta);
  }
  std::optional<ApiResponse> refused;
  const auto slot = render_slot(*req.principal, &refused);
  if (!slot) return *refused;
  const auto a = pool_.call(protocol::MeshImportRequest{format, test_hook(req)}, req.body, config_.render_timeout_s, true);
  if (!a.ok()) return from_worker(a);
  std::unique_lock<std::mutex> quota_lock(quota_mu_);  // the check and the new reference together
  if (auto full = over_store_quota(*req.principal, a.payload.size())) return *full;
  const protocol::MeshImportReply& m = a.reply;
  const json meta = {{"id", "sha256:" + hex},     {"format", m.format},
                     {"vertices", m.vertices},    {"triangles", m.triangles},
                     {"materials", m.materials},  {"textures", m.textures},
                     {"bounds", {m.bounds_min, m.bounds_max}}, {"bytes", req.body.size()},
                     {"warnings", m.warnings}};
  const bool created = store_.put_held(holder, "meshes", hex, a.payload, meta);
  ApiResponse r = json_response(created ? 201 : 200, meta);
  r.headers.emplace_back("Location", "/v1/meshes/sha256:" + hex);
  return r;
}

ApiResponse Api::get_mesh(const ApiRequest& req, const Params& p) { return blob(req, "meshes", p[0], false); }
ApiResponse Api::delete_mesh(const ApiRequest& req, const Params& p) { return blob(req, "meshes", p[0], true); }

ApiResponse Api::post_gbuffer(const ApiRequest& req, const Params&) {
  const std::string hex = sha256_hex(req.body);
  const std::string holder = tenant_holder(req.principal->tenant);  // as for meshes (post_mesh)
  if (auto meta = visible("gbuffers", hex, *req.principal)) {
    store_.hold(holder, "gbuffers", hex);
    return json_response(200, *meta);
  }
  std::optional<ApiResponse> refused;
  const auto slot = render_slot(*req.principal, &refused);
  if (!slot) return *refused;
  const auto a = pool_.call(protocol::GbufferImportRequest{test_hook(req)}, req.body, config_.render_timeout_s, true);
  if (!a.ok()) return from_worker(a);
  std::unique_lock<std::mutex> quota_lock(quota_mu_);
  if (auto full = over_store_quota(*req.principal, req.body.size())) return *full;
  json channels = json::array();
  for (OutputChannel c : a.reply.channels) channels.push_back(output_channel_name(c));
  const json meta = {{"id", "sha256:" + hex},
                     {"width", a.reply.width},
                     {"height", a.reply.height},
                     {"channels", channels},
                     {"bytes", req.body.size()}};
  const bool created = store_.put_held(holder, "gbuffers", hex, a.payload, meta);  // the ready-to-shade form the worker made
  ApiResponse r = json_response(created ? 201 : 200, meta);
  r.headers.emplace_back("Location", "/v1/gbuffers/sha256:" + hex);
  return r;
}

ApiResponse Api::get_gbuffer(const ApiRequest& req, const Params& p) { return blob(req, "gbuffers", p[0], false); }

// A texture image, content-addressed and owned like a mesh. The worker decodes it in full once (a
// truncated, damaged or oversized file is refused now); the store keeps the file as uploaded.
ApiResponse Api::post_texture(const ApiRequest& req, const Params&) {
  const std::string hex = sha256_hex(req.body);
  const std::string holder = tenant_holder(req.principal->tenant);
  if (auto meta = visible("textures", hex, *req.principal)) {
    store_.hold(holder, "textures", hex);
    return json_response(200, *meta);
  }
  std::optional<ApiResponse> refused;
  const auto slot = render_slot(*req.principal, &refused);
  if (!slot) return *refused;
  const auto a = pool_.call(protocol::TextureImportRequest{test_hook(req)}, req.body, config_.render_timeout_s, true);
  if (!a.ok()) return from_worker(a);
  std::unique_lock<std::mutex> quota_lock(quota_mu_);
  if (auto full = over_store_quota(*req.principal, req.body.size())) return *full;
  const protocol::TextureImportReply& t = a.reply;
  const json meta = {{"id", "sha256:" + hex}, {"format", t.format},     {"width", t.width},
                     {"height", t.height},    {"channels", t.channels}, {"bits", t.bits},
                     {"bytes", req.body.size()}};
  const bool created = store_.put_held(holder, "textures", hex, req.body, meta);
  ApiResponse r = json_response(created ? 201 : 200, meta);
  r.headers.emplace_back("Location", "/v1/textures/sha256:" + hex);
  return r;
}

// A glTF 2.0 scene file (POST /v1/scenes), content-addressed and owned like a mesh, for JSON
// wrappers on /v1/render and /v1/jobs to name (docs/api.md, "glTF scenes"). A worker maps it once
// (a bad file is refused now, as a glTF body would be); the store keeps the file as uploaded.
ApiResponse Api::post_scene(const ApiRequest& req, const Params&) {
  const std::string type = media_type(req.header("content-type"));
  std::string format = req.query_value("format");
  for (const auto& [key, value] : req.query)
    if (key != "format")
      return error_response(400, "invalid_request", "unknown query parameter " + key.substr(0, 64) + " (takes format)");
  if (format.empty()) format = type == "model/gltf-binary" ? "glb" : type == "model/gltf+json" ? "gltf" : "";
  if (format.empty() && (type.empty() || type == "application/octet-stream" || type == "application/x-www-form-urlencoded"))
    format = req.body.compare(0, 4, "glTF") == 0 ? "glb" : "gltf";  // a GLB starts with its magic
  if (format != "gltf" && format != "glb")
    return error_response(415, "unsupported_media_type",
                          "the body must be a glTF 2.0 file (Content-Type: model/gltf+json or model/gltf-binary, or "
                          "?format=gltf|glb)");
  const std::string hex = sha256_hex(req.body);
  const std::string holder = tenant_holder(req.principal->tenant);  // as for meshes (post_mesh)
  if (auto meta = visible("scenes", hex, *req.principal)) {
    store_.hold(holder, "scenes", hex);
    return json_response(200, *meta);
  }
  std::optional<ApiResponse> refused;
  const auto slot = render_slot(*req.principal, &refused);
  if (!slot) return *refused;
  const auto a = pool_.call(protocol::SceneImportRequest{format, test_hook(req)}, req.body, config_.render_timeout_s, true);
  if (!a.ok()) return from_worker(a);
  std::unique_lock<std::mutex> quota_lock(quota_mu_);
  if (auto full = over_store_quota(*req.principal, req.body.size())) return *full;
  const protocol::SceneImportReply& m = a.reply;
  const json meta = {{"id", "sha256:" + hex},   {"format", m.format},       {"cameras", m.cameras},
                     {"lights", m.lights},      {"objects", m.objects},     {"triangles", m.triangles},
                     {"warnings", m.warnings},  {"bytes", req.body.size()}};
  const bool created = store_.put_held(holder, "scenes", hex, req.body, meta);
  ApiResponse r = json_response(created ? 201 : 200, meta);
  r.headers.emplace_back("Location", "/v1/scenes/sha256:" + hex);
  return r;
}

ApiResponse Api::get_scene(const ApiRequest& req, const Params& p) { return blob(req, "scenes", p[0], false); }
ApiResponse Api::delete_scene(const ApiRequest& req, const Params& p) { return blob(req, "scenes", p[0], true); }

ApiResponse Api::get_texture(const ApiRequest& req, const Params& p) { return blob(req, "textures", p[0], false); }
ApiResponse Api::delete_texture(const ApiRequest& req, const Params& p) { return blob(req, "textures", p[0], true); }
ApiResponse Api::delete_gbuffer(const ApiRequest& req, const Params& p) { return blob(req, "gbuffers", p[0], true); }

std::vector<std::string> Api::holders(const Principal& p) const {
  if (p.admin()) return {};
  return {tenant_holder(p.tenant)};
}

std::optional<json> Api::visible(const std::string& kind, const std::string& hex, const Principal& p) const {
  if (!p.admin() && !store_.holds(tenant_holder(p.tenant), kind, hex)) return std::nullopt;
  return store_.meta(kind, hex);
}

// GET answers the blob's metadata to a holder (and to admins); DELETE drops the caller's reference
// (an admin's drops every tenant's). Another tenant's blob answers exactly as a missing one.
ApiResponse Api::blob(const ApiRequest& req, const std::string& kind, const std::string& id, bool remove) {
  const char* what = kind == "meshes"     ? "mesh"
                     : kind == "textures" ? "texture"
                     : kind == "scenes"   ? "scene"
                                          : "G-buffer";
  const std::string hex = blob_hex(id);
  if (hex.empty()) return error_response(404, "not_found", std::string("no such ") + what + " (ids are \"sha256:<64 hex>\")");
  const Principal& who = *req.principal;
  if (remove) {
    const bool had = who.admin() ? store_.remove_tenant_refs(kind, hex)
                                 : store_.release(tenant_holder(who.tenant), kind, hex);
    if (!had) return error_response(404, "not_found", std::string("no such ") + what);
    ApiResponse r;
    r.status = 204;
    r.content_type.clear();
    return r;
  }
  auto meta = visible(kind, hex, who);
  if (!meta) return error_response(404, "not_found", std::string("no such ") + what);
  return json_response(200, *meta);
}

ApiResponse Api::rendered(Answer<protocol::RenderReply>& a, std::chrono::steady_clock::time_point called) {
  if (!a.ok()) return from_worker(a);
  protocol::RenderReply& h = a.reply;
  // What the call took beyond the worker's own time: waiting for a free worker, the request and
  // the image crossing between the processes (docs/api.md, Server-Timing).
  const double call_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - called).count();
  h.timings["transfer"] = std::max(0.0, call_ms - h.worker_ms);
  metrics_.add_rendered(h.frames, h.triangles, h.pixels);
  metrics_.add_texture_cache(h.texture_cache_hits, h.texture_cache_misses, h.texture_cache_evictions);
  ApiResponse r;
  r.content_type = protocol::image_content_type(h.encoding);
  r.body = std::move(a.payload);  // images can be large: no copy
  r.headers.emplace_back("Server-Timing", server_timing(h.timings));
  r.headers.emplace_back("X-Clshade-Backend", h.backend);
  r.headers.emplace_back("X-Clshade-Device", h.device);
  r.headers.emplace_back("X-Clshade-Frames", std::to_string(h.frames));
  metrics_.count_reply_caches(h.scene_cache, h.gbuffer_cache);
  if (!h.gbuffer_cache.empty()) r.headers.emplace_back("X-Clshade-GBuffer-Cache", h.gbuffer_cache);
  if (!h.scene_cache.empty()) r.headers.emplace_back("X-Clshade-Scene-Cache", h.scene_cache);
  for (const std::string& w : h.warnings) {  // glTF: one header per thing skipped or approximated
    std::string line = w.substr(0, 512);
    for (char& c : line)
      if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) c = ' ';
    r.headers.emplace_back("X-Clshade-Warning", line);
  }
  return r;
}

ApiResponse Api::post_render(const ApiRequest& req, const Params&) {
  protocol::RenderRequest call;
  call.accept = wants_png(req) ? protocol::ImageEncoding::png : protocol::ImageEncoding::exr;
  call.hook = test_hook(req);
  call.holders = holders(*req.principal);
  const std::string type = media_type(req.header("content-type"));
  if (gltf_media_type(type)) {
    // glTF bodies: the query chooses the size and the camera (docs/api.md, "glTF scenes").
    call.format = type == "model/gltf-binary" ? "glb" : "gltf";
    if (req.body.size() > config_.limits.max_mesh_bytes)
      return error_response(413, "payload_too_large",
                            "the glTF is " + std::to_string(req.body.size()) + " bytes, over the limit of " +
                                std::to_string(config_.limits.max_mesh_bytes) + " (--max-mesh-bytes)");
    auto number = [&](const char* name, long long lo, long long hi, long long* out) -> std::optional<ApiResponse> {
      const auto n = req.query.count(name);
      if (n == 0) return std::nullopt;
      const std::string v = req.query_value(name);
      const bool digits = n == 1 && !v.empty() && v.size() <= 9 &&
                          std::all_of(v.begin(), v.end(), [](char c) { return c >= '0' && c <= '9'; });
      if (!digits || std::stoll(v) < lo || std::stoll(v) > hi)
        return error_response(400, "invalid_request",
                              std::string("query parameter ") + name + " must be one integer from " +
                                  std::to_string(lo) + " to " + std::to_string(hi));
      *out = std::stoll(v);
      return std::nullopt;
    };
    const long long side = config_.limits.max_image_side;
    long long width = 0, height = 0, camera = -1;
    if (auto bad = number("width", 1, side, &width)) return *bad;
    if (auto bad = number("height", 1, side, &height)) return *bad;
    if (auto bad = number("camera", 0, config_.limits.max_cameras - 1, &camera)) return *bad;
    for (const auto& [key, value] : req.query)
      if (key != "width" && key != "height" && key != "camera")
        return error_response(400, "invalid_request",
                              "unknown query parameter " + key.substr(0, 64) + " (a glTF body takes width, height, camera)");
    call.width = static_cast<int>(width);
    call.height = static_cast<int>(height);
    call.camera = camera;
  }
  std::optional<ApiResponse> refused;
  const auto slot = render_slot(*req.principal, &refused);
  if (!slot) return *refused;
  const auto t0 = std::chrono::steady_clock::now();
  auto a = pool_.call(call, req.body, config_.render_timeout_s, true);
  return rendered(a, t0);
}

ApiResponse Api::post_shade(const ApiRequest& req, const Params&) {
  protocol::ShadeRequest call;
  call.accept = wants_png(req) ? protocol::ImageEncoding::png : protocol::ImageEncoding::exr;
  call.hook = test_hook(req);
  call.holders = holders(*req.principal);
  std::optional<ApiResponse> refused;
  const auto slot = render_slot(*req.principal, &refused);
  if (!slot) return *refused;
  const auto t0 = std::chrono::steady_clock::now();
  auto a = pool_.call(call, req.body, config_.render_timeout_s, true);
  return rendered(a, t0);
}

namespace {

// Drake's protocol answers errors as short plain text (its client copies the body into its exception).
ApiResponse text_response(int status, const std::string& text) {
  ApiResponse r;
  r.status = status;
  r.content_type = "text/plain; charset=utf-8";
  r.body = text + "\n";
  return r;
}

// A JSON error answer (from_worker, busy) as plain text with the same status and headers.
ApiResponse as_text(ApiResponse r) {
  std::string message = "internal error";
  try {
    message = json::parse(r.body).value("message", message);
  } catch (const std::exception&) {
  }
  ApiResponse t = text_response(r.status, message);
  t.headers = std::move(r.headers);
  return t;
}

}  // namespace

ApiResponse Api::post_drake(const ApiRequest& req, const Params&) {
  if (draining_) return as_text(busy("draining", "the server is shutting down; retry on another replica"));
  std::vector<FormPart> parts;
  std::string boundary;
  try {
    boundary = multipart_boundary(req.header("content-type"));
  } catch (const MultipartError& e) {
    return text_response(415, std::string(e.what()) + " (Drake's render form)");
  }
  try {
    parts = parse_multipart(req.body, boundary);
  } catch (const MultipartError& e) {
    return text_response(400, e.what());
  }
  std::string_view scene;
  DrakeRequest dr;
  try {
    dr = read_drake_form(parts, config_.limits, &scene);
  } catch (const DrakeError& e) {
    return text_response(e.status(), e.what());
  }
  if (scene.size() > config_.limits.max_mesh_bytes)
    return text_response(413, "the scene is " + std::to_string(scene.size()) + " bytes, over the limit of " +
                                  std::to_string(config_.limits.max_mesh_bytes) + " (--max-mesh-bytes)");
  protocol::DrakeRenderRequest call;
  call.request = dr;
  call.hook = test_hook(req);
  std::optional<ApiResponse> refused;
  const auto slot = render_slot(*req.principal, &refused);
  if (!slot) return as_text(*refused);
  auto a = pool_.call(call, std::string(scene), config_.render_timeout_s, true);
  if (!a.ok()) return as_text(from_worker(a));
  const protocol::DrakeRenderReply& h = a.reply;
  metrics_.count_drake_scene(h.cache_hit);
  metrics_.add_rendered(1, h.triangles, h.pixels);
  ApiResponse r;
  r.content_type = h.content_type;
  r.body = std::move(a.payload);
  r.headers.emplace_back("Server-Timing", server_timing(h.timings));
  r.headers.emplace_back("X-Clshade-Backend", h.backend);
  r.headers.emplace_back("X-Clshade-Scene-Cache", h.cache_hit ? "hit" : "miss");
  return r;
}

ApiResponse Api::post_job(const ApiRequest& req, const Params&) {
  // Checked before the scene costs a worker call (and again by submit, which writes nothing then).
  if (const std::string down = jobs_.unavailable(); !down.empty())
    return busy("queue_unavailable", "the job queue is unreachable: " + down + "; retry later");
  // queued_jobs: the tenant's unfinished jobs plus its submissions in progress on this replica.
  const std::string& tenant = req.principal->tenant;
  const std::uint64_t max_jobs = auth_.anonymous() ? 0 : auth_.quotas(tenant).queued_jobs;
  if (max_jobs > 0) {
    std::lock_guard<std::mutex> lock(quota_mu_);
    std::uint64_t unfinished = static_cast<std::uint64_t>(submitting_[tenant]);
    for (const JobRecord& r : jobs_.list())
      unfinished += r.tenant == tenant && (r.state == JobState::queued || r.state == JobState::running);
    if (unfinished >= max_jobs) {
      if (submitting_[tenant] == 0) submitting_.erase(tenant);
      return over_quota(tenant, "queued_jobs", 429,
                        "this tenant has " + std::to_string(unfinished) + " unfinished jobs, its queued_jobs quota of " +
                            std::to_string(max_jobs) + "; retry when one has finished",
                        config_.retry_after_s);
    }
  }
  {
    std::lock_guard<std::mutex> lock(quota_mu_);  // the body is stored; its frames come later
    if (auto full = over_store_quota(*req.principal, req.body.size())) return *full;
  }
  ++submitting_[tenant];  // counted until submit() has made the job visible to list()
  struct Submitting {
    Api& api;
    const std::string& tenant;
    ~Submitting() {
      std::lock_guard<std::mutex> lock(api.quota_mu_);
      if (--api.submitting_[tenant] <= 0) api.submitting_.erase(tenant);
    }
  } submitting{*this, tenant};
  protocol::SceneCheckRequest check;
  check.holders = holders(*req.principal);
  std::optional<ApiResponse> refused;
  auto slot = render_slot(*req.principal, &refused);
  if (!slot) return *refused;
  const auto a = pool_.call(check, req.body, config_.render_timeout_s, true);
  slot.reset();
  if (!a.ok()) return from_worker(a);
  // The job holds its meshes (or its G-buffer) until it finishes (a DELETE by their owner meanwhile
  // does not break it); the references are written before the job can start.
  const std::string id = new_job_id();
  for (const std::string& hex : a.reply.meshes) store_.hold(job_holder(id), "meshes", hex);
  for (const std::string& hex : a.reply.gbuffers) store_.hold(job_holder(id), "gbuffers", hex);
  for (const std::string& hex : a.reply.scenes) store_.hold(job_holder(id), "scenes", hex);
  const JobKind kind = a.reply.relight ? JobKind::relight : JobKind::render;
  const Jobs::Submitted s = jobs_.submit(kind, req.body, a.reply, test_hook(req), req.principal->tenant, id);
  if (s.status != Jobs::Submitted::Status::ok) store_.release_all(job_holder(id));
  if (s.status == Jobs::Submitted::Status::full) return busy("queue_full", "the job queue is full; retry later");
  if (s.status == Jobs::Submitted::Status::unavailable)
    return busy("queue_unavailable", "the job queue is unreachable: " + s.reason + "; retry later");
  json body = s.job.to_json();
  body["location"] = "/v1/jobs/" + s.job.id;
  ApiResponse r = json_response(202, body);
  r.headers.emplace_back("Location", "/v1/jobs/" + s.job.id);
  return r;
}

Api::RenderSlot::~RenderSlot() {
  std::lock_guard<std::mutex> lock(api_.quota_mu_);
  if (--api_.renders_[tenant_] <= 0) api_.renders_.erase(tenant_);
}

std::unique_ptr<Api::RenderSlot> Api::render_slot(const Principal& p, std::optional<ApiResponse>* refused) {
  const std::uint64_t limit = auth_.anonymous() ? 0 : auth_.quotas(p.tenant).concurrent_renders;
  std::lock_guard<std::mutex> lock(quota_mu_);
  int& n = renders_[p.tenant];
  if (limit > 0 && static_cast<std::uint64_t>(n) >= limit) {
    if (n == 0) renders_.erase(p.tenant);
    *refused = over_quota(p.tenant, "concurrent_renders", 429,
                          "this tenant has " + std::to_string(limit) +
                              " renders in flight, its concurrent_renders quota; retry when one has finished",
                          1);
    return nullptr;
  }
  ++n;
  return std::make_unique<RenderSlot>(*this, p.tenant);
}

// store_bytes: what the tenant's references hold and its jobs' folders (bodies, frames, results),
// plus what the request would store now (507: freeing space takes a DELETE, of a blob or of a
// finished job, so there is no Retry-After). Caller holds quota_mu_. With --queue the tenant's jobs
// come from Redis (JobsUnavailable while it is unreachable: 503 queue_unavailable).
std::optional<ApiResponse> Api::over_store_quota(const Principal& p, std::uint64_t new_bytes) const {
  const std::uint64_t limit = auth_.anonymous() ? 0 : auth_.quotas(p.tenant).store_bytes;
  if (limit == 0) return std::nullopt;
  const std::uint64_t blobs = store_.held_bytes(tenant_holder(p.tenant));
  std::uint64_t jobs = 0;
  for (const JobRecord& r : jobs_.list())
    if (r.tenant == p.tenant) jobs += Store::tree_bytes(job_dir(store_, r.id));
  if (blobs + jobs + new_bytes <= limit) return std::nullopt;
  return over_quota(p.tenant, "store_bytes", 507,
                    "this tenant holds " + std::to_string(blobs) + " bytes of meshes, textures and G-buffers and " +
                        std::to_string(jobs) + " bytes of job files; " + std::to_string(new_bytes) +
                        " more would pass its store_bytes quota of " + std::to_string(limit) +
                        "; delete what it no longer needs (finished jobs too)",
                    0);
}

ApiResponse Api::over_quota(const std::string& tenant, const char* quota, int status, const std::string& message,
                            int retry_after_s) const {
  metrics_.count_quota_refusal(tenant, quota);
  ApiResponse r = error_response(status, "quota_exceeded", message);
  if (retry_after_s > 0) r.headers.emplace_back("Retry-After", std::to_string(retry_after_s));
  return r;
}

// Jobs of other tenants answer as missing ones (admins see every job).
bool Api::owns(const Principal& p, const JobRecord& r) { return p.admin() || r.tenant == p.tenant; }

ApiResponse Api::list_jobs(const ApiRequest& req, const Params&) {
  json list = json::array();
  for (const JobRecord& r : jobs_.list())
    if (owns(*req.principal, r)) list.push_back(r.to_json());
  return json_response(200, {{"jobs", list}});
}

ApiResponse Api::get_job(const ApiRequest& req, const Params& p) {
  if (!Jobs::valid_id(p[0])) return error_response(404, "not_found", "no such job");
  const auto r = jobs_.get(p[0]);
  if (!r || !owns(*req.principal, *r)) return error_response(404, "not_found", "no such job");
  return json_response(200, r->to_json());
}

// An unfinished job is cancelled (200 with the job); a finished one is removed with its files
// (204): the only way its frames and result stop counting toward store_bytes.
ApiResponse Api::delete_job(const ApiRequest& req, const Params& p) {
  if (!Jobs::valid_id(p[0])) return error_response(404, "not_found", "no such job");
  const auto mine = jobs_.get(p[0]);
  if (!mine || !owns(*req.principal, *mine)) return error_response(404, "not_found", "no such job");
  if (job_state_final(mine->state)) {
    const Jobs::Removed gone = jobs_.remove(p[0]);
    if (gone == Jobs::Removed::removed) {
      ApiResponse r;
      r.status = 204;
      r.content_type.clear();
      return r;
    }
    if (gone == Jobs::Removed::missing) return error_response(404, "not_found", "no such job");
  }  // unfinished: a cancelled job whose runner is still stopping answers as a cancel does
  auto r = jobs_.cancel(p[0]);
  if (!r) return error_response(404, "not_found", "no such job");
  for (int i = 0; i < 100 && r->state == JobState::running; ++i) {  // a running frame is stopped at once
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    r = jobs_.get(p[0]);
  }
  return json_response(200, r->to_json());
}

ApiResponse Api::get_job_result(const ApiRequest& req, const Params& p) { return job_file(req, p[0], -1); }

ApiResponse Api::get_job_frame(const ApiRequest& req, const Params& p) {
  const std::string& n = p[1];
  if (n.empty() || n.size() > 9 || !std::all_of(n.begin(), n.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return error_response(404, "not_found", "no such frame (frames are numbered 0, 1, ...)");
  return job_file(req, p[0], std::stoi(n));
}

ApiResponse Api::job_file(const ApiRequest& req, const std::string& id, int frame) {
  if (!Jobs::valid_id(id)) return error_response(404, "not_found", "no such job");
  const auto job = jobs_.get(id);
  if (!job || !owns(*req.principal, *job)) return error_response(404, "not_found", "no such job");
  if (frame >= job->frames_total) return error_response(404, "not_found", "no such frame");
  const std::string path = frame < 0 ? jobs_.result_path(id) : jobs_.frame_path(id, frame);
  if ((frame < 0 && job->state != JobState::done) || !file_exists(path)) {
    std::string msg = std::string("the job is ") + job_state_name(job->state) + " (" +
                      std::to_string(job->frames_done) + " of " + std::to_string(job->frames_total) + " frames done)";
    if (frame >= 0) msg = "frame " + std::to_string(frame) + " is not rendered yet: " + msg;
    return error_response(409, "not_ready", msg);
  }
  if (wants_png(req)) {
    auto a = pool_.call(protocol::PreviewRequest{path}, {}, config_.render_timeout_s, true);
    if (!a.ok()) return from_worker(a);
    ApiResponse r;
    r.content_type = "image/png";
    r.body = std::move(a.payload);
    return r;
  }
  ApiResponse r;
  r.content_type = "image/x-exr";
  r.file = path;
  return r;
}

ApiResponse Api::get_info(const ApiRequest& req, const Params&) {
  json limits = protocol::limits_to_json(config_.limits);
  limits["max_body_bytes"] = config_.max_body_bytes;
  limits["max_gbuffer_bytes"] = config_.max_gbuffer_bytes;
  limits["max_path_bytes"] = config_.max_path_bytes;
  limits["max_queue"] = config_.max_queue;
  limits["max_queued_jobs"] = config_.max_queued_jobs;
  limits["queue_wait_s"] = config_.queue_wait_s;
  limits["render_timeout_s"] = config_.render_timeout_s;
  limits["worker_memory_mb"] = config_.worker_memory_mb;
  return json_response(200, {{"name", "clshade"},
                             {"version", CLSHADE_VERSION},
                             {"api", "v1"},
                             {"backend", pool_.backend()},
                             {"device", pool_.device()},
                             {"workers", config_.workers},
                             {"ready", pool_.ready() && !draining_ && jobs_.unavailable().empty()},
                             {"jobs_queue", jobs_.describe()},
                             {"limits", limits},
                             {"auth", auth_info(*req.principal)},
                             {"client", client_info(req)}});
}

// Who the server takes the caller to be: the address the throttle and the logs use and the scheme
// it called with; X-Forwarded-For/-Proto count only from a --trusted-proxies peer.
json Api::client_info(const ApiRequest& req) const {
  return {{"address", proxies_.client_address(req.peer, req.header("x-forwarded-for"))},
          {"scheme", proxies_.client_scheme(req.peer, req.header("x-forwarded-proto"))}};
}

// What /v1/info says of access: the mode and the caller to every caller; the key file's state
// (counts, last reload, last error; never a key or a hash) to admins only.
json Api::auth_info(const Principal& p) const {
  json a = {{"mode", auth_.anonymous() ? "anonymous" : "api_keys"},
            {"tenant", p.tenant},
            {"role", role_name(p.role)}};
  if (p.admin() && !auth_.anonymous()) {
    const Authenticator::State st = auth_.state();
    a["keys"] = st.keys;
    a["tenants"] = st.tenants;
    a["loaded_at"] = st.loaded_at;
    a["last_error"] = st.last_error;
  }
  return a;
}

ApiResponse Api::get_metrics(const ApiRequest&, const Params&) {
  ApiResponse r;
  r.content_type = "text/plain; version=0.0.4";
  std::vector<Metrics::Gauge> gauges{
      {"clshade_queue_depth", "Requests waiting for a free worker.", double(pool_.waiting())},
      {"clshade_workers_busy", "Workers running a call.", double(pool_.busy())},
      {"clshade_workers_alive", "Workers started and not yet replaced.", double(pool_.alive())},
      {"clshade_workers_configured", "Configured worker count (--workers).", double(pool_.count())},
      {"clshade_ready", "1 when /readyz answers 200.",
       (pool_.ready() && !draining_ && jobs_.unavailable().empty()) ? 1.0 : 0.0},
      {"clshade_in_flight_requests", "API requests being handled.", double(in_flight_)},
  };
  for (Metrics::Gauge& g : jobs_.gauges()) gauges.push_back(std::move(g));
  r.body = metrics_.render(gauges);
  return r;
}

}  // namespace clshade::server
