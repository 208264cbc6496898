// JSON text for everything the server writes (HTTP bodies, worker replies, logs, job and store
// records): one serializer that cannot throw. Strings may hold request bytes that are not UTF-8;
// nlohmann's plain dump() throws type_error 316 on them, this writes U+FFFD instead.
#pragma once
#include <string>

#include <nlohmann/json.hpp>

namespace clshade::server {

inline std::string json_text(const nlohmann::json& j) {
  return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

}  // namespace clshade::server
