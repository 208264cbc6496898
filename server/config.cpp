// Flag table of clshade-server: one row per flag (name, kind, target, help); env CLSHADE_<NAME>.
#include "server/config.h"
#include "server/queue/redis.h"

#include "server/http/auth.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <sched.h>
#include <unistd.h>

namespace clshade::server {
namespace {

enum class Kind { text, integer, u64, real, flag };

struct Flag {
  const char* name;
  Kind kind;
  const char* help;
  std::function<void*(ServerConfig&)> target;
  double min = 0, max = 0;  // numeric range (max 0: unbounded above)
};

std::vector<Flag> flag_table() {
  using C = ServerConfig;
  auto f = [](const char* n, Kind k, const char* h, std::function<void*(C&)> t, double lo = 0,
              double hi = 0) { return Flag{n, k, h, std::move(t), lo, hi}; };
  return {
      f("listen", Kind::text, "HOST:PORT to listen on (port 0 picks a free port)",
        [](C& c) { return &c.listen; }),
      f("store", Kind::text, "directory of meshes, G-buffers, jobs and results", [](C& c) { return &c.store; }),
      f("workers", Kind::integer, "worker processes (0: one per CPU of the container's cgroup quota, at most 8, within its memory limit)",
        [](C& c) { return &c.workers; }, 0, 256),
      f("backend", Kind::text, "auto | reference | opencl", [](C& c) { return &c.backend; }),
      f("cl-device", Kind::text, "OpenCL device: index or name substring (empty: default)",
        [](C& c) { return &c.cl_device; }),
      f("cl-binary-cache", Kind::text,
        "OpenCL program binaries kept between starts, so a worker loads its programs instead of building them "
        "(a folder, or off; empty: STORE/cl-binaries)",
        [](C& c) { return &c.cl_binary_cache; }),
      f("http-threads", Kind::integer, "HTTP connection threads", [](C& c) { return &c.http_threads; }, 1, 4096),
      f("job-runners", Kind::integer, "background job threads (0: max(1, workers/2))",
        [](C& c) { return &c.job_runners; }, 0, 256),
      f("max-queue", Kind::integer, "requests that may wait for a worker (0: 2 x workers); then 503",
        [](C& c) { return &c.max_queue; }, 0, 1 << 20),
      f("queue-wait-s", Kind::real, "longest wait for a free worker before 503",
        [](C& c) { return &c.queue_wait_s; }, 0, 86400),
      f("max-queued-jobs", Kind::integer, "queued jobs before 503", [](C& c) { return &c.max_queued_jobs; }, 1,
        1 << 24),
      f("render-timeout-s", Kind::real,
        "wall clock of one render (a job call of N frames: N times this); the worker is killed after",
        [](C& c) { return &c.render_timeout_s; }, 0.05, 86400),
      f("worker-start-timeout-s", Kind::real, "worker start-up incl. kernel build and warm-up",
        [](C& c) { return &c.worker_start_timeout_s; }, 1, 86400),
      f("worker-memory-mb", Kind::integer, "address-space limit of a worker in MiB (0: none)",
        [](C& c) { return &c.worker_memory_mb; }, 0, 1 << 24),
      f("encode-threads", Kind::integer,
        "EXR encoder threads of each worker (0: max(1, CPUs / workers), so the workers together use each core once)",
        [](C& c) { return &c.encode_threads; }, 0, 256),
      f("gbuffer-cache-mb", Kind::integer, "decoded G-buffers each worker keeps in memory for /v1/shade, MiB",
        [](C& c) { return &c.gbuffer_cache_mb; }, 0, 1 << 24),
      f("texture-cache-mb", Kind::integer,
        "decoded stored textures (PNG/JPEG from /v1/textures) each worker keeps in memory for /v1/render, MiB",
        [](C& c) { return &c.texture_cache_mb; }, 0, 1 << 24),
      f("grace-s", Kind::real, "SIGTERM: how long in-flight work may still run",
        [](C& c) { return &c.grace_s; }, 0, 86400),
      f("retry-after-s", Kind::integer, "Retry-After of 503 answers", [](C& c) { return &c.retry_after_s; }, 1,
        3600),
      f("max-body-bytes", Kind::u64, "largest request body", [](C& c) { return &c.max_body_bytes; }, 1),
      f("max-gbuffer-bytes", Kind::u64, "largest uploaded G-buffer EXR",
        [](C& c) { return &c.max_gbuffer_bytes; }, 1),
      f("max-path-bytes", Kind::integer, "longest request target (path and query); then 414",
        [](C& c) { return &c.max_path_bytes; }, 16, 8000),
      f("read-timeout-s", Kind::integer, "socket read timeout", [](C& c) { return &c.read_timeout_s; }, 1, 3600),
      f("write-timeout-s", Kind::integer, "socket write timeout", [](C& c) { return &c.write_timeout_s; }, 1,
        3600),
      f("keep-alive-s", Kind::integer, "keep-alive idle timeout", [](C& c) { return &c.keep_alive_s; }, 0, 3600),
      f("max-json-depth", Kind::integer, "scene JSON nesting depth",
        [](C& c) { return &c.limits.max_json_depth; }, 1, 10000),
      f("max-json-bytes", Kind::u64, "scene JSON size (render, jobs, shade bodies)",
        [](C& c) { return &c.limits.max_json_bytes; }, 1),
      f("max-image-side", Kind::integer, "width and height", [](C& c) { return &c.limits.max_image_side; }, 1,
        kImageSideBound),
      f("max-pixels-per-request", Kind::u64, "width x height x frames of one request (422 above)",
        [](C& c) { return &c.limits.max_pixels_per_request; }, 1),
      f("max-lights", Kind::integer, "lights per scene", [](C& c) { return &c.limits.max_lights; }, 0, 1 << 20),
      f("max-objects", Kind::integer, "objects per scene", [](C& c) { return &c.limits.max_objects; }, 1, 1 << 24),
      f("max-cameras", Kind::integer, "cameras (frames) per scene", [](C& c) { return &c.limits.max_cameras; }, 1,
        1 << 24),
      f("max-materials", Kind::integer, "materials per scene", [](C& c) { return &c.limits.max_materials; }, 1,
        1 << 24),
      f("max-rigs", Kind::integer, "light rigs per relight request (POST /v1/shade)",
        [](C& c) { return &c.limits.max_rigs; }, 1, 1 << 16),
      f("max-mesh-bytes", Kind::u64, "bytes of one mesh file", [](C& c) { return &c.limits.max_mesh_bytes; }, 1),
      f("max-vertices", Kind::u64, "vertices per mesh", [](C& c) { return &c.limits.max_vertices; }, 1),
      f("max-triangles", Kind::u64, "triangles per mesh", [](C& c) { return &c.limits.max_triangles; }, 1),
      f("max-scene-triangles", Kind::u64, "triangles per scene, summed over objects (422 above)",
        [](C& c) { return &c.limits.max_scene_triangles; }, 1),
      f("max-texture-side", Kind::integer, "width and height of one texture image (422 above)",
        [](C& c) { return &c.limits.max_texture_side; }, 1, 1 << 16),
      f("max-scene-texels", Kind::u64, "texels of a scene's textures, summed over distinct textures (422 above)",
        [](C& c) { return &c.limits.max_scene_texels; }, 1),
      f("max-texture-decoded-bytes", Kind::u64, "decoded bytes of one texture image (422 above)",
        [](C& c) { return &c.limits.max_texture_decoded_bytes; }, 1),
      f("max-abs-coordinate", Kind::real, "magnitude bound of every number in a scene or mesh",
        [](C& c) { return &c.limits.max_abs_coordinate; }, 1, 1e30),
      f("test-hooks", Kind::flag, "honour the X-Clshade-Test-Hook header (tests only; never in production)",
        [](C& c) { return &c.test_hooks; }),
      f("log-requests", Kind::flag, "one JSON line per request on stderr (--log-requests=0 to silence)",
        [](C& c) { return &c.log_requests; }),
      f("port-file", Kind::text, "write the bound port to this file once listening",
        [](C& c) { return &c.port_file; }),
      f("worker-exe", Kind::text, "executable started as worker (default: this binary)",
        [](C& c) { return &c.worker_exe; }),
      f("api-keys", Kind::text, "API key file: [{\"tenant\", \"key\": \"sha256:HEX\", \"role\"}] (re-read on SIGHUP; empty: anonymous, loopback only)",
        [](C& c) { return &c.api_keys; }),
      f("allow-anonymous", Kind::flag, "serve without --api-keys on a non-loopback address (anyone who reaches the port may do anything)",
        [](C& c) { return &c.allow_anonymous; }),
      f("trusted-proxies", Kind::text, "comma-separated CIDRs of proxies whose X-Forwarded-For names the client (empty: none)",
        [](C& c) { return &c.trusted_proxies; }),
      f("auth-fail-burst", Kind::integer, "failed key attempts per client address before 429",
        [](C& c) { return &c.auth_fail_burst; }, 1, 1 << 20),
      f("auth-fail-window-s", Kind::real, "seconds over which the failed-attempt allowance refills",
        [](C& c) { return &c.auth_fail_window_s; }, 1, 86400),
      f("queue", Kind::text,
        "redis://HOST:PORT[/DB]: jobs spread over every replica through Redis Streams (empty: the on-disk queue "
        "of this replica); the password comes from CLSHADE_QUEUE_PASSWORD or --queue-password-file",
        [](C& c) { return &c.queue; }),
      f("queue-prefix", Kind::text, "--queue: keys are clshade:PREFIX:... (letters, digits, - _ .)",
        [](C& c) { return &c.queue_prefix; }),
      f("queue-password-file", Kind::text, "--queue: file holding the Redis password (one line)",
        [](C& c) { return &c.queue_password_file; }),
      f("queue-lease-s", Kind::real, "--queue: a task idle this long in a dead runner's hands is taken over (0: 3 x --render-timeout-s)",
        [](C& c) { return &c.queue_lease_s; }, 0, 86400 * 7),
      f("queue-max-attempts", Kind::integer, "--queue: a task failing the same way this often fails its job",
        [](C& c) { return &c.queue_max_attempts; }, 1, 1000),
      f("queue-task-frames", Kind::integer, "--queue: frames per task, rendered in one worker call through the render/encode pipeline", [](C& c) { return &c.queue_task_frames; },
        1, 1024),
      f("replica-name", Kind::text, "--queue: this replica's name in the job's per-replica counts (default HOST:PID)",
        [](C& c) { return &c.replica_name; }),
      f("queue-consume", Kind::flag, "--queue: take tasks from the queue (0: this replica answers the job API but renders no job frame)",
        [](C& c) { return &c.queue_consume; }),
      f("drake-lights", Kind::text, "POST /render: light rig JSON for scenes without lights (default: a camera light)",
        [](C& c) { return &c.drake_lights; }),
      f("drake-depth", Kind::text, "POST /render depth images: tiff32 (float metres) or png16 (millimetres)",
        [](C& c) { return &c.drake_depth; }),
      f("drake-cache-entries", Kind::integer, "POST /render: parsed scenes kept per worker by scene_sha256",
        [](C& c) { return &c.drake_cache_entries; }, 0, 4096),
      f("drake-cache-mb", Kind::integer, "POST /render: mesh MiB the scene cache of a worker may hold",
        [](C& c) { return &c.drake_cache_mb; }, 0, 1 << 20),
  };
}

// CPUs this process may use: the affinity mask, capped by a cgroup CPU quota (v2 cpu.max or
// v1 cfs_quota/period), so a container gets its own limit and not the host's core count.
int available_cpus() {
  cpu_set_t set;
  int n = 0;
  if (sched_getaffinity(0, sizeof set, &set) == 0) n = CPU_COUNT(&set);
  if (n <= 0) n = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  double quota = -1, period = -1;
  std::ifstream v2("/sys/fs/cgroup/cpu.max");
  std::string q;
  if (v2 >> q >> period && q != "max") quota = std::atof(q.c_str());
  if (quota < 0) {
    std::ifstream a("/sys/fs/cgroup/cpu/cpu.cfs_quota_us"), b("/sys/fs/cgroup/cpu/cpu.cfs_period_us");
    if (!(a >> quota && b >> period)) quota = -1;
  }
  if (quota > 0 && period > 0) n = std::min(n, std::max(1, static_cast<int>(std::ceil(quota / period))));
  return n;
}

// Bytes of memory this process may use under a cgroup limit (v2 memory.max, v1 limit_in_bytes); 0 if none.
std::uint64_t cgroup_memory_limit() {
  for (const char* path : {"/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"}) {
    std::ifstream in(path);
    std::string v;
    if (in >> v && v != "max") {
      const std::uint64_t bytes = std::strtoull(v.c_str(), nullptr, 10);
      if (bytes > 0 && bytes < (1ull << 60)) return bytes;
    }
  }
  return 0;
}

std::string env_name(const char* flag) {
  std::string s = "CLSHADE_";
  for (const char* p = flag; *p; ++p) s += (*p == '-') ? '_' : static_cast<char>(std::toupper(*p));
  return s;
}

void set_value(const Flag& fl, ServerConfig& c, const std::string& value, const std::string& origin) {
  void* t = fl.target(c);
  auto bad = [&](const std::string& why) {
    throw std::invalid_argument(origin + ": " + why + " (got \"" + value + "\")");
  };
  auto check_range = [&](double v) {
    if (!(v >= fl.min) || (fl.max > 0 && v > fl.max)) {
      std::ostringstream os;
      os << "must be within [" << fl.min << ", " << (fl.max > 0 ? std::to_string(fl.max) : "inf") << "]";
      bad(os.str());
    }
  };
  switch (fl.kind) {
    case Kind::text:
      *static_cast<std::string*>(t) = value;
      return;
    case Kind::flag:
      if (value == "1" || value == "true" || value == "on" || value.empty()) *static_cast<bool*>(t) = true;
      else if (value == "0" || value == "false" || value == "off") *static_cast<bool*>(t) = false;
      else bad("must be 0/1/true/false");
      return;
    case Kind::integer: {
      long long v = 0;
      auto [p, ec] = std::from_chars(value.data(), value.data() + value.size(), v);
      if (ec != std::errc() || p != value.data() + value.size()) bad("must be an integer");
      check_range(static_cast<double>(v));
      *static_cast<int*>(t) = static_cast<int>(v);
      return;
    }
    case Kind::u64: {
      std::uint64_t v = 0;
      auto [p, ec] = std::from_chars(value.data(), value.data() + value.size(), v);
      if (ec != std::errc() || p != value.data() + value.size()) bad("must be a non-negative integer");
      check_range(static_cast<double>(v));
      *static_cast<std::uint64_t*>(t) = v;
      return;
    }
    case Kind::real: {
      char* end = nullptr;
      const double v = std::strtod(value.c_str(), &end);
      if (value.empty() || end != value.c_str() + value.size() || !std::isfinite(v)) bad("must be a number");
      check_range(v);
      *static_cast<double*>(t) = v;
      return;
    }
  }
}

}  // namespace

std::string ServerConfig::host() const {
  const auto colon = listen.rfind(':');
  std::string h = colon == std::string::npos ? listen : listen.substr(0, colon);
  if (h.size() >= 2 && h.front() == '[' && h.back() == ']') h = h.substr(1, h.size() - 2);
  return h;
}

int ServerConfig::port() const {
  const auto colon = listen.rfind(':');
  if (colon == std::string::npos) return 8080;
  return std::atoi(listen.c_str() + colon + 1);
}

ServerConfig parse_server_config(const std::vector<std::string>& args, bool* help) {
  ServerConfig c;
  const auto table = flag_table();
  if (help) *help = false;
  for (const Flag& fl : table) {
    const std::string env = env_name(fl.name);
    if (const char* v = std::getenv(env.c_str())) set_value(fl, c, v, env);
  }
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--help" || a == "-h") {
      if (help) *help = true;
      continue;
    }
    if (a.rfind("--", 0) != 0) throw std::invalid_argument(a + ": unexpected argument (see --help)");
    std::string name = a.substr(2), value;
    bool has_value = false;
    if (const auto eq = name.find('='); eq != std::string::npos) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
      has_value = true;
    }
    const auto it = std::find_if(table.begin(), table.end(), [&](const Flag& f) { return name == f.name; });
    if (it == table.end()) throw std::invalid_argument("--" + name + ": unknown flag (see --help)");
    if (!has_value && it->kind == Kind::flag && i + 1 < args.size()) {
      const std::string& next = args[i + 1];  // "--test-hooks 1" as well as "--test-hooks" / "--test-hooks=1"
      if (next == "0" || next == "1" || next == "true" || next == "false" || next == "on" || next == "off") {
        value = next;
        ++i;
      }
    }
    if (!has_value && it->kind != Kind::flag) {
      if (i + 1 >= args.size()) throw std::invalid_argument("--" + name + ": needs a value");
      value = args[++i];
    }
    set_value(*it, c, value, "--" + name);
  }
  return c;
}

