// Background batch jobs (POST /v1/jobs): the Jobs interface the API talks to, and JobManager, the
// one-machine implementation (the default): persisted under store/jobs/<id>/ (job.json, scene.json or
// relight.json, frames/<n>.exr, result.exr; every file written to a temp name and renamed). Frames
// (cameras of a scene, or rigs of a relight body) render kJobFramesPerCall to a worker call, which
// stores each frame as soon as it is encoded (a scene's through the pipeline: frame i encodes while
// i + 1 renders), so progress is visible, a cancel kills the call inside a frame, and after a restart
// (even kill -9) stored frames are kept and unfinished jobs run again from where they were. The
// result is assembled by copying the frames' compressed chunks (assemble_exr_files).
// The other implementation, RedisJobs (redis_jobs.h, --queue), spreads jobs over every replica.
#pragma once
#include <atomic>
#include <condition_variable>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/metrics.h"
#include "server/store/store.h"
#include "server/worker/worker_pool.h"

namespace clshade::server {

enum class JobState { queued, running, done, failed, cancelled };
// What a job's frames are: cameras of a scene (render) or rigs of a /v1/shade body (relight).
enum class JobKind { render, relight };
const char* job_kind_name(JobKind k);
const char* job_state_name(JobState s);
bool parse_job_state(const std::string& s, JobState* out);  // false when `s` names no state
inline bool job_state_final(JobState s) { return s == JobState::done || s == JobState::failed || s == JobState::cancelled; }
std::string new_job_id();  // job-<32 random hex>

struct JobRecord {
  std::string id;
  JobKind kind = JobKind::render;
  JobState state = JobState::queued;
  int frames_total = 0;
  int frames_done = 0;
  std::string created, started, finished;  // RFC 3339 UTC, empty until reached
  protocol::Timings timings;                           // ms per phase, summed over frames
  nlohmann::json error;                                // null, or {"error": code, "message": ...}
  Outputs outputs;                                     // the scene's outputs (for assembling the result)
  std::string hook;                                    // test hook (only with --test-hooks)
  std::string tenant;                                  // who submitted it (only they and admins see it)
  // --queue only: {"name": {"frames": n, "ms": t}} per replica that rendered frames, and the
  // number of tasks taken over after a lease ran out (null / 0 on the one-machine queue: not shown).
  nlohmann::json replicas;
  int tasks_reclaimed = 0;
  nlohmann::json to_json() const;                      // the API view (GET /v1/jobs/{id})
};

// The jobs' shared state cannot be reached (the Redis of --queue is down): the API answers 503 +
// Retry-After with this message.
class JobsUnavailable : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Where a job's files live in the store (both implementations; replicas sharing the store agree).
std::string job_dir(const Store& store, const std::string& id);
std::string job_frame_path(const Store& store, const std::string& id, int n);
std::string job_result_path(const Store& store, const std::string& id);
bool valid_job_id(const std::string& id);  // job-<32 lower-case hex>
// The job's body in the store: scene.json (render) or relight.json (relight).
std::string job_body_path(const Store& store, const std::string& id, JobKind kind);
// Reads the body and its kind (from which of the two files is there); false when neither is.
bool read_job_body(const Store& store, const std::string& id, JobKind* kind, std::string* body);
// Drops the store references (STORE/refs/jobs/<id>/) that nobody will release: those of jobs that
// ended (a replica died before release_all) and, once the folder is 10 minutes old, of jobs that do
// not exist (a replica died between writing them and creating the job; a younger folder may be a
// submission in progress on another replica). `state_of` answers a job's state, nullopt when there
// is no such job; it may throw (nothing is released then). Blobs nobody holds then go.
void sweep_job_refs(Store& store, const std::function<std::optional<JobState>(const std::string& id)>& state_of);
// Frames a job renders in one worker call (job_frames): enough for the pipeline to overlap encode
// and render and to spread the scene's parse, few enough that a stop or a restart loses little.
constexpr int kJobFramesPerCall = 8;

// Renders frames `frames` of a job (cameras, or rigs) in one worker call (protocol::JobFramesRequest),
// the worker storing each at job_frame_path as soon as it is encoded. A job submitted by a tenant
// (`held`) names only what job_holder(id) holds. The call may take frames.size() x `timeout_s`
// (--render-timeout-s is a frame's). `cancelled` is polled every 50 ms while it runs (and kills it).
Answer<protocol::RenderReply> call_job_frames(WorkerPool& pool, const Store& store, JobKind kind,
                                              const std::string& body, const std::vector<int>& frames,
                                              const std::string& id, const std::string& hook, bool held,
                                              double timeout_s, const std::function<bool()>& cancelled);

// Counts the files of a job_frames call as they appear (the worker stores them in order).
class FrameWatch {
 public:
  explicit FrameWatch(std::vector<std::string> files) : files_(std::move(files)) {}
  int poll();  // frames stored since the last poll
  int stored() const { return next_; }

