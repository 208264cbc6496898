// RedisConnection over hiredis 0.14 (Debian bookworm; RESP2 replies only). hiredis is blocking
// here: each connection has connect and command timeouts, and any I/O error or timeout drops the
// connection (hiredis leaves a context unusable after one), so the next command redials after the
// backoff. Replies are copied into RedisValue at once and freed.
#include "server/queue/redis.h"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <random>

#include <sys/socket.h>
#include <sys/time.h>

#include <hiredis/hiredis.h>

namespace clshade::server {
namespace {

timeval to_timeval(double seconds) {
  seconds = std::max(0.001, seconds);
  timeval tv{};
  tv.tv_sec = static_cast<time_t>(seconds);
  tv.tv_usec = static_cast<suseconds_t>((seconds - static_cast<double>(tv.tv_sec)) * 1e6);
  return tv;
}

bool all_digits(std::string_view s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; });
}

// An idle connection whose peer closed it reads as EOF (or an error) without blocking.
bool peer_closed(int fd) {
  char byte;
  const ssize_t n = ::recv(fd, &byte, 1, MSG_PEEK | MSG_DONTWAIT);
  return n == 0 || (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR);
}

RedisValue copy_reply(const redisReply* r) {
  RedisValue v;
  switch (r->type) {
    case REDIS_REPLY_STRING:
      v.type = RedisValue::Type::string;
      v.text.assign(r->str, r->len);
      break;
    case REDIS_REPLY_STATUS:
      v.type = RedisValue::Type::status;
      v.text.assign(r->str, r->len);
      break;
    case REDIS_REPLY_ERROR:
      v.type = RedisValue::Type::error;
      v.text.assign(r->str, r->len);
      break;
    case REDIS_REPLY_INTEGER:
      v.type = RedisValue::Type::integer;
      v.integer = r->integer;
      break;
    case REDIS_REPLY_ARRAY:
      v.type = RedisValue::Type::array;
      v.items.reserve(r->elements);
      for (std::size_t i = 0; i < r->elements; ++i) v.items.push_back(copy_reply(r->element[i]));
      break;
    case REDIS_REPLY_NIL:
    default:
      v.type = RedisValue::Type::nil;
      break;
  }
  return v;
}

const char* type_name(RedisValue::Type t) {
  switch (t) {
    case RedisValue::Type::nil: return "nil";
    case RedisValue::Type::string: return "string";
    case RedisValue::Type::status: return "status";
    case RedisValue::Type::integer: return "integer";
    case RedisValue::Type::error: return "error";
    case RedisValue::Type::array: return "array";
  }
  return "?";
}

[[noreturn]] void unexpected(const char* what, const char* want, const RedisValue& got) {
  throw RedisError(RedisError::Kind::protocol,
                   std::string("redis reply to ") + what + ": expected " + want + ", got " + got.describe());
}

}  // namespace

std::string RedisEndpoint::str() const {
  const bool v6 = host.find(':') != std::string::npos;
  return "redis://" + (v6 ? "[" + host + "]" : host) + ":" + std::to_string(port) + "/" + std::to_string(db);
}

RedisEndpoint parse_redis_url(const std::string& url) {
  auto bad = [&](const std::string& why) {
    throw std::invalid_argument("must be redis://HOST:PORT[/DB]: " + why);
  };
  if (url.rfind("rediss://", 0) == 0) bad("TLS (rediss://) is not supported by this build; use a TLS tunnel");
  if (url.rfind("redis://", 0) != 0) bad("the scheme is not redis://");
  std::string rest = url.substr(8);
  if (rest.find_first_of("?#") != std::string::npos) bad("no query or fragment is accepted");
  const auto slash = rest.find('/');
  const std::string authority = rest.substr(0, slash);
  const std::string path = slash == std::string::npos ? "" : rest.substr(slash + 1);
  if (authority.find('@') != std::string::npos)
    bad("credentials do not belong in the URL (it shows in process lists and logs); "
        "set CLSHADE_QUEUE_PASSWORD or --queue-password-file");
  RedisEndpoint e;
  std::string port;
  if (!authority.empty() && authority[0] == '[') {
    const auto close = authority.find(']');
    if (close == std::string::npos) bad("unterminated [IPv6] host");
    e.host = authority.substr(1, close - 1);
    const std::string after = authority.substr(close + 1);
    if (!after.empty()) {
      if (after[0] != ':') bad("junk after ]");
      port = after.substr(1);
      if (port.empty()) bad("empty port");
    }
  } else {
    const auto colon = authority.rfind(':');
    e.host = authority.substr(0, colon);
    if (colon != std::string::npos) {
      port = authority.substr(colon + 1);
      if (port.empty()) bad("empty port");
    }
    if (e.host.find(':') != std::string::npos) bad("IPv6 hosts go in brackets: redis://[::1]:6379");
  }
  if (e.host.empty()) bad("no host");
  for (char c : e.host)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-' || c == '_' || c == ':' || c == '%'))
      bad("host has a character other than letters, digits, '.', '-', '_'");
  if (!port.empty()) {
    if (!all_digits(port) || port.size() > 5 || std::stoi(port) < 1 || std::stoi(port) > 65535)
      bad("port must be 1..65535");
    e.port = std::stoi(port);
  }
  if (!path.empty()) {
    if (!all_digits(path) || path.size() > 6) bad("the database must be a number: redis://HOST:PORT/0");
    e.db = std::stoi(path);
  }
  return e;
}

