// Background batch jobs (POST /v1/jobs): persisted under store/jobs/<id>/ (job.json, scene.json,
// frames/<n>.exr, result.exr; every file written to a temp name and renamed). Frames render one
// worker call each, so progress is visible, a cancel stops between or inside frames, and after a
// restart (even kill -9) finished frames are kept and unfinished jobs run again from where they were.
#pragma once
#include <atomic>
#include <condition_variable>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/metrics.h"
#include "server/store/store.h"
#include "server/worker/worker_pool.h"

namespace clshade::server {

enum class JobState { queued, running, done, failed, cancelled };
const char* job_state_name(JobState s);

struct JobRecord {
  std::string id;
  JobState state = JobState::queued;
  int frames_total = 0;
  int frames_done = 0;
  std::string created, started, finished;  // RFC 3339 UTC, empty until reached
  protocol::Timings timings;                           // ms per phase, summed over frames
  nlohmann::json error;                                // null, or {"error": code, "message": ...}
  Outputs outputs;                                     // the scene's outputs (for assembling the result)
  std::string hook;                                    // test hook (only with --test-hooks)
  nlohmann::json to_json() const;                      // the API view (GET /v1/jobs/{id})
};

struct JobOptions {
  int runners = 1;
  int max_queued = 1000;
  double frame_timeout_s = 300;
};

class JobManager {
 public:
  JobManager(Store& store, WorkerPool& pool, Metrics& metrics, JobOptions options);
  ~JobManager();

  void recover();  // loads store/jobs; queued and running jobs are queued again
  void start();    // starts the runner threads
  // Stops taking new frames (returns at once); running jobs go back to "queued" after their frame.
  void begin_stop();
  // begin_stop(), then waits: a frame in flight may finish until `deadline`, then its worker is
  // killed. Unfinished jobs stay queued on disk.
  void stop(Clock::time_point deadline);

  // Persists and queues a validated scene. `check` is the worker's scene_check answer.
  // Returns nullopt when the queue is full.
  std::optional<JobRecord> submit(const std::string& scene, const protocol::SceneCheckReply& check,
                                  const std::string& hook);
  std::optional<JobRecord> get(const std::string& id) const;
  std::vector<JobRecord> list() const;
  std::optional<JobRecord> cancel(const std::string& id);
  int queued() const;
  int running() const;

  std::string frame_path(const std::string& id, int n) const;
  std::string result_path(const std::string& id) const;
  static bool valid_id(const std::string& id);

 private:
  void run_loop();
  void run_job(const std::string& id);
  void persist(const JobRecord& r);  // caller holds mu_
  std::string dir(const std::string& id) const;
  bool read_record(const std::string& id, JobRecord* out) const;  // job.json -> record

  Store& store_;
  WorkerPool& pool_;
  Metrics& metrics_;
  JobOptions options_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::map<std::string, JobRecord> jobs_;
  std::deque<std::string> queue_;
  std::map<std::string, bool> cancel_;  // running job -> cancel requested
  std::atomic<bool> stopping_{false};
  std::atomic<bool> hard_stop_{false};
  std::vector<std::thread> runners_;
};

}  // namespace clshade::server
