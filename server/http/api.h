// The REST API as plain structs: ApiRequest in, ApiResponse out. No sockets and no httplib here
// (server/http/http_server.cpp adapts), so routing, errors and admission are testable directly.
#pragma once
#include <atomic>
#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "server/config.h"
#include "server/http/auth.h"
#include "server/jobs/jobs.h"
#include "server/metrics.h"
#include "server/store/store.h"
#include "server/worker/worker_pool.h"

namespace clshade::server {

struct ApiRequest {
  std::string method;  // "GET", "POST", ... ("HEAD" is answered as GET)
  std::string path;    // decoded path, no query
  std::multimap<std::string, std::string> query;
  std::map<std::string, std::string> headers;  // lower-case names
  std::string body;
  std::string request_id;
  std::string peer;  // the socket peer's address (the client, unless it is a trusted proxy)
  // Who calls: set by Api::handle, or before it by the HTTP layer (which authenticates before it
  // reads a body, so an unknown caller cannot make the server read 512 MiB).
  std::optional<Principal> principal;

  std::string header(const std::string& lower_name) const;
  std::string query_value(const std::string& name) const;
};

struct ApiResponse {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
  std::string file;  // when set, the body is this file's content (streamed by the HTTP layer)
  std::vector<std::pair<std::string, std::string>> headers;
};

// {"error": code, "message": message[, "path": path]} with `status`.
ApiResponse error_response(int status, const std::string& code, const std::string& message,
                           const std::string& path = "");

class Api;

// One route of the API: method, pattern (segments "{name}" match one path segment, passed to the
// handler in order), what body it takes, and its handler. The one list of routes: dispatch, 404/405,
// the HTTP layer's body routes and the OpenAPI test all read api_routes().
struct Route {
  using Params = std::vector<std::string>;
  using Handler = ApiResponse (Api::*)(const ApiRequest&, const Params&);
  const char* method;
  const char* pattern;
  enum class Body { none, json, mesh, gbuffer, texture, form } body;  // form: multipart/form-data (POST /render)
  Handler handler;
  Access access = Access::key;  // who may call it (with --api-keys; without, everyone on loopback)
};
const std::vector<Route>& api_routes();

// Route lookup: the matching route, or status 404 (no such path) / 405 (path exists; `allow` lists methods).
struct RouteMatch {
  const Route* route = nullptr;
  std::vector<std::string> params;
  int status = 200;
  std::string allow;
};
RouteMatch match_route(const std::string& method, const std::string& path);

class Api {
 public:
  Api(const ServerConfig& config, Store& store, WorkerPool& pool, Jobs& jobs, Metrics& metrics,
      Authenticator& auth);

  // Never throws; every failure is an error response.
  ApiResponse handle(const ApiRequest& request);
  // Authenticates a request for `route` from its headers alone: sets request.principal, or returns
  // the answer to send instead (401/403/429; plain text for Drake's route, as its client expects).
  std::optional<ApiResponse> authenticate(ApiRequest& request, const Route& route);
  // Largest body the route accepts (the HTTP layer counts bytes against it while reading).
  std::uint64_t body_limit(const Route& route) const;

  void begin_drain() { draining_ = true; }
  bool draining() const { return draining_; }
  int in_flight() const { return in_flight_; }

 private:
  friend const std::vector<Route>& api_routes();
  using Params = Route::Params;

  ApiResponse dispatch(const ApiRequest& req, const RouteMatch& m);
  // Maps a failed call, or the worker's error reply, to the client's answer.
  ApiResponse from_worker(CallError error, const std::optional<protocol::ErrorReply>& refused) const;
  template <class Reply>
  ApiResponse from_worker(const Answer<Reply>& a) const { return from_worker(a.error, a.refused); }
  ApiResponse busy(const std::string& code, const std::string& message) const;  // 503 + Retry-After
  std::string test_hook(const ApiRequest& req) const;
  nlohmann::json auth_info(const Principal& p) const;
  nlohmann::json client_info(const ApiRequest& req) const;