void finalize_server_config(ServerConfig& c) {
  const auto colon = c.listen.rfind(':');
  if (colon == std::string::npos || colon + 1 == c.listen.size())
    throw std::invalid_argument("--listen: must be HOST:PORT (got \"" + c.listen + "\")");
  for (std::size_t i = colon + 1; i < c.listen.size(); ++i)
    if (!std::isdigit(static_cast<unsigned char>(c.listen[i])) || c.port() > 65535)
      throw std::invalid_argument("--listen: port must be 0..65535 (got \"" + c.listen + "\")");
  if (c.backend != "auto" && c.backend != "reference" && c.backend != "opencl")
    throw std::invalid_argument("--backend: must be auto, reference or opencl (got \"" + c.backend + "\")");
  if (c.store.empty()) throw std::invalid_argument("--store: must not be empty");
  if (c.cl_binary_cache.empty()) c.cl_binary_cache = c.store + "/cl-binaries";
  if (c.drake_depth != "tiff32" && c.drake_depth != "png16")
    throw std::invalid_argument("--drake-depth: must be tiff32 or png16 (got \"" + c.drake_depth + "\")");
  // Secure by default: without keys, only a loopback listener (or an explicit --allow-anonymous).
  if (c.api_keys.empty() && !c.allow_anonymous && !is_loopback_host(c.host()))
    throw std::invalid_argument("--listen " + c.listen +
                                ": not a loopback address, and no --api-keys: anyone who reaches the port could "
                                "do anything. Give --api-keys FILE (docs/api.md, \"Access\"), or --allow-anonymous "
                                "if a proxy in front authenticates");
  if (!c.trusted_proxies.empty()) (void)ProxyTrust(c.trusted_proxies);  // throws naming the bad entry
  if (c.workers == 0) {  // one per CPU of the container (cgroup quota), at most 8, and as many as fit in memory
    int n = std::clamp(available_cpus(), 1, 8);
    const std::uint64_t mem = cgroup_memory_limit();
    if (mem > 0 && c.worker_memory_mb > 0)
      n = std::clamp(static_cast<int>(mem / (std::uint64_t(c.worker_memory_mb) << 20)), 1, n);
    c.workers = n;
  }
  if (c.max_queue == 0) c.max_queue = 2 * c.workers;
  if (c.encode_threads == 0) c.encode_threads = std::max(1, std::max(1, available_cpus()) / c.workers);
  if (!c.queue.empty()) {
    try {
      (void)parse_redis_url(c.queue);
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument("--queue: " + std::string(e.what()) + " (got \"" + c.queue + "\")");
    }
    if (c.queue_lease_s == 0) c.queue_lease_s = 3 * c.render_timeout_s;
    if (c.queue_lease_s < 0.1) throw std::invalid_argument("--queue-lease-s: must be at least 0.1");
    // The password never comes from the command line (it would show in ps and in logs).
    if (!c.queue_password_file.empty()) {
      std::ifstream in(c.queue_password_file, std::ios::binary);
      if (!in.is_open()) throw std::invalid_argument("--queue-password-file: cannot read " + c.queue_password_file);
      std::stringstream text;
      text << in.rdbuf();
      std::string pw = text.str();
      while (!pw.empty() && (pw.back() == '\n' || pw.back() == '\r')) pw.pop_back();
      if (pw.empty()) throw std::invalid_argument("--queue-password-file: " + c.queue_password_file + " is empty");
      c.queue_password = pw;
    } else if (const char* pw = std::getenv("CLSHADE_QUEUE_PASSWORD")) {
      c.queue_password = pw;
    }
    if (c.replica_name.empty()) {
      char host[256] = {};
      if (::gethostname(host, sizeof host - 1) != 0 || !host[0]) std::snprintf(host, sizeof host, "replica");
      c.replica_name = std::string(host) + ":" + std::to_string(::getpid());
    }
  }
  if (c.job_runners == 0) c.job_runners = std::max(1, c.workers / 2);
}

std::string server_config_help() {
  std::ostringstream os;
  os << "usage: clshade-server [--flag VALUE | --flag=VALUE]...\n"
        "Every flag also reads the environment variable shown (flags win).\n\n";
  const ServerConfig defaults;
  for (const Flag& fl : flag_table()) {
    ServerConfig c = defaults;
    void* t = fl.target(c);
    std::string def;
    switch (fl.kind) {
      case Kind::text: def = *static_cast<std::string*>(t); break;
      case Kind::flag: def = *static_cast<bool*>(t) ? "1" : "0"; break;
      case Kind::integer: def = std::to_string(*static_cast<int*>(t)); break;
      case Kind::u64: def = std::to_string(*static_cast<std::uint64_t*>(t)); break;
      case Kind::real: {
        std::ostringstream d;
        d << *static_cast<double*>(t);
        def = d.str();
        break;
      }
    }
    os << "  --" << fl.name << " (" << env_name(fl.name) << ", default \"" << def << "\")\n      " << fl.help
       << "\n";
  }
  return os.str();
}

}  // namespace clshade::server
