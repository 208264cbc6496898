// The Redis client of clshade (the only code that talks to hiredis, in redis.cpp): the queue URL,
// replies copied into checked values, one connection with timeouts, reconnect and backoff, Lua
// scripts by SHA with a reload on NOSCRIPT, and a small pool of connections for request threads.
#pragma once
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

struct redisContext;

namespace clshade::server {

// redis://HOST:PORT[/DB]. No credentials in the URL (they would end up on command lines and in
// logs): the password comes from CLSHADE_QUEUE_PASSWORD or --queue-password-file.
struct RedisEndpoint {
  std::string host;
  int port = 6379;
  int db = 0;
  std::string str() const;  // redis://HOST:PORT/DB, for logs and /readyz
};
// Throws std::invalid_argument naming what is wrong.
RedisEndpoint parse_redis_url(const std::string& url);

struct RedisOptions {
  RedisEndpoint endpoint;
  std::string username;  // ACL user (empty: the default user)
  std::string password;  // empty: no AUTH
  double connect_timeout_s = 2;
  double command_timeout_s = 5;
  double backoff_min_s = 0.1;  // first wait after a failed connect; doubles up to backoff_max_s
  double backoff_max_s = 5;
};

// What went wrong with a command. `io`: no connection or it broke (the connection is dropped and
// redialled after the backoff); `reply`: the server answered an error; `protocol`: the reply had
// a type or size this client did not expect (a bug or a foreign server; the connection is dropped).
class RedisError : public std::runtime_error {
 public:
  enum class Kind { io, reply, protocol };
  RedisError(Kind kind, const std::string& what) : std::runtime_error(what), kind_(kind) {}
  Kind kind() const { return kind_; }

 private:
  Kind kind_;
};

// One reply, copied out of hiredis at once (so no hiredis type escapes redis.cpp). The accessors
// check the type (and sizes) and throw RedisError{protocol} naming `what` otherwise.
struct RedisValue {
  enum class Type { nil, string, status, integer, error, array };
  Type type = Type::nil;
  std::string text;  // string, status, error
  long long integer = 0;
  std::vector<RedisValue> items;

  bool is_nil() const { return type == Type::nil; }
  bool is_error() const { return type == Type::error; }
  // Error replies start with a code word ("NOSCRIPT No matching script..."): true when it is `code`.
  bool is_error_code(std::string_view code) const;
  const std::string& string(const char* what) const;      // bulk string only
  const std::string& status(const char* what) const;      // status ("OK", "PONG") only
  long long as_integer(const char* what) const;           // integer only
  // An array of [min, max] elements.
  const std::vector<RedisValue>& array(const char* what, std::size_t min, std::size_t max) const;
  std::string describe() const;  // "array(3)", "error: ..."; for error messages
};

// A Lua script run with EVALSHA; loaded (SCRIPT LOAD) on first use and again after NOSCRIPT
// (a restarted Redis forgets loaded scripts).
struct RedisScript {
  const char* name;
  const char* body;
};

// One connection. Not thread-safe: one user at a time (RedisPool hands them out). Every command
// connects first when needed; while the server is unreachable, commands fail at once with `io`
// until the backoff has passed, so callers never stall on a dead server longer than one timeout.
class RedisConnection {
 public:
  explicit RedisConnection(RedisOptions options);
  ~RedisConnection();
  RedisConnection(const RedisConnection&) = delete;
  RedisConnection& operator=(const RedisConnection&) = delete;

  // One command, binary-safe arguments. Error replies are returned (is_error()), not thrown.
  RedisValue command(const std::vector<std::string>& args);
  // command() that throws RedisError{reply} on an error reply, naming the command.
  RedisValue checked(const std::vector<std::string>& args);
  // Several commands in one round trip; one reply each, in order.
  std::vector<RedisValue> pipeline(const std::vector<std::vector<std::string>>& commands);
  // EVALSHA script KEYS... ARGV...; an error reply is thrown as RedisError{reply}.
  RedisValue eval(const RedisScript& script, const std::vector<std::string>& keys,
                  const std::vector<std::string>& args);

  // Timeout of the next commands (a blocking XREADGROUP needs more than its BLOCK time).
  void set_command_timeout(double seconds);
  bool connected() const { return ctx_ != nullptr; }
  // Connects now unless connected or inside the backoff; false with last_error() when it fails.
  bool ensure_connected();
  std::string last_error() const { return last_error_; }
  std::uint64_t reconnects() const { return reconnects_; }  // successful connects after the first
  const RedisOptions& options() const { return options_; }

 private:
  void connect_or_throw();
  void drop(const std::string& why);  // closes the connection, starts the backoff
  RedisValue read_reply();

  RedisOptions options_;
  redisContext* ctx_ = nullptr;
  double command_timeout_s_;
  std::chrono::steady_clock::time_point next_attempt_{};
  double backoff_s_ = 0;
  std::string last_error_;
  std::uint64_t connects_ = 0, reconnects_ = 0;
  std::vector<std::pair<const RedisScript*, std::string>> shas_;  // script -> loaded SHA
};

// Connections for request threads: at most `size`, made on first use; lease() waits while all are
// out. A Lease returns its connection on destruction.
class RedisPool {
 public:
  RedisPool(RedisOptions options, int size);
  ~RedisPool();

  class Lease {
   public:
    Lease(RedisPool& pool, std::unique_ptr<RedisConnection> c) : pool_(&pool), c_(std::move(c)) {}
    Lease(Lease&& o) noexcept : pool_(o.pool_), c_(std::move(o.c_)) {}
    Lease& operator=(Lease&&) = delete;
    ~Lease();
    RedisConnection* operator->() { return c_.get(); }
    RedisConnection& operator*() { return *c_; }

   private:
    RedisPool* pool_;
    std::unique_ptr<RedisConnection> c_;
  };
  Lease lease();
  const RedisOptions& options() const { return options_; }

 private:
  RedisOptions options_;
  int size_;
  int made_ = 0;
  std::mutex mu_;
  std::condition_variable cv_;
  std::vector<std::unique_ptr<RedisConnection>> idle_;
};

}  // namespace clshade::server
