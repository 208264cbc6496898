// clshade-server: flags -> store, API keys, worker pool, job manager, API, HTTP; then waits for
// SIGTERM/SIGINT (SIGHUP re-reads --api-keys) and drains (readiness fails at once, new work 503, in-flight work gets --grace-s, queued jobs stay
// on disk). Started with --worker-fd it is a worker process instead (server/worker/worker.h).
#include <atomic>
#include <csignal>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>

#include <malloc.h>
#include <pthread.h>
#include <unistd.h>

#include "render/scene/scene_json.h"
#include "server/config.h"
#include "server/http/api.h"
#include "server/http/auth.h"
#include "server/http/http_server.h"
#include "server/jobs/jobs.h"
#include "server/jobs/redis_jobs.h"
#include "server/metrics.h"
#include "server/store/store.h"
#include "server/worker/worker.h"
#include "server/worker/worker_pool.h"

using namespace clshade::server;

namespace {

std::string self_exe() {
  char buf[4096];
  const ssize_t n = ::readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (n <= 0) return "";
  buf[n] = '\0';
  return buf;
}

// Large buffers (a request's image: 3.3 MB for a 1080p half EXR, 7.4 MB float) come from malloc's
// heap and stay there once freed, so the next request reuses pages already mapped. By default glibc
// maps each one afresh and unmaps it on free: in this VM the first touch of a fresh 4 KiB page costs
// ~5 ms per MiB, so every copy of a reply into fresh memory cost more than the copy (a 3.3 MB copy:
// 0.4 ms into mapped pages, 18-21 ms into fresh ones; loaded 2-core EPYC). The heap keeps at most
// what the largest request needed; both the server and its workers (this binary) do this.
void keep_large_allocations() {
  ::mallopt(M_MMAP_THRESHOLD, 32 << 20);   // glibc's largest: bigger blocks are still mapped each time
  ::mallopt(M_TRIM_THRESHOLD, 512 << 20);  // free heap kept before it is given back to the system
}

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

}  // namespace

