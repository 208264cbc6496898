// Jobs spread over every replica through Redis Streams (--queue redis://...). A job is one hash of
// state and counters plus its tasks (frame ranges) in one stream that every replica's runners read
// through one consumer group. Every state change is one Lua script, so counters and transitions
// are atomic however many replicas act at once. Rendering is not here: server/jobs/ drives a
// QueueRunner with its worker pool. Key layout, lease and failure rules: docs/deploy.md ("Jobs
// over Redis").
#pragma once
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/queue/redis.h"

namespace clshade::server {

struct QueueOptions {
  RedisOptions redis;
  std::string prefix;          // keys are "clshade:" + prefix + ":" + ... (empty prefix: "clshade:...")
  std::string replica;         // this replica's name in per-replica counts (default host:pid)
  double lease_s = 900;        // a task idle this long in a runner's hands may be taken over
  int max_attempts = 3;        // a task failing the same way this often fails its job
  int task_frames = 1;         // frames per task
  int max_active_jobs = 1000;  // unfinished jobs (all replicas); then submit answers "full"
  int pool_size = 4;           // connections for request threads
};

// Checks the queue options a user gave (prefix characters, ranges); throws std::invalid_argument.
void validate_queue_options(const QueueOptions& o);

// A job as the job hash holds it.
struct QueueJob {
  std::string id, state, tenant, hook;
  int frames_total = 0, frames_done = 0, tasks_total = 0;
  long long created_ms = 0, started_ms = 0, finished_ms = 0;  // Redis server time (ms since the epoch)
  nlohmann::json outputs;                             // the scene's outputs (to assemble the result)
  nlohmann::json error;                               // null or {"error": code, "message": text}
  nlohmann::json timings = nlohmann::json::object();  // ms per phase, summed over frames
  struct Replica {
    int frames = 0;
    double ms = 0;
  };
  std::map<std::string, Replica> replicas;  // who rendered how many frames, in how long
  int reclaimed = 0;                        // tasks taken over after a lease ran out
  bool finished() const { return state == "done" || state == "failed" || state == "cancelled"; }
};

struct NewJob {
  std::string id;  // job-<32 hex>, made by the caller
  int frames_total = 0;
  std::string tenant, hook;
  nlohmann::json outputs;
};

// A unit of work handed to a runner: a frame range, or the assembly of a finished job's result.
struct QueueTask {
  enum class Kind { frames, assemble };
  Kind kind = Kind::frames;
  std::string entry;  // stream entry id (frames only)
  std::string job, tenant;
  int first = 0, count = 0, attempt = 1;
  long long deliveries = 1;  // times the group handed this entry out
  bool reclaimed = false;    // taken over from a runner whose lease ran out
};

// Snapshot of the queue for /readyz and /metrics (refreshed by QueueHealth's thread).
struct QueueStatus {
  bool up = false;
  std::string reason;        // why not, for /readyz
  long long tasks_waiting = 0;   // entries in the stream (undelivered + being worked on)
  long long tasks_pending = 0;   // delivered, not yet acknowledged
  long long jobs_active = 0;     // unfinished jobs
};

class RedisJobQueue {
 public:
  explicit RedisJobQueue(QueueOptions options);

  const QueueOptions& options() const { return options_; }
  const std::string& base() const { return base_; }  // "clshade:PREFIX:"
  std::string job_key(const std::string& id) const { return base_ + "job:" + id; }
  std::string frames_key(const std::string& id) const { return base_ + "job:" + id + ":frames"; }
  std::string tasks_key() const { return base_ + "tasks"; }
  std::string jobs_key() const { return base_ + "jobs"; }
  std::string active_key() const { return base_ + "active"; }
  std::string assembly_key() const { return base_ + "assembly"; }
  static const char* group() { return "runners"; }

  // Request side (any thread). Every call throws RedisError when Redis cannot be reached or
  // answers something unexpected; nothing is retried here (the API answers 503 + Retry-After).
  enum class SubmitResult { ok, full };
  // Stores the job hash and all its tasks in one script: either all of it exists or none.
  SubmitResult submit(const NewJob& job);
  std::optional<QueueJob> get(const std::string& id);
  std::vector<QueueJob> list();
  // queued/running -> cancelled (everywhere: runners drop its tasks and abandon its frames).
  // Returns the job after the call, nullopt when it does not exist.
  std::optional<QueueJob> cancel(const std::string& id);
  // Deletes a finished job's hash, frame bitmap and index entries in one script; an unfinished
  // job is left as it is.
  enum class RemoveResult { removed, missing, unfinished };
  RemoveResult remove(const std::string& id);
  // Creates the stream and the consumer group when missing (idempotent).
  void ensure_group(RedisConnection& c);
  // One round trip: PING, stream length, pending count, active jobs.
  QueueStatus probe(RedisConnection& c);

