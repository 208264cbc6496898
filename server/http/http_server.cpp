// cpp-httplib adapter. Measured pitfalls of 0.11.4 and what this file does about each:
// - set_payload_max_length does not bound chunked or compressed bodies: every body is read through
//   a ContentReader that counts bytes against the route's limit; Content-Encoding is refused (415).
// - a Range header multiplies any response: req.ranges is cleared before routing (Range is ignored).
// - without an exception handler, what() leaks in an EXCEPTION_WHAT header: one is installed.
// - REMOTE_ADDR is a header a client can send: logs use req.remote_addr (the socket peer), and
//   X-Forwarded-For only from a --trusted-proxies peer (the log's "client").
// - the default 8-thread pool starves under slow clients: --http-threads sizes it.
// - std::regex routes on long paths: GET/DELETE are routed in the pre-routing handler by segment
//   comparison; bodies go to literal POST routes; the target length is capped (414).
// - a multipart/form-data body makes ContentReader's plain overload call a null multipart receiver
//   (500, bad_function_call): the Content-Type header is set aside while the raw body is read and
//   put back afterwards; forms are split by server/http/multipart.cpp, never by httplib.
#include "server/http/http_server.h"
#include "server/json_text.h"

#include <atomic>
#include <chrono>
#include <cmath>
#include <iostream>

#include <fcntl.h>
#include <unistd.h>

#include <httplib.h>

namespace clshade::server {
namespace {

using json = nlohmann::json;

struct RequestContext {
  std::chrono::steady_clock::time_point start;
  std::uint64_t id = 0;
  std::uint64_t bytes_in = 0;
};
thread_local RequestContext tl_ctx;
std::atomic<std::uint64_t> g_request_counter{0};

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

const char* status_code_name(int status) {
  switch (status) {
    case 400: return "invalid_request";
    case 404: return "not_found";
    case 405: return "method_not_allowed";
    case 408: return "request_timeout";
    case 411: return "length_required";
    case 413: return "payload_too_large";
    case 414: return "uri_too_long";
    case 415: return "unsupported_media_type";
    case 416: return "range_not_satisfiable";
    case 417: return "expectation_failed";
    case 503: return "unavailable";
    default: return status >= 500 ? "internal_error" : "invalid_request";
  }
}

void write_error(httplib::Response& res, int status, const std::string& code, const std::string& message) {
  res.status = status;
  res.set_content(json_text(json{{"error", code}, {"message", message}}), "application/json");
}

ApiRequest to_api_request(const httplib::Request& req) {
  ApiRequest a;
  a.method = req.method;
  a.path = req.path;
  for (const auto& [k, v] : req.params) a.query.emplace(k, v);
  for (const auto& [k, v] : req.headers) {
    std::string name = lower(k);
    // A repeated Authorization header is kept whole (joined as a list), so the key check sees it
    // and refuses the request instead of trusting whichever copy came last.
    if (name == "authorization" && a.headers.count(name)) a.headers[name] += ", " + v;
    else a.headers[name] = v;
  }
  a.request_id = std::to_string(tl_ctx.id);
  a.peer = req.remote_addr;
  return a;
}

// Images from this size on are handed to httplib as a content provider over the body itself;
// set_content would copy them (a 1080p EXR: 3.3 MB, into fresh pages more often than not). Only
// images: httplib compresses a set_content body of a text or JSON type for a client that asks,
// never a provider's.
constexpr std::size_t kProvidedBody = std::size_t(64) << 10;

void write_api_response(httplib::Response& res, ApiResponse&& r) {
  res.status = r.status;
  for (const auto& [k, v] : r.headers) res.set_header(k.c_str(), v);
  if (!r.file.empty()) {
    const int fd = ::open(r.file.c_str(), O_RDONLY | O_CLOEXEC);
    off_t size = fd >= 0 ? ::lseek(fd, 0, SEEK_END) : -1;
    if (fd < 0 || size < 0) {
      if (fd >= 0) ::close(fd);
      write_error(res, 500, "internal_error", "the stored file could not be read");
      return;
    }
    auto shared_fd = std::make_shared<int>(fd);
    res.set_content_provider(
        static_cast<std::size_t>(size), r.content_type,
        [shared_fd](std::size_t offset, std::size_t length, httplib::DataSink& sink) {
          char buf[1 << 16];
          const std::size_t want = std::min(length, sizeof buf);
          const ssize_t k = ::pread(*shared_fd, buf, want, static_cast<off_t>(offset));
          if (k <= 0) return false;
          sink.write(buf, static_cast<std::size_t>(k));
          return true;
        },
        [shared_fd](bool) { ::close(*shared_fd); });
    return;
  }
  if (r.body.size() >= kProvidedBody && r.content_type.rfind("image/", 0) == 0) {  // from the worker's reply, not copied
    auto body = std::make_shared<std::string>(std::move(r.body));
    res.set_content_provider(body->size(), r.content_type,
                             [body](std::size_t offset, std::size_t length, httplib::DataSink& sink) {
                               return sink.write(body->data() + offset, length);
                             });
    return;
  }
  if (!r.body.empty() || !r.content_type.empty()) res.set_content(r.body, r.content_type);
}

}  // namespace

struct HttpServer::Impl {
  const ServerConfig& config;
  Api& api;
  Metrics& metrics;
  const ProxyTrust proxies;  // the log's "client": the peer, or what a trusted proxy says it is
  httplib::Server svr;

