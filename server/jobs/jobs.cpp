// JobManager: a FIFO of job ids, runner threads that render up to kJobFramesPerCall frames per worker
// call, and job.json rewritten atomically after every state change and every stored frame.
#include "server/jobs/jobs.h"
#include "server/json_text.h"

#include <algorithm>
#include <ctime>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <random>
#include <set>

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

namespace clshade::server {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

std::string now_utc() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

}  // namespace

bool parse_job_state(const std::string& s, JobState* out) {
  for (JobState st : {JobState::queued, JobState::running, JobState::done, JobState::failed, JobState::cancelled})
    if (s == job_state_name(st)) {
      *out = st;
      return true;
    }
  return false;
}

namespace {

void log_line(const std::string& s) { std::cerr << "clshade-server: " << s << std::endl; }

}  // namespace

std::string new_job_id() {
  static std::mutex mu;
  static std::mt19937_64 rng{std::random_device{}() ^ (std::uint64_t(std::time(nullptr)) << 20)};
  std::lock_guard<std::mutex> lock(mu);
  static const char* kHex = "0123456789abcdef";
  std::string id = "job-";
  for (int i = 0; i < 2; ++i) {
    const std::uint64_t v = rng();
    for (int s = 60; s >= 0; s -= 4) id += kHex[(v >> s) & 0xF];
  }
  return id;
}

const char* job_state_name(JobState s) {
  switch (s) {
    case JobState::queued: return "queued";
    case JobState::running: return "running";
    case JobState::done: return "done";
    case JobState::failed: return "failed";
    case JobState::cancelled: return "cancelled";
  }
  return "?";
}

const char* job_kind_name(JobKind k) { return k == JobKind::relight ? "relight" : "render"; }

json JobRecord::to_json() const {
  json t = json::object();
  for (const auto& [phase, ms] : timings) t[phase] = ms;
  json j = {{"id", id},
            {"kind", job_kind_name(kind)},
            {"state", job_state_name(state)},
            {"frames_done", frames_done},
            {"frames_total", frames_total},
            {"created", created},
            {"timings", t},
            {"error", error}};
  if (!started.empty()) j["started"] = started;
  if (!finished.empty()) j["finished"] = finished;
  if (replicas.is_object()) {
    j["replicas"] = replicas;
    j["tasks_reclaimed"] = tasks_reclaimed;
  }
  return j;
}

