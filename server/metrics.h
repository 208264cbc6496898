// Prometheus metrics of the server (text exposition format 0.0.4): requests by route and status,
// latency histograms, rendered frames/triangles/pixels, worker restarts; gauges are sampled at scrape.
#pragma once
#include <cstdint>
#include <map>
#include <mutex>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

namespace clshade::server {

class Metrics {
 public:
  // route is the route template ("/v1/jobs/{id}") or "other", so label sets stay bounded.
  void count_request(const std::string& route, const std::string& method, int status, double seconds);
  void add_rendered(std::uint64_t frames, std::uint64_t triangles, std::uint64_t pixels);
  void count_worker_restart(const std::string& reason);
  void count_job(const std::string& final_state);
  void count_drake_scene(bool cache_hit);  // POST /render: the worker's parsed-scene cache
  void count_gbuffer_cache(bool hit);      // POST /v1/shade: the worker's decoded G-buffer cache
  void count_gltf_scene(bool hit);         // a glTF wrapper (render or job call): the worker's parsed-glTF cache
  // A worker reply's cache fields ("hit", "miss", or "" where the call used no such cache): the
  // parsed-glTF cache (a glTF wrapper) and the G-buffer cache (a relight), counted as above.
  void count_reply_caches(const std::string& scene_cache, const std::string& gbuffer_cache);
  // POST /v1/render: stored textures found in / decoded into the workers' texture caches, evictions.
  void add_texture_cache(std::uint64_t hits, std::uint64_t misses, std::uint64_t evictions);
  // A refused caller: reason is missing, malformed, unknown_key, forbidden or throttled.
  void count_auth_failure(const std::string& reason);
  // A request refused by a tenant's quota: queued_jobs, concurrent_renders or store_bytes.
  void count_quota_refusal(const std::string& tenant, const std::string& quota);

  // Renders every metric; `gauges` are (name, help, value) sampled by the caller. `counter`: a
  // count that only grows while the process lives (TYPE counter, name ending in _total).
  struct Gauge {
    std::string name, help;
    double value;
    bool counter = false;
  };
  std::string render(const std::vector<Gauge>& gauges) const;

  static const std::vector<double>& buckets();  // latency histogram upper bounds, seconds

 private:
  struct Histogram {
    std::vector<std::uint64_t> counts;  // per bucket (not cumulative)
    double sum = 0;
    std::uint64_t count = 0;
  };
  mutable std::mutex mu_;
  std::map<std::tuple<std::string, std::string, int>, std::uint64_t> requests_;
  std::map<std::string, Histogram> latency_;
  std::map<std::string, std::uint64_t> restarts_;
  std::map<std::string, std::uint64_t> jobs_;
  std::map<std::string, std::uint64_t> auth_failures_;
  std::map<std::pair<std::string, std::string>, std::uint64_t> quota_refusals_;  // (tenant, quota)
  std::uint64_t frames_ = 0, triangles_ = 0, pixels_ = 0;
  std::uint64_t drake_hits_ = 0, drake_misses_ = 0;
  std::uint64_t gbuffer_hits_ = 0, gbuffer_misses_ = 0;
  std::uint64_t gltf_hits_ = 0, gltf_misses_ = 0;
  std::uint64_t texture_hits_ = 0, texture_misses_ = 0, texture_evictions_ = 0;
};

}  // namespace clshade::server
