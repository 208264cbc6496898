// WorkerPool: fork + exec of workers on the supervisor thread only (PR_SET_PDEATHSIG follows the
// forking thread), a slot table under one mutex, and per-call deadlines enforced by poll + SIGKILL.
#include "server/worker/worker_pool.h"

#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <iostream>

#include <fcntl.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <unistd.h>

namespace clshade::server {
namespace {

void log_line(const std::string& s) { std::cerr << "clshade-server: " << s << std::endl; }

std::chrono::steady_clock::time_point deadline_after(double seconds) {
  return Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
}

}  // namespace

const char* call_error_name(CallError e) {
  switch (e) {
    case CallError::none: return "none";
    case CallError::busy: return "busy";
    case CallError::unavailable: return "unavailable";
    case CallError::timeout: return "timeout";
    case CallError::crashed: return "crashed";
    case CallError::oom: return "oom";
    case CallError::cancelled: return "cancelled";
    case CallError::protocol: return "protocol";
  }
  return "?";
}

WorkerPool::WorkerPool(WorkerPoolOptions options, Metrics& metrics)
    : options_(std::move(options)), metrics_(metrics), slots_(static_cast<std::size_t>(options_.count)) {}

WorkerPool::~WorkerPool() { shutdown(); }

void WorkerPool::start() { supervisor_ = std::thread([this] { supervise(); }); }

void WorkerPool::supervise() {
  std::unique_lock<std::mutex> lock(mu_);
  while (!stopping_) {
    std::vector<int> empty;
    for (std::size_t i = 0; i < slots_.size(); ++i)
      if (slots_[i].state == SlotState::empty) empty.push_back(static_cast<int>(i));
    if (empty.empty() || !fatal_error_.empty()) {
      supervise_cv_.wait_for(lock, std::chrono::seconds(1));
      continue;
    }
    for (int i : empty) slots_[static_cast<std::size_t>(i)].state = SlotState::starting;
    lock.unlock();
    // Workers are forked here, on this long-lived thread (PR_SET_PDEATHSIG follows the forking
    // thread); their start-ups (kernel builds, warm-up) then run in parallel.
    std::vector<Launch> launched;
    for (int i : empty) {
      Launch l;
      l.index = i;
      if (launch(l)) launched.push_back(l);
    }
    std::vector<std::thread> waiters;
    std::vector<char> ok(launched.size(), 0);
    for (std::size_t k = 0; k < launched.size(); ++k)
      waiters.emplace_back([this, &launched, &ok, k] { ok[k] = finish_start(launched[k]) ? 1 : 0; });
    for (auto& t : waiters) t.join();
    lock.lock();
    bool any_failed = launched.size() != empty.size();
    for (int i : empty) {
      if (slots_[static_cast<std::size_t>(i)].state == SlotState::starting) {
        slots_[static_cast<std::size_t>(i)].state = SlotState::empty;
        any_failed = true;
      }
    }
    if (any_failed) supervise_cv_.wait_for(lock, std::chrono::seconds(1));  // back off before the next try
  }
}

bool WorkerPool::launch(Launch& l) {
  int sv[2];
  if (::socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0) {
    log_line(std::string("socketpair failed: ") + std::strerror(errno));
    return false;
  }
  // Socket buffers of 4 MiB (the default 208 KiB made a 1080p EXR reply of 3.3 MB cross in ~16
  // rounds, each waking the other process: 3-8 ms). Capped by net.core.wmem_max; failure is harmless.
  for (int fd : sv) {
    const int bytes = 4 << 20;
    ::setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &bytes, sizeof bytes);
    ::setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &bytes, sizeof bytes);
  }
  // Everything the child needs is prepared before fork: after it, only async-signal-safe calls.
  const std::string exe = options_.exe;
  std::vector<std::string> arg_storage{exe, "--worker-fd", "3"};
  std::vector<char*> argv;
  for (auto& a : arg_storage) argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t parent = ::getpid();

  const pid_t pid = ::fork();
  if (pid < 0) {
    log_line(std::string("fork failed: ") + std::strerror(errno));
    ::close(sv[0]);
    ::close(sv[1]);
    return false;
  }
  if (pid == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(126);
    sigset_t none;
    sigemptyset(&none);
    ::sigprocmask(SIG_SETMASK, &none, nullptr);
    ::signal(SIGPIPE, SIG_DFL);
    if (sv[1] == 3) {
      ::fcntl(3, F_SETFD, 0);
    } else if (::dup2(sv[1], 3) < 0) {
      ::_exit(125);
    }
#ifdef SYS_close_range
    ::syscall(SYS_close_range, 4u, ~0u, 0u);
#else
    for (int fd = 4; fd < 4096; ++fd) ::close(fd);
#endif
    ::execv(exe.c_str(), argv.data());
    ::_exit(127);
  }
  ::close(sv[1]);
  l.pid = pid;
  l.fd = sv[0];
  return true;
}