 private:
  std::vector<std::string> files_;
  int next_ = 0;
};

// What the API needs from a job queue. get/list/cancel/submit may throw JobsUnavailable.
class Jobs {
 public:
  virtual ~Jobs() = default;
  virtual void recover() = 0;  // picks up what a previous run left (one-machine: store/jobs)
  virtual void start() = 0;    // starts the runner threads
  virtual void begin_stop() = 0;  // stops taking new frames (returns at once)
  // begin_stop(), then waits: a worker call in flight (its frames) may finish until `deadline`, then its worker is killed.
  virtual void stop(Clock::time_point deadline) = 0;

  struct Submitted {
    enum class Status { ok, full, unavailable } status = Status::ok;
    JobRecord job;       // ok
    std::string reason;  // unavailable: why (for the 503's message)
  };
  // Persists and queues a validated scene or relight body. `check` is the worker's scene_check answer.
  // `id` is new_job_id(), made by the caller (which writes the job's store references under it first).
  virtual Submitted submit(JobKind kind, const std::string& body, const protocol::SceneCheckReply& check,
                           const std::string& hook, const std::string& tenant, const std::string& id) = 0;
  virtual std::optional<JobRecord> get(const std::string& id) = 0;
  virtual std::vector<JobRecord> list() = 0;
  virtual std::optional<JobRecord> cancel(const std::string& id) = 0;
  // Removes a finished (done, failed, cancelled) job: its record and its folder (body, frames,
  // result), which then no longer count toward its tenant's store_bytes. `unfinished`: nothing
  // changed (cancel it first).
  enum class Removed { removed, missing, unfinished };
  virtual Removed remove(const std::string& id) = 0;
  // Non-empty: new jobs cannot be taken now, and why (/readyz answers 503 with it).
  virtual std::string unavailable() const { return {}; }
  // Gauges for /metrics (sampled at scrape; never waits on a remote service).
  virtual std::vector<Metrics::Gauge> gauges() const = 0;
  // What /v1/info shows as "jobs_queue": {"kind": "disk"} or the Redis settings (no password).
  virtual nlohmann::json describe() const = 0;

  std::string frame_path(const std::string& id, int n) const { return job_frame_path(store_, id, n); }
  std::string result_path(const std::string& id) const { return job_result_path(store_, id); }
  static bool valid_id(const std::string& id) { return valid_job_id(id); }

 protected:
  explicit Jobs(Store& store) : store_(store) {}
  Store& store_;
};

struct JobOptions {
  int runners = 1;
  int max_queued = 1000;
  double frame_timeout_s = 300;
};

// The one-machine queue: jobs run on the replica that accepted them.
class JobManager : public Jobs {
 public:
  JobManager(Store& store, WorkerPool& pool, Metrics& metrics, JobOptions options);
  ~JobManager() override;

  void recover() override;  // loads store/jobs; queued and running jobs are queued again
  void start() override;    // starts the runner threads
  // Stops taking new frames (returns at once); running jobs go back to "queued" after their frame.
  void begin_stop() override;
  // begin_stop(), then waits: a frame in flight may finish until `deadline`, then its worker is
  // killed. Unfinished jobs stay queued on disk.
  void stop(Clock::time_point deadline) override;

  // Full: the queue holds max_queued jobs.
  Submitted submit(JobKind kind, const std::string& body, const protocol::SceneCheckReply& check,
                   const std::string& hook, const std::string& tenant, const std::string& id) override;
  std::optional<JobRecord> get(const std::string& id) override;
  std::vector<JobRecord> list() override;
  std::optional<JobRecord> cancel(const std::string& id) override;
  Removed remove(const std::string& id) override;
  std::vector<Metrics::Gauge> gauges() const override;
  nlohmann::json describe() const override { return {{"kind", "disk"}}; }
  int queued() const;
  int running() const;

 private:
  void run_loop();
  void run_job(const std::string& id);
  void persist(const JobRecord& r);  // caller holds mu_
  std::string dir(const std::string& id) const;
  bool read_record(const std::string& id, JobRecord* out) const;  // job.json -> record
  bool removed_elsewhere(const JobRecord& r) const;               // caller holds mu_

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