  Impl(const ServerConfig& c, Api& a, Metrics& m)
      : config(c), api(a), metrics(m), proxies(c.trusted_proxies) {
    configure();
  }

  void configure() {
    const std::size_t threads = static_cast<std::size_t>(config.http_threads);
    svr.new_task_queue = [threads] { return new httplib::ThreadPool(threads); };
    svr.set_read_timeout(config.read_timeout_s, 0);
    svr.set_write_timeout(config.write_timeout_s, 0);
    svr.set_keep_alive_timeout(config.keep_alive_s);
    svr.set_keep_alive_max_count(100);
    svr.set_payload_max_length(static_cast<std::size_t>(config.max_body_bytes));
    svr.set_tcp_nodelay(true);

    svr.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
      return pre_route(req, res);
    });
    auto body_route = [this](const httplib::Request& req, httplib::Response& res,
                             const httplib::ContentReader& reader) { with_body(req, res, reader); };
    // Routes with a body are literal patterns; everything else is answered in pre_route.
    for (const Route& r : api_routes()) {
      if (r.body == Route::Body::none) continue;
      const std::string method = r.method;
      if (method == "POST") svr.Post(r.pattern, body_route);
      else if (method == "PUT") svr.Put(r.pattern, body_route);
      else if (method == "PATCH") svr.Patch(r.pattern, body_route);
      else std::cerr << "clshade-server: route " << method << " " << r.pattern << " cannot take a body" << std::endl;
    }