bool WorkerPool::finish_start(const Launch& l) {
  auto fail = [&](const std::string& why) {
    ::kill(l.pid, SIGKILL);
    int status = 0;
    ::waitpid(l.pid, &status, 0);
    ::close(l.fd);
    log_line("worker " + std::to_string(l.index) + " failed to start: " + why);
    return false;
  };
  const auto deadline = deadline_after(options_.start_timeout_s);
  WireStatus st = write_message(l.fd, protocol::request_message(options_.init), deadline);
  WireMessage message;
  if (st == WireStatus::ok) st = read_message(l.fd, message, 1 << 20, deadline);
  if (st != WireStatus::ok) return fail(std::string("no ready message (") + wire_status_name(st) + ")");
  protocol::InitReply ready;
  protocol::ErrorReply refused;
  std::string why;
  switch (protocol::decode_reply(message, ready, refused, why)) {
    case protocol::ReplyKind::ok: break;
    case protocol::ReplyKind::refused: {
      std::lock_guard<std::mutex> lock(mu_);
      fatal_error_ = refused.message;
    }
      return fail(refused.message);
    case protocol::ReplyKind::malformed: return fail("malformed ready message: " + why);
  }
  std::lock_guard<std::mutex> lock(mu_);
  Slot& s = slots_[static_cast<std::size_t>(l.index)];
  s.pid = l.pid;
  s.fd = l.fd;
  s.state = SlotState::idle;
  backend_ = ready.backend;
  device_ = ready.device;
  ++started_once_;
  idle_cv_.notify_all();
  return true;
}

