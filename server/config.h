// clshade-server configuration: every flag with its environment equivalent (CLSHADE_<FLAG>), its
// default and its help text, in one table so --help, docs/api.md and /v1/info agree.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "render/limits.h"

namespace clshade::server {

struct ServerConfig {
  std::string listen = "127.0.0.1:8080";  // HOST:PORT (port 0: any free port)
  std::string store = "clshade-store";    // meshes, G-buffers, jobs, results
  int workers = 0;                        // worker processes (0: one per CPU of the cgroup quota, at most 8,
                                          // no more than the cgroup memory limit / worker_memory_mb)
  std::string backend = "auto";           // auto | reference | opencl
  std::string cl_device;                  // OpenCL device (index or name substring; empty: first GPU/CPU)
  std::string cl_binary_cache;            // OpenCL program binaries of earlier starts: a folder, or off
                                          // (empty: STORE/cl-binaries; finalize_server_config fills it in)
  int http_threads = 32;                  // HTTP connection threads (slow clients hold one each)
  int job_runners = 0;                    // background job threads (0: max(1, workers / 2))
  // Admission and time limits.
  int max_queue = 0;                      // requests waiting for a worker (0: 2 x workers); then 503
  double queue_wait_s = 30;               // longest wait for a free worker before 503
  int max_queued_jobs = 1000;             // queued jobs; then 503
  double render_timeout_s = 300;          // wall clock of one worker call (one frame of a job)
  double worker_start_timeout_s = 300;    // worker start-up incl. kernel build and warm-up
  int worker_memory_mb = 4096;            // address-space limit per worker (0: none)
  int encode_threads = 0;                 // EXR encoder threads per worker (0: max(1, CPUs / workers))
  int gbuffer_cache_mb = 512;             // decoded G-buffers each worker keeps for /v1/shade (0: none)
  int texture_cache_mb = 256;             // decoded stored textures each worker keeps for /v1/render (0: none)
  double grace_s = 30;                    // SIGTERM: in-flight work may finish within this
  int retry_after_s = 2;                  // Retry-After of 503 answers
  // HTTP limits.
  std::uint64_t max_body_bytes = 512ull << 20;      // any request body
  std::uint64_t max_gbuffer_bytes = 512ull << 20;   // an uploaded G-buffer EXR
  int max_path_bytes = 1024;              // request target (path + query); longer: 414
  int read_timeout_s = 10, write_timeout_s = 60, keep_alive_s = 5;
  // The scene/mesh limits shared with the CLI (render/limits.h).
  Limits limits;
  // Operation.
  bool test_hooks = false;                // honour X-Clshade-Test-Hook (tests only)
  bool log_requests = true;               // one JSON line per request on stderr
  std::string port_file;                  // write the bound port here once listening (tests, scripts)
  std::string worker_exe;                 // executable run as worker (default: this binary)
  // Who may call (server/http/auth.h, docs/api.md "Access").
  std::string api_keys;                   // key file (JSON); empty: anonymous, allowed on loopback only
  bool allow_anonymous = false;           // serve without keys on a non-loopback address
  std::string trusted_proxies;            // CIDRs whose X-Forwarded-For is believed (empty: none)
  int auth_fail_burst = 20;               // failed key attempts per client address before 429 ...
  double auth_fail_window_s = 60;         // ... refilled over this many seconds
  // Jobs over Redis Streams (--queue; docs/deploy.md "Jobs over Redis"). Empty: the on-disk queue.
  std::string queue;                      // redis://HOST:PORT[/DB]
  std::string queue_prefix;               // keys "clshade:PREFIX:..." (several deployments, one Redis)
  std::string queue_password_file;        // file holding the password (else CLSHADE_QUEUE_PASSWORD)
  std::string queue_password;             // not a flag: read from the file or the environment only
  double queue_lease_s = 0;               // a task idle this long may be taken over (0: 3 x render timeout)
  int queue_max_attempts = 3;             // a task failing the same way this often fails its job
  int queue_task_frames = 4;              // frames per task (docs/deploy.md, "Figures": why 4)
  std::string replica_name;               // this replica in per-replica counts (default HOST:PID)
  bool queue_consume = true;              // false: API only (submit, poll, cancel); renders no job frame
  // Drake's render-server route (POST /render, docs/drake.md).
  std::string drake_lights;               // light rig JSON file for scenes without lights (empty: the default)
  std::string drake_depth = "tiff32";     // depth answers: tiff32 (float metres) | png16 (millimetres)
  int drake_cache_entries = 8;            // parsed scenes per worker, by scene_sha256 (0: no cache)
  int drake_cache_mb = 256;               // and their mesh data at most

  std::string host() const;
  int port() const;
};

// Parses argv (without the program name) over environment variables over defaults.
// Throws std::invalid_argument with "--flag: problem" on bad input. Sets *help for --help.
ServerConfig parse_server_config(const std::vector<std::string>& args, bool* help);
// --help text: every flag, its environment variable and its default.
std::string server_config_help();
// Applies derived defaults (workers, queue, runners) and checks consistency.
void finalize_server_config(ServerConfig& config);

}  // namespace clshade::server
