// Supervised worker processes: every parse of untrusted bytes and every render runs in one of them.
// Each worker is this binary started with --worker-fd (fork + exec, so it builds its own renderer and
// OpenCL context), talks over a socketpair, has an address-space limit, and is killed when a call
// runs past its deadline. A crashed, hung or out-of-memory worker fails only its own call and a
// supervisor thread starts a replacement.
#pragma once
#include <atomic>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <sys/types.h>

#include "server/metrics.h"
#include "server/worker/protocol.h"
#include "server/worker/wire.h"

namespace clshade::server {

struct WorkerPoolOptions {
  std::string exe;                 // executable started as `exe --worker-fd 3`
  int count = 1;
  protocol::InitRequest init;      // first message to every worker (backend, limits, store, ...)
  double start_timeout_s = 300;    // start-up incl. kernel build and warm-up
  int max_queue = 2;               // callers that may wait for a free worker (admission)
  double queue_wait_s = 30;        // longest wait for a free worker
  std::uint64_t max_reply_bytes = 4ull << 30;
};

enum class CallError {
  none,         // reply holds the worker's answer (which may itself be an error reply)
  busy,         // queue full or no worker free in time: 503 + Retry-After
  unavailable,  // pool stopping or never started a worker: 503
  timeout,      // the call ran past its deadline; the worker was killed
  crashed,      // the worker died (signal or exit) during the call
  oom,          // the worker ran out of memory and was replaced
  cancelled,    // the caller cancelled; the worker was killed
  protocol,     // malformed or oversized reply; the worker was killed
};
const char* call_error_name(CallError e);

// The answer to one typed call: a reply (ok()), the worker's own error reply (`refused`), or a
// failed call (`error`). Malformed replies never get here as replies: they are CallError::protocol.
template <class Reply>
struct Answer {
  CallError error = CallError::none;
  std::optional<protocol::ErrorReply> refused;
  Reply reply{};
  std::string payload;
  bool ok() const { return error == CallError::none && !refused; }
};

class WorkerPool {
 public:
  WorkerPool(WorkerPoolOptions options, Metrics& metrics);
  ~WorkerPool();
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  void start();     // starts the supervisor, which starts the workers
  void shutdown();  // stops the supervisor and every worker (idempotent)

  // Runs one call on a free worker. `admit`: false for background jobs (they wait without
  // counting against max_queue). `cancelled` is polled while waiting and while the worker runs.
  // A reply that does not decode as Request::Reply (or as an error reply) retires the worker.
  template <class Request>
  Answer<typename Request::Reply> call(const Request& request, std::string payload, double timeout_s, bool admit,
                                       const std::function<bool()>& cancelled = {}) {
    Answer<typename Request::Reply> a;
    protocol::ErrorReply refused;
    const CallError e = call_message(
        protocol::request_message(request, std::move(payload)), timeout_s, admit, cancelled,
        [&](WireMessage& reply, std::string& why) {
          switch (protocol::decode_reply(reply, a.reply, refused, why)) {
            case protocol::ReplyKind::ok: a.payload = std::move(reply.payload); return Verdict::valid;
            case protocol::ReplyKind::refused: a.refused = refused; return refused.restart ? Verdict::restart
                                                                                            : Verdict::valid;
            case protocol::ReplyKind::malformed: break;
          }
          why = std::string("malformed reply to ") + protocol::op_name(Request::op) + ": " + why;
          return Verdict::malformed;
        });
    a.error = e;
    if (e != CallError::none) a.refused.reset();
    return a;
  }

  bool ready() const;               // every initial worker has started once and one is alive
  std::string fatal_error() const;  // set when a worker refused its configuration at start-up
  std::string backend() const;
  std::string device() const;
  int busy() const;
  int alive() const;
  int waiting() const;
  int count() const { return options_.count; }

 private:
  enum class Verdict { valid, restart, malformed };
  using ReplyCheck = std::function<Verdict(WireMessage& reply, std::string& why)>;
  // Sends `request`, reads the reply and lets `check` decode it (before the worker is idle again).
  CallError call_message(const WireMessage& request, double timeout_s, bool admit,
                         const std::function<bool()>& cancelled, const ReplyCheck& check);

  enum class SlotState { empty, starting, idle, busy };
  struct Slot {
    SlotState state = SlotState::empty;
    pid_t pid = -1;
    int fd = -1;
  };

  struct Launch {
    int index = -1;
    pid_t pid = -1;
    int fd = -1;
  };
  void supervise();
  bool launch(Launch& l);              // fork + exec; on the supervisor thread only
  bool finish_start(const Launch& l);  // init message, waits for "ready"; any thread
  void retire(int index, const char* reason);   // kills + reaps; slot becomes empty
  std::string exit_detail(pid_t pid, bool wait_blocking);

  WorkerPoolOptions options_;
  Metrics& metrics_;
  mutable std::mutex mu_;
  std::condition_variable idle_cv_, supervise_cv_;
  std::vector<Slot> slots_;
  int waiting_ = 0;
  int started_once_ = 0;
  bool initial_round_done_ = false;
  bool stopping_ = false;
  std::string fatal_error_, backend_, device_;
  std::thread supervisor_;
};

}  // namespace clshade::server