  RedisPool& pool() { return pool_; }
  std::atomic<std::uint64_t> redis_errors{0};  // commands that failed (any kind), for /metrics

 private:
  QueueOptions options_;
  std::string base_;
  RedisPool pool_;
};

// One job runner's view of the queue (one per runner thread: it owns its connection, so a blocking
// read never holds anyone else up). Every call throws RedisError; the caller backs off and retries.
class QueueRunner {
 public:
  QueueRunner(RedisJobQueue& queue, int index);
  const std::string& consumer() const { return consumer_; }

  // The next task: this consumer's own unfinished entries first (a restarted replica with a stable
  // name resumes at once), then an assembly whose lease ran out, then an entry whose lease ran out
  // (XAUTOCLAIM), then a new entry (XREADGROUP, blocking up to block_s). nullopt: nothing came.
  std::optional<QueueTask> next(double block_s);

  struct Begin {
    bool run = false;     // false: the job is finished or gone; the task was acknowledged and dropped
    std::string state;
    int frames_total = 0;
    nlohmann::json outputs;
    std::string hook, tenant;
  };
  // Marks the job running (first task) and returns what rendering needs.
  Begin begin(const QueueTask& task);
  // The job's state now ("" when it is gone): runners poll it to abandon cancelled work.
  std::string job_state(const std::string& job);
  // Resets the task's idle time (frames: XCLAIM JUSTID; assembly: a new deadline), so a long task
  // is not taken over while this runner still works on it.
  void renew(const QueueTask& task);

  struct Stored {
    bool assemble = false;  // this call stored the job's last frame: assemble the result now
    int frames_done = 0;
    bool ignored = false;   // the job had finished (cancelled, failed) meanwhile
  };
  // The task's frames are in the store (renamed into place): count them (idempotent per frame),
  // add the timings, XACK + XDEL the entry.
  Stored stored(const QueueTask& task, double ms, const nlohmann::json& timings);
  // The task failed with `code`. The job fails when the task has failed this way max_attempts
  // times (or at once when `permanent`); otherwise the task is queued again. True: job failed.
  bool failed(const QueueTask& task, const std::string& code, const std::string& message, bool permanent);
  // Gives a task back unfinished (shutdown): queued again at once, attempts unchanged.
  void release(const QueueTask& task);
  // The result is stored: the job is done (unless it was cancelled meanwhile). Returns the state.
  std::string assembled(const QueueTask& task);

  std::uint64_t reclaims() const { return reclaims_; }
  // The next next() reads this consumer's own pending entries first again (after a Redis error left
  // a task unacknowledged in its hands: taken up at once, not after the lease).
  void resume_own() { own_history_done_ = false; }

 private:
  std::optional<QueueTask> read_entry(const RedisValue& entry, const char* what);
  std::optional<QueueTask> claim_assembly();
  std::optional<QueueTask> autoclaim();
  std::optional<QueueTask> read_group(const std::string& id, double block_s);
  long long deliveries(const std::string& entry);  // XPENDING: times the group handed it out
  RedisValue run(const std::vector<std::string>& args);  // NOGROUP -> ensure_group + retry

  RedisJobQueue& queue_;
  RedisConnection conn_;
  std::string consumer_;
  bool own_history_done_ = false;
  std::string autoclaim_cursor_ = "0-0";
  std::chrono::steady_clock::time_point next_claim_check_{};
  std::uint64_t reclaims_ = 0;
};

// Keeps a QueueStatus fresh (one probe a second on its own connection), so /readyz and /metrics
// never wait on Redis.
class QueueHealth {
 public:
  explicit QueueHealth(RedisJobQueue& queue);
  ~QueueHealth();
  void start();
  void stop();
  QueueStatus status() const;
  std::uint64_t reconnects() const { return reconnects_; }

 private:
  RedisJobQueue& queue_;
  RedisConnection conn_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  QueueStatus status_;
  bool stopping_ = false;
  std::atomic<std::uint64_t> reconnects_{0};
  std::thread thread_;
};

}  // namespace clshade::server
