// The REST API as plain structs: ApiRequest in, ApiResponse out. No sockets and no httplib here
// (server/http/http_server.cpp adapts), so routing, errors and admission are testable directly.
#pragma once
#include <atomic>
#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "server/config.h"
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

// One route of the API. `pattern` segments "{name}" match one path segment.
struct Route {
  const char* method;
  const char* pattern;
  enum class Body { none, json, mesh, gbuffer, form } body;  // form: multipart/form-data (POST /render)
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
  Api(const ServerConfig& config, Store& store, WorkerPool& pool, JobManager& jobs, Metrics& metrics);

  // Never throws; every failure is an error response.
  ApiResponse handle(const ApiRequest& request);
  // Largest body the route accepts (the HTTP layer counts bytes against it while reading).
  std::uint64_t body_limit(const Route& route) const;

  void begin_drain() { draining_ = true; }
  bool draining() const { return draining_; }
  int in_flight() const { return in_flight_; }

 private:
  ApiResponse dispatch(const ApiRequest& req, const RouteMatch& m);
  ApiResponse from_worker(const CallResult& res);  // maps a failed call or error reply
  ApiResponse busy(const std::string& code, const std::string& message) const;  // 503 + Retry-After
  ApiResponse post_mesh(const ApiRequest& req);
  ApiResponse post_gbuffer(const ApiRequest& req);
  ApiResponse get_blob(const std::string& kind, const std::string& id, bool remove);
  ApiResponse post_render(const ApiRequest& req, bool shade);
  ApiResponse post_drake(const ApiRequest& req);  // Drake's render-server protocol (docs/drake.md)
  ApiResponse post_job(const ApiRequest& req);
  ApiResponse get_job_file(const ApiRequest& req, const std::string& id, int frame);
  ApiResponse info() const;
  ApiResponse metrics() const;
  std::string test_hook(const ApiRequest& req) const;

  const ServerConfig& config_;
  Store& store_;
  WorkerPool& pool_;
  JobManager& jobs_;
  Metrics& metrics_;
  std::atomic<bool> draining_{false};
  std::atomic<int> in_flight_{0};
};

// The OpenAPI 3 document served at /openapi.json (server/openapi.json, embedded at build time).
const std::string& openapi_document();

}  // namespace clshade::server
