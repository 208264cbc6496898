// RedisJobQueue and QueueRunner: the key layout, the Lua scripts that change a job (each one
// atomic on the server, with the server's clock), and the checked parsing of every reply.
//
//   clshade:P:tasks            stream of tasks {job, first, count, tenant, attempt}; group "runners"
//   clshade:P:job:ID           hash: state, counters, times, outputs, error, t:<phase>, r:<replica>:*
//   clshade:P:job:ID:frames    bitmap of stored frames (counting stays exact when a task runs twice)
//   clshade:P:jobs             sorted set of every job id by creation time (GET /v1/jobs)
//   clshade:P:active           set of unfinished job ids (admission: --max-queued-jobs)
//   clshade:P:assembly         sorted set: job id -> deadline of the runner assembling its result
#include "server/queue/job_queue.h"
#include "server/json_text.h"

#include <algorithm>
#include <charconv>
#include <cctype>
#include <iostream>

namespace clshade::server {
namespace {

using json = nlohmann::json;
using Kind = RedisError::Kind;

// Every script starts with the same helpers: the server's clock in ms, and "is this state live".
#define CLSHADE_LUA_PRELUDE                                                             \
  "local function now_ms() local t = redis.call('TIME') "                               \
  "return tonumber(t[1]) * 1000 + math.floor(tonumber(t[2]) / 1000) end\n"              \
  "local function ms(x) return string.format('%.0f', x) end\n"                          \
  "local function live(s) return s == 'queued' or s == 'running' end\n"

// KEYS job, jobs, active, tasks. ARGV id, frames_total, task_frames, tenant, hook, outputs, max_active.
const RedisScript kSubmit{"submit", CLSHADE_LUA_PRELUDE R"LUA(
if redis.call('SCARD', KEYS[3]) >= tonumber(ARGV[7]) then return 'full' end
if redis.call('EXISTS', KEYS[1]) == 1 then return redis.error_reply('ERR job exists') end
local now = ms(now_ms())
local total, per = tonumber(ARGV[2]), tonumber(ARGV[3])
redis.call('HSET', KEYS[1], 'id', ARGV[1], 'state', 'queued', 'tenant', ARGV[4], 'hook', ARGV[5],
           'outputs', ARGV[6], 'frames_total', total, 'frames_done', 0,
           'tasks_total', math.ceil(total / per), 'created_ms', now)
redis.call('ZADD', KEYS[2], now, ARGV[1])
redis.call('SADD', KEYS[3], ARGV[1])
for first = 0, total - 1, per do
  redis.call('XADD', KEYS[4], '*', 'job', ARGV[1], 'first', first, 'count', math.min(per, total - first),
             'tenant', ARGV[4], 'attempt', 1)
end
return 'ok'
)LUA"};

// KEYS job, tasks. ARGV entry ("" for an assembly), group.
const RedisScript kBegin{"begin", CLSHADE_LUA_PRELUDE R"LUA(
local s = redis.call('HMGET', KEYS[1], 'state', 'frames_total', 'outputs', 'hook', 'tenant')
if not live(s[1]) then
  if ARGV[1] ~= '' then
    redis.call('XACK', KEYS[2], ARGV[2], ARGV[1])
    redis.call('XDEL', KEYS[2], ARGV[1])
  end
  return {'skip', s[1] or 'gone'}
end
if s[1] == 'queued' then redis.call('HSET', KEYS[1], 'state', 'running', 'started_ms', ms(now_ms())) end
return {'run', 'running', s[2], s[3], s[4], s[5]}
)LUA"};

// KEYS job, frames, tasks, assembly. ARGV entry, group, id, first, count, replica, ms, lease_ms,
// then (phase, ms) pairs.
const RedisScript kStored{"stored", CLSHADE_LUA_PRELUDE R"LUA(
redis.call('XACK', KEYS[3], ARGV[2], ARGV[1])
redis.call('XDEL', KEYS[3], ARGV[1])
local s = redis.call('HMGET', KEYS[1], 'state', 'frames_total')
if not live(s[1]) then return {'ignored', 0} end
local first, count, new = tonumber(ARGV[4]), tonumber(ARGV[5]), 0
for n = first, first + count - 1 do
  if redis.call('SETBIT', KEYS[2], n, 1) == 0 then new = new + 1 end
end
local done = redis.call('HINCRBY', KEYS[1], 'frames_done', new)
if new > 0 then
  redis.call('HINCRBY', KEYS[1], 'r:' .. ARGV[6] .. ':frames', new)
  redis.call('HINCRBYFLOAT', KEYS[1], 'r:' .. ARGV[6] .. ':ms', ARGV[7])
  for i = 9, #ARGV - 1, 2 do redis.call('HINCRBYFLOAT', KEYS[1], 't:' .. ARGV[i], ARGV[i + 1]) end
  if done >= tonumber(s[2]) then
    redis.call('ZADD', KEYS[4], 'NX', ms(now_ms() + tonumber(ARGV[8])), ARGV[3])
    return {'assemble', done}
  end
end
return {'ok', done}
)LUA"};

// KEYS job, tasks, active, assembly. ARGV entry, group, id, first, count, code, error_json,
// max_attempts, permanent, tenant, kind, attempt.
const RedisScript kFail{"fail", CLSHADE_LUA_PRELUDE R"LUA(
local frames = ARGV[11] == 'frames'
if frames then
  redis.call('XACK', KEYS[2], ARGV[2], ARGV[1])
  redis.call('XDEL', KEYS[2], ARGV[1])
end
if not live(redis.call('HGET', KEYS[1], 'state')) then return {'ignored', 0} end
local what = frames and ARGV[4] or 'assemble'
local c = redis.call('HINCRBY', KEYS[1], 'fail:' .. what .. ':' .. ARGV[6], 1)
if ARGV[9] == '1' or c >= tonumber(ARGV[8]) then
  redis.call('HSET', KEYS[1], 'state', 'failed', 'error', ARGV[7], 'finished_ms', ms(now_ms()))
  redis.call('SREM', KEYS[3], ARGV[3])
  redis.call('ZREM', KEYS[4], ARGV[3])
  return {'failed', c}
end
if frames then
  redis.call('XADD', KEYS[2], '*', 'job', ARGV[3], 'first', ARGV[4], 'count', ARGV[5], 'tenant', ARGV[10],
             'attempt', tonumber(ARGV[12]) + 1)
else
  redis.call('ZADD', KEYS[4], 'XX', 0, ARGV[3])
end
return {'retry', c}
)LUA"};

// KEYS job, tasks, assembly. ARGV entry, group, id, first, count, tenant, attempt, kind.
const RedisScript kRelease{"release", CLSHADE_LUA_PRELUDE R"LUA(
if ARGV[8] ~= 'frames' then
  redis.call('ZADD', KEYS[3], 'XX', 0, ARGV[3])
  return 'ok'
end
redis.call('XACK', KEYS[2], ARGV[2], ARGV[1])
redis.call('XDEL', KEYS[2], ARGV[1])
if live(redis.call('HGET', KEYS[1], 'state')) then
  redis.call('XADD', KEYS[2], '*', 'job', ARGV[3], 'first', ARGV[4], 'count', ARGV[5], 'tenant', ARGV[6],
             'attempt', ARGV[7])
end
return 'ok'
)LUA"};

// KEYS job, active, assembly. ARGV id.
const RedisScript kAssembled{"assembled", CLSHADE_LUA_PRELUDE R"LUA(
redis.call('ZREM', KEYS[3], ARGV[1])
local s = redis.call('HGET', KEYS[1], 'state')
if not live(s) then return s or 'gone' end
redis.call('HSET', KEYS[1], 'state', 'done', 'finished_ms', ms(now_ms()))
redis.call('SREM', KEYS[2], ARGV[1])
return 'done'
)LUA"};

// KEYS job, active, assembly. ARGV id.
const RedisScript kCancel{"cancel", CLSHADE_LUA_PRELUDE R"LUA(
local s = redis.call('HGET', KEYS[1], 'state')
if not s then return false end
if not live(s) then return s end
redis.call('HSET', KEYS[1], 'state', 'cancelled', 'finished_ms', ms(now_ms()))
redis.call('SREM', KEYS[2], ARGV[1])
redis.call('ZREM', KEYS[3], ARGV[1])
return 'cancelled'
)LUA"};

// KEYS job, frames, jobs, active, assembly. ARGV id. Only a finished job goes; its tasks still in
// the stream find no job hash (begin() drops them, stored()/fail() ignore them).
const RedisScript kRemove{"remove", CLSHADE_LUA_PRELUDE R"LUA(
local s = redis.call('HGET', KEYS[1], 'state')
if not s then return 'missing' end
if live(s) then return 'unfinished' end
redis.call('DEL', KEYS[1], KEYS[2])
redis.call('ZREM', KEYS[3], ARGV[1])
redis.call('SREM', KEYS[4], ARGV[1])
redis.call('ZREM', KEYS[5], ARGV[1])
return 'removed'
)LUA"};

// KEYS assembly. ARGV lease_ms. Takes one assembly whose deadline passed (its runner died).
const RedisScript kClaimAssembly{"claim_assembly", CLSHADE_LUA_PRELUDE R"LUA(
local now = now_ms()
local ids = redis.call('ZRANGEBYSCORE', KEYS[1], '-inf', ms(now), 'LIMIT', 0, 1)
if #ids == 0 then return false end
redis.call('ZADD', KEYS[1], ms(now + tonumber(ARGV[1])), ids[1])
return ids[1]
)LUA"};

// KEYS assembly. ARGV id, lease_ms.
const RedisScript kRenewAssembly{"renew_assembly", CLSHADE_LUA_PRELUDE R"LUA(
return redis.call('ZADD', KEYS[1], 'XX', 'CH', ms(now_ms() + tonumber(ARGV[2])), ARGV[1])
)LUA"};

#undef CLSHADE_LUA_PRELUDE

long long to_number(const std::string& s, const char* what) {
  long long v = 0;
  const auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size())
    throw RedisError(Kind::protocol, std::string(what) + ": not an integer: \"" + s.substr(0, 40) + "\"");
  return v;
}

double to_real(const std::string& s, const char* what) {
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (s.empty() || end != s.c_str() + s.size())
    throw RedisError(Kind::protocol, std::string(what) + ": not a number: \"" + s.substr(0, 40) + "\"");
  return v;
}

json to_json_field(const std::string& s, const char* what) {
  json j = json::parse(s, nullptr, false);
  if (j.is_discarded()) throw RedisError(Kind::protocol, std::string(what) + ": not JSON");
  return j;
}

bool valid_job_id(const std::string& id) {
  if (id.size() != 36 || id.rfind("job-", 0) != 0) return false;
  return std::all_of(id.begin() + 4, id.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

std::string ms_text(double seconds) { return std::to_string(static_cast<long long>(seconds * 1000.0)); }

// HGETALL of a job hash -> QueueJob.
QueueJob parse_job(const RedisValue& v) {
  const auto& kv = v.array("HGETALL job", 0, 100000);
  if (kv.size() % 2) throw RedisError(Kind::protocol, "HGETALL job: odd number of elements");
  QueueJob j;
  j.outputs = json::object();
  for (std::size_t i = 0; i < kv.size(); i += 2) {
    const std::string& k = kv[i].string("job field name");
    const std::string& val = kv[i + 1].string("job field value");
    if (k == "id") j.id = val;
    else if (k == "state") j.state = val;
    else if (k == "tenant") j.tenant = val;
    else if (k == "hook") j.hook = val;
    else if (k == "frames_total") j.frames_total = static_cast<int>(to_number(val, "frames_total"));
    else if (k == "frames_done") j.frames_done = static_cast<int>(to_number(val, "frames_done"));
    else if (k == "tasks_total") j.tasks_total = static_cast<int>(to_number(val, "tasks_total"));
    else if (k == "created_ms") j.created_ms = to_number(val, "created_ms");
    else if (k == "started_ms") j.started_ms = to_number(val, "started_ms");
    else if (k == "finished_ms") j.finished_ms = to_number(val, "finished_ms");
    else if (k == "outputs") j.outputs = to_json_field(val, "outputs");
    else if (k == "error") j.error = to_json_field(val, "error");
    else if (k.rfind("t:", 0) == 0) j.timings[k.substr(2)] = to_real(val, "timing");
    else if (k.rfind("r:", 0) == 0) {  // r:<replica>:frames | r:<replica>:ms (replica names may hold ':')
      const auto colon = k.rfind(':');
      const std::string name = k.substr(2, colon - 2), what = k.substr(colon + 1);
      if (colon <= 2 || name.empty()) continue;
      if (what == "frames") j.replicas[name].frames = static_cast<int>(to_number(val, "replica frames"));
      else if (what == "ms") j.replicas[name].ms = to_real(val, "replica ms");
    } else if (k == "reclaimed") j.reclaimed = static_cast<int>(to_number(val, "reclaimed"));
  }
  if (!valid_job_id(j.id) || j.state.empty())
    throw RedisError(Kind::protocol, "job hash without a valid id and state");
  return j;
}

}  // namespace

void validate_queue_options(const QueueOptions& o) {
  if (o.prefix.size() > 64) throw std::invalid_argument("--queue-prefix: at most 64 characters");
  for (char c : o.prefix)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.'))
      throw std::invalid_argument("--queue-prefix: only letters, digits, '-', '_' and '.' (got \"" + o.prefix + "\")");
  if (!(o.lease_s >= 0.1)) throw std::invalid_argument("--queue-lease-s: must be at least 0.1");
  if (o.max_attempts < 1) throw std::invalid_argument("--queue-max-attempts: must be at least 1");
  if (o.task_frames < 1 || o.task_frames > 1024) throw std::invalid_argument("--queue-task-frames: must be 1..1024");
  if (o.replica.empty() || o.replica.size() > 200) throw std::invalid_argument("--replica-name: 1..200 characters");
  for (char c : o.replica)
    if (static_cast<unsigned char>(c) < 0x21 || static_cast<unsigned char>(c) > 0x7e)
      throw std::invalid_argument("--replica-name: printable ASCII without spaces");
}

RedisJobQueue::RedisJobQueue(QueueOptions options)
    : options_(std::move(options)),
      base_("clshade:" + (options_.prefix.empty() ? std::string() : options_.prefix + ":")),
      pool_(options_.redis, options_.pool_size) {}

void RedisJobQueue::ensure_group(RedisConnection& c) {
  const RedisValue v = c.command({"XGROUP", "CREATE", tasks_key(), group(), "0", "MKSTREAM"});
  if (v.is_error() && !v.is_error_code("BUSYGROUP")) throw RedisError(Kind::reply, "XGROUP CREATE: " + v.text);
  if (!v.is_error()) v.status("XGROUP CREATE");
}

RedisJobQueue::SubmitResult RedisJobQueue::submit(const NewJob& job) {
  auto c = pool_.lease();
  try {
    const RedisValue v = c->eval(kSubmit, {job_key(job.id), jobs_key(), active_key(), tasks_key()},
                                 {job.id, std::to_string(job.frames_total), std::to_string(options_.task_frames),
                                  job.tenant, job.hook, json_text(job.outputs), std::to_string(options_.max_active_jobs)});
    const std::string& s = v.type == RedisValue::Type::status ? v.status("submit") : v.string("submit");
    if (s == "full") return SubmitResult::full;
    if (s != "ok") throw RedisError(Kind::protocol, "submit: unexpected answer \"" + s.substr(0, 40) + "\"");
    return SubmitResult::ok;
  } catch (...) {
    ++redis_errors;
    throw;
  }
}

std::optional<QueueJob> RedisJobQueue::get(const std::string& id) {
  auto c = pool_.lease();
  try {
    const RedisValue v = c->checked({"HGETALL", job_key(id)});
    if (v.array("HGETALL job", 0, 100000).empty()) return std::nullopt;
    return parse_job(v);
  } catch (...) {
    ++redis_errors;
    throw;
  }
}

std::vector<QueueJob> RedisJobQueue::list() {
  auto c = pool_.lease();
  try {
    const RedisValue ids = c->checked({"ZRANGE", jobs_key(), "0", "-1"});
    std::vector<QueueJob> out;
    const auto& items = ids.array("ZRANGE jobs", 0, 10000000);
    for (std::size_t i = 0; i < items.size(); i += 256) {  // pipelined in chunks
      std::vector<std::vector<std::string>> cmds;
      for (std::size_t k = i; k < std::min(items.size(), i + 256); ++k)
        cmds.push_back({"HGETALL", job_key(items[k].string("job id"))});
      for (const RedisValue& v : c->pipeline(cmds)) {
        if (v.is_error()) throw RedisError(Kind::reply, "HGETALL: " + v.text);
        if (!v.array("HGETALL job", 0, 100000).empty()) out.push_back(parse_job(v));
      }
    }
    return out;
  } catch (...) {
    ++redis_errors;
    throw;
  }
}

std::optional<QueueJob> RedisJobQueue::cancel(const std::string& id) {
  {
    auto c = pool_.lease();
    try {
      const RedisValue v = c->eval(kCancel, {job_key(id), active_key(), assembly_key()}, {id});
      if (v.is_nil()) return std::nullopt;
      v.string("cancel");
    } catch (...) {
      ++redis_errors;
      throw;
    }
  }
  return get(id);
}

RedisJobQueue::RemoveResult RedisJobQueue::remove(const std::string& id) {
  auto c = pool_.lease();
  try {
    const RedisValue v =
        c->eval(kRemove, {job_key(id), frames_key(id), jobs_key(), active_key(), assembly_key()}, {id});
    const std::string& s = v.type == RedisValue::Type::status ? v.status("remove") : v.string("remove");
    if (s == "removed") return RemoveResult::removed;
    if (s == "missing") return RemoveResult::missing;
    if (s == "unfinished") return RemoveResult::unfinished;
    throw RedisError(Kind::protocol, "remove: unexpected answer \"" + s.substr(0, 40) + "\"");
  } catch (...) {
    ++redis_errors;
    throw;
  }
}

QueueStatus RedisJobQueue::probe(RedisConnection& c) {
  QueueStatus st;
  auto replies = c.pipeline({{"PING"}, {"XLEN", tasks_key()}, {"XPENDING", tasks_key(), group()}, {"SCARD", active_key()}});
  if (replies[0].is_error()) throw RedisError(Kind::reply, "PING: " + replies[0].text);
  if (replies[0].status("PING") != "PONG") throw RedisError(Kind::protocol, "PING: not PONG");
  if (replies[2].is_error_code("NOGROUP")) {
    ensure_group(c);
  } else {
    if (replies[2].is_error()) throw RedisError(Kind::reply, "XPENDING: " + replies[2].text);
    st.tasks_pending = replies[2].array("XPENDING summary", 4, 4)[0].as_integer("XPENDING count");
  }
  if (replies[1].is_error()) throw RedisError(Kind::reply, "XLEN: " + replies[1].text);
  if (replies[3].is_error()) throw RedisError(Kind::reply, "SCARD: " + replies[3].text);
  st.tasks_waiting = replies[1].as_integer("XLEN");
  st.jobs_active = replies[3].as_integer("SCARD");
  st.up = true;
  return st;
}

// ---- QueueRunner

QueueRunner::QueueRunner(RedisJobQueue& queue, int index)
    : queue_(queue), conn_(queue.options().redis), consumer_(queue.options().replica + "/" + std::to_string(index)) {}

RedisValue QueueRunner::run(const std::vector<std::string>& args) {
  for (int attempt = 0;; ++attempt) {
    RedisValue v = conn_.command(args);
    if (v.is_error_code("NOGROUP") && attempt == 0) {  // Redis lost the group (restarted without data)
      queue_.ensure_group(conn_);
      continue;
    }
    if (v.is_error()) {
      ++queue_.redis_errors;
      throw RedisError(Kind::reply, args[0] + ": " + v.text);
    }
    return v;
  }
}

std::optional<QueueTask> QueueRunner::read_entry(const RedisValue& entry, const char* what) {
  const auto& e = entry.array(what, 2, 2);
  QueueTask t;
  t.entry = e[0].string("stream entry id");
  if (e[1].is_nil()) {  // deleted while pending (only in history reads): forget it
    run({"XACK", queue_.tasks_key(), RedisJobQueue::group(), t.entry});
    return std::nullopt;
  }
  const auto& f = e[1].array("stream entry fields", 0, 64);
  bool have_first = false, have_count = false;
  std::string bad;
  try {
    for (std::size_t i = 0; i + 1 < f.size(); i += 2) {
      const std::string& k = f[i].string("field name");
      const std::string& v = f[i + 1].string("field value");
      if (k == "job") t.job = v;
      else if (k == "tenant") t.tenant = v;
      else if (k == "first") t.first = static_cast<int>(to_number(v, "first")), have_first = true;
      else if (k == "count") t.count = static_cast<int>(to_number(v, "count")), have_count = true;
      else if (k == "attempt") t.attempt = static_cast<int>(to_number(v, "attempt"));
    }
    if (!valid_job_id(t.job) || !have_first || !have_count || t.first < 0 || t.count < 1 || t.count > 1024 ||
        t.attempt < 1)
      bad = "missing or out-of-range fields";
  } catch (const RedisError& err) {
    bad = err.what();
  }
  if (!bad.empty()) {  // not one of ours: never loop on it
    std::cerr << "clshade-server: queue: dropping malformed task " << t.entry << " (" << bad << ")" << std::endl;
    run({"XACK", queue_.tasks_key(), RedisJobQueue::group(), t.entry});
    run({"XDEL", queue_.tasks_key(), t.entry});
    return std::nullopt;
  }
  return t;
}

std::optional<QueueTask> QueueRunner::read_group(const std::string& id, double block_s) {
  std::vector<std::string> cmd{"XREADGROUP", "GROUP", RedisJobQueue::group(), consumer_, "COUNT", id == ">" ? "1" : "16"};
  if (id == ">" && block_s > 0) {
    cmd.push_back("BLOCK");
    cmd.push_back(ms_text(block_s));
    conn_.set_command_timeout(block_s + queue_.options().redis.command_timeout_s);
  }
  cmd.insert(cmd.end(), {"STREAMS", queue_.tasks_key(), id});
  RedisValue v;
  try {
    v = run(cmd);
  } catch (...) {
    conn_.set_command_timeout(queue_.options().redis.command_timeout_s);
    throw;
  }
  conn_.set_command_timeout(queue_.options().redis.command_timeout_s);
  if (v.is_nil()) return std::nullopt;  // BLOCK timed out
  const auto& streams = v.array("XREADGROUP", 1, 1);
  const auto& stream = streams[0].array("XREADGROUP stream", 2, 2);
  for (const RedisValue& entry : stream[1].array("XREADGROUP entries", 0, 16)) {
    auto t = read_entry(entry, "XREADGROUP entry");
    if (t) {
      if (id != ">") t->deliveries = deliveries(t->entry);  // a restarted consumer picking up its own
      return t;
    }
  }
  return std::nullopt;
}

long long QueueRunner::deliveries(const std::string& entry) {
  const RedisValue p = run({"XPENDING", queue_.tasks_key(), RedisJobQueue::group(), entry, entry, "1"});
  const auto& rows = p.array("XPENDING", 0, 1);
  return rows.empty() ? 1 : rows[0].array("XPENDING row", 4, 4)[3].as_integer("XPENDING deliveries");
}

std::optional<QueueTask> QueueRunner::claim_assembly() {
  const RedisValue v = conn_.eval(kClaimAssembly, {queue_.assembly_key()}, {ms_text(queue_.options().lease_s)});
  if (v.is_nil()) return std::nullopt;
  QueueTask t;
  t.kind = QueueTask::Kind::assemble;
  t.job = v.string("claim_assembly");
  t.reclaimed = true;
  if (!valid_job_id(t.job)) throw RedisError(Kind::protocol, "claim_assembly: not a job id");
  ++reclaims_;
  return t;
}

std::optional<QueueTask> QueueRunner::autoclaim() {
  const RedisValue v = run({"XAUTOCLAIM", queue_.tasks_key(), RedisJobQueue::group(), consumer_,
                            ms_text(queue_.options().lease_s), autoclaim_cursor_, "COUNT", "1"});
  const auto& r = v.array("XAUTOCLAIM", 2, 3);  // Redis 7 adds the deleted ids as a third element
  autoclaim_cursor_ = r[0].string("XAUTOCLAIM cursor");
  for (const RedisValue& entry : r[1].array("XAUTOCLAIM entries", 0, 1)) {
    auto t = read_entry(entry, "XAUTOCLAIM entry");
    if (!t) continue;
    t->reclaimed = true;
    t->deliveries = deliveries(t->entry);
    ++reclaims_;
    run({"HINCRBY", queue_.job_key(t->job), "reclaimed", "1"});
    return t;
  }
  return std::nullopt;
}

std::optional<QueueTask> QueueRunner::next(double block_s) {
  if (!own_history_done_) {
    if (auto t = read_group("0", 0)) return t;
    own_history_done_ = true;
  }
  const auto now = std::chrono::steady_clock::now();
  if (now >= next_claim_check_) {
    // Checked a few times per lease: a dead runner's task waits at most lease + this interval.
    const double every = std::clamp(queue_.options().lease_s / 4, 0.1, 5.0);
    next_claim_check_ = now + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                  std::chrono::duration<double>(every));
    if (auto t = claim_assembly()) {
      next_claim_check_ = now;  // there may be more
      return t;
    }
    if (auto t = autoclaim()) {
      next_claim_check_ = now;
      return t;
    }
    if (autoclaim_cursor_ != "0-0") next_claim_check_ = now;  // finish the scan of the pending list
  }
  const double block = std::min(block_s, std::clamp(queue_.options().lease_s / 4, 0.1, 5.0));
  return read_group(">", block);
}

QueueRunner::Begin QueueRunner::begin(const QueueTask& task) {
  const std::string entry = task.kind == QueueTask::Kind::frames ? task.entry : "";
  const RedisValue v = conn_.eval(kBegin, {queue_.job_key(task.job), queue_.tasks_key()}, {entry, RedisJobQueue::group()});
  const auto& r = v.array("begin", 2, 6);
  Begin b;
  b.state = r[1].string("begin state");
  if (r[0].string("begin verdict") != "run") return b;
  if (r.size() != 6) throw RedisError(Kind::protocol, "begin: run without the job's fields");
  b.run = true;
  b.frames_total = static_cast<int>(to_number(r[2].string("frames_total"), "frames_total"));
  b.outputs = to_json_field(r[3].string("outputs"), "outputs");
  b.hook = r[4].string("hook");
  b.tenant = r[5].string("tenant");
  if (b.frames_total < 1 || task.first + task.count > b.frames_total)
    throw RedisError(Kind::protocol, "begin: the task's frames lie outside the job");
  return b;
}

std::string QueueRunner::job_state(const std::string& job) {
  const RedisValue v = run({"HGET", queue_.job_key(job), "state"});
  return v.is_nil() ? std::string() : v.string("HGET state");
}

void QueueRunner::renew(const QueueTask& task) {
  if (task.kind == QueueTask::Kind::assemble) {
    conn_.eval(kRenewAssembly, {queue_.assembly_key()}, {task.job, ms_text(queue_.options().lease_s)});
    return;
  }
  const RedisValue v = run({"XCLAIM", queue_.tasks_key(), RedisJobQueue::group(), consumer_, "0", task.entry, "JUSTID"});
  v.array("XCLAIM", 0, 1);
}

QueueRunner::Stored QueueRunner::stored(const QueueTask& task, double ms, const json& timings) {
  std::vector<std::string> args{task.entry, RedisJobQueue::group(), task.job, std::to_string(task.first),
                                std::to_string(task.count), queue_.options().replica, std::to_string(ms),
                                ms_text(queue_.options().lease_s)};
  if (timings.is_object())
    for (const auto& [phase, value] : timings.items()) {
      // Phase names as kPhaseOrder spells them ("resolve+shade" included).
      const bool token = !phase.empty() && phase.size() <= 32 && std::all_of(phase.begin(), phase.end(), [](char c) {
        return std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '+';
      });
      if (token && value.is_number()) {
        args.push_back(phase);
        args.push_back(std::to_string(value.get<double>()));
      }
    }
  const RedisValue v = conn_.eval(kStored, {queue_.job_key(task.job), queue_.frames_key(task.job), queue_.tasks_key(),
                                            queue_.assembly_key()},
                                  args);
  const auto& r = v.array("stored", 2, 2);
  Stored s;
  const std::string& verdict = r[0].string("stored verdict");
  s.frames_done = static_cast<int>(r[1].as_integer("stored frames_done"));
  s.assemble = verdict == "assemble";
  s.ignored = verdict == "ignored";
  return s;
}

bool QueueRunner::failed(const QueueTask& task, const std::string& code, const std::string& message, bool permanent) {
  const json error = {{"error", code}, {"message", message}};
  const bool frames = task.kind == QueueTask::Kind::frames;
  const RedisValue v =
      conn_.eval(kFail, {queue_.job_key(task.job), queue_.tasks_key(), queue_.active_key(), queue_.assembly_key()},
                 {frames ? task.entry : "", RedisJobQueue::group(), task.job, std::to_string(task.first),
                  std::to_string(task.count), code, json_text(error), std::to_string(queue_.options().max_attempts),
                  permanent ? "1" : "0", task.tenant, frames ? "frames" : "assemble", std::to_string(task.attempt)});
  const bool job_failed = v.array("fail", 2, 2)[0].string("fail verdict") == "failed";
  if (!frames) next_claim_check_ = {};  // an assembly to retry: look for it at the next call
  return job_failed;
}

void QueueRunner::release(const QueueTask& task) {
  const bool frames = task.kind == QueueTask::Kind::frames;
  conn_.eval(kRelease, {queue_.job_key(task.job), queue_.tasks_key(), queue_.assembly_key()},
             {frames ? task.entry : "", RedisJobQueue::group(), task.job, std::to_string(task.first),
              std::to_string(task.count), task.tenant, std::to_string(task.attempt), frames ? "frames" : "assemble"});
  if (!frames) next_claim_check_ = {};
}

std::string QueueRunner::assembled(const QueueTask& task) {
  const RedisValue v = conn_.eval(kAssembled, {queue_.job_key(task.job), queue_.active_key(), queue_.assembly_key()}, {task.job});
  return v.string("assembled");
}

// ---- QueueHealth

QueueHealth::QueueHealth(RedisJobQueue& queue) : queue_(queue), conn_(queue.options().redis) {
  status_.reason = "not probed yet";
}

QueueHealth::~QueueHealth() { stop(); }

void QueueHealth::start() {
  thread_ = std::thread([this] {
    std::unique_lock<std::mutex> lock(mu_);
    while (!stopping_) {
      lock.unlock();
      QueueStatus st;
      try {
        st = queue_.probe(conn_);
      } catch (const std::exception& e) {
        st.up = false;
        st.reason = e.what();
        ++queue_.redis_errors;
      }
      reconnects_ = conn_.reconnects();
      lock.lock();
      if (status_.up && !st.up) std::cerr << "clshade-server: queue: " << st.reason << std::endl;
      if (!status_.up && st.up && status_.reason != "not probed yet")
        std::cerr << "clshade-server: queue: " << queue_.options().redis.endpoint.str() << " reachable again" << std::endl;
      status_ = st;
      cv_.wait_for(lock, std::chrono::seconds(1), [this] { return stopping_; });
    }
  });
}

void QueueHealth::stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
    cv_.notify_all();
  }
  if (thread_.joinable()) thread_.join();
}

QueueStatus QueueHealth::status() const {
  std::lock_guard<std::mutex> lock(mu_);
  return status_;
}

}  // namespace clshade::server
