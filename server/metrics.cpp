// Metrics: counters under one mutex (a scrape is rare, an update is a map lookup).
#include "server/metrics.h"

#include <sstream>

namespace clshade::server {
namespace {

std::string escape_label(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '\\' || c == '"') out += '\\';
    if (c == '\n') {
      out += "\\n";
      continue;
    }
    out += c;
  }
  return out;
}

}  // namespace

const std::vector<double>& Metrics::buckets() {
  static const std::vector<double> b{0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120};
  return b;
}

void Metrics::count_request(const std::string& route, const std::string& method, int status, double seconds) {
  std::lock_guard<std::mutex> lock(mu_);
  ++requests_[{route, method, status}];
  Histogram& h = latency_[route];
  if (h.counts.empty()) h.counts.assign(buckets().size() + 1, 0);
  std::size_t i = 0;
  while (i < buckets().size() && seconds > buckets()[i]) ++i;
  ++h.counts[i];
  h.sum += seconds;
  ++h.count;
}

void Metrics::add_rendered(std::uint64_t frames, std::uint64_t triangles, std::uint64_t pixels) {
  std::lock_guard<std::mutex> lock(mu_);
  frames_ += frames;
  triangles_ += triangles;
  pixels_ += pixels;
}

void Metrics::count_worker_restart(const std::string& reason) {
  std::lock_guard<std::mutex> lock(mu_);
  ++restarts_[reason];
}

void Metrics::count_job(const std::string& final_state) {
  std::lock_guard<std::mutex> lock(mu_);
  ++jobs_[final_state];
}

void Metrics::count_gltf_scene(bool hit) {
  std::lock_guard<std::mutex> lock(mu_);
  ++(hit ? gltf_hits_ : gltf_misses_);
}

void Metrics::count_reply_caches(const std::string& scene_cache, const std::string& gbuffer_cache) {
  if (!scene_cache.empty()) count_gltf_scene(scene_cache == "hit");
  if (!gbuffer_cache.empty()) count_gbuffer_cache(gbuffer_cache == "hit");
}

void Metrics::count_gbuffer_cache(bool hit) {
  std::lock_guard<std::mutex> lock(mu_);
  ++(hit ? gbuffer_hits_ : gbuffer_misses_);
}

void Metrics::add_texture_cache(std::uint64_t hits, std::uint64_t misses, std::uint64_t evictions) {
  std::lock_guard<std::mutex> lock(mu_);
  texture_hits_ += hits;
  texture_misses_ += misses;
  texture_evictions_ += evictions;
}

void Metrics::count_drake_scene(bool cache_hit) {
  std::lock_guard<std::mutex> lock(mu_);
  ++(cache_hit ? drake_hits_ : drake_misses_);
}

void Metrics::count_auth_failure(const std::string& reason) {
  std::lock_guard<std::mutex> lock(mu_);
  ++auth_failures_[reason];
}

void Metrics::count_quota_refusal(const std::string& tenant, const std::string& quota) {
  std::lock_guard<std::mutex> lock(mu_);
  ++quota_refusals_[{tenant, quota}];
}