bool valid_job_id(const std::string& id) {
  if (id.size() != 36 || id.rfind("job-", 0) != 0) return false;
  return std::all_of(id.begin() + 4, id.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

std::string job_dir(const Store& store, const std::string& id) { return store.jobs_dir() + "/" + id; }

std::string job_frame_path(const Store& store, const std::string& id, int n) {
  char name[32];
  std::snprintf(name, sizeof name, "/frames/%06d.exr", n);
  return job_dir(store, id) + name;
}

std::string job_result_path(const Store& store, const std::string& id) { return job_dir(store, id) + "/result.exr"; }

std::string job_body_path(const Store& store, const std::string& id, JobKind kind) {
  return job_dir(store, id) + (kind == JobKind::relight ? "/relight.json" : "/scene.json");
}

bool read_job_body(const Store& store, const std::string& id, JobKind* kind, std::string* body) {
  for (JobKind k : {JobKind::render, JobKind::relight})
    if (read_whole_file(job_body_path(store, id, k), *body, 1ull << 34)) {
      *kind = k;
      return true;
    }
  return false;
}

Answer<protocol::RenderReply> call_job_frames(WorkerPool& pool, const Store& store, JobKind kind,
                                              const std::string& body, const std::vector<int>& frames,
                                              const std::string& id, const std::string& hook, bool held,
                                              double timeout_s, const std::function<bool()>& cancelled) {
  protocol::JobFramesRequest req;
  req.relight = kind == JobKind::relight;
  for (int n : frames) {
    req.frames.push_back(static_cast<std::uint64_t>(n));
    req.files.push_back(job_frame_path(store, id, n));
  }
  req.tmp_dir = store.tmp_dir();
  req.cache_key = id;
  req.hook = hook;
  // The meshes or G-buffer the job held at submit (jobs stored before tenants carry none and are not checked).
  if (held) req.holders = {job_holder(id)};
  return pool.call(req, body, timeout_s * static_cast<double>(std::max<std::size_t>(1, frames.size())), false,
                   cancelled);
}

int FrameWatch::poll() {
  int fresh = 0;
  while (next_ < static_cast<int>(files_.size()) && file_exists(files_[static_cast<std::size_t>(next_)])) {
    ++next_;
    ++fresh;
  }
  return fresh;
}

JobManager::JobManager(Store& store, WorkerPool& pool, Metrics& metrics, JobOptions options)
    : Jobs(store), pool_(pool), metrics_(metrics), options_(options) {}

JobManager::~JobManager() { stop(Clock::now()); }

std::string JobManager::dir(const std::string& id) const { return job_dir(store_, id); }

// A finished job this replica knows whose job.json is gone: removed (DELETE) through another replica
// sharing the store. One stat per finished job.
bool JobManager::removed_elsewhere(const JobRecord& r) const {
  return job_state_final(r.state) && !cancel_.count(r.id) && !file_exists(dir(r.id) + "/job.json");
}

std::vector<Metrics::Gauge> JobManager::gauges() const {
  return {{"clshade_jobs_queued", "Jobs waiting to run.", double(queued())},
          {"clshade_jobs_running", "Jobs running now.", double(running())}};
}

void JobManager::persist(const JobRecord& r) {
  json j = r.to_json();
  j["outputs"] = protocol::outputs_to_json(r.outputs);
  j["hook"] = r.hook;
  j["tenant"] = r.tenant;
  j["kind"] = job_kind_name(r.kind);
  try {
    write_file_atomic(dir(r.id) + "/job.json", json_text(j), store_.tmp_dir());
  } catch (const std::exception& e) {
    log_line(std::string("cannot persist job: ") + e.what());
  }
}

bool JobManager::read_record(const std::string& id, JobRecord* out) const {
  std::string text;
  if (!read_whole_file(dir(id) + "/job.json", text, 16 << 20)) return false;
  const json j = json::parse(text, nullptr, false);
  try {
    JobRecord r;
    r.id = id;
    if (!parse_job_state(j.at("state").get<std::string>(), &r.state)) return false;
    r.kind = j.value("kind", std::string("render")) == "relight" ? JobKind::relight : JobKind::render;
    r.frames_total = j.at("frames_total").get<int>();
    r.frames_done = j.value("frames_done", 0);
    r.created = j.value("created", std::string());
    r.started = j.value("started", std::string());
    r.finished = j.value("finished", std::string());
    if (const auto t = j.find("timings"); t != j.end() && t->is_object())
      for (const auto& [phase, ms] : t->items())
        if (ms.is_number()) r.timings[phase] = ms.get<double>();
    r.error = j.value("error", json());
    std::string why;
    if (!protocol::outputs_from_json(j.at("outputs"), r.outputs, why)) {
      log_line("job " + id + ": job.json outputs " + why);
      return false;
    }
    r.hook = j.value("hook", std::string());
    r.tenant = j.value("tenant", std::string());  // jobs stored before tenants: nobody's (admins see them)
    *out = std::move(r);
    return true;
  } catch (const std::exception&) {
    return false;
  }
}

// (Declared in jobs.h.) The ids are collected first: release_all removes folders of this listing.
void sweep_job_refs(Store& store, const std::function<std::optional<JobState>(const std::string& id)>& state_of) {
  std::error_code ec;
  std::vector<std::string> lingering_ids;
  for (const auto& e : fs::directory_iterator(fs::path(store.root()) / "refs" / "jobs", ec)) {
    const std::string id = e.path().filename().string();
    if (!valid_job_id(id)) continue;
    bool lingering = false;
    if (const std::optional<JobState> state = state_of(id)) {
      lingering = job_state_final(*state);
    } else {
      std::error_code mec;
      const auto mtime = fs::last_write_time(e.path(), mec);
      lingering = !mec && fs::file_time_type::clock::now() - mtime > std::chrono::minutes(10);
    }
    if (lingering) lingering_ids.push_back(id);
  }
  for (const std::string& id : lingering_ids) store.release_all(job_holder(id));
  if (!lingering_ids.empty())
    log_line("released the store references of " + std::to_string(lingering_ids.size()) + " ended or missing jobs");
}

void JobManager::recover() {
  std::error_code ec;
  std::vector<JobRecord> found;
  for (const auto& entry : fs::directory_iterator(store_.jobs_dir(), ec)) {
    const std::string id = entry.path().filename().string();
    if (!valid_id(id)) continue;
    JobRecord r;
    if (!read_record(id, &r)) {
      log_line("job " + id + ": no readable job.json, skipped");
      continue;
    }
    if (r.state == JobState::queued || r.state == JobState::running) {
      int done = 0;
      for (int n = 0; n < r.frames_total; ++n) done += file_exists(frame_path(id, n));
      r.frames_done = done;
      r.state = JobState::queued;
      if (done == r.frames_total && file_exists(result_path(id))) {
        r.state = JobState::done;  // killed between the result's rename and job.json
        if (r.finished.empty()) r.finished = now_utc();
        persist(r);
      }
    }
    found.push_back(std::move(r));
  }
  std::sort(found.begin(), found.end(), [](const JobRecord& a, const JobRecord& b) {
    return a.created != b.created ? a.created < b.created : a.id < b.id;
  });
  std::map<std::string, JobState> states;
  for (const JobRecord& r : found) states[r.id] = r.state;
  {
    std::lock_guard<std::mutex> lock(mu_);
    int requeued = 0;
    for (JobRecord& r : found) {
      if (r.state == JobState::queued) {
        queue_.push_back(r.id);
        ++requeued;
      }
      jobs_[r.id] = std::move(r);
    }
    if (!jobs_.empty())
      log_line("recovered " + std::to_string(jobs_.size()) + " jobs, " + std::to_string(requeued) + " queued again");
  }
  // recover() queued every unfinished job again, so "queued" is the only state that keeps them.
  sweep_job_refs(store_, [&](const std::string& id) -> std::optional<JobState> {
    const auto it = states.find(id);
    if (it == states.end()) return std::nullopt;
    return it->second;
  });
}


void JobManager::start() {
  for (int i = 0; i < options_.runners; ++i) runners_.emplace_back([this] { run_loop(); });
}

void JobManager::begin_stop() {
  std::lock_guard<std::mutex> lock(mu_);
  stopping_ = true;
  cv_.notify_all();
}

void JobManager::stop(Clock::time_point deadline) {
  begin_stop();
  // A frame in flight may finish until the deadline; then the cancel check kills its worker.
  std::thread killer([this, deadline] {
    while (Clock::now() < deadline) {
      bool any = false;
      {
        std::lock_guard<std::mutex> lock(mu_);
        any = !cancel_.empty();
      }
      if (!any) return;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    hard_stop_ = true;
  });
  for (auto& t : runners_)
    if (t.joinable()) t.join();
  runners_.clear();
  killer.join();
}

Jobs::Submitted JobManager::submit(JobKind kind, const std::string& body, const protocol::SceneCheckReply& check,
                                   const std::string& hook, const std::string& tenant, const std::string& id) {
  std::unique_lock<std::mutex> lock(mu_);
  if (static_cast<int>(queue_.size()) >= options_.max_queued) return {Submitted::Status::full, {}, {}};
  JobRecord r;
  r.id = id;
  r.kind = kind;
  r.tenant = tenant;
  r.frames_total = static_cast<int>(check.frames);  // at most --max-cameras, or --max-rigs
  r.outputs = check.outputs;
  r.created = now_utc();
  r.hook = hook;
  fs::create_directories(dir(r.id) + "/frames");
  write_file_atomic(job_body_path(store_, r.id, kind), body, store_.tmp_dir());
  persist(r);
  jobs_[r.id] = r;
  queue_.push_back(r.id);
  cv_.notify_one();
  return {Submitted::Status::ok, r, {}};
}

std::optional<JobRecord> JobManager::get(const std::string& id) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    const auto it = jobs_.find(id);
    if (it != jobs_.end()) {
      if (!removed_elsewhere(it->second)) return it->second;
      jobs_.erase(it);
      return std::nullopt;
    }
  }
  // Not ours: another replica sharing this store may run it; its job.json (written by temp name +
  // rename) is that replica's last persisted state.
  JobRecord r;
  if (!read_record(id, &r)) return std::nullopt;
  return r;
}

std::vector<JobRecord> JobManager::list() {
  std::vector<JobRecord> out;
  std::set<std::string> known;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = jobs_.begin(); it != jobs_.end();) {
      if (removed_elsewhere(it->second)) {
        it = jobs_.erase(it);
        continue;
      }
      out.push_back(it->second);
      known.insert(it->first);
      ++it;
    }
  }
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(store_.jobs_dir(), ec)) {
    const std::string id = entry.path().filename().string();
    JobRecord r;
    if (valid_id(id) && !known.count(id) && read_record(id, &r)) out.push_back(std::move(r));
  }
  std::sort(out.begin(), out.end(), [](const JobRecord& a, const JobRecord& b) {
    return a.created != b.created ? a.created < b.created : a.id < b.id;
  });
  return out;
}

