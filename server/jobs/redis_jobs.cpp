// RedisJobs: the API side (submit, get, list, cancel through RedisJobQueue) and the runner threads
// (QueueRunner: take a task, render its frames in one worker call that renames each into the
// store as it is encoded, then acknowledge; renew the lease and watch for a cancel meanwhile).
#include "server/jobs/redis_jobs.h"

#include <algorithm>
#include <ctime>
#include <filesystem>
#include <iostream>

namespace clshade::server {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

void log_line(const std::string& s) { std::cerr << "clshade-server: queue: " << s << std::endl; }

// Redis server time in ms since the epoch -> RFC 3339 UTC ("" for 0: not reached yet).
std::string rfc3339_ms(long long ms) {
  if (ms <= 0) return {};
  const std::time_t t = static_cast<std::time_t>(ms / 1000);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string now_utc() { return rfc3339_ms(static_cast<long long>(std::time(nullptr)) * 1000); }

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

// A failed worker call as the job's error: code, message, and whether trying again can help.
struct Failure {
  std::string code, message;
  bool permanent = false;
};

Failure failure_of(CallError error, const std::optional<protocol::ErrorReply>& refused) {
  switch (error) {
    case CallError::none:  // the worker refused the frame: the scene itself is at fault, every time
      if (refused)
        return {refused->error.empty() ? "internal_error" : refused->error, refused->message,
                refused->status < 500};
      return {"internal_error", "the worker gave no answer", false};
    case CallError::timeout:
      return {"render_timeout", "a worker call of frames ran past --render-timeout-s per frame", false};
    case CallError::crashed: return {"worker_crashed", "the worker rendering a frame crashed", false};
    case CallError::oom: return {"worker_out_of_memory", "the worker ran out of memory", false};
    case CallError::protocol: return {"worker_protocol_error", "the worker sent a malformed answer", false};
    default: return {"unavailable", "no worker was available", false};
  }
}

}  // namespace

// What one runner thread keeps between tasks: the scene of the job it rendered last.
struct RedisJobs::RunnerCache {
  std::string job, scene;
  JobKind kind = JobKind::render;
};

RedisJobs::RedisJobs(Store& store, WorkerPool& pool, Metrics& metrics, RedisJobsOptions options)
    : Jobs(store), pool_(pool), metrics_(metrics), options_(std::move(options)), queue_(options_.queue),
      health_(queue_) {}

RedisJobs::~RedisJobs() { stop(Clock::now()); }

void RedisJobs::recover() {
  try {
    {
      auto c = queue_.pool().lease();
      queue_.ensure_group(*c);
    }
    sweep_refs();
  } catch (const std::exception& e) {  // not fatal: the runners create it once Redis answers
    log_line(queue_.options().redis.endpoint.str() + " not reachable at start-up (" + e.what() +
             "); jobs wait until it is");
  }
}

void RedisJobs::sweep_refs() {
  sweep_job_refs(store_, [this](const std::string& id) -> std::optional<JobState> {
    const auto j = queue_.get(id);
    JobState st = JobState::queued;
    if (!j) return std::nullopt;
    if (!parse_job_state(j->state, &st)) return JobState::queued;  // not ours to judge: kept
    return st;
  });
  sweep_pending_ = false;
}

void RedisJobs::start() {
  health_.start();
  for (int i = 0; i < options_.runners; ++i) runners_.emplace_back([this, i] { run_loop(i); });
}

void RedisJobs::begin_stop() {
  std::lock_guard<std::mutex> lock(mu_);
  stopping_ = true;
  cv_.notify_all();
}

void RedisJobs::stop(Clock::time_point deadline) {
  begin_stop();
  std::thread killer([this, deadline] {
    while (Clock::now() < deadline) {
      if (busy_ == 0) return;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    hard_stop_ = true;
  });
  for (auto& t : runners_)
    if (t.joinable()) t.join();
  runners_.clear();
  killer.join();
  health_.stop();
}

void RedisJobs::pause(double seconds) {
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait_for(lock, std::chrono::duration<double>(seconds), [this] { return stopping_.load(); });
}

std::string RedisJobs::unavailable() const {
  const QueueStatus st = health_.status();
  return st.up ? std::string() : st.reason;
}

Jobs::Submitted RedisJobs::submit(JobKind kind, const std::string& scene, const protocol::SceneCheckReply& check,
                                  const std::string& hook, const std::string& tenant, const std::string& id) {
  if (const std::string down = unavailable(); !down.empty()) return {Submitted::Status::unavailable, {}, down};
  JobRecord r;
  r.id = id;
  r.kind = kind;
  r.tenant = tenant;
  r.frames_total = static_cast<int>(check.frames);
  r.outputs = check.outputs;
  r.created = now_utc();
  r.hook = hook;
  r.replicas = json::object();
  // The scene goes to the store first (runners read it from there); when Redis then refuses or
  // cannot be reached, the folder is removed again, so a refused submission leaves nothing behind.
  const std::string dir = job_dir(store_, r.id);
  fs::create_directories(dir + "/frames");
  auto remove_dir = [&] {
    std::error_code ec;
    fs::remove_all(dir, ec);
  };
  try {
    write_file_atomic(job_body_path(store_, r.id, kind), scene, store_.tmp_dir());
  } catch (...) {
    remove_dir();
    throw;
  }
  NewJob job;
  job.id = r.id;
  job.frames_total = r.frames_total;
  job.hook = hook;
  job.tenant = tenant;
  job.outputs = protocol::outputs_to_json(check.outputs);
  try {
    if (queue_.submit(job) == RedisJobQueue::SubmitResult::full) {
      remove_dir();
      return {Submitted::Status::full, {}, {}};
    }
  } catch (const std::exception& e) {
    // A reply lost after Redis ran the script leaves a job without its scene: its first task then
    // fails the job with "scene missing" (docs/deploy.md), never a hang.
    remove_dir();
    return {Submitted::Status::unavailable, {}, e.what()};
  }
  return {Submitted::Status::ok, r, {}};
}

JobRecord RedisJobs::to_record(const QueueJob& j) const {
  JobRecord r;
  r.id = j.id;
  // The kind is the body's file name in the shared store (Redis holds no copy of it).
  r.kind = file_exists(job_body_path(store_, j.id, JobKind::relight)) ? JobKind::relight : JobKind::render;
  if (!parse_job_state(j.state, &r.state))
    throw JobsUnavailable("job " + j.id + " has the unknown state \"" + j.state.substr(0, 32) + "\" in Redis");
  r.frames_total = j.frames_total;
  r.frames_done = j.frames_done;
  r.created = rfc3339_ms(j.created_ms);
  r.started = rfc3339_ms(j.started_ms);
  r.finished = rfc3339_ms(j.finished_ms);
  if (j.timings.is_object())
    for (const auto& [phase, ms] : j.timings.items())
      if (ms.is_number()) r.timings[phase] = ms.get<double>();
  r.error = j.error;
  r.hook = j.hook;
  r.tenant = j.tenant;
  std::string why;
  if (j.outputs.is_object() && !j.outputs.empty()) (void)protocol::outputs_from_json(j.outputs, r.outputs, why);
  r.replicas = json::object();
  for (const auto& [name, rep] : j.replicas) r.replicas[name] = {{"frames", rep.frames}, {"ms", rep.ms}};
  r.tasks_reclaimed = j.reclaimed;
  return r;
}

std::optional<JobRecord> RedisJobs::get(const std::string& id) {
  try {
    const auto j = queue_.get(id);
    if (!j) return std::nullopt;
    return to_record(*j);
  } catch (const RedisError& e) {
    throw JobsUnavailable(e.what());
  }
}

std::vector<JobRecord> RedisJobs::list() {
  try {
    std::vector<JobRecord> out;
    for (const QueueJob& j : queue_.list()) out.push_back(to_record(j));
    return out;
  } catch (const RedisError& e) {
    throw JobsUnavailable(e.what());
  }
}

// A job reached a final state: counted, and its store references dropped (its meshes may go now).
void RedisJobs::job_finished(const std::string& id, const char* state) {
  metrics_.count_job(state);
  store_.release_all(job_holder(id));
}

std::optional<JobRecord> RedisJobs::cancel(const std::string& id) {
  try {
    const auto before = queue_.get(id);
    if (!before) return std::nullopt;
    const auto after = queue_.cancel(id);
    if (!after) return std::nullopt;
    if (!before->finished() && after->state == "cancelled") job_finished(id, "cancelled");
    return to_record(*after);
  } catch (const RedisError& e) {
    throw JobsUnavailable(e.what());
  }
}

Jobs::Removed RedisJobs::remove(const std::string& id) {
  RedisJobQueue::RemoveResult r;
  try {
    r = queue_.remove(id);
  } catch (const RedisError& e) {
    throw JobsUnavailable(e.what());
  }
  if (r == RedisJobQueue::RemoveResult::unfinished) return Removed::unfinished;
  // Missing in Redis: a folder may still be left by a removal interrupted after the script.
  const bool had = store_.remove_tree(job_dir(store_, id));
  store_.release_all(job_holder(id));
  return r == RedisJobQueue::RemoveResult::removed || had ? Removed::removed : Removed::missing;
}

std::vector<Metrics::Gauge> RedisJobs::gauges() const {
  const QueueStatus st = health_.status();
  return {
      {"clshade_jobs_running", "Job tasks this replica's runners work on now.", double(busy_.load())},
      {"clshade_queue_up", "1 when the last probe of the Redis queue (--queue) succeeded.", st.up ? 1.0 : 0.0},
      {"clshade_queue_tasks_waiting", "Tasks in the stream, all replicas (last probe).", double(st.tasks_waiting)},
      {"clshade_queue_tasks_pending", "Tasks handed to a runner and not yet acknowledged (last probe).",
       double(st.tasks_pending)},
      {"clshade_queue_jobs_active", "Unfinished jobs, all replicas (last probe).", double(st.jobs_active)},
      // Counts of this replica since it started (Prometheus counters: rate() them).
      {"clshade_queue_tasks_done_total", "Tasks this replica stored and acknowledged.", double(tasks_done_.load()),
       true},
      {"clshade_queue_tasks_reclaimed_total", "Tasks this replica took over after their lease ran out.",
       double(tasks_reclaimed_.load()), true},
      {"clshade_queue_frames_reused_total",
       "Frames found already stored when a task ran again (not rendered twice).", double(frames_reused_.load()),
       true},
      {"clshade_queue_redis_errors_total", "Redis commands of this replica that failed.",
       double(queue_.redis_errors.load()), true},
      {"clshade_queue_reconnects_total", "Reconnects of the health probe to Redis.", double(health_.reconnects()),
       true},
  };
}

json RedisJobs::describe() const {
  const QueueOptions& o = queue_.options();
  return {{"kind", "redis"},
          {"endpoint", o.redis.endpoint.str()},
          {"keys", queue_.base()},
          {"replica", o.replica},
          {"lease_s", o.lease_s},
          {"max_attempts", o.max_attempts},
          {"task_frames", o.task_frames},
          {"runners", options_.runners},
          {"up", unavailable().empty()}};
}

bool RedisJobs::load_scene(RunnerCache& cache, const std::string& id) {
  if (cache.job == id) return true;
  cache.job.clear();
  if (!read_job_body(store_, id, &cache.kind, &cache.scene)) return false;
  cache.job = id;
  return true;
}

void RedisJobs::run_loop(int index) {
  QueueRunner q(queue_, index);
  RunnerCache cache;
  double backoff = 0.1;
  std::string last_error;
  while (!stopping_) {
    try {
      if (index == 0 && sweep_pending_) sweep_refs();  // Redis did not answer at start-up
      const auto task = q.next(1.0);
      if (!task) {
        backoff = 0.1;
        continue;
      }
      if (task->reclaimed) ++tasks_reclaimed_;
      ++busy_;
      struct Busy {
        std::atomic<int>& n;
        ~Busy() { --n; }
      } busy{busy_};
      // A task handed out this often had every runner holding it die (or lose Redis) first: a
      // frame that takes its replica down would otherwise be taken over for ever.
      const long long cap = 2LL * queue_.options().max_attempts;
      if (task->kind == QueueTask::Kind::frames && task->deliveries > cap) {
        log_line("job " + task->job + ": frames " + std::to_string(task->first) + "+" + std::to_string(task->count) +
                 " handed out " + std::to_string(task->deliveries) + " times; failing the job");
        if (q.failed(*task, "task_abandoned",
                     "frame " + std::to_string(task->first) + " was handed out " + std::to_string(task->deliveries) +
                         " times and every runner holding it died (or lost Redis) before storing it",
                     true))
          job_finished(task->job, "failed");
        continue;
      }
      const QueueRunner::Begin b = q.begin(*task);
      if (!b.run) continue;  // cancelled or failed meanwhile: begin() dropped the task
      if (task->kind == QueueTask::Kind::assemble) {
        Outputs outputs;
        std::string why;
        if (!protocol::outputs_from_json(b.outputs, outputs, why)) {
          if (q.failed(*task, "internal_error", "the job's outputs in Redis are malformed: " + why, true))
            job_finished(task->job, "failed");
          continue;
        }
        assemble(q, *task, outputs, b.frames_total);
      } else {
        run_frames(q, *task, b, cache);
      }
      backoff = 0.1;
      last_error.clear();
    } catch (const std::exception& e) {
      // Redis went away (or answered nonsense) in the middle: the task stays pending in this
      // consumer's name, so read our own pending entries first once Redis is back.
      q.resume_own();
      if (e.what() != last_error) log_line(std::string("runner ") + q.consumer() + ": " + e.what());
      last_error = e.what();
      pause(backoff);
      backoff = std::min(backoff * 2, 2.0);
    }
  }
}

void RedisJobs::run_frames(QueueRunner& q, const QueueTask& task, const QueueRunner::Begin& b, RunnerCache& cache) {
  if (!load_scene(cache, task.job)) {
    if (q.failed(task, "internal_error", "the job's scene is missing from the store", true))
      job_finished(task.job, "failed");
    return;
  }
  const auto t0 = std::chrono::steady_clock::now();
  auto last_poll = t0, last_renew = t0;
  const double renew_every = queue_.options().lease_s / 3;
  bool abandoned = false;  // the job is no longer live (cancelled or failed elsewhere)
  // Polled every 50 ms by the pool while the worker renders: asks Redis (every cancel_poll_s)
  // whether the job is still live, and renews the lease so a long frame is not taken over.
  auto cancelled = [&] {
    if (hard_stop_ || abandoned) return true;
    const auto now = std::chrono::steady_clock::now();
    if (std::chrono::duration<double>(now - last_poll).count() >= options_.cancel_poll_s) {
      last_poll = now;
      try {
        const std::string s = q.job_state(task.job);
        abandoned = s != "queued" && s != "running";
      } catch (const std::exception&) {  // Redis unreachable: keep rendering, store later
      }
    }
    if (std::chrono::duration<double>(now - last_renew).count() >= renew_every) {
      last_renew = now;
      try {
        q.renew(task);
      } catch (const std::exception&) {
      }
    }
    return abandoned || hard_stop_.load();
  };
  json timings = json::object();
  // The task's frames not stored yet (a runner that died before acknowledging may have stored
  // some), in one worker call that stores each as it is encoded.
  std::vector<int> todo;
  std::vector<std::string> files;
  for (int n = task.first; n < task.first + task.count; ++n) {
    const std::string path = frame_path(task.job, n);
    if (file_exists(path)) {
      ++frames_reused_;
      continue;
    }
    todo.push_back(n);
    files.push_back(path);
  }
  if (!todo.empty()) {
    if (stopping_) {
      q.release(task);
      return;
    }
    // At a stop the call goes on until stop()'s deadline (hard_stop_); frames it stored are kept
    // for whoever takes the task next.
    const auto a = call_job_frames(pool_, store_, cache.kind, cache.scene, todo, task.job, b.hook, !b.tenant.empty(),
                                   options_.frame_timeout_s, cancelled);
    FrameWatch watch(files);
    watch.poll();
    if (abandoned) {
      q.release(task);  // the job is finished: release() drops the entry
      return;
    }
    if (a.error == CallError::cancelled || a.error == CallError::unavailable) {  // stopping
      q.release(task);
      return;
    }
    if (!a.ok()) {
      const Failure f = failure_of(a.error, a.refused);
      if (q.failed(task, f.code, f.message, f.permanent)) job_finished(task.job, "failed");
      return;
    }
    if (watch.stored() != static_cast<int>(todo.size())) {
      log_line("job " + task.job + ": the worker answered before storing every frame");
      if (q.failed(task, "internal_error", "a frame could not be stored", false)) job_finished(task.job, "failed");
      return;
    }
    metrics_.add_rendered(todo.size(), a.reply.triangles, a.reply.pixels);
    metrics_.count_reply_caches(a.reply.scene_cache, a.reply.gbuffer_cache);  // a glTF or relight job's call
    for (const auto& [phase, ms] : a.reply.timings) timings[phase] = timings.value(phase, 0.0) + ms;
  }
  // Every frame of the task is in the store: count and acknowledge. Redis may be down now; the
  // frames are safe, so try again (with backoff) rather than render them a second time.
  const double ms = seconds_since(t0) * 1000.0;
  QueueRunner::Stored s;
  for (double wait = 0.1;; wait = std::min(wait * 2, 2.0)) {
    try {
      s = q.stored(task, ms, timings);
      break;
    } catch (const std::exception& e) {
      if (stopping_) throw;  // left pending: our own restart or the lease picks it up
      log_line("job " + task.job + ": storing the count of frames " + std::to_string(task.first) + "+" +
               std::to_string(task.count) + " waits for Redis (" + e.what() + ")");
      pause(wait);
    }
  }
  ++tasks_done_;
  if (s.assemble) {
    QueueTask at;
    at.kind = QueueTask::Kind::assemble;
    at.job = task.job;
    at.tenant = task.tenant;
    Outputs outputs;
    std::string why;
    if (!protocol::outputs_from_json(b.outputs, outputs, why)) {
      if (q.failed(at, "internal_error", "the job's outputs in Redis are malformed: " + why, true))
        job_finished(at.job, "failed");
      return;
    }
    assemble(q, at, outputs, b.frames_total);
  }
}

void RedisJobs::assemble(QueueRunner& q, const QueueTask& task, const Outputs& outputs, int frames_total) {
  const std::string result = result_path(task.job);
  if (!file_exists(result)) {  // else: stored by a runner that died before telling Redis
    protocol::AssembleRequest req;
    req.outputs = outputs;
    for (int n = 0; n < frames_total; ++n) req.files.push_back(frame_path(task.job, n));
    auto last_renew = std::chrono::steady_clock::now();
    auto cancelled = [&] {
      const auto now = std::chrono::steady_clock::now();
      if (std::chrono::duration<double>(now - last_renew).count() >= queue_.options().lease_s / 3) {
        last_renew = now;
        try {
          q.renew(task);
        } catch (const std::exception&) {
        }
      }
      return hard_stop_.load();
    };
    const auto a = pool_.call(req, {}, options_.frame_timeout_s, false, cancelled);
    if (a.error == CallError::cancelled || a.error == CallError::unavailable) {
      q.release(task);
      return;
    }
    if (!a.ok()) {
      const Failure f = failure_of(a.error, a.refused);
      if (q.failed(task, f.code, f.message, f.permanent)) job_finished(task.job, "failed");
      return;
    }
    try {
      write_file_atomic(result, a.payload, store_.tmp_dir());  // two at once: one correct file
    } catch (const std::exception& e) {
      log_line("job " + task.job + ": " + e.what());
      if (q.failed(task, "internal_error", "the result could not be stored", false)) job_finished(task.job, "failed");
      return;
    }
  }
  for (double wait = 0.1;; wait = std::min(wait * 2, 2.0)) {
    try {
      if (q.assembled(task) == "done") job_finished(task.job, "done");
      return;
    } catch (const std::exception& e) {
      if (stopping_) throw;  // the assembly lease runs out and another replica finds the result
      pause(wait);
    }
  }
}

}  // namespace clshade::server
