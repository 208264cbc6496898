// A real redis-server for tests: started on a free loopback port in its own temp folder with AOF on
// (appendfsync always, as the shipped configs set it), killed with the test process (PDEATHSIG).
// stop(), kill9() and start() again on the same folder model a restart on the same data.
#pragma once
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <netinet/in.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include "server/queue/redis.h"

namespace clshade::test {

inline std::string find_redis_server() {
  if (const char* e = std::getenv("CLSHADE_REDIS_SERVER")) return e;
  for (const char* p : {"/usr/bin/redis-server", "/usr/local/bin/redis-server"})
    if (::access(p, X_OK) == 0) return p;
  return "";
}

// A port that was free on 127.0.0.1 a moment ago (the kernel's pick).
inline int free_loopback_port() {
  const int s = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof a;
  int port = 0;
  if (::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 &&
      ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &len) == 0)
    port = ntohs(a.sin_port);
  ::close(s);
  return port;
}

class RedisServerProcess {
 public:
  explicit RedisServerProcess(std::string dir, std::vector<std::string> extra = {})
      : dir_(std::move(dir)), extra_(std::move(extra)) {
    std::filesystem::create_directories(dir_);
  }
  ~RedisServerProcess() { kill9(); }

  // Starts (or restarts, on the same folder and port) and waits until it answers PING.
  bool start() {
    const std::string exe = find_redis_server();
    if (exe.empty()) return false;
    for (int attempt = 0; attempt < 5; ++attempt) {
      if (port_ == 0 || attempt > 0) port_ = free_loopback_port();
      std::vector<std::string> args{exe, "--port", std::to_string(port_), "--bind", "127.0.0.1", "--dir", dir_,
                                    "--appendonly", "yes", "--appendfsync", "always", "--save", "",
                                    "--daemonize", "no", "--logfile", dir_ + "/redis.log"};
      args.insert(args.end(), extra_.begin(), extra_.end());
      pid_ = ::fork();
      if (pid_ == 0) {
        ::prctl(PR_SET_PDEATHSIG, SIGKILL);
        std::vector<char*> argv;
        for (auto& a : args) argv.push_back(a.data());
        argv.push_back(nullptr);
        ::execv(argv[0], argv.data());
        ::_exit(127);
      }
      if (wait_ready()) return true;
      kill9();
      if (keep_port_) break;  // a restart must come back on the same port
    }
    return false;
  }
  void kill9() { signal_and_reap(SIGKILL); }
  void stop() { signal_and_reap(SIGTERM); }
  // Later start()s reuse the port (clients keep their URL across a restart).
  void keep_port() { keep_port_ = true; }
  int port() const { return port_; }
  std::string url() const { return "redis://127.0.0.1:" + std::to_string(port_); }
  const std::string& dir() const { return dir_; }
  server::RedisOptions options() const {
    server::RedisOptions o;
    o.endpoint = server::parse_redis_url(url());
    o.backoff_min_s = 0.05;
    o.backoff_max_s = 0.5;
    return o;
  }

 private:
  bool wait_ready() {
    server::RedisOptions o = options();
    for (const auto& a : extra_)
      if (&a != &extra_.back() && a == "--requirepass") o.password = *(&a + 1);
    server::RedisConnection c(o);
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(15);
    while (std::chrono::steady_clock::now() < end) {
      int status = 0;
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return false;  // exited (port taken?)
      }
      try {
        if (c.command({"PING"}).text == "PONG") return true;
      } catch (const server::RedisError&) {
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  }
  void signal_and_reap(int sig) {
    if (pid_ <= 0) return;
    ::kill(pid_, sig);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
  }

  std::string dir_;
  std::vector<std::string> extra_;
  pid_t pid_ = -1;
  int port_ = 0;
  bool keep_port_ = false;
};

}  // namespace clshade::test