std::optional<JobRecord> JobManager::cancel(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);
  const auto it = jobs_.find(id);
  if (it == jobs_.end()) return std::nullopt;
  JobRecord& r = it->second;
  if (r.state == JobState::queued) {
    queue_.erase(std::remove(queue_.begin(), queue_.end(), id), queue_.end());
    r.state = JobState::cancelled;
    r.finished = now_utc();
    persist(r);
    metrics_.count_job("cancelled");
    store_.release_all(job_holder(id));
  } else if (r.state == JobState::running) {
    cancel_[id] = true;  // the runner kills its worker call and marks the job cancelled
  }
  return r;
}

Jobs::Removed JobManager::remove(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);  // held across the rename: list() never sees it half gone
  const auto it = jobs_.find(id);
  const bool known = it != jobs_.end();
  if (known) {
    // A runner still winding a cancelled job down (cancel_ holds it) may write its record once more.
    if (!job_state_final(it->second.state) || cancel_.count(id)) return Removed::unfinished;
  } else {
    JobRecord r;  // another replica sharing the store ran it
    if (!read_record(id, &r)) return Removed::missing;
    if (!job_state_final(r.state)) return Removed::unfinished;
  }
  const bool had = store_.remove_tree(dir(id));
  if (known) jobs_.erase(it);
  store_.release_all(job_holder(id));  // released when it ended; again in case that was interrupted
  return had || known ? Removed::removed : Removed::missing;
}