std::string WorkerPool::exit_detail(pid_t pid, bool wait_blocking) {
  int status = 0;
  pid_t r = 0;
  for (int i = 0; i < 50 && r == 0; ++i) {  // a dying worker is usually reaped within a few ms
    r = ::waitpid(pid, &status, WNOHANG);
    if (r == 0) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (r == 0 && wait_blocking) {
    ::kill(pid, SIGKILL);
    r = ::waitpid(pid, &status, 0);
    if (r == pid) return "closed its socket and was killed";
  }
  if (r != pid) return "not reaped";
  if (WIFSIGNALED(status)) return "killed by signal " + std::to_string(WTERMSIG(status));
  if (WIFEXITED(status)) return "exited with status " + std::to_string(WEXITSTATUS(status));
  return "ended";
}

void WorkerPool::retire(int index, const char* reason) {
  pid_t pid;
  int fd;
  {
    std::lock_guard<std::mutex> lock(mu_);
    Slot& s = slots_[static_cast<std::size_t>(index)];
    pid = s.pid;
    fd = s.fd;
  }
  if (pid > 0) {
    ::kill(pid, SIGKILL);
    int status = 0;
    ::waitpid(pid, &status, 0);  // ECHILD if already reaped: fine
  }
  if (fd >= 0) ::close(fd);
  metrics_.count_worker_restart(reason);
  std::lock_guard<std::mutex> lock(mu_);
  Slot& s = slots_[static_cast<std::size_t>(index)];
  s = Slot{};
  supervise_cv_.notify_all();
}

CallError WorkerPool::call_message(const WireMessage& request, double timeout_s, bool admit,
                                   const std::function<bool()>& cancelled, const ReplyCheck& check) {
  struct {
    CallError error = CallError::none;
    WireMessage reply;
    std::string detail;  // for logs only (e.g. "signal 11"), never for clients
  } result;
  int index = -1;
  {
    std::unique_lock<std::mutex> lock(mu_);
    auto find_idle = [&] {
      for (std::size_t i = 0; i < slots_.size(); ++i)
        if (slots_[i].state == SlotState::idle) return static_cast<int>(i);
      return -1;
    };
    if (stopping_) return CallError::unavailable;
    index = find_idle();
    if (index < 0) {
      if (admit && waiting_ >= options_.max_queue) return CallError::busy;
      ++waiting_;
      const auto queue_deadline = deadline_after(options_.queue_wait_s);
      while (index < 0) {
        idle_cv_.wait_for(lock, std::chrono::milliseconds(100));
        if (stopping_) {
          result.error = CallError::unavailable;
        } else if (cancelled && cancelled()) {
          result.error = CallError::cancelled;
        } else {
          index = find_idle();
          if (index < 0 && admit && Clock::now() >= queue_deadline) result.error = CallError::busy;
        }
        if (result.error != CallError::none) break;
      }
      --waiting_;
      if (result.error != CallError::none) return result.error;
    }
    slots_[static_cast<std::size_t>(index)].state = SlotState::busy;
  }
  const int fd = slots_[static_cast<std::size_t>(index)].fd;
  const pid_t pid = slots_[static_cast<std::size_t>(index)].pid;
  const auto deadline = deadline_after(timeout_s);
  WireStatus st = write_message(fd, request, deadline, cancelled);
  if (st == WireStatus::ok) st = read_message(fd, result.reply, options_.max_reply_bytes, deadline, cancelled);

  if (st == WireStatus::ok) {
    const Verdict v = check(result.reply, result.detail);
    if (v == Verdict::restart) {  // the worker asks to be replaced (out of memory)
      retire(index, "oom");
      return CallError::oom;
    }
    if (v == Verdict::valid) {
      std::lock_guard<std::mutex> lock(mu_);
      slots_[static_cast<std::size_t>(index)].state = SlotState::idle;
      idle_cv_.notify_one();
      return CallError::none;
    }
    result.error = CallError::protocol;  // `check` wrote what is wrong into result.detail
    retire(index, "protocol");
  }
  switch (st) {
    case WireStatus::ok: break;  // a malformed reply, handled above
    case WireStatus::timeout:
      result.error = CallError::timeout;
      result.detail = "ran past " + std::to_string(timeout_s) + " s";
      retire(index, "timeout");
      break;
    case WireStatus::cancelled:
      result.error = CallError::cancelled;
      retire(index, "cancelled");
      break;
    case WireStatus::too_large:
    case WireStatus::malformed:
      result.error = CallError::protocol;
      result.detail = st == WireStatus::too_large ? "oversized reply" : "reply header is not a JSON object";
      retire(index, "protocol");
      break;
    default:
      result.error = CallError::crashed;
      result.detail = exit_detail(pid, true);
      retire(index, "crash");
      break;
  }
  log_line("worker pid " + std::to_string(pid) + " " + call_error_name(result.error) + ": " + result.detail);
  return result.error;
}

void WorkerPool::shutdown() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopping_ && !supervisor_.joinable()) return;
    stopping_ = true;
    supervise_cv_.notify_all();
    idle_cv_.notify_all();
  }
  if (supervisor_.joinable()) supervisor_.join();
  std::vector<Slot> slots;
  {
    std::lock_guard<std::mutex> lock(mu_);
    slots = slots_;
    for (Slot& s : slots_)
      if (s.state == SlotState::idle) s = Slot{};
  }
  for (const Slot& s : slots) {
    if (s.pid <= 0) continue;
    if (s.state == SlotState::idle) {
      ::close(s.fd);  // the worker reads EOF and exits
      int status = 0;
      pid_t r = 0;
      for (int i = 0; i < 100 && r == 0; ++i) {
        r = ::waitpid(s.pid, &status, WNOHANG);
        if (r == 0) std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
      if (r == 0) {
        ::kill(s.pid, SIGKILL);
        ::waitpid(s.pid, &status, 0);
      }
    } else {
      ::kill(s.pid, SIGKILL);  // its caller sees EOF and retires the slot
    }
  }
}

bool WorkerPool::ready() const {
  std::lock_guard<std::mutex> lock(mu_);
  if (stopping_ || started_once_ < options_.count) return false;
  for (const Slot& s : slots_)
    if (s.state == SlotState::idle || s.state == SlotState::busy) return true;
  return false;
}

std::string WorkerPool::fatal_error() const {
  std::lock_guard<std::mutex> lock(mu_);
  return fatal_error_;
}
std::string WorkerPool::backend() const {
  std::lock_guard<std::mutex> lock(mu_);
  return backend_;
}
std::string WorkerPool::device() const {
  std::lock_guard<std::mutex> lock(mu_);
  return device_;
}
int WorkerPool::busy() const {
  std::lock_guard<std::mutex> lock(mu_);
  int n = 0;
  for (const Slot& s : slots_) n += s.state == SlotState::busy;
  return n;
}
int WorkerPool::alive() const {
  std::lock_guard<std::mutex> lock(mu_);
  int n = 0;
  for (const Slot& s : slots_) n += (s.state == SlotState::busy || s.state == SlotState::idle);
  return n;
}
int WorkerPool::waiting() const {
  std::lock_guard<std::mutex> lock(mu_);
  return waiting_;
}

}  // namespace clshade::server
