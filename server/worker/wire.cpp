// Framing: magic "CLW1", u32 header length, u64 payload length (host order: both ends are the same
// binary on the same machine), then the header JSON and the payload. poll() bounds every wait.
#include "server/worker/wire.h"
#include "server/json_text.h"

#include <algorithm>
#include <cerrno>
#include <cstring>

#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

namespace clshade::server {
namespace {

constexpr std::uint32_t kMagic = 0x31574c43;  // "CLW1"

struct Prefix {
  std::uint32_t magic;
  std::uint32_t header_len;
  std::uint64_t payload_len;
};

// Waits until fd is readable/writable; ok, timeout or cancelled.
WireStatus wait_fd(int fd, short events, Clock::time_point deadline, const std::function<bool()>& cancelled) {
  for (;;) {
    if (cancelled && cancelled()) return WireStatus::cancelled;
    int ms = 50;
    if (deadline != Clock::time_point::max()) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
      if (left <= 0) return WireStatus::timeout;
      ms = static_cast<int>(std::min<long long>(left, 50));
    }
    pollfd p{fd, events, 0};
    const int r = ::poll(&p, 1, ms);
    if (r < 0) {
      if (errno == EINTR) continue;
      return WireStatus::error;
    }
    if (r > 0) return WireStatus::ok;  // also on POLLHUP/POLLERR: the read/write reports it
  }
}

WireStatus write_all(int fd, const char* p, std::size_t n, Clock::time_point deadline,
                     const std::function<bool()>& cancelled) {
  while (n > 0) {
    const WireStatus w = wait_fd(fd, POLLOUT, deadline, cancelled);
    if (w != WireStatus::ok) return w;
    const ssize_t k = ::send(fd, p, n, MSG_NOSIGNAL | MSG_DONTWAIT);
    if (k < 0) {
      if (errno == EINTR || errno == EAGAIN || errno == EWOULDBLOCK) continue;
      return WireStatus::error;
    }
    p += k;
    n -= static_cast<std::size_t>(k);
  }
  return WireStatus::ok;
}

WireStatus read_all(int fd, char* p, std::size_t n, Clock::time_point deadline,
                    const std::function<bool()>& cancelled, bool at_start) {
  bool first = at_start;
  while (n > 0) {
    const WireStatus w = wait_fd(fd, POLLIN, deadline, cancelled);
    if (w != WireStatus::ok) return w;
    const ssize_t k = ::recv(fd, p, n, MSG_DONTWAIT);
    if (k < 0) {
      if (errno == EINTR || errno == EAGAIN || errno == EWOULDBLOCK) continue;
      return WireStatus::error;
    }
    if (k == 0) return first ? WireStatus::eof : WireStatus::error;
    first = false;
    p += k;
    n -= static_cast<std::size_t>(k);
  }
  return WireStatus::ok;
}

}  // namespace

const char* wire_status_name(WireStatus s) {
  switch (s) {
    case WireStatus::ok: return "ok";
    case WireStatus::eof: return "eof";
    case WireStatus::timeout: return "timeout";
    case WireStatus::cancelled: return "cancelled";
    case WireStatus::error: return "error";
    case WireStatus::too_large: return "too_large";
    case WireStatus::malformed: return "malformed";
  }
  return "?";
}

WireStatus write_message(int fd, const WireMessage& m, Clock::time_point deadline,
                         const std::function<bool()>& cancelled) {
  const std::string header = json_text(m.header);
  if (header.size() > kMaxWireHeader) return WireStatus::too_large;
  Prefix pre{kMagic, static_cast<std::uint32_t>(header.size()), m.payload.size()};
  WireStatus s = write_all(fd, reinterpret_cast<const char*>(&pre), sizeof pre, deadline, cancelled);
  if (s == WireStatus::ok) s = write_all(fd, header.data(), header.size(), deadline, cancelled);
  if (s == WireStatus::ok) s = write_all(fd, m.payload.data(), m.payload.size(), deadline, cancelled);
  return s;
}

WireStatus read_message(int fd, WireMessage& m, std::uint64_t max_payload, Clock::time_point deadline,
                        const std::function<bool()>& cancelled) {
  Prefix pre{};
  WireStatus s = read_all(fd, reinterpret_cast<char*>(&pre), sizeof pre, deadline, cancelled, true);
  if (s != WireStatus::ok) return s;
  if (pre.magic != kMagic) return WireStatus::error;
  if (pre.header_len > kMaxWireHeader || pre.payload_len > max_payload) return WireStatus::too_large;
  std::string header(pre.header_len, '\0');
  s = read_all(fd, header.data(), header.size(), deadline, cancelled, false);
  if (s != WireStatus::ok) return s;
  m.payload.assign(static_cast<std::size_t>(pre.payload_len), '\0');
  s = read_all(fd, m.payload.data(), m.payload.size(), deadline, cancelled, false);
  if (s != WireStatus::ok) return s;
  m.header = nlohmann::json::parse(header, nullptr, false);
  if (m.header.is_discarded() || !m.header.is_object()) return WireStatus::malformed;
  return WireStatus::ok;
}

}  // namespace clshade::server