int JobManager::queued() const {
  std::lock_guard<std::mutex> lock(mu_);
  return static_cast<int>(queue_.size());
}

int JobManager::running() const {
  std::lock_guard<std::mutex> lock(mu_);
  return static_cast<int>(cancel_.size());
}

void JobManager::run_loop() {
  for (;;) {
    std::string id;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
      if (stopping_) return;
      id = queue_.front();
      queue_.pop_front();
    }
    // Replicas may share the store: the process holding the job's lock runs it (the kernel releases
    // it when that process exits or crashes). Claimed before anything is written.
    const int lock_fd = ::open((dir(id) + "/.lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    const bool claimed = lock_fd >= 0 && ::flock(lock_fd, LOCK_EX | LOCK_NB) == 0;
    if (claimed) {
      {
        std::lock_guard<std::mutex> lock(mu_);
        JobRecord& r = jobs_[id];
        r.state = JobState::running;
        if (r.started.empty()) r.started = now_utc();
        cancel_[id] = false;
        persist(r);
      }
      run_job(id);
    } else {
      log_line("job " + id + " is run by another process sharing the store");
      std::lock_guard<std::mutex> lock(mu_);
      jobs_.erase(id);  // from now on its job.json is read from disk
    }
    if (lock_fd >= 0) ::close(lock_fd);
    std::lock_guard<std::mutex> lock(mu_);
    cancel_.erase(id);
  }
}

void JobManager::run_job(const std::string& id) {
  std::string scene;
  JobRecord snapshot;
  {
    std::lock_guard<std::mutex> lock(mu_);
    snapshot = jobs_[id];
  }
  auto finish = [&](JobState state, json error) {
    std::lock_guard<std::mutex> lock(mu_);
    JobRecord& r = jobs_[id];
    r.state = state;
    r.error = std::move(error);
    if (state != JobState::queued) {
      r.finished = now_utc();
      metrics_.count_job(job_state_name(state));
    }
    persist(r);
    if (state != JobState::queued) store_.release_all(job_holder(id));  // its meshes may go now
  };
  auto cancelled = [&] {
    if (hard_stop_) return true;
    std::lock_guard<std::mutex> lock(mu_);
    const auto it = cancel_.find(id);
    return it != cancel_.end() && it->second;
  };
  auto cancel_requested = [&] {
    std::lock_guard<std::mutex> lock(mu_);
    const auto it = cancel_.find(id);
    return it != cancel_.end() && it->second;
  };
  JobKind kind = JobKind::render;
  if (!read_job_body(store_, id, &kind, &scene)) {
    finish(JobState::failed, {{"error", "internal_error"}, {"message", "the job's scene is missing from the store"}});
    return;
  }
  auto fail_from = [&](CallError error, const std::optional<protocol::ErrorReply>& refused) {
    if (cancel_requested()) return finish(JobState::cancelled, nullptr);
    if (stopping_) return finish(JobState::queued, nullptr);  // runs again after the restart
    json err;
    switch (error) {
      case CallError::none:
        err = {{"error", refused ? refused->error : "internal_error"}, {"message", refused ? refused->message : ""}};
        break;
      case CallError::timeout:
        err = {{"error", "render_timeout"},
               {"message", "a worker call of frames ran past --render-timeout-s per frame"}};
        break;
      case CallError::crashed:
        err = {{"error", "worker_crashed"}, {"message", "the worker rendering a frame crashed"}};
        break;
      case CallError::oom:
        err = {{"error", "worker_out_of_memory"}, {"message", "the worker ran out of memory"}};
        break;
      default:
        err = {{"error", "unavailable"}, {"message", "no worker was available"}};
        break;
    }
    finish(JobState::failed, err);
  };

  // Frames not stored yet, kJobFramesPerCall to a worker call; the worker stores each as it is
  // encoded, and the cancel check below counts them as they appear.
  for (int n = 0; n < snapshot.frames_total;) {
    if (cancel_requested()) return finish(JobState::cancelled, nullptr);
    if (stopping_) return finish(JobState::queued, nullptr);
    std::vector<int> todo;
    for (; n < snapshot.frames_total && static_cast<int>(todo.size()) < kJobFramesPerCall; ++n)
      if (!file_exists(frame_path(id, n))) todo.push_back(n);
    if (todo.empty()) continue;
    std::vector<std::string> files;
    for (int f : todo) files.push_back(frame_path(id, f));
    FrameWatch watch(files);
    auto count_stored = [&] {
      const int fresh = watch.poll();
      if (fresh == 0) return 0;
      std::lock_guard<std::mutex> lock(mu_);
      JobRecord& r = jobs_[id];
      r.frames_done = std::min(r.frames_total, r.frames_done + fresh);
      persist(r);
      return fresh;
    };
    // Progress while the call runs. At a stop the call goes on (its frames are stored and kept for
    // the restart) until stop()'s deadline, when `cancelled` kills it.
    auto poll = [&] {
      count_stored();
      return cancelled();
    };
    const auto a = call_job_frames(pool_, store_, kind, scene, todo, id, snapshot.hook, !snapshot.tenant.empty(),
                                   options_.frame_timeout_s, poll);
    count_stored();
    if (!a.ok()) return fail_from(a.error, a.refused);
    if (watch.stored() != static_cast<int>(todo.size())) {
      log_line("job " + id + ": the worker answered before storing every frame");
      return finish(JobState::failed, {{"error", "internal_error"}, {"message", "a frame could not be stored"}});
    }
    metrics_.add_rendered(todo.size(), a.reply.triangles, a.reply.pixels);
    metrics_.count_reply_caches(a.reply.scene_cache, a.reply.gbuffer_cache);  // a glTF or relight job's call
    std::lock_guard<std::mutex> lock(mu_);
    JobRecord& r = jobs_[id];
    for (const auto& [phase, ms] : a.reply.timings) r.timings[phase] += ms;
    persist(r);
  }
  protocol::AssembleRequest req;
  req.outputs = snapshot.outputs;
  for (int n = 0; n < snapshot.frames_total; ++n) req.files.push_back(frame_path(id, n));
  const auto a = pool_.call(req, {}, options_.frame_timeout_s, false, cancelled);
  if (!a.ok()) return fail_from(a.error, a.refused);
  try {
    write_file_atomic(result_path(id), a.payload, store_.tmp_dir());
  } catch (const std::exception& e) {
    log_line(std::string("job ") + id + ": " + e.what());
    return finish(JobState::failed, {{"error", "internal_error"}, {"message", "the result could not be stored"}});
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    jobs_[id].frames_done = snapshot.frames_total;
  }
  finish(JobState::done, nullptr);
}

}  // namespace clshade::server