    svr.set_exception_handler([](const httplib::Request& req, httplib::Response& res, std::exception_ptr ep) {
      try {
        if (ep) std::rethrow_exception(ep);
      } catch (const std::exception& e) {
        std::cerr << "clshade-server: unhandled exception in " << req.method << " request: " << e.what() << std::endl;
      } catch (...) {
        std::cerr << "clshade-server: unhandled exception in " << req.method << " request" << std::endl;
      }
      res.headers.erase("EXCEPTION_WHAT");
      write_error(res, 500, "internal_error", "internal error (details are in the server log)");
    });
    // httplib's own errors (malformed request line, URI over 8 KiB, bad Range ...) get a JSON body too.
    svr.set_error_handler(httplib::Server::HandlerWithResponse([](const httplib::Request& req, httplib::Response& res) {
      const_cast<httplib::Request&>(req).ranges.clear();
      if (res.body.empty() && req.method != "HEAD")
        write_error(res, res.status, status_code_name(res.status), "the request could not be handled");
      return httplib::Server::HandlerResponse::Handled;
    }));
    svr.set_logger([this](const httplib::Request& req, const httplib::Response& res) { log(req, res); });
  }

  httplib::Server::HandlerResponse pre_route(const httplib::Request& req, httplib::Response& res) {
    tl_ctx = RequestContext{std::chrono::steady_clock::now(), ++g_request_counter, 0};
    const_cast<httplib::Request&>(req).ranges.clear();  // Range is not supported: full responses only
    res.set_header("X-Request-Id", std::to_string(tl_ctx.id));
    if (req.target.size() > static_cast<std::size_t>(config.max_path_bytes)) {
      write_error(res, 414, "uri_too_long",
                  "the request target is longer than " + std::to_string(config.max_path_bytes) + " bytes");
      return httplib::Server::HandlerResponse::Handled;
    }
    const RouteMatch m = match_route(req.method, req.path);
    if (m.route && m.route->body != Route::Body::none) return httplib::Server::HandlerResponse::Unhandled;
    // Everything without a request body (and every 404/405) is answered here.
    write_api_response(res, api.handle(to_api_request(req)));
    return httplib::Server::HandlerResponse::Handled;
  }

  void with_body(const httplib::Request& req, httplib::Response& res, const httplib::ContentReader& reader) {
    const RouteMatch m = match_route(req.method, req.path);
    if (!m.route) return write_error(res, 404, "not_found", "no such route");
    // Drake's protocol (POST /render) answers errors in plain text; every other route in JSON.
    const bool text_errors = m.route->body == Route::Body::form;
    auto answer_error = [&](httplib::Response& out, int status, const std::string& code, const std::string& message) {
      if (!text_errors) return clshade::server::write_error(out, status, code, message);
      out.status = status;
      out.set_content(message + "\n", "text/plain; charset=utf-8");
    };
    const std::uint64_t limit = api.body_limit(*m.route);
    const std::string encoding = lower(req.get_header_value("Content-Encoding"));
    const std::string transfer = lower(req.get_header_value("Transfer-Encoding"));
    const bool chunked = transfer == "chunked";
    const bool has_length = req.has_header("Content-Length");
    std::uint64_t length = 0;
    if (has_length) {
      const std::string v = req.get_header_value("Content-Length");
      if (v.empty() || v.size() > 19 || v.find_first_not_of("0123456789") != std::string::npos)
        return answer_error(res, 400, "invalid_request", "malformed Content-Length");
      length = std::stoull(v);
    }
    auto drain_small = [&] {  // keeps the connection usable after an early answer
      if (has_length && !chunked && length <= (64u << 10)) reader([](const char*, std::size_t) { return true; });
    };
    // Who calls is settled from the headers, before the body is read (a small one is drained so
    // the connection stays usable; a large one closes it).
    ApiRequest a = to_api_request(req);
    if (auto denied = api.authenticate(a, *m.route)) {
      drain_small();
      return write_api_response(res, std::move(*denied));
    }
    if (!encoding.empty() && encoding != "identity") {
      drain_small();
      return answer_error(res, 415, "unsupported_content_encoding",
                         "Content-Encoding is not accepted: send the body uncompressed");
    }
    if (!transfer.empty() && !chunked)
      return answer_error(res, 400, "invalid_request", "only Transfer-Encoding: chunked is supported");
    if (chunked && has_length)
      return answer_error(res, 400, "invalid_request", "Content-Length and Transfer-Encoding are exclusive");
    if (!chunked && !has_length)
      return answer_error(res, 411, "length_required", "send Content-Length or Transfer-Encoding: chunked");
    const std::string over = "the body is larger than " + std::to_string(limit) + " bytes";
    if (has_length && length > limit) return answer_error(res, 413, "payload_too_large", over);

    std::string body;
    if (has_length) body.reserve(static_cast<std::size_t>(length));
    bool too_large = false;
    auto& headers = const_cast<httplib::Request&>(req).headers;
    std::string form_type;  // a multipart/form-data Content-Type, set aside while reading
    if (const auto it = headers.find("Content-Type");
        it != headers.end() && lower(it->second).rfind("multipart/form-data", 0) == 0) {
      form_type = it->second;
      headers.erase(it);
    }
    const bool ok = reader([&](const char* data, std::size_t n) {
      tl_ctx.bytes_in += n;
      if (body.size() + n > limit) {
        too_large = true;
        return false;
      }
      body.append(data, n);
      return true;
    });
    if (!form_type.empty()) headers.emplace("Content-Type", form_type);
    if (too_large) return answer_error(res, 413, "payload_too_large", over);
    if (!ok) return answer_error(res, 400, "invalid_request", "the request body could not be read");
    a.body = std::move(body);
    write_api_response(res, api.handle(a));
  }

  void log(const httplib::Request& req, const httplib::Response& res) {
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - tl_ctx.start).count();
    const RouteMatch m = match_route(req.method, req.path);
    const std::string route = m.route ? m.route->pattern : "other";
    metrics.count_request(route, req.method, res.status, seconds);
    if (!config.log_requests) return;
    std::uint64_t bytes_out = res.body.size();
    if (bytes_out == 0 && res.has_header("Content-Length")) {
      const std::string v = res.get_header_value("Content-Length");
      if (!v.empty() && v.find_first_not_of("0123456789") == std::string::npos) bytes_out = std::stoull(v);
    }
    const json line = {{"id", tl_ctx.id},
                       {"remote", req.remote_addr},
                       {"client", proxies.client_address(req.remote_addr, req.get_header_value("X-Forwarded-For"))},
                       {"method", req.method},
                       {"route", route},
                       {"status", res.status},
                       {"bytes_in", tl_ctx.bytes_in},
                       {"bytes_out", bytes_out},
                       {"ms", std::round(seconds * 1e6) / 1e3}};
    std::cerr << json_text(line) + "\n" << std::flush;
  }
};

HttpServer::HttpServer(const ServerConfig& config, Api& api, Metrics& metrics)
    : impl_(std::make_unique<Impl>(config, api, metrics)) {}

HttpServer::~HttpServer() = default;

int HttpServer::bind() {
  const std::string host = impl_->config.host();
  const int port = impl_->config.port();
  if (port == 0) return impl_->svr.bind_to_any_port(host);
  return impl_->svr.bind_to_port(host, port) ? port : -1;
}

void HttpServer::run() { impl_->svr.listen_after_bind(); }

void HttpServer::stop() { impl_->svr.stop(); }

}  // namespace clshade::server