std::string Metrics::render(const std::vector<Gauge>& gauges) const {
  std::lock_guard<std::mutex> lock(mu_);
  std::ostringstream os;
  os << "# HELP clshade_http_requests_total HTTP requests by route template, method and status.\n"
        "# TYPE clshade_http_requests_total counter\n";
  for (const auto& [key, n] : requests_)
    os << "clshade_http_requests_total{route=\"" << escape_label(std::get<0>(key)) << "\",method=\""
       << escape_label(std::get<1>(key)) << "\",status=\"" << std::get<2>(key) << "\"} " << n << "\n";
  os << "# HELP clshade_http_request_duration_seconds Request latency by route template.\n"
        "# TYPE clshade_http_request_duration_seconds histogram\n";
  for (const auto& [route, h] : latency_) {
    std::uint64_t cum = 0;
    const std::string r = escape_label(route);
    for (std::size_t i = 0; i < buckets().size(); ++i) {
      cum += h.counts[i];
      os << "clshade_http_request_duration_seconds_bucket{route=\"" << r << "\",le=\"" << buckets()[i] << "\"} "
         << cum << "\n";
    }
    os << "clshade_http_request_duration_seconds_bucket{route=\"" << r << "\",le=\"+Inf\"} " << h.count << "\n";
    os << "clshade_http_request_duration_seconds_sum{route=\"" << r << "\"} " << h.sum << "\n";
    os << "clshade_http_request_duration_seconds_count{route=\"" << r << "\"} " << h.count << "\n";
  }
  os << "# HELP clshade_frames_rendered_total Frames rendered (requests and job frames).\n"
        "# TYPE clshade_frames_rendered_total counter\nclshade_frames_rendered_total "
     << frames_ << "\n";
  os << "# HELP clshade_triangles_rendered_total Triangles submitted to the renderer, summed over frames.\n"
        "# TYPE clshade_triangles_rendered_total counter\nclshade_triangles_rendered_total "
     << triangles_ << "\n";
  os << "# HELP clshade_pixels_rendered_total Pixels rendered, summed over frames.\n"
        "# TYPE clshade_pixels_rendered_total counter\nclshade_pixels_rendered_total "
     << pixels_ << "\n";
  os << "# HELP clshade_worker_restarts_total Worker processes replaced, by reason.\n"
        "# TYPE clshade_worker_restarts_total counter\n";
  if (restarts_.empty()) os << "clshade_worker_restarts_total{reason=\"crash\"} 0\n";
  for (const auto& [reason, n] : restarts_)
    os << "clshade_worker_restarts_total{reason=\"" << escape_label(reason) << "\"} " << n << "\n";
  os << "# HELP clshade_jobs_finished_total Jobs that reached a final state.\n"
        "# TYPE clshade_jobs_finished_total counter\n";
  for (const auto& [state, n] : jobs_)
    os << "clshade_jobs_finished_total{state=\"" << escape_label(state) << "\"} " << n << "\n";
  // A worker cache's counter: found in it (hit) or loaded into it (miss).
  auto cache_counter = [&os](const char* name, const char* help, std::uint64_t hits, std::uint64_t misses) {
    os << "# HELP " << name << " " << help << "\n# TYPE " << name << " counter\n"
       << name << "{result=\"hit\"} " << hits << "\n" << name << "{result=\"miss\"} " << misses << "\n";
  };
  cache_counter("clshade_drake_scene_cache_total",
                "POST /render scenes found in (hit) or parsed into (miss) a worker's cache.", drake_hits_, drake_misses_);
  cache_counter("clshade_gltf_scene_cache_total",
                "glTF wrapper calls (POST /v1/render, job frames) whose stored scene was found in (hit) or parsed "
                "into (miss) a worker's parsed-glTF cache (shared with POST /render).",
                gltf_hits_, gltf_misses_);
  cache_counter("clshade_gbuffer_cache_total",
                "G-buffers of POST /v1/shade and of relight jobs' worker calls found in (hit) or loaded into (miss) a "
                "worker's cache.", gbuffer_hits_,
                gbuffer_misses_);
  cache_counter("clshade_texture_cache_total",
                "POST /v1/render stored textures found in (hit) or decoded into (miss) a worker's texture cache.",
                texture_hits_, texture_misses_);
  os << "# HELP clshade_texture_cache_evictions_total Decoded textures dropped from a worker's texture cache to stay "
        "within --texture-cache-mb.\n"
        "# TYPE clshade_texture_cache_evictions_total counter\n"
     << "clshade_texture_cache_evictions_total " << texture_evictions_ << "\n";
  os << "# HELP clshade_auth_failures_total Requests refused by the API key check, by reason.\n"
        "# TYPE clshade_auth_failures_total counter\n";
  for (const char* reason : {"missing", "malformed", "unknown_key", "forbidden", "throttled"}) {
    const auto it = auth_failures_.find(reason);
    os << "clshade_auth_failures_total{reason=\"" << reason << "\"} " << (it == auth_failures_.end() ? 0 : it->second)
       << "\n";
  }
  os << "# HELP clshade_quota_refusals_total Requests refused by a tenant's quota (tenants from the key file).\n"
        "# TYPE clshade_quota_refusals_total counter\n";
  for (const auto& [key, n] : quota_refusals_)
    os << "clshade_quota_refusals_total{tenant=\"" << escape_label(key.first) << "\",quota=\"" << escape_label(key.second)
       << "\"} " << n << "\n";
  for (const Gauge& g : gauges)
    os << "# HELP " << g.name << " " << g.help << "\n# TYPE " << g.name << (g.counter ? " counter\n" : " gauge\n")
       << g.name << " " << g.value << "\n";
  return os.str();
}

}  // namespace clshade::server
