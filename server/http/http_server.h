// The HTTP front of the API: cpp-httplib 0.11.4 configured for untrusted clients (see http_server.cpp).
// The only server header that stands for httplib; the library itself stays in http_server.cpp.
#pragma once
#include <memory>

#include "server/http/api.h"
#include "server/config.h"
#include "server/metrics.h"

namespace clshade::server {

class HttpServer {
 public:
  HttpServer(const ServerConfig& config, Api& api, Metrics& metrics);
  ~HttpServer();
  int bind();   // binds --listen; returns the port (the chosen one for port 0), -1 on failure
  void run();   // serves until stop()
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace clshade::server