bool RedisValue::is_error_code(std::string_view code) const {
  return type == Type::error && text.size() >= code.size() && text.compare(0, code.size(), code) == 0 &&
         (text.size() == code.size() || text[code.size()] == ' ');
}

const std::string& RedisValue::string(const char* what) const {
  if (type != Type::string) unexpected(what, "a string", *this);
  return text;
}

const std::string& RedisValue::status(const char* what) const {
  if (type != Type::status) unexpected(what, "a status", *this);
  return text;
}

long long RedisValue::as_integer(const char* what) const {
  if (type != Type::integer) unexpected(what, "an integer", *this);
  return integer;
}

const std::vector<RedisValue>& RedisValue::array(const char* what, std::size_t min, std::size_t max) const {
  if (type != Type::array) unexpected(what, "an array", *this);
  if (items.size() < min || items.size() > max) {
    const std::string want = "an array of " + std::to_string(min) + ".." + std::to_string(max) + " elements";
    unexpected(what, want.c_str(), *this);
  }
  return items;
}

std::string RedisValue::describe() const {
  switch (type) {
    case Type::array: return "array(" + std::to_string(items.size()) + ")";
    case Type::integer: return "integer " + std::to_string(integer);
    case Type::error: return "error \"" + text.substr(0, 200) + "\"";
    case Type::string: return "string(" + std::to_string(text.size()) + ")";
    case Type::status: return "status \"" + text.substr(0, 60) + "\"";
    default: return type_name(type);
  }
}

RedisConnection::RedisConnection(RedisOptions options)
    : options_(std::move(options)), command_timeout_s_(options_.command_timeout_s) {}

RedisConnection::~RedisConnection() {
  if (ctx_) redisFree(ctx_);
}

void RedisConnection::drop(const std::string& why) {
  if (ctx_) redisFree(ctx_);
  ctx_ = nullptr;
  last_error_ = why;
  backoff_s_ = backoff_s_ <= 0 ? options_.backoff_min_s : std::min(options_.backoff_max_s, backoff_s_ * 2);
  // Jitter (0.8x..1.2x) so replicas that lost Redis at the same moment do not redial in step.
  thread_local std::mt19937 rng{std::random_device{}()};
  const double wait = backoff_s_ * std::uniform_real_distribution<double>(0.8, 1.2)(rng);
  next_attempt_ = std::chrono::steady_clock::now() +
                  std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(wait));
}

void RedisConnection::connect_or_throw() {
  if (ctx_) return;
  const auto now = std::chrono::steady_clock::now();
  const std::string where = options_.endpoint.str();
  if (now < next_attempt_) {
    const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(next_attempt_ - now).count();
    throw RedisError(RedisError::Kind::io,
                     where + " is unreachable (" + last_error_ + "); next try in " + std::to_string(ms) + " ms");
  }
  redisContext* c = redisConnectWithTimeout(options_.endpoint.host.c_str(), options_.endpoint.port,
                                            to_timeval(options_.connect_timeout_s));
  if (!c || c->err) {
    const std::string why = c ? c->errstr : "out of memory";
    if (c) redisFree(c);
    drop("connect: " + why);
    throw RedisError(RedisError::Kind::io, where + " is unreachable (connect: " + why + ")");
  }
  ctx_ = c;
  redisSetTimeout(ctx_, to_timeval(command_timeout_s_));
  redisEnableKeepAlive(ctx_);
  auto setup = [&](const std::vector<std::string>& args, const char* what) {
    RedisValue v;
    try {
      v = command(args);
    } catch (const RedisError& e) {
      throw RedisError(RedisError::Kind::io, where + ": " + what + ": " + e.what());
    }
    if (v.type != RedisValue::Type::status || v.text != "OK") {
      const std::string why = std::string(what) + " failed: " + v.describe();
      drop(why);
      throw RedisError(RedisError::Kind::io, where + ": " + why);
    }
  };
  if (!options_.password.empty()) {
    if (options_.username.empty()) setup({"AUTH", options_.password}, "AUTH");
    else setup({"AUTH", options_.username, options_.password}, "AUTH");
  }
  if (options_.endpoint.db != 0) setup({"SELECT", std::to_string(options_.endpoint.db)}, "SELECT");
  backoff_s_ = 0;
  last_error_.clear();
  if (++connects_ > 1) ++reconnects_;
}