int main(int argc, char** argv) {
  keep_large_allocations();
  if (argc == 3 && std::strcmp(argv[1], "--worker-fd") == 0) return run_worker(std::atoi(argv[2]));
  // The HTTP threads (32 by default) share one heap: a reply's buffers freed by one are there for the
  // next request whichever thread takes it (with one heap per thread, each warmed up on its own).
  // They parse and copy; the rendering is in the workers, which keep glibc's per-thread heaps.
  ::mallopt(M_ARENA_MAX, 1);

  ServerConfig config;
  try {
    bool help = false;
    config = parse_server_config(std::vector<std::string>(argv + 1, argv + argc), &help);
    if (help) {
      std::cout << server_config_help();
      return 0;
    }
    finalize_server_config(config);
  } catch (const std::exception& e) {
    std::cerr << "clshade-server: " << e.what() << std::endl;
    return 2;
  }
  if (config.worker_exe.empty()) config.worker_exe = self_exe();
  ::unsetenv("CLSHADE_QUEUE_PASSWORD");  // read; workers do not inherit it

  // Signals are taken by sigwait below; every thread (and, until exec, every worker) inherits the mask.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGHUP);  // re-read --api-keys
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  std::signal(SIGPIPE, SIG_IGN);

  std::unique_ptr<Store> store;
  try {
    store = std::make_unique<Store>(config.store);
  } catch (const std::exception& e) {
    std::cerr << "clshade-server: --store " << config.store << ": " << e.what() << std::endl;
    return 1;
  }
  // The Drake route's light rig: read and checked once here, so a bad file stops the start-up.
  std::string drake_rig;
  if (!config.drake_lights.empty()) {
    std::ifstream in(config.drake_lights, std::ios::binary);
    std::stringstream text;
    text << in.rdbuf();
    if (!in) {
      std::cerr << "clshade-server: --drake-lights " << config.drake_lights << ": cannot read the file" << std::endl;
      return 1;
    }
    drake_rig = text.str();
    try {
      (void)parse_light_rig(drake_rig, config.limits);
    } catch (const std::exception& e) {
      std::cerr << "clshade-server: --drake-lights " << config.drake_lights << ": " << e.what() << std::endl;
      return 1;
    }
  }
  std::unique_ptr<Authenticator> auth;
  try {
    AuthOptions ao;
    ao.key_file = config.api_keys;
    ao.fail_burst = config.auth_fail_burst;
    ao.fail_window_s = config.auth_fail_window_s;
    auth = std::make_unique<Authenticator>(ao);
  } catch (const std::exception& e) {
    std::cerr << "clshade-server: " << e.what() << std::endl;
    return 2;
  }
  Metrics metrics;
  WorkerPoolOptions wo;
  wo.exe = config.worker_exe;
  wo.count = config.workers;
  wo.start_timeout_s = config.worker_start_timeout_s;
  wo.max_queue = config.max_queue;
  wo.queue_wait_s = config.queue_wait_s;
  wo.init.limits = config.limits;
  wo.init.store = std::filesystem::absolute(config.store).string();
  wo.init.backend = config.backend;
  wo.init.cl_device = config.cl_device;
  wo.init.cl_binary_cache =
      config.cl_binary_cache == "off" ? std::string() : std::filesystem::absolute(config.cl_binary_cache).string();
  wo.init.test_hooks = config.test_hooks;
  wo.init.memory_limit_bytes = std::uint64_t(config.worker_memory_mb) << 20;
  wo.init.gbuffer_cache_bytes = std::uint64_t(config.gbuffer_cache_mb) << 20;
  wo.init.texture_cache_bytes = std::uint64_t(config.texture_cache_mb) << 20;
  wo.init.encode_threads = config.encode_threads;
  wo.init.drake.lights = drake_rig;
  wo.init.drake.depth = config.drake_depth;
  wo.init.drake.cache_entries = std::uint64_t(config.drake_cache_entries);
  wo.init.drake.cache_bytes = std::uint64_t(config.drake_cache_mb) << 20;
  WorkerPool pool(wo, metrics);
  // Jobs: on this replica's disk (default), or spread over every replica through Redis (--queue).
  std::unique_ptr<Jobs> jobs_ptr;
  if (config.queue.empty()) {
    jobs_ptr = std::make_unique<JobManager>(*store, pool, metrics,
                                            JobOptions{config.job_runners, config.max_queued_jobs, config.render_timeout_s});
  } else {
    RedisJobsOptions ro;
    try {
      ro.queue.redis.endpoint = parse_redis_url(config.queue);
      ro.queue.redis.password = config.queue_password;
      ro.queue.prefix = config.queue_prefix;
      ro.queue.replica = config.replica_name;
      ro.queue.lease_s = config.queue_lease_s;
      ro.queue.max_attempts = config.queue_max_attempts;
      ro.queue.task_frames = config.queue_task_frames;
      ro.queue.max_active_jobs = config.max_queued_jobs;
      validate_queue_options(ro.queue);
    } catch (const std::exception& e) {
      std::cerr << "clshade-server: " << e.what() << std::endl;
      return 2;
    }
    ro.runners = config.queue_consume ? config.job_runners : 0;
    ro.frame_timeout_s = config.render_timeout_s;
    std::cout << "clshade-server: jobs over Redis " << ro.queue.redis.endpoint.str() << " (keys clshade:"
              << (ro.queue.prefix.empty() ? "" : ro.queue.prefix + ":") << "..., replica " << ro.queue.replica
              << ", lease " << ro.queue.lease_s << " s, " << ro.queue.task_frames << " frame(s) per task)" << std::endl;
    jobs_ptr = std::make_unique<RedisJobs>(*store, pool, metrics, ro);
  }
  Jobs& jobs = *jobs_ptr;
  Api api(config, *store, pool, jobs, metrics, *auth);
  HttpServer http(config, api, metrics);

  const int port = http.bind();
  if (port <= 0) {
    std::cerr << "clshade-server: cannot listen on " << config.listen << std::endl;
    return 1;
  }
  pool.start();
  jobs.recover();
  jobs.start();
  std::cout << "clshade-server: listening on http://" << config.host() << ":" << port << " (backend "
            << config.backend << ", " << config.workers << " workers, store " << config.store << ", "
            << (auth->anonymous() ? std::string("anonymous: no --api-keys")
                                  : std::to_string(auth->state().keys) + " API keys")
            << ")" << std::endl;
  if (!config.port_file.empty()) {
    try {
      write_file_atomic(config.port_file, std::to_string(port) + "\n", store->tmp_dir());
    } catch (const std::exception& e) {
      std::cerr << "clshade-server: --port-file: " << e.what() << std::endl;
    }
  }
  std::thread http_thread([&] { http.run(); });

  std::atomic<int> exit_code{0};
  std::atomic<bool> done{false};
  std::thread watcher([&] {  // announces readiness, or gives up when workers refuse their configuration
    const auto start = std::chrono::steady_clock::now();
    bool announced = false;
    while (!done) {
      if (!announced && pool.ready()) {
        std::cout << "clshade-server: ready after " << seconds_since(start) << " s (backend " << pool.backend()
                  << ", device " << pool.device() << ")" << std::endl;
        announced = true;
      }
      const std::string fatal = pool.fatal_error();
      if (!fatal.empty()) {
        std::cerr << "clshade-server: " << fatal << std::endl;
        exit_code = 1;
        ::kill(::getpid(), SIGTERM);
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  });

  int sig = 0;
  for (;;) {
    sigwait(&signals, &sig);
    if (sig != SIGHUP) break;
    // Key rotation without a restart: a file that does not parse keeps the old keys.
    std::string error;
    if (auth->anonymous())
      std::cerr << "clshade-server: SIGHUP: no --api-keys file to re-read" << std::endl;
    else if (auth->reload(&error))
      std::cerr << "clshade-server: SIGHUP: " << config.api_keys << " re-read, " << auth->state().keys << " keys"
                << std::endl;
    else
      std::cerr << "clshade-server: SIGHUP: " << config.api_keys << ": " << error << "; the old keys stay"
                << std::endl;
  }
  const auto drain_start = std::chrono::steady_clock::now();
  const auto deadline = drain_start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                          std::chrono::duration<double>(config.grace_s));
  std::cout << "clshade-server: " << (sig == SIGTERM ? "SIGTERM" : "SIGINT") << ": draining (grace "
            << config.grace_s << " s)" << std::endl;
  api.begin_drain();
  jobs.begin_stop();
  while (api.in_flight() > 0 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  jobs.stop(deadline);
  http.stop();
  http_thread.join();
  pool.shutdown();
  done = true;
  watcher.join();
  std::cout << "clshade-server: stopped after " << seconds_since(drain_start) << " s" << std::endl;
  return exit_code;
}
