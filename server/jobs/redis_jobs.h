// Jobs spread over every replica (--queue redis://...): RedisJobs puts a job's state in Redis and its
// frames in tasks that the runners of every replica take from one consumer group (server/queue/),
// renders them with this replica's worker pool and stores the frames in the shared store by rename
// before acknowledging. Whoever stores the last frame assembles the result. Design, lease and
// failure modes: docs/deploy.md ("Jobs over Redis").
#pragma once
#include <atomic>
#include <condition_variable>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "server/jobs/jobs.h"
#include "server/queue/job_queue.h"

namespace clshade::server {

struct RedisJobsOptions {
  QueueOptions queue;
  int runners = 1;               // runner threads of this replica
  double frame_timeout_s = 300;  // wall clock of one worker call
  double cancel_poll_s = 0.5;    // how often a runner asks Redis whether its job is still live
};

class RedisJobs : public Jobs {
 public:
  RedisJobs(Store& store, WorkerPool& pool, Metrics& metrics, RedisJobsOptions options);
  ~RedisJobs() override;

  // Creates the stream's group and sweeps the store references of ended or missing jobs
  // (sweep_job_refs, states from Redis); when Redis does not answer yet, runner 0 does both later.
  void recover() override;
  void start() override;    // the health probe and the runner threads
  void begin_stop() override;
  // A frame in flight may finish until `deadline` and is stored; a task not finished is given back
  // to the group at once (another replica takes it without waiting for the lease).
  void stop(Clock::time_point deadline) override;

  // Unavailable when the last probe failed or Redis fails now; then nothing is left in the store.
  Submitted submit(JobKind kind, const std::string& scene, const protocol::SceneCheckReply& check, const std::string& hook,
                   const std::string& tenant, const std::string& id) override;
  std::optional<JobRecord> get(const std::string& id) override;
  std::vector<JobRecord> list() override;
  std::optional<JobRecord> cancel(const std::string& id) override;
  // Redis first (no replica lists it any more), then the shared store's folder.
  Removed remove(const std::string& id) override;
  std::string unavailable() const override;  // the health probe's reason, "" when Redis answers
  std::vector<Metrics::Gauge> gauges() const override;
  nlohmann::json describe() const override;

 private:
  void job_finished(const std::string& id, const char* state);
  void sweep_refs();  // sweep_job_refs with each job's state from Redis; throws RedisError
  struct RunnerCache;
  void run_loop(int index);
  // Renders the task's frames not yet in the store, renames each into place, then acknowledges.
  void run_frames(QueueRunner& q, const QueueTask& task, const QueueRunner::Begin& b, RunnerCache& cache);
  // Assembles the result of a job whose frames are all stored (idempotent: written by rename).
  void assemble(QueueRunner& q, const QueueTask& task, const Outputs& outputs, int frames_total);
  bool load_scene(RunnerCache& cache, const std::string& id);  // the job's body (scene or relight), kept per runner
  void pause(double seconds);                                   // sleeps unless stopping
  JobRecord to_record(const QueueJob& j) const;

  WorkerPool& pool_;
  Metrics& metrics_;
  RedisJobsOptions options_;
  RedisJobQueue queue_;
  QueueHealth health_;
  std::atomic<bool> stopping_{false};
  std::atomic<bool> hard_stop_{false};
  std::atomic<bool> sweep_pending_{true};  // until sweep_refs() has run once against Redis
  std::atomic<int> busy_{0};  // runners working on a task now
  std::atomic<std::uint64_t> tasks_done_{0}, tasks_reclaimed_{0}, frames_reused_{0};
  std::mutex mu_;
  std::condition_variable cv_;  // wakes pause() at stop
  std::vector<std::thread> runners_;
};

}  // namespace clshade::server
