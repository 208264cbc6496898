// The parent <-> worker protocol: length-prefixed messages on a Unix socket, a JSON header and a
// binary payload each. Reads and writes take a deadline and a cancel check (the parent never blocks
// on a hung worker); sizes are bounded before anything is allocated.
#pragma once
#include <chrono>
#include <cstdint>
#include <functional>
#include <string>

#include <nlohmann/json.hpp>

namespace clshade::server {

struct WireMessage {
  nlohmann::json header = nlohmann::json::object();
  std::string payload;
};

// malformed: the framing was intact but the header is not a JSON object.
enum class WireStatus { ok, eof, timeout, cancelled, error, too_large, malformed };
const char* wire_status_name(WireStatus s);

using Clock = std::chrono::steady_clock;
constexpr std::uint64_t kMaxWireHeader = 1u << 20;  // JSON header bytes

// write_message sends the header as json_text (server/json_text.h), so no reply can fail to encode.
// time_point::max() waits forever; `cancelled` (optional) is polled every 50 ms.
WireStatus write_message(int fd, const WireMessage& m, Clock::time_point deadline,
                         const std::function<bool()>& cancelled = {});
WireStatus read_message(int fd, WireMessage& m, std::uint64_t max_payload, Clock::time_point deadline,
                        const std::function<bool()>& cancelled = {});

}  // namespace clshade::server