bool RedisConnection::ensure_connected() {
  try {
    connect_or_throw();
    return true;
  } catch (const RedisError& e) {
    if (last_error_.empty()) last_error_ = e.what();
    return false;
  }
}

void RedisConnection::set_command_timeout(double seconds) {
  command_timeout_s_ = seconds;
  if (ctx_) redisSetTimeout(ctx_, to_timeval(seconds));
}

RedisValue RedisConnection::read_reply() {
  void* raw = nullptr;
  if (redisGetReply(ctx_, &raw) != REDIS_OK || !raw) {
    const std::string why = ctx_->errstr[0] ? ctx_->errstr : "connection lost";
    drop(why);
    throw RedisError(RedisError::Kind::io, options_.endpoint.str() + ": " + why);
  }
  redisReply* r = static_cast<redisReply*>(raw);
  RedisValue v = copy_reply(r);
  freeReplyObject(r);
  return v;
}

RedisValue RedisConnection::command(const std::vector<std::string>& args) {
  return pipeline({args}).at(0);
}

RedisValue RedisConnection::checked(const std::vector<std::string>& args) {
  RedisValue v = command(args);
  if (v.is_error()) throw RedisError(RedisError::Kind::reply, (args.empty() ? "" : args[0]) + ": " + v.text);
  return v;
}

std::vector<RedisValue> RedisConnection::pipeline(const std::vector<std::vector<std::string>>& commands) {
  if (ctx_ && peer_closed(ctx_->fd)) {  // the server went away while idle (restart): redial now
    redisFree(ctx_);
    ctx_ = nullptr;
  }
  connect_or_throw();
  std::vector<const char*> argv;
  std::vector<std::size_t> lens;
  for (const auto& args : commands) {
    argv.clear();
    lens.clear();
    for (const std::string& a : args) {
      argv.push_back(a.data());
      lens.push_back(a.size());
    }
    if (redisAppendCommandArgv(ctx_, static_cast<int>(argv.size()), argv.data(), lens.data()) != REDIS_OK) {
      const std::string why = ctx_->errstr[0] ? ctx_->errstr : "cannot queue the command";
      drop(why);
      throw RedisError(RedisError::Kind::io, options_.endpoint.str() + ": " + why);
    }
  }
  std::vector<RedisValue> out;
  out.reserve(commands.size());
  for (std::size_t i = 0; i < commands.size(); ++i) out.push_back(read_reply());
  return out;
}

RedisValue RedisConnection::eval(const RedisScript& script, const std::vector<std::string>& keys,
                                 const std::vector<std::string>& args) {
  auto sha_of = [&]() -> std::string& {
    for (auto& [s, sha] : shas_)
      if (s == &script) return sha;
    shas_.emplace_back(&script, std::string());
    return shas_.back().second;
  };
  for (int attempt = 0; attempt < 2; ++attempt) {
    std::string& sha = sha_of();
    if (sha.empty()) {
      RedisValue v = command({"SCRIPT", "LOAD", script.body});
      if (v.is_error()) throw RedisError(RedisError::Kind::reply, std::string("script ") + script.name + ": " + v.text);
      const std::string& s = v.string("SCRIPT LOAD");
      if (s.size() != 40) unexpected("SCRIPT LOAD", "a 40-digit SHA1", v);
      sha = s;
    }
    std::vector<std::string> cmd{"EVALSHA", sha, std::to_string(keys.size())};
    cmd.insert(cmd.end(), keys.begin(), keys.end());
    cmd.insert(cmd.end(), args.begin(), args.end());
    RedisValue v = command(cmd);
    if (v.is_error_code("NOSCRIPT")) {  // a restarted server: load it again
      sha.clear();
      continue;
    }
    if (v.is_error()) throw RedisError(RedisError::Kind::reply, std::string("script ") + script.name + ": " + v.text);
    return v;
  }
  throw RedisError(RedisError::Kind::protocol, std::string("script ") + script.name + ": NOSCRIPT after SCRIPT LOAD");
}

RedisPool::RedisPool(RedisOptions options, int size) : options_(std::move(options)), size_(std::max(1, size)) {}

RedisPool::~RedisPool() = default;

RedisPool::Lease RedisPool::lease() {
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait(lock, [&] { return !idle_.empty() || made_ < size_; });
  if (!idle_.empty()) {
    auto c = std::move(idle_.back());
    idle_.pop_back();
    return Lease(*this, std::move(c));
  }
  ++made_;
  lock.unlock();
  return Lease(*this, std::make_unique<RedisConnection>(options_));
}

RedisPool::Lease::~Lease() {
  if (!c_) return;
  std::lock_guard<std::mutex> lock(pool_->mu_);
  pool_->idle_.push_back(std::move(c_));
  pool_->cv_.notify_one();
}

}  // namespace clshade::server