  // Route handlers (api_routes() names each).
  ApiResponse get_healthz(const ApiRequest& req, const Params& p);
  ApiResponse get_readyz(const ApiRequest& req, const Params& p);
  ApiResponse get_metrics(const ApiRequest& req, const Params& p);
  ApiResponse get_openapi(const ApiRequest& req, const Params& p);
  ApiResponse get_info(const ApiRequest& req, const Params& p);
  ApiResponse post_mesh(const ApiRequest& req, const Params& p);
  ApiResponse get_mesh(const ApiRequest& req, const Params& p);
  ApiResponse delete_mesh(const ApiRequest& req, const Params& p);
  ApiResponse post_render(const ApiRequest& req, const Params& p);
  ApiResponse post_job(const ApiRequest& req, const Params& p);
  ApiResponse list_jobs(const ApiRequest& req, const Params& p);
  ApiResponse get_job(const ApiRequest& req, const Params& p);
  ApiResponse delete_job(const ApiRequest& req, const Params& p);
  ApiResponse get_job_result(const ApiRequest& req, const Params& p);
  ApiResponse get_job_frame(const ApiRequest& req, const Params& p);
  ApiResponse post_gbuffer(const ApiRequest& req, const Params& p);
  ApiResponse get_gbuffer(const ApiRequest& req, const Params& p);
  ApiResponse delete_gbuffer(const ApiRequest& req, const Params& p);
  ApiResponse post_texture(const ApiRequest& req, const Params& p);
  ApiResponse get_texture(const ApiRequest& req, const Params& p);
  ApiResponse delete_texture(const ApiRequest& req, const Params& p);
  ApiResponse post_scene(const ApiRequest& req, const Params& p);
  ApiResponse get_scene(const ApiRequest& req, const Params& p);
  ApiResponse delete_scene(const ApiRequest& req, const Params& p);
  ApiResponse post_shade(const ApiRequest& req, const Params& p);
  ApiResponse post_drake(const ApiRequest& req, const Params& p);  // Drake's render-server protocol (docs/drake.md)

  ApiResponse blob(const ApiRequest& req, const std::string& kind, const std::string& id, bool remove);
  // The worker's holders for a caller: its tenant's references; none (no check) for admins.
  std::vector<std::string> holders(const Principal& p) const;
  // A blob's metadata if the caller may see it (holds it, or is an admin).
  std::optional<nlohmann::json> visible(const std::string& kind, const std::string& hex, const Principal& p) const;
  static bool owns(const Principal& p, const JobRecord& r);

  // Quotas (with --api-keys; none without). A held slot counts one synchronous worker call of its
  // tenant against Quotas::concurrent_renders; null with *refused set when the tenant is at its limit.
  class RenderSlot {
   public:
    RenderSlot(Api& api, std::string tenant) : api_(api), tenant_(std::move(tenant)) {}
    ~RenderSlot();
    RenderSlot(const RenderSlot&) = delete;
    RenderSlot& operator=(const RenderSlot&) = delete;

   private:
    Api& api_;
    std::string tenant_;
  };
  std::unique_ptr<RenderSlot> render_slot(const Principal& p, std::optional<ApiResponse>* refused);
  std::optional<ApiResponse> over_store_quota(const Principal& p, std::uint64_t new_bytes) const;
  std::optional<ApiResponse> over_rate(const ApiRequest& req, const Route& route);  // requests_per_minute
  ApiResponse over_quota(const std::string& tenant, const char* quota, int status, const std::string& message,
                         int retry_after_s) const;
  // The image answer of render and shade, to a call made at `called`.
  ApiResponse rendered(Answer<protocol::RenderReply>& a, std::chrono::steady_clock::time_point called);
  ApiResponse job_file(const ApiRequest& req, const std::string& id, int frame);

  const ServerConfig& config_;
  Store& store_;
  WorkerPool& pool_;
  Jobs& jobs_;
  Metrics& metrics_;
  Authenticator& auth_;
  ProxyTrust proxies_;
  TenantRate rate_;  // requests_per_minute
  std::mutex quota_mu_;
  std::map<std::string, int> renders_;         // tenant -> synchronous worker calls in flight
  std::map<std::string, int> submitting_;      // tenant -> job submissions between check and submit
  std::atomic<bool> draining_{false};
  std::atomic<int> in_flight_{0};
};

// The OpenAPI 3 document served at /openapi.json (server/openapi.json, embedded at build time).
const std::string& openapi_document();

}  // namespace clshade::server
