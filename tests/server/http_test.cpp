// API tests over real HTTP on loopback: clshade-server runs as a child process (port 0, its own store,
// --test-hooks) and is stopped by a scope guard. Covers every route and error class, batch jobs,
// restarts with jobs on disk, crashed/hung/killed workers, admission, relighting, bad inputs, the
// cpp-httplib 0.11.4 pitfalls (chunked/gzip bodies, Range, exception text, REMOTE_ADDR) and the CLI.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <algorithm>
#include <set>
#include <sstream>
#include <limits>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>
#include <zlib.h>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "render/image/exr.h"
#include "render/image/preview.h"
#include "render/mesh/mesh.h"
#include "render/renderer.h"
#include "render/scene/scene_json.h"
#include "tests/scene/gltf_builder.h"
#include "server/http/api.h"
#include "server/config.h"
#include "server/store/sha256.h"

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace clshade;
using namespace clshade::server;

#ifndef CLSHADE_SERVER_EXE
#error "CLSHADE_SERVER_EXE must name the clshade-server binary"
#endif
#if defined(__SANITIZE_ADDRESS__)
#define HTTP_TEST_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define HTTP_TEST_ASAN 1
#endif
#endif

namespace {

std::string test_out_dir() {
  const char* env = std::getenv("CLSHADE_TEST_OUT");
  std::string base = env ? env : (fs::temp_directory_path() / "clshade-test-out").string();
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = info ? std::string(info->test_suite_name()) + "." + info->name() : "http";
  const fs::path dir = fs::path(base) / "http" / (name + "-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir.string();
}

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::string backend() {
  const char* b = std::getenv("CLSHADE_TEST_BACKEND");
  return b ? b : "reference";
}

// A clshade-server child process on a free loopback port; killed (and reaped) by the destructor.
class ServerProcess {
 public:
  ServerProcess(std::string store, std::vector<std::string> extra, int workers = 2)
      : store_(std::move(store)) {
    fs::create_directories(store_);
    const std::string port_file = store_ + ".port";
    fs::remove(port_file);
    log_ = store_ + ".log";
    std::vector<std::string> args{CLSHADE_SERVER_EXE,   "--listen",  "127.0.0.1:0", "--port-file", port_file,
                                  "--store",            store_,      "--workers",   std::to_string(workers),
                                  "--backend",          backend(),   "--test-hooks"};
    for (auto& e : extra) args.push_back(e);
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    pid_ = ::fork();
    if (pid_ == 0) {
      const int fd = ::open(log_.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      ::dup2(fd, 1);
      ::dup2(fd, 2);
      ::execv(argv[0], argv.data());
      ::_exit(127);
    }
    for (int i = 0; i < 400 && port_ == 0; ++i) {  // 20 s
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      const std::string p = read_text(port_file);
      if (!p.empty()) port_ = std::atoi(p.c_str());
      if (exited()) break;
    }
  }
  ~ServerProcess() { kill_now(); }
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;

  int port() const { return port_; }
  pid_t pid() const { return pid_; }
  const std::string& store() const { return store_; }
  std::string log() const { return read_text(log_); }

  // Waits for /readyz == 200.
  bool wait_ready(double seconds = 60) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    while (std::chrono::steady_clock::now() < end) {
      if (port_ > 0) {
        httplib::Client c("127.0.0.1", port_);
        c.set_connection_timeout(1, 0);
        auto r = c.Get("/readyz");
        if (r && r->status == 200) return true;
      }
      if (exited()) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  }
  bool exited() {
    if (pid_ <= 0) return true;
    int status = 0;
    const pid_t r = ::waitpid(pid_, &status, WNOHANG);
    if (r == pid_) {
      status_ = status;
      pid_ = -1;
      return true;
    }
    return false;
  }
  void signal(int sig) {
    if (pid_ > 0) ::kill(pid_, sig);
  }
  // Waits for the process to end; returns its wait status (or -1 on timeout).
  int wait_exit(double seconds) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
    while (std::chrono::steady_clock::now() < end) {
      if (exited()) return status_;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return -1;
  }
  void kill_now() {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      int status = 0;
      ::waitpid(pid_, &status, 0);
      pid_ = -1;
      // Workers die with their parent (PR_SET_PDEATHSIG); give them a moment.
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
  // The worker processes (children whose parent is the server).
  std::vector<pid_t> workers() const {
    std::vector<pid_t> out;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator("/proc", ec)) {
      const std::string name = e.path().filename().string();
      if (name.find_first_not_of("0123456789") != std::string::npos) continue;
      const std::string stat = read_text(e.path().string() + "/stat");
      const auto close = stat.rfind(')');
      if (close == std::string::npos) continue;
      std::istringstream is(stat.substr(close + 2));
      char state;
      pid_t ppid;
      is >> state >> ppid;
      if (ppid == pid_ && state != 'Z') out.push_back(std::atoi(name.c_str()));
    }
    return out;
  }
  httplib::Client client() const {
    httplib::Client c("127.0.0.1", port_);
    c.set_connection_timeout(5, 0);
    c.set_read_timeout(120, 0);
    c.set_write_timeout(60, 0);
    return c;
  }

 private:
  std::string store_, log_;
  pid_t pid_ = -1;
  int port_ = 0;
  int status_ = 0;
};

// --- raw HTTP over a socket, for requests httplib's client will not send ---------------------------

struct RawResponse {
  int status = 0;
  std::map<std::string, std::string> headers;  // lower-case names
  std::string body;
};

int connect_loopback(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

bool readable(int fd, int ms) {
  pollfd p{fd, POLLIN, 0};
  return ::poll(&p, 1, ms) > 0;
}

// Reads one response (headers, then Content-Length bytes, or until EOF).
RawResponse read_response(int fd, double seconds = 20) {
  RawResponse r;
  std::string buf;
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  std::size_t header_end = std::string::npos, need = std::string::npos;
  while (std::chrono::steady_clock::now() < end) {
    if (!readable(fd, 50)) continue;
    char tmp[65536];
    const ssize_t k = ::recv(fd, tmp, sizeof tmp, 0);
    if (k <= 0) break;
    buf.append(tmp, static_cast<std::size_t>(k));
    if (header_end == std::string::npos && (header_end = buf.find("\r\n\r\n")) != std::string::npos) {
      std::istringstream hs(buf.substr(0, header_end));
      std::string line;
      std::getline(hs, line);
      if (line.size() > 12) r.status = std::atoi(line.c_str() + 9);
      while (std::getline(hs, line)) {
        if (!line.empty() && line.back() == '\r') line.pop_back();
        const auto colon = line.find(':');
        if (colon == std::string::npos) continue;
        std::string k2 = line.substr(0, colon);
        for (char& c : k2) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
        std::string v = line.substr(colon + 1);
        while (!v.empty() && v.front() == ' ') v.erase(0, 1);
        r.headers[k2] = v;
      }
      if (r.headers.count("content-length")) need = std::stoul(r.headers["content-length"]);
    }
    if (header_end != std::string::npos && need != std::string::npos && buf.size() >= header_end + 4 + need) break;
  }
  if (header_end != std::string::npos) r.body = buf.substr(header_end + 4, need);
  return r;
}

// Sends `head` then `body` in `chunk`-byte pieces, stopping early once the server answers.
RawResponse raw_request(int port, const std::string& head, const std::string& body = "", std::size_t chunk = 4096) {
  const int fd = connect_loopback(port);
  if (fd < 0) return {};
  ::send(fd, head.data(), head.size(), MSG_NOSIGNAL);
  for (std::size_t off = 0; off < body.size(); off += chunk) {
    if (readable(fd, 0)) break;  // answered early (413, 415, ...): stop sending
    const std::size_t n = std::min(chunk, body.size() - off);
    if (::send(fd, body.data() + off, n, MSG_NOSIGNAL) < 0) break;
  }
  RawResponse r = read_response(fd);
  ::close(fd);
  return r;
}

std::string chunked(const std::string& data, std::size_t piece) {
  std::ostringstream os;
  for (std::size_t off = 0; off < data.size(); off += piece) {
    const std::size_t n = std::min(piece, data.size() - off);
    os << std::hex << n << "\r\n" << data.substr(off, n) << "\r\n";
  }
  os << "0\r\n\r\n";
  return os.str();
}

std::string gzip(const std::string& data) {
  z_stream z{};
  deflateInit2(&z, 9, Z_DEFLATED, 31, 8, Z_DEFAULT_STRATEGY);
  std::string out(deflateBound(&z, data.size()) + 64, '\0');
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data.data()));
  z.avail_in = static_cast<uInt>(data.size());
  z.next_out = reinterpret_cast<Bytef*>(out.data());
  z.avail_out = static_cast<uInt>(out.size());
  deflate(&z, Z_FINISH);
  out.resize(z.total_out);
  deflateEnd(&z);
  return out;
}

// --- scenes -------------------------------------------------------------------------------------

json inline_mesh(const Mesh& m) {
  return {{"positions", m.positions}, {"indices", m.indices}, {"normals", m.normals}};
}

json camera_at(double x, double y, double z) {
  return {{"eye", {x, y, z}}, {"target", {0, 0.2, 0}}, {"projection", "perspective"}, {"fovy", 45},
          {"near", 0.1},      {"far", 50}};
}

json lights_json() {
  return json::array({{{"type", "point"}, {"position", {2, 4, 3}}, {"intensity", 1.2}, {"attenuation", {1, 0, 0.01}}},
                      {{"type", "directional"}, {"direction", {0.2, -1, -0.4}}, {"color", {0.7, 0.8, 1}}, {"intensity", 0.4}},
                      {{"type", "spot"}, {"position", {-2, 4, 2}}, {"direction", {0.5, -1, -0.4}}, {"exponent", 8}, {"cutoff", 40}},
                      {{"type", "area"}, {"position", {0, 3, 0}}, {"u", {1, 0, 0}}, {"v", {0, 0, -1}}, {"samples", 2}}});
}

json materials_json() {
  return {{"gold", {{"ka", {0.25, 0.2, 0.07}}, {"kd", {0.8, 0.6, 0.2}}, {"ks", {0.9, 0.8, 0.5}}, {"shininess", 64}}},
          {"blue", {{"kd", {0.15, 0.3, 0.8}}, {"ks", {0.6, 0.6, 0.6}}, {"shininess", 0}}}};
}

// Two inline objects (sphere + box), size w x h, `frames` cameras (a batch when frames > 1).
json test_scene(int w = 48, int h = 32, int frames = 1, const std::string& shading = "phong") {
  json s = {{"width", w},
            {"height", h},
            {"ambient", {0.1, 0.1, 0.1}},
            {"background", {0.05, 0.05, 0.05, 1}},
            {"shading", shading},
            {"lights", lights_json()},
            {"materials", materials_json()},
            {"objects", json::array({{{"mesh", inline_mesh(make_uv_sphere(0.6f, 12, 8))}, {"material", "gold"},
                                      {"translation", {-0.5, 0.4, 0}}},
                                     {{"mesh", inline_mesh(make_box(0.6f, 0.6f, 0.6f))}, {"material", "blue"},
                                      {"translation", {0.6, 0.3, 0.2}}}})},
            {"outputs", {{"channels", {"rgba", "z"}}, {"pixel_type", "float"}}}};
  if (frames == 1) {
    s["camera"] = camera_at(0, 2, 4);
  } else {
    s["cameras"] = json::array();
    for (int i = 0; i < frames; ++i) {
      const double a = 6.283185307179586 * i / frames;
      s["cameras"].push_back(camera_at(4 * std::sin(a), 2, 4 * std::cos(a)));
    }
  }
  return s;
}

// The /v1/shade body that relights a G-buffer of test_scene(): the scene's camera, lights and
// materials, object ids 0 and 1 as its two objects, the given outputs.
json relight_request(const json& scene, const std::string& gbuffer_id, const json& outputs) {
  return {{"gbuffer", gbuffer_id},
          {"camera", scene["camera"]},
          {"lights", scene["lights"]},
          {"materials", scene["materials"]},
          {"object_materials", {"gold", "blue"}},
          {"ambient", scene["ambient"]},
          {"background", scene["background"]},
          {"outputs", outputs}};
}

std::vector<Frame> decode(const std::string& body) {
  return decode_exr(std::vector<std::uint8_t>(body.begin(), body.end()), ExrReadPolicy{});
}

bool planes_equal(const std::vector<float>& a, const std::vector<float>& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (!(a[i] == b[i]) && !(std::isnan(a[i]) && std::isnan(b[i]))) return false;
  return true;
}

json body_json(const httplib::Result& r) { return json::parse(r->body, nullptr, false); }

// Every error answer: JSON {error, message}, no exception text header, no store path.
void expect_clean_error(const httplib::Result& r, int status, const std::string& code, const std::string& store = "") {
  ASSERT_TRUE(r) << "no response";
  EXPECT_EQ(r->status, status) << r->body;
  EXPECT_FALSE(r->has_header("EXCEPTION_WHAT"));
  const json j = body_json(r);
  ASSERT_TRUE(j.is_object()) << r->body;
  EXPECT_EQ(j.value("error", std::string()), code) << r->body;
  EXPECT_FALSE(j.value("message", std::string()).empty());
  if (!store.empty()) {
    EXPECT_EQ(r->body.find(store), std::string::npos) << r->body;
  }
  EXPECT_EQ(r->body.find("what()"), std::string::npos);
}

// Polls GET /v1/jobs/{id} until it is in a final state.
json wait_job(httplib::Client& c, const std::string& id, double seconds = 120) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  json j;
  while (std::chrono::steady_clock::now() < end) {
    auto r = c.Get("/v1/jobs/" + id);
    if (r && r->status == 200) {
      j = body_json(r);
      const std::string s = j.value("state", std::string());
      if (s == "done" || s == "failed" || s == "cancelled") return j;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return j;
}

std::vector<std::string> default_flags() {
  return {"--max-json-bytes", "262144", "--max-mesh-bytes", "1048576", "--max-pixels-per-request", "2000000",
          "--render-timeout-s", "4", "--max-path-bytes", "512", "--log-requests", "1"};
}

class HttpTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = test_out_dir();
    server_ = std::make_unique<ServerProcess>(dir_ + "/store", default_flags());
    ASSERT_TRUE(server_->wait_ready()) << server_->log();
  }
  httplib::Client client() { return server_->client(); }
  httplib::Result post_json(const std::string& path, const json& body, const httplib::Headers& h = {}) {
    auto c = client();
    return c.Post(path, h, body.dump(), "application/json");
  }
  std::string dir_;
  std::unique_ptr<ServerProcess> server_;
};

// --- unit tests of the plain-struct layer -------------------------------------------------------

TEST(Sha256, FipsVectors) {
  EXPECT_EQ(sha256_hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(sha256_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(sha256_hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  Sha256 h;  // incremental updates across block boundaries give the same digest
  const std::string msg(1000, 'a');
  for (std::size_t i = 0; i < msg.size(); i += 7) h.update(msg.data() + i, std::min<std::size_t>(7, msg.size() - i));
  EXPECT_EQ(h.hex_digest(), sha256_hex(msg));
  EXPECT_EQ(sha256_hex(std::string(1000000, 'a')),
            "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
  EXPECT_TRUE(is_sha256_hex(sha256_hex("x")));
  EXPECT_FALSE(is_sha256_hex("ABC"));
}

TEST(ServerConfig, FlagsEnvironmentAndErrors) {
  ::setenv("CLSHADE_MAX_QUEUE", "7", 1);
  ::setenv("CLSHADE_WORKERS", "5", 1);
  bool help = false;
  ServerConfig c = parse_server_config({"--workers", "3", "--max-lights=5", "--test-hooks"}, &help);
  finalize_server_config(c);
  EXPECT_EQ(c.workers, 3);  // the flag wins over CLSHADE_WORKERS
  EXPECT_EQ(c.max_queue, 7);
  EXPECT_EQ(c.limits.max_lights, 5);
  EXPECT_TRUE(c.test_hooks);
  EXPECT_FALSE(help);
  ::unsetenv("CLSHADE_MAX_QUEUE");
  ::unsetenv("CLSHADE_WORKERS");
  EXPECT_THROW(parse_server_config({"--no-such-flag", "1"}, nullptr), std::invalid_argument);
  EXPECT_THROW(parse_server_config({"--workers", "many"}, nullptr), std::invalid_argument);
  EXPECT_THROW(parse_server_config({"--workers", "-1"}, nullptr), std::invalid_argument);
  ServerConfig bad = parse_server_config({"--listen", "localhost"}, nullptr);
  EXPECT_THROW(finalize_server_config(bad), std::invalid_argument);
  EXPECT_NE(server_config_help().find("CLSHADE_RENDER_TIMEOUT_S"), std::string::npos);
  // Encoder threads per worker: by default the workers share the CPUs (one each past one per CPU).
  ServerConfig many = parse_server_config({"--workers", "256"}, nullptr);
  finalize_server_config(many);
  EXPECT_EQ(many.encode_threads, 1);
  ServerConfig one = parse_server_config({"--workers", "1"}, nullptr);
  finalize_server_config(one);
  EXPECT_GE(one.encode_threads, 1);
  EXPECT_GE(one.encode_threads, many.encode_threads);
  ServerConfig given = parse_server_config({"--workers", "256", "--encode-threads", "3"}, nullptr);
  finalize_server_config(given);
  EXPECT_EQ(given.encode_threads, 3);
  EXPECT_THROW(parse_server_config({"--encode-threads", "-1"}, nullptr), std::invalid_argument);
  // The program-binary cache: in the store by default, a folder of its own, or off.
  ServerConfig cache = parse_server_config({"--store", "/srv/s"}, nullptr);
  finalize_server_config(cache);
  EXPECT_EQ(cache.cl_binary_cache, "/srv/s/cl-binaries");
  ::setenv("CLSHADE_CL_BINARY_CACHE", "off", 1);
  ServerConfig off = parse_server_config({"--store", "/srv/s"}, nullptr);
  finalize_server_config(off);
  EXPECT_EQ(off.cl_binary_cache, "off");
  ::unsetenv("CLSHADE_CL_BINARY_CACHE");
}

TEST(Routes, MatchNotFoundAndMethodNotAllowed) {
  EXPECT_STREQ(match_route("GET", "/v1/jobs/job-1/frames/3").route->pattern, "/v1/jobs/{id}/frames/{n}");
  EXPECT_STREQ(match_route("HEAD", "/healthz").route->pattern, "/healthz");
  EXPECT_EQ(match_route("GET", "/v1/nope").status, 404);
  EXPECT_EQ(match_route("GET", "/v1/render/").status, 404);
  const RouteMatch m = match_route("PUT", "/v1/meshes/sha256:00");
  EXPECT_EQ(m.status, 405);
  EXPECT_EQ(m.allow, "GET, DELETE, HEAD");
}

// The OpenAPI document lists exactly the routes the server has (and nothing else).
TEST(Routes, OpenApiDocumentMatchesRouteTable) {
  const json doc = json::parse(openapi_document());
  ASSERT_EQ(doc.value("openapi", std::string()).substr(0, 2), "3.");
  std::set<std::string> documented, served;
  for (const auto& [path, item] : doc.at("paths").items())
    for (const auto& [method, op] : item.items()) {
      if (method == "parameters") continue;
      std::string m = method;
      for (char& ch : m) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
      documented.insert(m + " " + path);
      EXPECT_TRUE(op.contains("responses")) << path;
    }
  for (const Route& r : api_routes()) served.insert(std::string(r.method) + " " + r.pattern);
  EXPECT_EQ(documented, served);
}

// --- HTTP ----------------------------------------------------------------------------------------

TEST_F(HttpTest, HealthReadyInfoMetricsOpenApi) {
  auto c = client();
  auto r = c.Get("/healthz");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  r = c.Get("/readyz");
  EXPECT_EQ(r->status, 200);
  EXPECT_EQ(body_json(r).value("status", std::string()), "ready");
  r = c.Get("/v1/info");
  ASSERT_EQ(r->status, 200);
  const json info = body_json(r);
  EXPECT_EQ(info.value("backend", std::string()), backend());
  EXPECT_EQ(info["limits"].value("max_json_bytes", 0), 262144);
  EXPECT_EQ(info["limits"].value("max_path_bytes", 0), 512);
  r = c.Get("/openapi.json");
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(r->get_header_value("Content-Type"), "application/json");
  EXPECT_EQ(r->body, openapi_document());
  r = c.Get("/metrics");
  ASSERT_EQ(r->status, 200);
  EXPECT_NE(r->get_header_value("Content-Type").find("text/plain"), std::string::npos);
  for (const char* name : {"clshade_http_requests_total{route=\"/v1/info\",method=\"GET\",status=\"200\"} 1",
                           "clshade_http_request_duration_seconds_bucket", "clshade_queue_depth",
                           "clshade_workers_busy", "clshade_frames_rendered_total", "clshade_triangles_rendered_total",
                           "clshade_pixels_rendered_total", "clshade_worker_restarts_total"})
    EXPECT_NE(r->body.find(name), std::string::npos) << name;
  r = c.Head("/healthz");
  EXPECT_EQ(r->status, 200);
}

TEST_F(HttpTest, MeshUploadIsContentAddressed) {
  auto c = client();
  const std::string obj = read_text(std::string(CLSHADE_TEST_DATA) + "/mesh/pyramid.obj");
  auto r = c.Post("/v1/meshes?format=obj", obj, "application/octet-stream");
  ASSERT_EQ(r->status, 201) << r->body;
  const json meta = body_json(r);
  EXPECT_EQ(meta.value("id", std::string()), "sha256:" + sha256_hex(obj));
  EXPECT_EQ(meta.value("vertices", 0), 10);  // 5 positions, split per (v, vt) corner: 10 mesh vertices
  EXPECT_EQ(meta.value("triangles", 0), 6);
  EXPECT_EQ(meta["bounds"], json::parse("[[0,0,0],[1,1,1]]"));
  EXPECT_EQ(r->get_header_value("Location"), "/v1/meshes/" + meta.value("id", std::string()));
  r = c.Post("/v1/meshes?format=obj", obj, "application/octet-stream");  // the same bytes: 200, same id
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(body_json(r)["id"], meta["id"]);
  r = c.Get("/v1/meshes/" + meta.value("id", std::string()));
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(body_json(r)["triangles"], 6);
  // Every format, from the query, from Content-Type, or sniffed.
  for (const auto& [file, type] : std::vector<std::pair<std::string, std::string>>{
           {"pyramid_ascii.ply", "application/ply"}, {"pyramid_le.ply", ""}, {"pyramid_binary.stl", "model/stl"},
           {"pyramid_ascii.stl", ""}, {"pyramid_embedded.gltf", "model/gltf+json"},
           {"pyramid_hierarchy.glb", "model/gltf-binary"}}) {
    const std::string bytes = read_text(std::string(CLSHADE_TEST_DATA) + "/mesh/" + file);
    r = c.Post("/v1/meshes", bytes, type.empty() ? "application/octet-stream" : type.c_str());
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 201) << file << ": " << r->body;
    EXPECT_GT(body_json(r).value("triangles", 0), 0) << file;
  }
  r = c.Delete("/v1/meshes/" + meta.value("id", std::string()));
  EXPECT_EQ(r->status, 204);
  expect_clean_error(c.Get("/v1/meshes/" + meta.value("id", std::string())), 404, "not_found");
  expect_clean_error(c.Delete("/v1/meshes/" + meta.value("id", std::string())), 404, "not_found");
  expect_clean_error(c.Get("/v1/meshes/sha256:xyz"), 404, "not_found");
  expect_clean_error(c.Post("/v1/meshes?format=fbx", obj, "application/octet-stream"), 400, "invalid_request");
  expect_clean_error(c.Post("/v1/meshes", obj, "image/png"), 415, "unsupported_media_type");
  // Files with nothing to draw: 422 saying why, and nothing stored.
  for (const std::string& empty : {std::string("v 0 0 0\nv 1 0 0\nv 0 1 0\np 1 2 3\n"),
                                   std::string("v 0 0 0\nv 1 0 0\nl 1 2\n")}) {
    r = c.Post("/v1/meshes?format=obj", empty, "application/octet-stream");
    expect_clean_error(r, 422, "invalid_mesh");
    EXPECT_NE(r->body.find("no triangles to draw"), std::string::npos) << r->body;
    expect_clean_error(c.Get("/v1/meshes/sha256:" + sha256_hex(empty)), 404, "not_found");
  }
}

TEST_F(HttpTest, RenderSingleBatchAndPreview) {
  auto r = post_json("/v1/render", test_scene());
  ASSERT_EQ(r->status, 200) << r->body;
  EXPECT_EQ(r->get_header_value("Content-Type"), "image/x-exr");
  EXPECT_EQ(r->get_header_value("X-Clshade-Backend"), backend());
  EXPECT_FALSE(r->get_header_value("X-Clshade-Device").empty());
  // Server-Timing names only the phases that ran: the reference reports one "render"; the OpenCL
  // pipeline its passes, shading fused into "resolve+shade" unless CLSHADE_CL_SPLIT_PHASES is set.
  const std::string timing = r->get_header_value("Server-Timing");
  std::set<std::string> phases;
  for (std::size_t at = 0; at < timing.size();) {
    const std::size_t end = std::min(timing.find(',', at), timing.size());
    const std::string entry = timing.substr(at, end - at);
    const std::size_t b = entry.find_first_not_of(' '), semi = entry.find(";dur=");
    ASSERT_NE(semi, std::string::npos) << timing;
    phases.insert(entry.substr(b, semi - b));
    at = end + 1;
  }
  EXPECT_TRUE(phases.count("parse") && phases.count("encode")) << timing;
  EXPECT_TRUE(phases.count("transfer")) << timing;  // the call to the worker beyond the worker's own time
  if (backend() == "reference") {
    EXPECT_TRUE(phases.count("render")) << timing;
    for (const char* absent : {"upload", "raster", "shade", "resolve"}) EXPECT_FALSE(phases.count(absent)) << timing;
  } else {
    EXPECT_TRUE(phases.count("upload") && phases.count("raster")) << timing;
    const bool split = std::getenv("CLSHADE_CL_SPLIT_PHASES") != nullptr;
    EXPECT_EQ(phases.count("resolve+shade"), split ? 0u : 1u) << timing;
    EXPECT_EQ(phases.count("shade"), split ? 1u : 0u) << timing;
  }
  auto frames = decode(r->body);
  ASSERT_EQ(frames.size(), 1u);
  EXPECT_EQ(frames[0].width, 48);
  EXPECT_EQ(frames[0].height, 32);

  r = post_json("/v1/render", test_scene(32, 24, 3));
  ASSERT_EQ(r->status, 200) << r->body;
  frames = decode(r->body);
  ASSERT_EQ(frames.size(), 3u);  // multi-part, one part per camera
  EXPECT_EQ(r->get_header_value("X-Clshade-Frames"), "3");

  r = post_json("/v1/render", test_scene(), {{"Accept", "image/png"}});
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(r->get_header_value("Content-Type"), "image/png");
  ASSERT_GE(r->body.size(), 8u);
  EXPECT_EQ(r->body.substr(1, 3), "PNG");

  auto c = client();
  const std::string metrics = c.Get("/metrics")->body;
  EXPECT_NE(metrics.find("clshade_frames_rendered_total 5"), std::string::npos) << metrics;
}

// The service adds nothing and loses nothing: the HTTP render equals an in-process render. The
// image is over 64 KiB, so the server writes it from the worker's reply (http_server.cpp
// kProvidedBody) rather than from a copy.
TEST_F(HttpTest, RenderEqualsInProcessRender) {
  json scene = test_scene(160, 120);
  scene["outputs"] = {{"channels", {"rgba", "z", "n", "p", "id"}}, {"pixel_type", "float"}};
  auto r = post_json("/v1/render", scene);
  ASSERT_EQ(r->status, 200) << r->body;
  EXPECT_GE(r->body.size(), std::size_t(64) << 10);
  EXPECT_EQ(r->get_header_value("Content-Length"), std::to_string(r->body.size()));
  const auto got = decode(r->body);
  Scene s = parse_scene(scene.dump(), Limits{});
  resolve_meshes(s, [](const MeshRef&) { return nullptr; }, Limits{});
  if (backend() != "reference") GTEST_SKIP() << "bitwise comparison only against the reference backend";
  auto renderer = make_reference_renderer();
  const std::vector<std::uint8_t> bytes = encode_exr(renderer->render(s), s.outputs, false);
  const auto want = decode(std::string(bytes.begin(), bytes.end()));
  ASSERT_EQ(got.size(), 1u);
  EXPECT_TRUE(planes_equal(got[0].rgba, want[0].rgba));
  EXPECT_TRUE(planes_equal(got[0].z, want[0].z));
  EXPECT_TRUE(planes_equal(got[0].normal, want[0].normal));
  EXPECT_TRUE(planes_equal(got[0].position, want[0].position));
  EXPECT_EQ(got[0].id, want[0].id);
}

TEST_F(HttpTest, RenderWithUploadedMesh) {
  auto c = client();
  const std::vector<std::uint8_t> ply = write_ply(make_torus(0.5f, 0.2f, 24, 12));
  auto r = c.Post("/v1/meshes?format=ply", std::string(ply.begin(), ply.end()), "application/octet-stream");
  ASSERT_EQ(r->status, 201) << r->body;
  json scene = test_scene();
  scene["objects"][0]["mesh"] = body_json(r)["id"];
  r = post_json("/v1/render", scene);
  ASSERT_EQ(r->status, 200) << r->body;
  scene["objects"][0]["mesh"] = "sha256:" + std::string(64, 'a');
  r = post_json("/v1/render", scene);
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/objects/0/mesh");
  scene["objects"][0]["mesh"] = "part:torus";
  r = post_json("/v1/render", scene);
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/objects/0/mesh");
}

TEST_F(HttpTest, ErrorClasses) {
  auto c = client();
  const std::string store = server_->store();
  // 400: syntax error, unknown key (with the JSON pointer), empty body.
  expect_clean_error(c.Post("/v1/render", "{\"width\": ", "application/json"), 400, "invalid_request", store);
  json scene = test_scene();
  scene["lights"][0]["colour"] = {1, 1, 1};
  auto r = post_json("/v1/render", scene);
  expect_clean_error(r, 400, "invalid_request", store);
  EXPECT_EQ(body_json(r).value("path", std::string()), "/lights/0/colour");
  expect_clean_error(c.Post("/v1/render", "", "application/json"), 400, "invalid_request");
  // Bytes that are not UTF-8 in a key: 400 naming it, escaped (this used to crash the worker while it
  // encoded its own error message), and the body is valid JSON.
  for (const char* route : {"/v1/render", "/v1/jobs"}) {
    r = c.Post(route, "{\"width\": 64, \"height\": 48, \"\xff\xfe\": 1}", "application/json");
    expect_clean_error(r, 400, "invalid_request", store);
    EXPECT_NE(body_json(r).value("message", std::string()).find("ill-formed UTF-8 byte; last read: '\"\\xFF'"),
              std::string::npos)
        << route << ": " << r->body;
  }
  // 404, 405 (+ Allow).
  expect_clean_error(c.Get("/v1/nothing"), 404, "not_found");
  expect_clean_error(c.Get("/v1/jobs/job-0000"), 404, "not_found");
  r = c.Put("/v1/render", "{}", "application/json");
  expect_clean_error(r, 405, "method_not_allowed");
  EXPECT_EQ(r->get_header_value("Allow"), "POST");
  expect_clean_error(c.Get("/v1/render"), 405, "method_not_allowed");
  // 411: a POST with neither Content-Length nor chunked.
  RawResponse raw = raw_request(server_->port(), "POST /v1/render HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
  EXPECT_EQ(raw.status, 411) << raw.body;
  EXPECT_NE(raw.body.find("length_required"), std::string::npos);
  // 413: Content-Length over the route's limit (answered before the body is read).
  raw = raw_request(server_->port(),
                    "POST /v1/render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: "
                    "999999999\r\n\r\n");
  EXPECT_EQ(raw.status, 413) << raw.body;
  EXPECT_NE(raw.body.find("payload_too_large"), std::string::npos);
  // 414: the target is capped at --max-path-bytes (and never reaches std::regex).
  expect_clean_error(c.Get("/v1/meshes/" + std::string(600, 'a')), 414, "uri_too_long");
  raw = raw_request(server_->port(), "GET /" + std::string(20000, 'a') + " HTTP/1.1\r\nHost: x\r\n\r\n");
  EXPECT_EQ(raw.status, 414);
  // 415: wrong media type, and any Content-Encoding.
  expect_clean_error(c.Post("/v1/render", "<scene/>", "application/xml"), 415, "unsupported_media_type");
  // A form to a JSON route: 415 (httplib 0.11.4 answered 500, bad_function_call).
  const std::string form_body = "--b\r\nContent-Disposition: form-data; name=\"scene\"\r\n\r\n{}\r\n--b--\r\n";
  expect_clean_error(c.Post("/v1/render", form_body, "multipart/form-data; boundary=b"), 415, "unsupported_media_type");
  httplib::Headers gz{{"Content-Encoding", "gzip"}};
  expect_clean_error(c.Post("/v1/render", gz, gzip(test_scene().dump()), "application/json"), 415,
                     "unsupported_content_encoding");
  // 422: valid but over the pixel budget (width x height x frames).
  r = post_json("/v1/render", test_scene(2000, 1001));
  expect_clean_error(r, 422, "over_limit", store);
  EXPECT_NE(body_json(r).value("message", std::string()).find("pixels"), std::string::npos);
  EXPECT_TRUE(server_->wait_ready(5));  // and the server is still fine
}

TEST_F(HttpTest, ChunkedBodiesAreCountedAgainstTheLimit) {
  const std::string head =
      "POST /v1/render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\n"
      "Connection: close\r\n\r\n";
  // Within the limit: a chunked scene renders.
  RawResponse ok = raw_request(server_->port(), head, chunked(test_scene(16, 16).dump(), 1000));
  EXPECT_EQ(ok.status, 200) << ok.body;
  // 1 MiB of JSON whitespace in 4 KiB chunks against a 256 KiB limit: 413, not a 1 MiB read.
  const std::string big = "{\"width\": 16" + std::string(1 << 20, ' ') + "}";
  RawResponse r = raw_request(server_->port(), head, chunked(big, 4096));
  EXPECT_EQ(r.status, 413) << r.body;
  EXPECT_NE(r.body.find("payload_too_large"), std::string::npos);
  // Transfer-Encoding other than chunked is refused rather than read to the end of the stream.
  r = raw_request(server_->port(),
                  "POST /v1/render HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: gzip, chunked\r\nConnection: close\r\n\r\n",
                  "0\r\n\r\n");
  EXPECT_EQ(r.status, 400) << r.body;
  EXPECT_TRUE(server_->wait_ready(5));
}

TEST_F(HttpTest, CompressedBodiesAreRefused) {
  // A gzip bomb: 64 MiB of spaces compress to ~64 KiB; the server must not inflate it.
  const std::string bomb = gzip("{\"width\": 16" + std::string(64 << 20, ' ') + "}");
  ASSERT_LT(bomb.size(), 262144u);
  std::ostringstream head;
  head << "POST /v1/render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Encoding: gzip\r\n"
       << "Content-Length: " << bomb.size() << "\r\nConnection: close\r\n\r\n";
  RawResponse r = raw_request(server_->port(), head.str(), bomb);
  EXPECT_EQ(r.status, 415) << r.body;
  // Chunked and compressed: refused the same way.
  RawResponse r2 = raw_request(server_->port(),
                               "POST /v1/meshes HTTP/1.1\r\nHost: x\r\nContent-Encoding: deflate\r\nTransfer-Encoding: "
                               "chunked\r\nConnection: close\r\n\r\n",
                               chunked(bomb, 8192));
  EXPECT_EQ(r2.status, 415) << r2.body;
  EXPECT_TRUE(server_->wait_ready(5));
}

TEST_F(HttpTest, RangeHeadersDoNotAmplifyResponses) {
  auto c = client();
  const std::size_t plain = c.Get("/openapi.json")->body.size();
  std::string ranges = "bytes=0-";
  for (int i = 0; i < 200; ++i) ranges += ",0-";
  auto r = c.Get("/openapi.json", {{"Range", ranges}});
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 200);
  EXPECT_EQ(r->body.size(), plain);
  EXPECT_EQ(r->get_header_value("Content-Type"), "application/json");
  r = c.Get("/v1/nothing", {{"Range", ranges}});  // error answers too
  EXPECT_EQ(r->status, 404);
  EXPECT_LT(r->body.size(), 200u);
}

TEST_F(HttpTest, NoExceptionTextAndRealPeerAddress) {
  auto c = client();
  const std::string store = server_->store();
  httplib::Headers spoof{{"REMOTE_ADDR", "6.6.6.6"}, {"X-Forwarded-For", "6.6.6.6"}};
  std::vector<httplib::Result> answers;
  answers.push_back(c.Post("/v1/gbuffers", spoof, std::string(5000, '\x76'), "image/x-exr"));  // EXR magic junk
  answers.push_back(c.Post("/v1/meshes?format=glb", spoof, "glTF\x02\0\0\0junk", "application/octet-stream"));
  answers.push_back(c.Post("/v1/shade", spoof, "{\"gbuffer\": \"sha256:" + std::string(64, '0') + "\"}", "application/json"));
  answers.push_back(c.Post("/v1/render", spoof, "[1,2,3]", "application/json"));
  answers.push_back(c.Get("/v1/jobs/job-" + std::string(32, '0') + "/frames/1", spoof));
  for (const auto& r : answers) {
    ASSERT_TRUE(r);
    EXPECT_GE(r->status, 400);
    EXPECT_LT(r->status, 500) << r->body;
    EXPECT_FALSE(r->has_header("EXCEPTION_WHAT"));
    EXPECT_EQ(r->body.find(store), std::string::npos) << r->body;
    EXPECT_EQ(r->body.find("Imf::"), std::string::npos) << r->body;
    EXPECT_EQ(r->body.find("basic_string"), std::string::npos) << r->body;
    EXPECT_TRUE(body_json(r).contains("error")) << r->body;
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  const std::string log = server_->log();
  EXPECT_NE(log.find("\"remote\":\"127.0.0.1\""), std::string::npos) << log;
  EXPECT_EQ(log.find("6.6.6.6"), std::string::npos);  // the log uses the socket peer, not headers
}

// Bad inputs of the reference issue, through HTTP: each is a 4xx with a message, never a crash.
TEST_F(HttpTest, BadInputsAreClearErrors) {
  auto c = client();
  const std::vector<std::pair<std::string, std::string>> scenes{
      {"NaN literal", "{\"width\": NaN}"},
      {"huge number", "{\"width\": 1e400, \"height\": 4}"},
      {"duplicate key", "{\"width\": 4, \"width\": 5}"},
      {"deep nesting", std::string(200, '[') + std::string(200, ']')},
      {"negative size", test_scene(-4, 4).dump()},
      {"bad index", json{{"width", 8}, {"height", 8}, {"camera", camera_at(0, 0, 3)},
                         {"objects", {{{"mesh", {{"positions", {0, 0, 0, 1, 0, 0, 0, 1, 0}}, {"indices", {0, 1, 7}}}}}}}}
                        .dump()},
      {"eye == target", json{{"width", 8}, {"height", 8},
                             {"camera", {{"eye", {0, 0, 0}}, {"target", {0, 0, 0}}, {"projection", "perspective"},
                                         {"fovy", 45}, {"near", 0.1}, {"far", 10}}},
                             {"objects", {{{"mesh", {{"positions", {0, 0, 0, 1, 0, 0, 0, 1, 0}}, {"indices", {0, 1, 2}}}}}}}}
                            .dump()},
  };
  for (const auto& [what, body] : scenes) {
    auto r = c.Post("/v1/render", body, "application/json");
    ASSERT_TRUE(r) << what;
    EXPECT_TRUE(r->status == 400 || r->status == 422) << what << ": " << r->status << " " << r->body;
    EXPECT_FALSE(body_json(r).value("message", std::string()).empty()) << what;
  }
  const std::vector<std::pair<std::string, std::string>> meshes{
      {"obj", "v 0 0 0\nv 1 0 0\nf 1 2 9\n"},
      {"obj", "v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"},
      {"ply", "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000\nproperty float x\nend_header\n"},
      {"ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
              "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 -1\n"},
      {"stl", std::string(80, ' ') + std::string("\xff\xff\xff\x7f", 4)},
      {"gltf", "{\"asset\":{\"version\":\"2.0\"},\"buffers\":[{\"uri\":\"file:///etc/passwd\",\"byteLength\":4}]}"},
      {"glb", "glTF"},
  };
  for (const auto& [format, bytes] : meshes) {
    auto r = c.Post("/v1/meshes?format=" + format, bytes, "application/octet-stream");
    ASSERT_TRUE(r) << format;
    EXPECT_EQ(r->status, 422) << format << ": " << r->body;
    EXPECT_EQ(body_json(r).value("error", std::string()), "invalid_mesh");
    EXPECT_NE(body_json(r).value("message", std::string()).find(format == "glb" ? "gl" : format.substr(0, 2)),
              std::string::npos)
        << r->body;
  }
  EXPECT_TRUE(server_->wait_ready(5));
}

TEST_F(HttpTest, CrashedWorkerFailsOnlyItsRequest) {
  auto c = client();
  auto r = c.Post("/v1/render", {{"X-Clshade-Test-Hook", "crash"}}, test_scene().dump(), "application/json");
  expect_clean_error(r, 500, "worker_crashed", server_->store());
  r = post_json("/v1/render", test_scene());  // the other worker (and the replacement) carry on
  EXPECT_EQ(r->status, 200);
  ASSERT_TRUE(server_->wait_ready(30));
  const std::string m = c.Get("/metrics")->body;
  EXPECT_NE(m.find("clshade_worker_restarts_total{reason=\"crash\"} 1"), std::string::npos) << m;
}

// A reply the parent cannot decode is a worker failure: a clean 500, a log line naming the field,
// and the worker replaced, for every route that calls a worker.
TEST_F(HttpTest, MalformedWorkerReplyIsAWorkerFailure) {
  auto c = client();
  const httplib::Headers bad{{"X-Clshade-Test-Hook", "bad_reply"}};
  expect_clean_error(c.Post("/v1/render", bad, test_scene().dump(), "application/json"), 500, "worker_protocol_error",
                     server_->store());
  const std::string obj = read_text(std::string(CLSHADE_TEST_DATA) + "/mesh/pyramid.obj");
  expect_clean_error(c.Post("/v1/meshes?format=obj", bad, obj, "application/octet-stream"), 500,
                     "worker_protocol_error");
  ASSERT_TRUE(server_->wait_ready(30));
  EXPECT_EQ(post_json("/v1/render", test_scene())->status, 200);
  const std::string m = c.Get("/metrics")->body;
  EXPECT_NE(m.find("clshade_worker_restarts_total{reason=\"protocol\"} 2"), std::string::npos) << m;
  const std::string log = server_->log();
  EXPECT_NE(log.find("malformed reply to render: /timings: missing"), std::string::npos) << log;
  EXPECT_NE(log.find("malformed reply to mesh_import: /format: missing"), std::string::npos) << log;
}

TEST_F(HttpTest, HangingRenderHitsItsTimeout) {
  auto c = client();
  const auto t0 = std::chrono::steady_clock::now();
  auto r = c.Post("/v1/render", {{"X-Clshade-Test-Hook", "hang"}}, test_scene().dump(), "application/json");
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  expect_clean_error(r, 503, "render_timeout");
  EXPECT_FALSE(r->get_header_value("Retry-After").empty());
  EXPECT_GE(s, 3.5);
  EXPECT_LT(s, 15.0);
  EXPECT_EQ(post_json("/v1/render", test_scene())->status, 200);
  const std::string m = c.Get("/metrics")->body;
  EXPECT_NE(m.find("clshade_worker_restarts_total{reason=\"timeout\"} 1"), std::string::npos) << m;
}

TEST(HttpWorkers, OutOfMemoryFailsOnlyItsRequest) {
#if defined(HTTP_TEST_ASAN)
  GTEST_SKIP() << "the address-space limit is not applied under AddressSanitizer";
#endif
  ServerProcess server(test_out_dir() + "/store", {"--worker-memory-mb", "1024"}, 1);
  ASSERT_TRUE(server.wait_ready()) << server.log();
  auto c = server.client();
  auto r = c.Post("/v1/render", {{"X-Clshade-Test-Hook", "oom"}}, test_scene().dump(), "application/json");
  expect_clean_error(r, 500, "worker_out_of_memory");
  ASSERT_TRUE(server.wait_ready(30));
  EXPECT_EQ(c.Post("/v1/render", test_scene().dump(), "application/json")->status, 200);
  EXPECT_NE(c.Get("/metrics")->body.find("clshade_worker_restarts_total{reason=\"oom\"} 1"), std::string::npos);
}

TEST(HttpWorkers, WorkerKilledMidRender) {
  ServerProcess server(test_out_dir() + "/store", {}, 1);
  ASSERT_TRUE(server.wait_ready()) << server.log();
  auto c = server.client();
  std::atomic<int> status{0};
  std::thread t([&] {
    auto cc = server.client();
    auto r = cc.Post("/v1/render", {{"X-Clshade-Test-Hook", "slow:5000"}}, test_scene().dump(), "application/json");
    status = r ? r->status : -1;
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const auto workers = server.workers();
  ASSERT_EQ(workers.size(), 1u);
  ::kill(workers[0], SIGKILL);
  t.join();
  EXPECT_EQ(status, 500);
  ASSERT_TRUE(server.wait_ready(30));
  EXPECT_EQ(c.Post("/v1/render", test_scene().dump(), "application/json")->status, 200);
  const auto after = server.workers();
  ASSERT_EQ(after.size(), 1u);
  EXPECT_NE(after[0], workers[0]);
}

TEST(HttpWorkers, FullQueueAnswers503AtOnce) {
  ServerProcess server(test_out_dir() + "/store", {"--max-queue", "1", "--queue-wait-s", "30"}, 1);
  ASSERT_TRUE(server.wait_ready()) << server.log();
  std::vector<std::thread> slow;
  std::atomic<int> ok{0};
  for (int i = 0; i < 2; ++i) {  // one running, one queued
    slow.emplace_back([&] {
      auto c = server.client();
      auto r = c.Post("/v1/render", {{"X-Clshade-Test-Hook", "slow:1500"}}, test_scene(8, 8).dump(), "application/json");
      if (r && r->status == 200) ++ok;
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
  }
  auto c = server.client();
  const auto t0 = std::chrono::steady_clock::now();
  auto r = c.Post("/v1/render", test_scene(8, 8).dump(), "application/json");
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  expect_clean_error(r, 503, "busy");
  EXPECT_EQ(r->get_header_value("Retry-After"), "2");
  EXPECT_LT(s, 0.5);
  for (auto& t : slow) t.join();
  EXPECT_EQ(ok, 2);
}

TEST_F(HttpTest, BatchJobFromSubmitToResult) {
  auto c = client();
  const json scene = test_scene(32, 24, 3);
  auto r = post_json("/v1/jobs", scene);
  ASSERT_EQ(r->status, 202) << r->body;
  const json job = body_json(r);
  const std::string id = job.value("id", std::string());
  EXPECT_EQ(r->get_header_value("Location"), "/v1/jobs/" + id);
  EXPECT_EQ(job.value("frames_total", 0), 3);
  const json end = wait_job(c, id);
  ASSERT_EQ(end.value("state", std::string()), "done") << end.dump();
  EXPECT_EQ(end.value("frames_done", 0), 3);
  EXPECT_TRUE(end["timings"].contains("parse"));
  EXPECT_TRUE(end["error"].is_null());

  r = c.Get("/v1/jobs/" + id + "/result");
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(r->get_header_value("Content-Type"), "image/x-exr");
  const auto result = decode(r->body);
  ASSERT_EQ(result.size(), 3u);
  const std::string result_bytes = r->body;
  auto direct = post_json("/v1/render", scene);
  const auto want = decode(direct->body);
  // Frames rendered several to a worker call, stored one by one, assembled by copying their
  // compressed chunks: the very bytes of the batch rendered at once.
  EXPECT_TRUE(result_bytes == direct->body) << result_bytes.size() << " vs " << direct->body.size() << " bytes";
  for (int n = 0; n < 3; ++n) {
    EXPECT_TRUE(planes_equal(result[n].rgba, want[n].rgba)) << "frame " << n;
    r = c.Get("/v1/jobs/" + id + "/frames/" + std::to_string(n));
    ASSERT_EQ(r->status, 200);
    const auto one = decode(r->body);
    ASSERT_EQ(one.size(), 1u);
    EXPECT_TRUE(planes_equal(one[0].rgba, want[n].rgba));
  }
  r = c.Get("/v1/jobs/" + id + "/frames/1", {{"Accept", "image/png"}});
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(r->get_header_value("Content-Type"), "image/png");
  expect_clean_error(c.Get("/v1/jobs/" + id + "/frames/3"), 404, "not_found");
  expect_clean_error(c.Get("/v1/jobs/" + id + "/frames/x"), 404, "not_found");
  r = c.Get("/v1/jobs");
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(body_json(r)["jobs"][0]["id"], id);
  // DELETE of a finished job removes it and its folder (an unfinished one is cancelled: below).
  const fs::path folder = fs::path(server_->store()) / "jobs" / id;
  EXPECT_TRUE(fs::exists(folder / "result.exr"));
  r = c.Delete("/v1/jobs/" + id);
  EXPECT_EQ(r->status, 204) << r->body;
  EXPECT_TRUE(r->body.empty());
  EXPECT_FALSE(fs::exists(folder));
  for (const std::string& tail : {std::string(), std::string("/result"), std::string("/frames/0")})
    expect_clean_error(c.Get("/v1/jobs/" + id + tail), 404, "not_found");
  expect_clean_error(c.Delete("/v1/jobs/" + id), 404, "not_found");
  EXPECT_TRUE(body_json(c.Get("/v1/jobs"))["jobs"].empty());
  // A bad scene is refused at submit time, not as a failed job.
  json bad = scene;
  bad["cameras"][1]["fovy"] = 200;
  r = post_json("/v1/jobs", bad);
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/cameras/1/fovy");
}

TEST_F(HttpTest, CancelStopsAJob) {
  auto c = client();
  auto r = c.Post("/v1/jobs", {{"X-Clshade-Test-Hook", "slow:1000"}}, test_scene(16, 16, 6).dump(), "application/json");
  ASSERT_EQ(r->status, 202);
  const std::string id = body_json(r).value("id", std::string());
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  r = c.Delete("/v1/jobs/" + id);
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(body_json(r).value("state", std::string()), "cancelled") << r->body;
  const json end = wait_job(c, id, 10);
  EXPECT_EQ(end.value("state", std::string()), "cancelled");
  EXPECT_LT(end.value("frames_done", 99), 6);
  expect_clean_error(c.Get("/v1/jobs/" + id + "/result"), 409, "not_ready");
  EXPECT_EQ(c.Delete("/v1/jobs/" + id)->status, 204) << "a cancelled job is finished: removed";
}

// kill -9 with jobs on disk: finished results survive, unfinished jobs run again where they were.
TEST(HttpRestart, Kill9KeepsResultsAndResumesJobs) {
  const std::string store = test_out_dir() + "/store";
  std::string quick, slow;
  int slow_done_before = 0;
  {
    ServerProcess a(store, {}, 1);
    ASSERT_TRUE(a.wait_ready()) << a.log();
    auto c = a.client();
    auto r = c.Post("/v1/jobs", test_scene(16, 16, 2).dump(), "application/json");
    ASSERT_EQ(r->status, 202);
    quick = body_json(r).value("id", std::string());
    ASSERT_EQ(wait_job(c, quick).value("state", std::string()), "done");
    r = c.Post("/v1/jobs", {{"X-Clshade-Test-Hook", "slow:300"}}, test_scene(16, 16, 8).dump(), "application/json");
    ASSERT_EQ(r->status, 202);
    slow = body_json(r).value("id", std::string());
    for (int i = 0; i < 200 && slow_done_before < 2; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      slow_done_before = body_json(c.Get("/v1/jobs/" + slow)).value("frames_done", 0);
    }
    ASSERT_GE(slow_done_before, 2);
    a.kill_now();  // SIGKILL: no drain, no clean-up
  }
  ServerProcess b(store, {}, 1);
  ASSERT_TRUE(b.wait_ready()) << b.log();
  auto c = b.client();
  auto r = c.Get("/v1/jobs/" + quick + "/result");
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(decode(r->body).size(), 2u);
  const json resumed = body_json(c.Get("/v1/jobs/" + slow));
  EXPECT_GE(resumed.value("frames_done", 0), slow_done_before);  // finished frames were kept
  const json end = wait_job(c, slow);
  ASSERT_EQ(end.value("state", std::string()), "done") << end.dump();
  r = c.Get("/v1/jobs/" + slow + "/result");
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(decode(r->body).size(), 8u);
  EXPECT_NE(b.log().find("queued again"), std::string::npos);
}

TEST(HttpRestart, SigtermDrainsAndKeepsQueuedJobs) {
  const std::string store = test_out_dir() + "/store";
  std::string job;
  {
    ServerProcess a(store, {"--grace-s", "10"}, 1);
    ASSERT_TRUE(a.wait_ready()) << a.log();
    auto c = a.client();
    // A job of slow frames holds the only worker; a render waits behind it (in flight).
    auto r = c.Post("/v1/jobs", {{"X-Clshade-Test-Hook", "slow:1200"}}, test_scene(8, 8, 3).dump(), "application/json");
    ASSERT_EQ(r->status, 202);
    job = body_json(r).value("id", std::string());
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    std::atomic<int> inflight_status{0};
    std::thread t([&] {
      auto cc = a.client();
      auto rr = cc.Post("/v1/render", test_scene(8, 8).dump(), "application/json");
      inflight_status = rr ? rr->status : -1;
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    a.signal(SIGTERM);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    r = c.Get("/readyz");
    const int ready_status = r ? r->status : -1;
    auto rejected = c.Post("/v1/render", test_scene(8, 8).dump(), "application/json");
    const int health = r ? c.Get("/healthz")->status : -1;
    t.join();
    EXPECT_EQ(ready_status, 503);  // readiness fails at once
    expect_clean_error(rejected, 503, "draining");
    EXPECT_EQ(health, 200);
    EXPECT_EQ(inflight_status, 200);  // in-flight work finished
    const int status = a.wait_exit(15);
    ASSERT_NE(status, -1) << "did not exit within the grace period";
    EXPECT_TRUE(WIFEXITED(status));
    EXPECT_EQ(WEXITSTATUS(status), 0);
  }
  ServerProcess b(store, {}, 1);
  ASSERT_TRUE(b.wait_ready()) << b.log();
  auto c = b.client();
  const json end = wait_job(c, job);
  EXPECT_EQ(end.value("state", std::string()), "done") << end.dump();
  EXPECT_EQ(end.value("frames_done", 0), 3);
}

// Two replicas on one store (the compose / Kubernetes layout): a job submitted through one is read
// through the other, and a mesh uploaded to one renders on the other.
TEST(HttpRestart, ReplicasShareTheStore) {
  const std::string store = test_out_dir() + "/store";
  ServerProcess a(store, {}, 1);
  ServerProcess b(store, {}, 1);
  ASSERT_TRUE(a.wait_ready()) << a.log();
  ASSERT_TRUE(b.wait_ready()) << b.log();
  auto ca = a.client();
  auto cb = b.client();
  auto r = ca.Post("/v1/jobs", test_scene(16, 16, 2).dump(), "application/json");
  ASSERT_EQ(r->status, 202);
  const std::string id = body_json(r).value("id", std::string());
  ASSERT_EQ(wait_job(cb, id).value("state", std::string()), "done");  // polled through B
  r = cb.Get("/v1/jobs/" + id + "/result");
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(decode(r->body).size(), 2u);
  bool listed = false;
  const json list = body_json(cb.Get("/v1/jobs"));
  for (const auto& j : list["jobs"]) listed = listed || j["id"] == id;
  EXPECT_TRUE(listed);
  const std::vector<std::uint8_t> ply = write_ply(make_uv_sphere(0.5f, 10, 6));
  r = ca.Post("/v1/meshes?format=ply", std::string(ply.begin(), ply.end()), "application/octet-stream");
  ASSERT_EQ(r->status, 201);
  json scene = test_scene(16, 16);
  scene["objects"][0]["mesh"] = body_json(r)["id"];
  EXPECT_EQ(cb.Post("/v1/render", scene.dump(), "application/json")->status, 200);
  // DELETE of the finished job through B: gone through A too, which ran it (and knew it).
  EXPECT_EQ(cb.Delete("/v1/jobs/" + id)->status, 204);
  expect_clean_error(ca.Get("/v1/jobs/" + id), 404, "not_found");
  EXPECT_TRUE(body_json(ca.Get("/v1/jobs"))["jobs"].empty());
}

// Render with outputs [p, n, id], relight that G-buffer with the same lights: the same colour.
TEST_F(HttpTest, RelightingRoundTrip) {
  auto c = client();
  for (const std::string shading : {"phong", "blinn_phong", "flat"}) {
    json scene = test_scene(40, 30, 1, shading);
    scene["outputs"] = {{"channels", {"rgba", "p", "n", "id"}}, {"pixel_type", "float"}};
    auto r = post_json("/v1/render", scene);
    ASSERT_EQ(r->status, 200) << r->body;
    const auto direct = decode(r->body);
    auto up = c.Post("/v1/gbuffers", r->body, "image/x-exr");
    ASSERT_EQ(up->status, 201) << up->body;
    const json meta = body_json(up);
    EXPECT_EQ(meta.value("width", 0), 40);
    EXPECT_EQ(c.Get("/v1/gbuffers/" + meta.value("id", std::string()))->status, 200);
    const json shade = {{"gbuffer", meta["id"]},        {"camera", scene["camera"]},
                        {"lights", scene["lights"]},    {"materials", scene["materials"]},
                        {"object_materials", {"gold", "blue"}}, {"ambient", scene["ambient"]},
                        {"background", scene["background"]},    {"shading", shading},
                        {"outputs", {{"channels", {"rgba", "id"}}, {"pixel_type", "float"}}}};
    r = post_json("/v1/shade", shade);
    ASSERT_EQ(r->status, 200) << r->body;
    EXPECT_FALSE(r->get_header_value("Server-Timing").empty());
    EXPECT_EQ(r->get_header_value("X-Clshade-Backend"), backend());  // shaded on the configured backend
    const auto relit = decode(r->body);
    ASSERT_EQ(relit.size(), 1u);
    ASSERT_EQ(relit[0].rgba.size(), direct[0].rgba.size());
    EXPECT_EQ(relit[0].id, direct[0].id);
    double max_diff = 0;
    std::size_t covered = 0;
    for (std::size_t i = 0; i < direct[0].rgba.size(); ++i) {
      const double a = direct[0].rgba[i], b = relit[0].rgba[i];
      max_diff = std::max(max_diff, std::abs(a - b) / std::max(1.0, std::abs(a)));
    }
    for (auto id : direct[0].id) covered += id != kEmptyId;
    EXPECT_GT(covered, 100u) << shading;
    EXPECT_LE(max_diff, 1e-5) << shading;
    // Different lights give a different image (the relight is not a copy).
    json dim = shade;
    dim["lights"] = json::array({{{"type", "directional"}, {"direction", {0, -1, 0}}, {"intensity", 0.1}}});
    r = post_json("/v1/shade", dim);
    ASSERT_EQ(r->status, 200);
    EXPECT_FALSE(planes_equal(decode(r->body)[0].rgba, direct[0].rgba));
  }
  // Errors: gouraud, unknown G-buffer, missing material, object ids beyond object_materials.
  json scene = test_scene(16, 16);
  scene["outputs"] = {{"channels", {"p", "n", "id"}}};
  auto r = post_json("/v1/render", scene);
  const std::string id = body_json(c.Post("/v1/gbuffers", r->body, "image/x-exr")).value("id", std::string());
  json shade = {{"gbuffer", id}, {"camera", scene["camera"]}, {"shading", "gouraud"}};
  r = post_json("/v1/shade", shade);
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/shading");
  shade["shading"] = "phong";
  shade["object_materials"] = {"default", "nonexistent"};
  r = post_json("/v1/shade", shade);
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/object_materials/1");
  shade["object_materials"] = {"default"};
  r = post_json("/v1/shade", shade);
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/object_materials");
  shade["gbuffer"] = "sha256:" + std::string(64, 'b');
  r = post_json("/v1/shade", shade);
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/gbuffer");
  shade["gbuffer"] = id;
  shade["extra"] = 1;
  expect_clean_error(post_json("/v1/shade", shade), 400, "invalid_request");
  EXPECT_EQ(c.Delete("/v1/gbuffers/" + id)->status, 204);
  // Deleted is unknown, though the workers that shaded it above still cache it.
  shade.erase("extra");
  r = post_json("/v1/shade", shade);
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/gbuffer") << r->body;
}

TEST_F(HttpTest, GbufferUploadRejectsUnsuitableFiles) {
  auto c = client();
  expect_clean_error(c.Post("/v1/gbuffers", std::string("\x76\x2f\x31\x01", 4) + std::string(500, 'x'), "image/x-exr"),
                     422, "invalid_gbuffer", server_->store());
  json scene = test_scene(16, 16);  // rgba + z only: no P, N, id
  auto r = post_json("/v1/render", scene);
  expect_clean_error(c.Post("/v1/gbuffers", r->body, "image/x-exr"), 422, "invalid_gbuffer");
  r = post_json("/v1/render", test_scene(16, 16, 2));  // multi-part
  expect_clean_error(c.Post("/v1/gbuffers", r->body, "image/x-exr"), 422, "invalid_gbuffer");
  expect_clean_error(c.Post("/v1/gbuffers", "abc", "text/html"), 415, "unsupported_media_type");
}

// A small RGBA checker PNG (encode_png) for texture uploads; `seed` changes its bytes.
// The value of one series ("name{labels}") in a /metrics body; fails the test when absent.
std::uint64_t metric_value(const std::string& body, const std::string& series) {
  const std::size_t at = body.find("\n" + series + " ");
  if (at == std::string::npos) {
    ADD_FAILURE() << "no series " << series;
    return ~std::uint64_t(0);
  }
  return std::stoull(body.substr(at + series.size() + 2));
}

std::string checker_png(int size, int seed = 0) {
  Rgba8Image img;
  img.width = img.height = size;
  img.pixels.resize(std::size_t(size * size * 4));
  for (int y = 0; y < size; ++y)
    for (int x = 0; x < size; ++x) {
      const bool dark = ((x / 2) + (y / 2)) % 2 == 1;
      std::uint8_t* p = &img.pixels[std::size_t((y * size + x) * 4)];
      p[0] = dark ? std::uint8_t(20 + seed) : 230;
      p[1] = dark ? 20 : 230;
      p[2] = dark ? 20 : 230;
      p[3] = 255;
    }
  const std::vector<std::uint8_t> png = encode_png(img);
  return std::string(png.begin(), png.end());
}

// A PNG header claiming width x height RGBA with a few bytes of data: a decompression bomb.
std::string png_bomb(std::uint32_t width, std::uint32_t height) {
  std::string b("\x89PNG\r\n\x1a\n", 8);
  auto put32 = [&](std::uint32_t v) {
    for (int s = 24; s >= 0; s -= 8) b.push_back(static_cast<char>((v >> s) & 0xFF));
  };
  auto chunk = [&](const char* type, const std::string& data) {
    put32(static_cast<std::uint32_t>(data.size()));
    const std::size_t start = b.size();
    b += std::string(type, 4) + data;
    put32(static_cast<std::uint32_t>(crc32(0, reinterpret_cast<const Bytef*>(b.data() + start), uInt(b.size() - start))));
  };
  std::string ihdr;
  for (std::uint32_t v : {width, height})
    for (int s = 24; s >= 0; s -= 8) ihdr.push_back(static_cast<char>((v >> s) & 0xFF));
  ihdr += std::string("\x08\x06\x00\x00\x00", 5);
  chunk("IHDR", ihdr);
  chunk("IDAT", std::string("\x78\x9c\x63\x00\x00", 5));
  chunk("IEND", "");
  return b;
}

// POST /v1/textures: content-addressed like meshes, decoded once by a worker; every bad file a 4xx
// naming what is wrong, nothing stored for it.
TEST_F(HttpTest, TextureUploadAndBadTextures) {
  auto c = client();
  const std::string png = checker_png(8);
  auto r = c.Post("/v1/textures", png, "image/png");
  ASSERT_EQ(r->status, 201) << r->body;
  const json meta = body_json(r);
  const std::string id = "sha256:" + sha256_hex(png);
  EXPECT_EQ(meta.value("id", std::string()), id);
  EXPECT_EQ(meta.value("format", std::string()), "png");
  EXPECT_EQ(meta.value("width", 0), 8);
  EXPECT_EQ(meta.value("height", 0), 8);
  EXPECT_EQ(meta.value("channels", 0), 4);
  EXPECT_EQ(meta.value("bits", 0), 8);
  EXPECT_EQ(meta.value("bytes", 0), static_cast<int>(png.size()));
  EXPECT_EQ(r->get_header_value("Location"), "/v1/textures/" + id);
  EXPECT_EQ(c.Post("/v1/textures", png, "application/octet-stream")->status, 200);  // the same bytes
  r = c.Get("/v1/textures/" + id);
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(body_json(r), meta);
  EXPECT_TRUE(fs::exists(server_->store() + "/textures/" + id.substr(7) + ".img"));
  // 16-bit grey.
  const std::vector<std::uint8_t> g16 = encode_png_gray16(3, 2, {0, 1000, 65535, 7, 8, 9});
  r = c.Post("/v1/textures", std::string(g16.begin(), g16.end()), "image/png");
  ASSERT_EQ(r->status, 201) << r->body;
  EXPECT_EQ(body_json(r).value("channels", 0), 1);
  EXPECT_EQ(body_json(r).value("bits", 0), 16);

  // Bad uploads.
  auto message = [](const httplib::Result& res) { return body_json(res).value("message", std::string()); };
  r = c.Post("/v1/textures", std::string("{\"not\": \"an image\"}"), "application/octet-stream");
  expect_clean_error(r, 422, "invalid_texture", server_->store());
  EXPECT_NE(message(r).find("not a PNG or JPEG file"), std::string::npos) << r->body;
  r = c.Post("/v1/textures", png.substr(0, png.size() / 2), "image/png");
  expect_clean_error(r, 422, "invalid_texture", server_->store());
  EXPECT_NE(message(r).find("png: "), std::string::npos) << r->body;
  r = c.Post("/v1/textures", png.substr(0, png.size() - 4), "image/png");  // only IEND's CRC missing
  expect_clean_error(r, 422, "invalid_texture");
  EXPECT_NE(message(r).find("truncated"), std::string::npos) << r->body;
  const std::string bomb = png_bomb(65535, 65535);
  EXPECT_LT(bomb.size(), 64u);
  r = c.Post("/v1/textures", bomb, "image/png");
  expect_clean_error(r, 422, "over_limit");
  EXPECT_NE(message(r).find("65535x65535, over the texture side limit"), std::string::npos) << r->body;
  EXPECT_FALSE(fs::exists(server_->store() + "/textures/" + sha256_hex(bomb) + ".img")) << "a refused upload was stored";
  expect_clean_error(c.Post("/v1/textures", "abc", "text/html"), 415, "unsupported_media_type");
  expect_clean_error(c.Post("/v1/textures", "", "image/png"), 400, "invalid_request");
  // DELETE drops it; then it is gone.
  EXPECT_EQ(c.Delete("/v1/textures/" + id)->status, 204);
  expect_clean_error(c.Get("/v1/textures/" + id), 404, "not_found");
  expect_clean_error(c.Delete("/v1/textures/" + id), 404, "not_found");
  expect_clean_error(c.Get("/v1/textures/sha256:xyz"), 404, "not_found");
  EXPECT_FALSE(fs::exists(server_->store() + "/textures/" + id.substr(7) + ".img"));
}

// A scene names an uploaded texture as a material's kd_texture: the worker reads it from the store
// (with the tenant check) and decodes it; an unknown id, a part: name or a mesh without UVs is a 400 at
// the path. (What the texture does to the pixels is the kernel-vs-reference tests' business.)
const char* kQuadObj = "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
                       "f 1/1/1 2/2/1 3/3/1 4/4/1\n";

json textured_scene(const std::string& mesh_id, const std::string& texture) {
  json scene = test_scene();
  scene["objects"] = json::array({{{"mesh", mesh_id}, {"material", "tex"}}});
  scene["materials"]["tex"] = {{"kd", {1, 1, 1}}, {"kd_texture", texture}};
  return scene;
}

TEST_F(HttpTest, RenderWithAnUploadedTexture) {
  auto c = client();
  auto r = c.Post("/v1/meshes?format=obj", std::string(kQuadObj), "application/octet-stream");
  ASSERT_EQ(r->status, 201) << r->body;
  const std::string mesh = body_json(r).value("id", std::string());
  r = c.Post("/v1/textures", checker_png(8), "image/png");
  ASSERT_EQ(r->status, 201) << r->body;
  const std::string tex = body_json(r).value("id", std::string());
  r = post_json("/v1/render", textured_scene(mesh, tex));
  ASSERT_EQ(r->status, 200) << r->body;
  const std::vector<Frame> first = decode(r->body);
  ASSERT_FALSE(first.empty());
  // Two more renders: two workers, so at least one of the three finds the texture decoded; a cached
  // texture gives the same image.
  for (int i = 0; i < 2; ++i) {
    r = post_json("/v1/render", textured_scene(mesh, tex));
    ASSERT_EQ(r->status, 200) << r->body;
    EXPECT_EQ(decode(r->body).at(0).rgba, first[0].rgba);
  }
  const std::string m = c.Get("/metrics")->body;
  const std::uint64_t hits = metric_value(m, "clshade_texture_cache_total{result=\"hit\"}");
  const std::uint64_t misses = metric_value(m, "clshade_texture_cache_total{result=\"miss\"}");
  EXPECT_EQ(hits + misses, 3u) << m;
  EXPECT_GE(hits, 1u) << m;
  EXPECT_EQ(metric_value(m, "clshade_texture_cache_evictions_total"), 0u) << m;
  for (const std::string& bad : {"sha256:" + std::string(64, 'c'), std::string("part:checker")}) {
    r = post_json("/v1/render", textured_scene(mesh, bad));
    expect_clean_error(r, 400, "invalid_request", server_->store());
    EXPECT_EQ(body_json(r).value("path", std::string()), "/materials/tex/kd_texture") << r->body;
  }
  EXPECT_NE(body_json(r).value("message", std::string()).find("--texture NAME=PATH"), std::string::npos) << r->body;
  // A sphere has no UVs: the texture cannot be sampled.
  json scene = textured_scene(mesh, tex);
  scene["objects"][0]["mesh"] = inline_mesh(make_uv_sphere(0.6f, 12, 8));
  r = post_json("/v1/render", scene);
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/objects/0/mesh") << r->body;
}

// The worker's texture cache within --texture-cache-mb: three 512 KiB images (256x256 RGBA, 16-bit
// samples) in 1 MiB, one worker: A, B, C miss (C pushes A out), A misses again (pushes B out), C hits.
// A deleted texture is unknown even while the worker has it cached.
TEST(HttpTextures, CacheBoundEvictionsAndDelete) {
  ServerProcess server(test_out_dir() + "/store", {"--texture-cache-mb", "1"}, 1);
  ASSERT_TRUE(server.wait_ready()) << server.log();
  auto c = server.client();
  auto r = c.Post("/v1/meshes?format=obj", std::string(kQuadObj), "application/octet-stream");
  ASSERT_EQ(r->status, 201) << r->body;
  const std::string mesh = body_json(r).value("id", std::string());
  std::string ids[3];
  for (int k = 0; k < 3; ++k) {
    r = c.Post("/v1/textures", checker_png(256, k), "image/png");
    ASSERT_EQ(r->status, 201) << r->body;
    ids[k] = body_json(r).value("id", std::string());
  }
  for (int k : {0, 1, 2, 0, 2}) {
    r = c.Post("/v1/render", textured_scene(mesh, ids[k]).dump(), "application/json");
    ASSERT_EQ(r->status, 200) << k << ": " << r->body;
  }
  const std::string m = c.Get("/metrics")->body;
  EXPECT_EQ(metric_value(m, "clshade_texture_cache_total{result=\"hit\"}"), 1u) << m;
  EXPECT_EQ(metric_value(m, "clshade_texture_cache_total{result=\"miss\"}"), 4u) << m;
  EXPECT_EQ(metric_value(m, "clshade_texture_cache_evictions_total"), 2u) << m;
  EXPECT_EQ(c.Delete("/v1/textures/" + ids[2])->status, 204);  // cached in the worker
  r = c.Post("/v1/render", textured_scene(mesh, ids[2]).dump(), "application/json");
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/materials/tex/kd_texture") << r->body;
}

// Decoded once: the upload stores the ready-to-shade form and a relight decodes no EXR; workers keep
// hot G-buffers in memory (X-Clshade-GBuffer-Cache, clshade_gbuffer_cache_total). Many rigs: one
// multi-part EXR, one part per rig (its clshade/rig attribute names it). Bad input: each a 4xx naming the problem.
TEST_F(HttpTest, RelightStoredFormCacheRigsAndBadInput) {
  auto c = client();
  json scene = test_scene(24, 16);
  scene["outputs"] = {{"channels", {"rgba", "p", "n", "id"}}, {"pixel_type", "float"}};
  auto r = post_json("/v1/render", scene);
  ASSERT_EQ(r->status, 200) << r->body;
  const std::vector<Frame> direct = decode(r->body);
  auto up = c.Post("/v1/gbuffers", r->body, "image/x-exr");
  ASSERT_EQ(up->status, 201) << up->body;
  const std::string id = body_json(up).value("id", std::string());
  const std::string hex = id.substr(7);
  EXPECT_TRUE(fs::exists(server_->store() + "/gbuffers/" + hex + ".gbuf")) << "the ready-to-shade form is stored";
  EXPECT_FALSE(fs::exists(server_->store() + "/gbuffers/" + hex + ".exr")) << "the EXR itself is not kept";
  const json shade = relight_request(scene, id, {{"channels", {"rgba", "id"}}, {"pixel_type", "float"}});
  // Two workers: within three requests some worker sees the G-buffer a second time.
  int hits = 0, misses = 0;
  for (int i = 0; i < 3; ++i) {
    r = post_json("/v1/shade", shade);
    ASSERT_EQ(r->status, 200) << r->body;
    const std::string cache = r->get_header_value("X-Clshade-GBuffer-Cache");
    hits += cache == "hit";
    misses += cache == "miss";
    EXPECT_EQ(decode(r->body)[0].id, direct[0].id);
  }
  EXPECT_EQ(hits + misses, 3);
  EXPECT_GE(hits, 1);
  EXPECT_LE(misses, 2);
  const std::string m = c.Get("/metrics")->body;
  EXPECT_NE(m.find("clshade_gbuffer_cache_total{result=\"hit\"} " + std::to_string(hits)), std::string::npos) << m;
  EXPECT_NE(m.find("clshade_gbuffer_cache_total{result=\"miss\"} " + std::to_string(misses)), std::string::npos) << m;

  // Rigs: one part per rig, named, each the same as the one-rig request with its lights.
  json rigs = shade;
  const json dim = json::array({{{"type", "directional"}, {"direction", {0, -1, 0}}, {"intensity", 0.3}}});
  rigs["rigs"] = json::array({{{"name", "key"}}, {{"name", "dim"}, {"lights", dim}}, json::object()});
  r = post_json("/v1/shade", rigs);
  ASSERT_EQ(r->status, 200) << r->body;
  EXPECT_EQ(r->get_header_value("X-Clshade-Frames"), "3");
  const std::vector<std::uint8_t> bytes(r->body.begin(), r->body.end());
  const std::vector<ExrPartInfo> parts = inspect_exr(bytes);
  ASSERT_EQ(parts.size(), 3u);
  EXPECT_EQ(parts[0].name, "frame0000");
  EXPECT_EQ(parts[0].string_attributes.at("clshade/rig"), "key");
  EXPECT_EQ(parts[1].string_attributes.at("clshade/rig"), "dim");
  EXPECT_EQ(parts[2].string_attributes.at("clshade/rig"), "rig2");
  const std::vector<Frame> relit = decode(r->body);
  json one = shade;
  const std::vector<Frame> single = decode(post_json("/v1/shade", one)->body);
  EXPECT_TRUE(planes_equal(relit[0].rgba, single[0].rgba));
  EXPECT_TRUE(planes_equal(relit[2].rgba, single[0].rgba));
  one["lights"] = dim;
  EXPECT_TRUE(planes_equal(relit[1].rgba, decode(post_json("/v1/shade", one)->body)[0].rgba));
  EXPECT_FALSE(planes_equal(relit[1].rgba, relit[0].rgba));

  auto expect_path = [&](const json& body, int status, const std::string& path, const std::string& words) {
    auto a = post_json("/v1/shade", body);
    expect_clean_error(a, status, status == 422 ? "over_limit" : "invalid_request");
    const json e = body_json(a);
    EXPECT_EQ(e.value("path", std::string()), path) << body.dump();
    EXPECT_NE(e.value("message", std::string()).find(words), std::string::npos) << e.dump();
  };
  json bad = shade;
  bad["rigs"] = json::array();
  expect_path(bad, 400, "/rigs", "must not be empty");
  bad["rigs"] = json::array();
  for (int i = 0; i < 257; ++i) bad["rigs"].push_back(json::object());
  expect_path(bad, 400, "/rigs", "at most 256 rigs");
  bad = shade;
  bad["rigs"] = json::array({{{"lights", json::array({{{"type", "spot"}}})}}});
  expect_path(bad, 400, "/rigs/0/lights/0/position", "required");
  bad = shade;
  bad["object_materials"] = {"gold"};
  expect_path(bad, 400, "/object_materials", "object id 1");
  bad = shade;
  bad["width"] = 32;
  expect_path(bad, 400, "/width", "24");
  bad = shade;
  bad["gbuffer"] = "sha256:" + std::string(64, 'c');
  expect_path(bad, 400, "/gbuffer", "no G-buffer with this id");
  bad = shade;
  bad["outputs"] = {{"channels", {"rgba", "z"}}};
  expect_path(bad, 400, "/outputs/channels/1", "no such channel");

  // Uploads: no N, a NaN, an infinity outside Z: 422 naming the problem.
  Frame f = direct[0];
  f.normal.clear();
  Outputs o;
  o.channels = {OutputChannel::p, OutputChannel::id};
  o.pixel_type = PixelType::float32;
  auto exr = [](const Frame& fr, const Outputs& out) {
    const auto b = encode_exr({fr}, out, false);
    return std::string(b.begin(), b.end());
  };
  auto a = c.Post("/v1/gbuffers", exr(f, o), "image/x-exr");
  expect_clean_error(a, 422, "invalid_gbuffer");
  EXPECT_NE(body_json(a).value("message", std::string()).find("no N (N.X, N.Y, N.Z)"), std::string::npos) << a->body;
  o.channels = {OutputChannel::p, OutputChannel::n, OutputChannel::id};
  f = direct[0];
  f.position[5] = std::numeric_limits<float>::quiet_NaN();
  a = c.Post("/v1/gbuffers", exr(f, o), "image/x-exr");
  expect_clean_error(a, 422, "invalid_gbuffer");
  EXPECT_NE(body_json(a).value("message", std::string()).find("NaN value in channel group \"p\" at pixel (5, 0)"),
            std::string::npos)
      << a->body;
  f = direct[0];
  f.normal[24] = std::numeric_limits<float>::infinity();
  a = c.Post("/v1/gbuffers", exr(f, o), "image/x-exr");
  expect_clean_error(a, 422, "invalid_gbuffer");
  EXPECT_NE(body_json(a).value("message", std::string()).find("infinite value in channel group \"n\" at pixel (0, 1)"),
            std::string::npos)
      << a->body;
}

// The glTF both glTF-body tests render: a box of one base colour seen by two perspective cameras.
testing_gltf::Builder two_camera_box() {
  testing_gltf::Builder b;
  b.doc["materials"] = {{{"pbrMetallicRoughness", {{"baseColorFactor", {0.8, 0.3, 0.2, 1.0}}}}}};
  b.node({{"mesh", b.box_mesh(0)}});
  const int cam = b.camera({{"type", "perspective"}, {"perspective", {{"yfov", 0.8}, {"znear", 0.1}}}});
  b.node({{"camera", cam}, {"translation", {0, 0, 4}}});
  b.node({{"camera", cam}, {"translation", {1.5, 0, 3.5}}, {"rotation", {0, 0.2, 0, 0.9797958971}}});
  return b;
}

// POST /v1/render with a glTF 2.0 body (issue 14 part 2): the file's cameras are a batch unless
// ?camera= chooses one, lit by the headlight rig (its light follows each camera) when the file has no
// lights; .glb as model/gltf-binary; refusals name the problem.
TEST_F(HttpTest, GltfBodiesRenderAsScenes) {
  using testing_gltf::Builder;
  auto c = client();
  Builder b = two_camera_box();
  const testing_gltf::Bytes file = b.gltf();
  const std::string gltf(file.begin(), file.end());
  auto r = c.Post("/v1/render?width=32&height=24", gltf, "model/gltf+json");
  ASSERT_EQ(r->status, 200) << r->body;
  EXPECT_EQ(r->get_header_value("X-Clshade-Frames"), "2");
  const std::vector<std::uint8_t> bytes(r->body.begin(), r->body.end());
  ASSERT_EQ(inspect_exr(bytes).size(), 2u) << "two cameras: a two-part EXR";
  const std::vector<Frame> batch = decode(r->body);
  ASSERT_EQ(batch.size(), 2u);
  for (const Frame& f : batch) {
    EXPECT_EQ(f.width, 32);
    EXPECT_EQ(f.height, 24);
    const std::size_t centre = 12 * 32 + 16;
    EXPECT_GT(f.rgba[centre], 0.05f) << "the headlight lights the box at the image centre";  // R of RGBA planes
    EXPECT_GT(f.rgba[3 * f.rgba.size() / 4 + centre], 0.5f) << "covered: alpha";
    // The contract's headlight rig, as `clshade render` lights the same file: a transparent background
    // (Drake's light blue belongs to Drake's route alone).
    for (int k = 0; k < 4; ++k) EXPECT_EQ(f.rgba[k * f.rgba.size() / 4], 0.0f) << "uncovered corner, channel " << k;
  }
  EXPECT_FALSE(planes_equal(batch[0].rgba, batch[1].rgba));
  // One camera chosen: a single part, the same image as that camera's part of the batch (the rig's
  // camera light follows each camera, so each frame of the batch is lit as it would be alone).
  r = c.Post("/v1/render?width=32&height=24&camera=1", gltf, "model/gltf+json");
  ASSERT_EQ(r->status, 200) << r->body;
  const std::vector<Frame> one = decode(r->body);
  ASSERT_EQ(one.size(), 1u);
  EXPECT_TRUE(planes_equal(one[0].rgba, batch[1].rgba));

  // The same document as .glb (the buffer in the BIN chunk).
  json doc = b.doc;
  doc["buffers"] = {{{"byteLength", b.bin.size()}}};
  std::string js = doc.dump();
  while (js.size() % 4) js += ' ';
  testing_gltf::Bytes bin = b.bin;
  while (bin.size() % 4) bin.push_back(0);
  std::string glb = "glTF";
  auto u32 = [&](std::uint32_t v) {
    for (int k = 0; k < 4; ++k) glb += static_cast<char>((v >> (8 * k)) & 0xFF);
  };
  u32(2);
  u32(static_cast<std::uint32_t>(12 + 8 + js.size() + 8 + bin.size()));
  u32(static_cast<std::uint32_t>(js.size()));
  u32(0x4E4F534A);  // "JSON"
  glb += js;
  u32(static_cast<std::uint32_t>(bin.size()));
  u32(0x004E4942);  // "BIN\0"
  glb.append(bin.begin(), bin.end());
  r = c.Post("/v1/render?width=32&height=24", glb, "model/gltf-binary");
  ASSERT_EQ(r->status, 200) << r->body;
  const std::vector<Frame> from_glb = decode(r->body);
  ASSERT_EQ(from_glb.size(), 2u);
  EXPECT_TRUE(planes_equal(from_glb[0].rgba, batch[0].rgba));

  auto refused = [&](const std::string& body, const std::string& type, const std::string& query, int status,
                     const std::string& words) {
    auto a = c.Post("/v1/render" + query, body, type);
    ASSERT_TRUE(a) << words;
    EXPECT_EQ(a->status, status) << a->body;
    const json e = body_json(a);
    EXPECT_NE(e.value("message", std::string()).find(words), std::string::npos) << a->body;
  };
  json v1 = {{"asset", {{"version", "1.0"}}}, {"meshes", json::object()}};
  refused(v1.dump(), "model/gltf+json", "", 422, "glTF 1.0");
  Builder lines;
  lines.node({{"mesh", lines.box_mesh(-1, 1)}});  // LINES only
  lines.node({{"camera", lines.camera({{"type", "perspective"}, {"perspective", {{"yfov", 0.8}, {"znear", 0.1}}}})}});
  const testing_gltf::Bytes lf = lines.gltf();
  refused(std::string(lf.begin(), lf.end()), "model/gltf+json", "", 422, "no triangles");
  json external = b.doc;
  external["buffers"] = {{{"byteLength", b.bin.size()}, {"uri", "http://example.com/box.bin"}}};
  refused(external.dump(), "model/gltf+json", "", 422, "external URI");
  // A server reads no file: a URI with '+' or %2B is refused as written, naming its path.
  for (const char* uri : {"a+b.bin", "a%2Bb.bin"}) {
    external["buffers"][0]["uri"] = uri;
    refused(external.dump(), "model/gltf+json", "", 422, std::string("/buffers/0/uri: external URI '") + uri + "' refused");
  }
  refused(std::string("glTF\x02\x00\x00\x00garbage", 15), "model/gltf-binary", "", 422, "");
  refused(gltf, "model/gltf+json", "?camera=2", 400, "camera 2 does not exist");
  refused(gltf, "model/gltf+json", "?width=0", 400, "width must be one integer");
  refused(gltf, "model/gltf+json", "?size=3", 400, "unknown query parameter size");
  expect_clean_error(c.Post("/v1/jobs", gltf, "model/gltf+json"), 415, "unsupported_media_type");
}

// A textured GLB (the 4x4 test PNG in a bufferView, nearest filter): rendered textured as a glTF body;
// uploaded to /v1/meshes, it keeps its material and image (stored mesh v4), so a scene naming it
// without a material renders textured and one with a material uses that; bad images are 422s
// naming their JSON path; DELETE takes the mesh and its texture.
TEST_F(HttpTest, TexturedGlbBodiesAndUploadsRenderTextured) {
  using testing_gltf::Builder;
  auto c = client();
  const json nearest = {{"magFilter", 9728}, {"minFilter", 9728}};
  // The textured quad GLB; `metal`: without metallicFactor, so glTF's default 1.
  auto textured = [&](const testing_gltf::Bytes& png, bool metal) {
    Builder b;
    const int tex = b.texture(b.image(png), b.sampler(nearest));
    b.node({{"mesh", b.quad_mesh(b.material(tex))}});
    if (metal) b.doc["materials"][0]["pbrMetallicRoughness"].erase("metallicFactor");
    b.node({{"camera", b.camera({{"type", "orthographic"},
                                 {"orthographic", {{"xmag", 1}, {"ymag", 1}, {"znear", 0.1}, {"zfar", 10}}}})},
            {"translation", {0, 0, 2}}});
    const testing_gltf::Bytes g = b.glb();
    return std::string(g.begin(), g.end());
  };
  const std::string glb = textured(testing_gltf::png_4x4(), false);
  // As a glTF body: texel (0, 0) is blue (sRGB 20, 10, 250), texel (3, 3) yellow (230, 250, 145).
  auto r = c.Post("/v1/render?width=8&height=8", glb, "model/gltf-binary");
  ASSERT_EQ(r->status, 200) << r->body;
  EXPECT_FALSE(r->has_header("X-Clshade-Warning")) << r->get_header_value("X-Clshade-Warning");
  const Frame body = decode(r->body).at(0);
  const std::size_t n = body.pixel_count(), top_left = 0, bottom_right = 63;
  EXPECT_GT(body.rgba[2 * n + top_left], 4 * body.rgba[top_left]) << "blue texel";
  EXPECT_GT(body.rgba[bottom_right], 1.5 * body.rgba[2 * n + bottom_right]) << "yellow texel";

  // Uploaded: the material and its image are kept.
  r = c.Post("/v1/meshes?format=glb", glb, "application/octet-stream");
  ASSERT_EQ(r->status, 201) << r->body;
  const json meta = body_json(r);
  EXPECT_EQ(meta.value("materials", -1), 1);
  EXPECT_EQ(meta.value("textures", -1), 1);
  EXPECT_EQ(meta["warnings"], json::array());
  {  // the same quad as a metal (metallicFactor absent: glTF's 1): its texture cannot show, and both
     // the upload and a render say so
    const std::string metal = textured(testing_gltf::png_4x4(), true);
    auto u = c.Post("/v1/meshes?format=glb", metal, "application/octet-stream");
    ASSERT_EQ(u->status, 201) << u->body;
    const json w = body_json(u)["warnings"];
    ASSERT_EQ(w.size(), 1u) << u->body;
    EXPECT_NE(w[0].get<std::string>().find("/materials/0: metallicFactor 1"), std::string::npos) << w[0];
    u = c.Post("/v1/render?width=8&height=8", metal, "model/gltf-binary");
    ASSERT_EQ(u->status, 200) << u->body;
    EXPECT_NE(u->get_header_value("X-Clshade-Warning").find("metallicFactor 1"), std::string::npos)
        << u->get_header_value("X-Clshade-Warning");
  }
  const std::string id = meta.value("id", std::string());
  json scene = test_scene(16, 16);
  scene["objects"] = json::array({{{"mesh", id}}});
  scene["camera"] = camera_at(0.3, 0.2, 3);
  scene["outputs"] = {{"channels", {"albedo", "id"}}, {"pixel_type", "float"}};
  r = post_json("/v1/render", scene);
  ASSERT_EQ(r->status, 200) << r->body;
  const Frame f = decode(r->body).at(0);
  // Nearest filtering: every covered pixel's albedo is one texel's colour, decoded from sRGB.
  auto srgb8 = [](int c8) {
    const double x = c8 / 255.0;
    return x <= 0.04045 ? x / 12.92 : std::pow((x + 0.055) / 1.055, 2.4);
  };
  std::set<int> seen;
  std::size_t covered = 0;
  for (std::size_t i = 0; i < f.pixel_count(); ++i) {
    if (f.id[i] == kEmptyId) continue;
    ++covered;
    int found = -1;
    for (int t = 0; t < 16 && found < 0; ++t) {
      bool all = true;
      for (int k = 0; k < 3; ++k)
        all = all && std::fabs(f.albedo[std::size_t(k) * f.pixel_count() + i] -
                               srgb8(testing_gltf::texel_4x4(t % 4, t / 4, k))) < 1e-4;
      if (all) found = t;
    }
    EXPECT_GE(found, 0) << "pixel " << i << ": albedo " << f.albedo[i] << " is no texel's colour";
    seen.insert(found);
  }
  EXPECT_GT(covered, 60u);
  EXPECT_GE(seen.size(), 8u) << "most texels are seen";
  // A scene material wins over the mesh's own.
  scene["objects"][0]["material"] = "gold";
  r = post_json("/v1/render", scene);
  ASSERT_EQ(r->status, 200) << r->body;
  const Frame g = decode(r->body).at(0);
  const double gold = materials_json()["gold"]["kd"][0].get<double>();
  for (std::size_t i = 0; i < g.pixel_count(); ++i) {
    if (g.id[i] == kEmptyId) continue;
    ASSERT_NEAR(g.albedo[i], gold, 1e-6) << "pixel " << i;
  }

  // The material's other Phong terms travel with the stored mesh too (mesh format v5): a black, matte
  // quad whose glTF material is emissive, under no light and no ambient light, is its emissiveFactor
  // exactly on every covered pixel.
  {
    Builder e;
    e.doc["materials"] = {{{"pbrMetallicRoughness", {{"baseColorFactor", {0, 0, 0, 1}}, {"metallicFactor", 0}}},
                           {"emissiveFactor", {0.25, 0.5, 1}}}};
    e.node({{"mesh", e.quad_mesh(0)}});
    const testing_gltf::Bytes eg = e.glb();
    auto u = c.Post("/v1/meshes?format=glb", std::string(eg.begin(), eg.end()), "application/octet-stream");
    ASSERT_EQ(u->status, 201) << u->body;
    json es = test_scene(16, 16);
    es["objects"] = json::array({{{"mesh", body_json(u).value("id", std::string())}}});
    es["camera"] = camera_at(0.3, 0.2, 3);
    es["lights"] = json::array();
    es["ambient"] = {0, 0, 0};
    es["outputs"] = {{"channels", {"rgba", "id"}}, {"pixel_type", "float"}};
    auto rr = post_json("/v1/render", es);
    ASSERT_EQ(rr->status, 200) << rr->body;
    const Frame ef = decode(rr->body).at(0);
    std::size_t lit = 0;
    for (std::size_t i = 0; i < ef.pixel_count(); ++i) {
      if (ef.id[i] == kEmptyId) continue;
      ++lit;
      for (std::size_t k = 0; k < 3; ++k)
        ASSERT_EQ(ef.rgba[k * ef.pixel_count() + i], (k == 0 ? 0.25f : k == 1 ? 0.5f : 1.0f)) << "pixel " << i << " channel " << k;
    }
    EXPECT_GT(lit, 20u);
  }

  // Bad images: 422 naming the JSON path, nothing stored.
  auto refused = [&](const std::string& file, const std::string& code, const std::string& words) {
    auto a = c.Post("/v1/meshes?format=glb", file, "application/octet-stream");
    expect_clean_error(a, 422, code);
    EXPECT_NE(body_json(a).value("message", std::string()).find(words), std::string::npos) << a->body;
    a = c.Post("/v1/render", file, "model/gltf-binary");
    expect_clean_error(a, 422, code);
    EXPECT_NE(body_json(a).value("message", std::string()).find(words), std::string::npos) << a->body;
  };
  const std::string junk = "this is not an image";
  refused(textured(testing_gltf::Bytes(junk.begin(), junk.end()), false), "invalid_mesh", "glb: /images/0: image: ");
  Builder bad = Builder();
  bad.node({{"mesh", bad.quad_mesh(bad.material(3))}});
  const testing_gltf::Bytes bg = bad.glb();
  refused(std::string(bg.begin(), bg.end()), "invalid_mesh", "/materials/0/pbrMetallicRoughness/baseColorTexture/index");

  // DELETE removes the stored mesh and with it the image inside it (one blob, nothing left behind).
  const std::string blob = server_->store() + "/meshes/" + id.substr(7) + ".mesh";
  EXPECT_TRUE(fs::exists(blob));
  r = c.Delete(("/v1/meshes/" + id).c_str());
  EXPECT_EQ(r->status, 204) << r->body;
  EXPECT_FALSE(fs::exists(blob));
  EXPECT_EQ(c.Get(("/v1/meshes/" + id).c_str())->status, 404);
  // and a render naming it is a 400, though the worker that rendered it before still caches it.
  scene["objects"][0].erase("material");
  r = post_json("/v1/render", scene);
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/objects/0/mesh") << r->body;
}

// A glTF uploaded to /v1/scenes and named by a JSON wrapper on /v1/render and /v1/jobs (issue 14
// part 2): the wrapper alone renders what the file as a body renders; gltf_camera, camera(s),
// lights, ambient and outputs override the file; refusals name the wrapper's JSON path.
TEST_F(HttpTest, GltfWrapperNamesAnUploadedScene) {
  using testing_gltf::Builder;
  auto c = client();
  Builder b = two_camera_box();
  const testing_gltf::Bytes file = b.gltf();
  const std::string gltf(file.begin(), file.end());
  auto r = c.Post("/v1/scenes", gltf, "model/gltf+json");
  ASSERT_EQ(r->status, 201) << r->body;
  const json meta = body_json(r);
  const std::string id = meta.value("id", std::string());
  EXPECT_EQ(meta.value("cameras", 0), 2);
  EXPECT_EQ(meta.value("format", std::string()), "gltf");
  EXPECT_EQ(c.Post("/v1/scenes", gltf, "model/gltf+json")->status, 200) << "the same bytes again";
  EXPECT_EQ(c.Get("/v1/scenes/" + id)->status, 200);
  expect_clean_error(c.Post("/v1/scenes", "{\"asset\": {\"version\": \"1.0\"}}", "model/gltf+json"), 422,
                     "invalid_mesh");
  expect_clean_error(c.Post("/v1/scenes", gltf, "model/obj"), 415, "unsupported_media_type");

  // The wrapper alone == the file as the body (both cameras, the headlight rig).
  r = c.Post("/v1/render?width=32&height=24", gltf, "model/gltf+json");
  ASSERT_EQ(r->status, 200) << r->body;
  const std::vector<Frame> body_batch = decode(r->body);
  ASSERT_EQ(body_batch.size(), 2u);
  r = post_json("/v1/render", {{"gltf", id}, {"width", 32}, {"height", 24}});
  ASSERT_EQ(r->status, 200) << r->body;
  const std::vector<Frame> batch = decode(r->body);
  ASSERT_EQ(batch.size(), 2u);
  for (int i = 0; i < 2; ++i) EXPECT_TRUE(planes_equal(batch[i].rgba, body_batch[i].rgba)) << "camera " << i;
  r = post_json("/v1/render", {{"gltf", id}, {"width", 32}, {"height", 24}, {"gltf_camera", 1}});
  ASSERT_EQ(r->status, 200) << r->body;
  ASSERT_EQ(decode(r->body).size(), 1u);
  EXPECT_TRUE(planes_equal(decode(r->body)[0].rgba, batch[1].rgba));

  // The parsed file is cached per worker (shared with Drake's route): each worker parses it once,
  // whatever the size or camera asked; the answers and /metrics say which call hit.
  const std::string m0 = c.Get("/metrics")->body;
  int hits = 0, misses = 0;
  for (int k = 0; k < 6; ++k) {
    r = post_json("/v1/render", {{"gltf", id}, {"width", 16 + k}, {"height", 12}, {"gltf_camera", k % 2}});
    ASSERT_EQ(r->status, 200) << r->body;
    const std::string cache = r->get_header_value("X-Clshade-Scene-Cache");
    ASSERT_TRUE(cache == "hit" || cache == "miss") << cache;
    ++(cache == "hit" ? hits : misses);
  }
  EXPECT_LE(misses, 2) << "at most one parse per worker (2 workers)";
  EXPECT_GE(hits, 4);
  const std::string m1 = c.Get("/metrics")->body;
  const char* kHit = "clshade_gltf_scene_cache_total{result=\"hit\"}";
  const char* kMiss = "clshade_gltf_scene_cache_total{result=\"miss\"}";
  EXPECT_EQ(metric_value(m1, kHit) - metric_value(m0, kHit), std::uint64_t(hits)) << m1;
  EXPECT_EQ(metric_value(m1, kMiss) - metric_value(m0, kMiss), std::uint64_t(misses)) << m1;

  // Overrides: three contract cameras, no lights and no ambient (the covered box is black: the
  // headlight rig is not used), the outputs asked for.
  const json look = {{"eye", {0, 0, 4}}, {"target", {0, 0, 0}}, {"projection", "perspective"}, {"fovy", 45},
                     {"near", 0.1},      {"far", 50}};
  json over = {{"gltf", id},
               {"width", 32},
               {"height", 24},
               {"cameras", {look, look, look}},
               {"lights", json::array()},
               {"ambient", {0, 0, 0}},
               {"outputs", {{"channels", {"rgba", "id"}}, {"pixel_type", "float"}}}};
  r = post_json("/v1/render", over);
  ASSERT_EQ(r->status, 200) << r->body;
  EXPECT_EQ(r->get_header_value("X-Clshade-Frames"), "3");
  const std::vector<Frame> dark = decode(r->body);
  ASSERT_EQ(dark.size(), 3u);
  const std::size_t centre = 12 * 32 + 16, n = 32 * 24;
  ASSERT_EQ(dark[0].id.size(), n) << "the id output was asked for";
  EXPECT_NE(dark[0].id[centre], kEmptyId) << "the box covers the centre";
  EXPECT_EQ(dark[0].rgba[centre], 0.0f) << "no lights, no ambient: black";
  EXPECT_EQ(dark[0].rgba[3 * n + centre], 1.0f) << "covered";
  over["lights"] = {{{"type", "directional"}, {"direction", {0, 0, -1}}, {"intensity", 1.0}}};
  r = post_json("/v1/render", over);
  ASSERT_EQ(r->status, 200) << r->body;
  EXPECT_GT(decode(r->body)[0].rgba[centre], 0.05f) << "the wrapper's light lights the box";

  // As a job: frames are the cameras, the result the image /v1/render answers.
  r = post_json("/v1/jobs", over);
  ASSERT_EQ(r->status, 202) << r->body;
  const std::string job = body_json(r).value("id", std::string());
  EXPECT_EQ(body_json(r).value("frames_total", 0), 3);
  const json end = wait_job(c, job);
  ASSERT_EQ(end.value("state", std::string()), "done") << end.dump();
  r = c.Get("/v1/jobs/" + job + "/result");
  ASSERT_EQ(r->status, 200);
  const std::vector<Frame> from_job = decode(r->body);
  ASSERT_EQ(from_job.size(), 3u);
  const std::vector<Frame> lit = decode(post_json("/v1/render", over)->body);
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(planes_equal(from_job[i].rgba, lit[i].rgba)) << "frame " << i;

  auto refused = [&](const json& body, int status, const std::string& path) {
    auto a = post_json("/v1/render", body);
    ASSERT_TRUE(a);
    EXPECT_EQ(a->status, status) << a->body;
    EXPECT_EQ(body_json(a).value("path", std::string()), path) << a->body;
  };
  refused({{"gltf", "sha256:" + std::string(64, 'd')}}, 400, "/gltf");
  refused({{"gltf", "box.gltf"}}, 400, "/gltf");
  refused({{"gltf", id}, {"objects", json::array()}}, 400, "/objects");
  refused({{"gltf", id}, {"gltf_camera", 2}}, 400, "/gltf_camera");
  refused({{"gltf", id}, {"gltf_camera", 0}, {"camera", look}}, 400, "/gltf_camera");
  refused({{"gltf", id}, {"cameras", json::array()}}, 400, "/cameras");
  refused({{"gltf", id}, {"lights", {{{"type", "sun"}}}}}, 400, "/lights/0/type");
  refused({{"gltf", id}, {"outputs", {{"channels", {"colour"}}}}}, 400, "/outputs/channels/0");
  refused({{"gltf", id}, {"width", 0}}, 400, "/width");
  r = post_json("/v1/jobs", {{"gltf", id}, {"gltf_camera", 7}});
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/gltf_camera");
  ASSERT_EQ(c.Delete("/v1/scenes/" + id)->status, 204);
  refused({{"gltf", id}}, 400, "/gltf");
}

// A relight body as a job: frames are rigs, the result the multi-part EXR /v1/shade answers, each
// frame its rig's part; progress, cancel and refusals at submit as for render jobs.
TEST_F(HttpTest, RelightJobRigsAsFrames) {
  auto c = client();
  json scene = test_scene(24, 16);
  scene["outputs"] = {{"channels", {"rgba", "p", "n", "id"}}, {"pixel_type", "float"}};
  auto r = post_json("/v1/render", scene);
  ASSERT_EQ(r->status, 200) << r->body;
  auto up = c.Post("/v1/gbuffers", r->body, "image/x-exr");
  ASSERT_EQ(up->status, 201) << up->body;
  const std::string gid = body_json(up).value("id", std::string());
  json body = relight_request(scene, gid, {{"channels", {"rgba", "id"}}, {"pixel_type", "float"}});
  const json dim = json::array({{{"type", "directional"}, {"direction", {0, -1, 0}}, {"intensity", 0.3}}});
  body["rigs"] = json::array({{{"name", "key"}}, {{"name", "dim"}, {"lights", dim}}, {{"ambient", {0.2, 0.1, 0.0}}}});
  r = post_json("/v1/shade", body);
  ASSERT_EQ(r->status, 200) << r->body;
  const std::vector<Frame> want = decode(r->body);
  ASSERT_EQ(want.size(), 3u);

  auto gbuffer_lookups = [&] {
    const std::string m = c.Get("/metrics")->body;
    return metric_value(m, "clshade_gbuffer_cache_total{result=\"hit\"}") +
           metric_value(m, "clshade_gbuffer_cache_total{result=\"miss\"}");
  };
  const std::uint64_t lookups_before = gbuffer_lookups();
  r = post_json("/v1/jobs", body);
  ASSERT_EQ(r->status, 202) << r->body;
  const json job = body_json(r);
  const std::string id = job.value("id", std::string());
  EXPECT_EQ(job.value("kind", std::string()), "relight");
  EXPECT_EQ(job.value("frames_total", 0), 3);
  EXPECT_TRUE(fs::exists(server_->store() + "/jobs/" + id + "/relight.json"));
  const json end = wait_job(c, id);
  ASSERT_EQ(end.value("state", std::string()), "done") << end.dump();
  EXPECT_EQ(end.value("frames_done", 0), 3);
  EXPECT_TRUE(end["timings"].contains("shade")) << end.dump();
  EXPECT_GE(gbuffer_lookups(), lookups_before + 1) << "the job's worker calls count their G-buffer cache lookups";
  r = c.Get("/v1/jobs/" + id + "/result");
  ASSERT_EQ(r->status, 200);
  const std::vector<std::uint8_t> bytes(r->body.begin(), r->body.end());
  const std::vector<ExrPartInfo> parts = inspect_exr(bytes);
  ASSERT_EQ(parts.size(), 3u);
  EXPECT_EQ(parts[0].string_attributes.at("clshade/rig"), "key");
  EXPECT_EQ(parts[1].string_attributes.at("clshade/rig"), "dim");
  EXPECT_EQ(parts[2].string_attributes.at("clshade/rig"), "rig2");
  const std::vector<Frame> result = decode(r->body);
  ASSERT_EQ(result.size(), 3u);
  for (int n = 0; n < 3; ++n) {
    EXPECT_TRUE(planes_equal(result[n].rgba, want[n].rgba)) << "rig " << n;
    EXPECT_EQ(result[n].id, want[n].id) << "rig " << n;
    auto f = c.Get("/v1/jobs/" + id + "/frames/" + std::to_string(n));
    ASSERT_EQ(f->status, 200);
    const auto one = decode(f->body);
    ASSERT_EQ(one.size(), 1u);
    EXPECT_TRUE(planes_equal(one[0].rgba, want[n].rgba)) << "frame " << n;
  }
  EXPECT_FALSE(planes_equal(result[0].rgba, result[1].rgba));
  r = c.Get("/v1/jobs");
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(body_json(r)["jobs"][0].value("kind", std::string()), "relight");

  // Refused at submit, with the path /v1/shade names: an unknown G-buffer, ids beyond object_materials.
  json bad = body;
  bad["gbuffer"] = "sha256:" + std::string(64, 'c');
  r = post_json("/v1/jobs", bad);
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/gbuffer");
  bad = body;
  bad["rigs"][1]["object_materials"] = {"gold"};
  r = post_json("/v1/jobs", bad);
  expect_clean_error(r, 400, "invalid_request");
  EXPECT_EQ(body_json(r).value("path", std::string()), "/rigs/1/object_materials") << r->body;

  // Cancel between rigs; the job holds its G-buffer while it is unfinished (its owner may delete it).
  json many = body;
  many["rigs"] = json::array();
  for (int i = 0; i < 6; ++i) many["rigs"].push_back(json::object());
  r = c.Post("/v1/jobs", {{"X-Clshade-Test-Hook", "slow:600"}}, many.dump(), "application/json");
  ASSERT_EQ(r->status, 202) << r->body;
  const std::string slow = body_json(r).value("id", std::string());
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  r = c.Delete("/v1/jobs/" + slow);
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(body_json(r).value("state", std::string()), "cancelled") << r->body;
  const json stopped = wait_job(c, slow, 10);
  EXPECT_EQ(stopped.value("state", std::string()), "cancelled");
  EXPECT_LT(stopped.value("frames_done", 99), 6);
  expect_clean_error(c.Get("/v1/jobs/" + slow + "/result"), 409, "not_ready");
}

// The CLI's remote mode against a live server.
TEST_F(HttpTest, CliRemoteMode) {
#ifndef CLSHADE_CLI_EXE
  GTEST_SKIP() << "no CLI binary";
#else
  if (!fs::exists(CLSHADE_CLI_EXE)) GTEST_SKIP() << "no CLI binary at " << CLSHADE_CLI_EXE;
  const std::string url = "http://127.0.0.1:" + std::to_string(server_->port());
  auto run = [&](const std::string& args, std::string* out = nullptr) {
    const std::string cmd = std::string(CLSHADE_CLI_EXE) + " --server " + url + " " + args + " > " + dir_ +
                            "/cli.out 2> " + dir_ + "/cli.err";
    const int st = std::system(cmd.c_str());
    if (out) *out = read_text(dir_ + "/cli.out") + read_text(dir_ + "/cli.err");
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  };
  const std::vector<std::uint8_t> ply = write_ply(make_torus(0.5f, 0.2f, 16, 8));
  std::ofstream(dir_ + "/torus.ply", std::ios::binary).write(reinterpret_cast<const char*>(ply.data()), ply.size());
  json scene = test_scene(24, 16);
  scene["objects"][0]["mesh"] = "part:torus";
  std::ofstream(dir_ + "/scene.json") << scene.dump();
  std::string out;
  EXPECT_EQ(run("upload " + dir_ + "/torus.ply", &out), 0) << out;
  EXPECT_NE(out.find("sha256:"), std::string::npos);
  EXPECT_EQ(run("render " + dir_ + "/scene.json -o " + dir_ + "/out.exr --mesh torus=" + dir_ + "/torus.ply", &out), 0)
      << out;
  EXPECT_EQ(decode(read_text(dir_ + "/out.exr")).size(), 1u);
  json batch = test_scene(16, 16, 2);
  std::ofstream(dir_ + "/batch.json") << batch.dump();
  EXPECT_EQ(run("submit " + dir_ + "/batch.json --wait -o " + dir_ + "/batch.exr", &out), 0) << out;
  EXPECT_NE(out.find("2/2 frames"), std::string::npos) << out;
  EXPECT_EQ(decode(read_text(dir_ + "/batch.exr")).size(), 2u);
  EXPECT_EQ(run("jobs", &out), 0);
  const std::string job = out.substr(0, out.find(' '));
  EXPECT_EQ(job.rfind("job-", 0), 0u) << out;
  EXPECT_EQ(run("fetch " + job + " -o " + dir_ + "/fetched.exr", &out), 0) << out;
  EXPECT_EQ(read_text(dir_ + "/fetched.exr"), read_text(dir_ + "/batch.exr"));
  EXPECT_EQ(run("cancel " + job, &out), 0) << out;  // finished: left alone
  EXPECT_EQ(out, job + " done\n");
  EXPECT_EQ(run("fetch " + job + " -o " + dir_ + "/again.exr", &out), 0) << "cancel kept the finished job: " << out;
  EXPECT_EQ(run("delete " + job, &out), 0) << out;
  EXPECT_EQ(out, job + " removed\n");
  EXPECT_EQ(run("fetch " + job + " -o " + dir_ + "/gone.exr", &out), 2) << out;
  EXPECT_EQ(run("info", &out), 0);
  EXPECT_NE(out.find("\"limits\""), std::string::npos);
  // A bad request: exit 2 and the server's message with the JSON path.
  scene["camera"]["fovy"] = 500;
  std::ofstream(dir_ + "/bad.json") << scene.dump();
  EXPECT_EQ(run("render " + dir_ + "/bad.json -o " + dir_ + "/bad.exr --mesh torus=" + dir_ + "/torus.ply", &out), 2);
  EXPECT_NE(out.find("/camera/fovy"), std::string::npos) << out;
  EXPECT_EQ(run("fetch job-" + std::string(32, '0') + " -o " + dir_ + "/x.exr", &out), 2);
  // A server that is not there: exit 1.
  const std::string cmd = std::string(CLSHADE_CLI_EXE) + " --server http://127.0.0.1:1 info > /dev/null 2>&1";
  const int st = std::system(cmd.c_str());
  EXPECT_EQ(WEXITSTATUS(st), 1);
#endif
}

// --- access: API keys (server/http/auth.h wired into the edge) -----------------------------------

struct KeyFile {
  std::string path;
  void write(const std::vector<std::tuple<std::string, std::string, std::string>>& keys) const {
    json a = json::array();
    for (const auto& [tenant, key, role] : keys)
      a.push_back({{"tenant", tenant}, {"key", "sha256:" + sha256_hex(key)}, {"role", role}});
    const std::string tmp = path + ".tmp";
    std::ofstream(tmp) << a.dump();
    fs::rename(tmp, path);
  }
};

httplib::Headers bearer(const std::string& key) { return {{"Authorization", "Bearer " + key}}; }

constexpr const char* kAlpha = "alpha-key-0123456789abcdef0123456789abcdef";
constexpr const char* kAdmin = "ops-key-fedcba9876543210fedcba9876543210";

class HttpAccess : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = test_out_dir();
    keys_.path = dir_ + "/keys.json";
    keys_.write({{"alpha", kAlpha, "user"}, {"ops", kAdmin, "admin"}});
    auto flags = default_flags();
    flags.insert(flags.end(), {"--api-keys", keys_.path, "--auth-fail-burst", "6", "--auth-fail-window-s", "600"});
    server_ = std::make_unique<ServerProcess>(dir_ + "/store", flags, 1);
    ASSERT_TRUE(server_->wait_ready()) << server_->log();  // /readyz needs no key
  }
  httplib::Result get(const std::string& path, const httplib::Headers& h = {}) { return server_->client().Get(path, h); }
  std::string dir_;
  KeyFile keys_;
  std::unique_ptr<ServerProcess> server_;
};

void expect_unauthorized(const httplib::Result& r, const std::string& why) {
  ASSERT_TRUE(r) << why;
  EXPECT_EQ(r->status, 401) << why << ": " << r->body;
  EXPECT_NE(r->get_header_value("WWW-Authenticate").find("Bearer"), std::string::npos) << why;
  const json j = json::parse(r->body, nullptr, false);
  EXPECT_EQ(j.value("error", std::string()), "unauthorized") << why << ": " << r->body;
  EXPECT_EQ(r->body.find(kAlpha), std::string::npos);
}

TEST_F(HttpAccess, KeysRolesAndClearRefusals) {
  EXPECT_EQ(get("/healthz")->status, 200);
  EXPECT_EQ(get("/openapi.json")->status, 200);
  expect_unauthorized(get("/v1/info"), "no key");
  expect_unauthorized(get("/metrics"), "no key on /metrics");
  expect_unauthorized(get("/v1/jobs"), "no key on /v1/jobs");
  expect_unauthorized(get("/v1/info", bearer("wrong")), "unknown key");
  expect_unauthorized(get("/v1/info", bearer(std::string(kAlpha).substr(0, 20))), "truncated key");
  expect_unauthorized(get("/v1/info", {{"Authorization", "Bearer "}}), "empty Bearer");
  expect_unauthorized(get("/v1/info", {{"Authorization", "Basic !!!not-base64"}}), "malformed Basic");
  expect_unauthorized(get("/v1/info", {{"Authorization", "Bearer " + std::string(kAlpha)},
                                       {"Authorization", "Bearer wrong"}}),
                      "two Authorization headers");
  // A body route refuses before reading the body; Drake's route answers in plain text.
  auto r = server_->client().Post("/v1/render", test_scene().dump(), "application/json");
  expect_unauthorized(r, "render without a key");
  r = server_->client().Post("/render", "--x--\r\n", "multipart/form-data; boundary=x");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 401);
  EXPECT_EQ(r->get_header_value("Content-Type").rfind("text/plain", 0), 0u) << r->body;

  // A valid key, as Bearer and as Basic's password (any user name): the caller is named.
  r = get("/v1/info", bearer(kAlpha));
  ASSERT_EQ(r->status, 200) << r->body;
  json info = json::parse(r->body);
  EXPECT_EQ(info["auth"]["mode"], "api_keys");
  EXPECT_EQ(info["auth"]["tenant"], "alpha");
  EXPECT_EQ(info["auth"]["role"], "user");
  EXPECT_FALSE(info["auth"].contains("keys")) << "the key file's state is for admins";
  auto basic = server_->client();
  basic.set_basic_auth("clshade", kAlpha);
  r = basic.Get("/v1/info");
  ASSERT_EQ(r->status, 200) << r->body;
  r = server_->client().Post("/v1/render", bearer(kAlpha), test_scene().dump(), "application/json");
  ASSERT_EQ(r->status, 200) << r->body;
  r = get("/v1/info", bearer(kAdmin));
  ASSERT_EQ(r->status, 200) << r->body;
  info = json::parse(r->body);
  EXPECT_EQ(info["auth"]["role"], "admin");
  EXPECT_EQ(info["auth"]["keys"], 2);
  EXPECT_EQ(r->body.find(sha256_hex(kAlpha)), std::string::npos) << "no hash in /v1/info";
  r = get("/metrics", bearer(kAlpha));
  ASSERT_EQ(r->status, 200);
  const auto counted = [&](const std::string& reason) {
    const std::string key = "clshade_auth_failures_total{reason=\"" + reason + "\"} ";
    const auto at = r->body.find(key);
    return at == std::string::npos ? -1 : std::atoi(r->body.c_str() + at + key.size());
  };
  EXPECT_EQ(counted("missing"), 5) << r->body;      // info, metrics, jobs, render, Drake's route
  EXPECT_EQ(counted("unknown_key"), 2) << r->body;  // wrong, truncated
  EXPECT_GE(counted("malformed"), 2) << r->body;    // Basic, two headers (and the empty Bearer)
  // Failed attempts are logged with the client address, never with the key.
  const std::string log = server_->log();
  EXPECT_NE(log.find("\"auth_failed\""), std::string::npos);
  EXPECT_EQ(log.find(kAlpha), std::string::npos);
  EXPECT_EQ(log.find(std::string(kAlpha).substr(0, 20)), std::string::npos);
}

TEST_F(HttpAccess, FailedAttemptsAreThrottledPerAddress) {
  // The burst is 6 (SetUp); malformed and unknown credentials spend it, missing ones do not.
  for (int i = 0; i < 6; ++i) expect_unauthorized(get("/v1/info", bearer("guess-" + std::to_string(i))), "guess");
  auto r = get("/v1/info", bearer(kAlpha));
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 429) << "even a valid key waits once the address is throttled: " << r->body;
  EXPECT_FALSE(r->get_header_value("Retry-After").empty());
  EXPECT_EQ(get("/healthz")->status, 200);
}

TEST_F(HttpAccess, SighupRotatesKeysAndKeepsThemOnABadFile) {
  keys_.write({{"beta", "beta-key-1", "user"}});
  server_->signal(SIGHUP);
  bool rotated = false;
  for (int i = 0; i < 100 && !rotated; ++i) {
    auto r = get("/v1/info", bearer("beta-key-1"));
    rotated = r && r->status == 200;
    if (!rotated) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_TRUE(rotated) << server_->log();
  EXPECT_EQ(get("/v1/info", bearer(kAlpha))->status, 401);
  // A file that does not parse: the old keys stay, and the log says why.
  { std::ofstream(keys_.path) << "[{\"tenant\": \"x\", \"key\": \"plaintext\"}]"; }
  server_->signal(SIGHUP);
  bool logged = false;
  for (int i = 0; i < 100 && !logged; ++i) {
    logged = server_->log().find("the old keys stay") != std::string::npos;
    if (!logged) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_TRUE(logged) << server_->log();
  EXPECT_EQ(get("/v1/info", bearer("beta-key-1"))->status, 200);
}

// Key rotation under load: client threads call an authenticated route with a key that every file
// lists while the file is rewritten and SIGHUP sent again and again, half of the time mid-write (the
// server then reads a truncated file, which does not parse: the old keys stay). Not one of the
// steady key's requests may fail; the rotating key is the old one until the new file is loaded
// and the new one after.
TEST(HttpAccessRotation, SighupUnderLoadFailsNoRequestOfAValidKey) {
  const std::string dir = test_out_dir();
  const std::string path = dir + "/keys.json";
  const std::string steady = "steady-key-00112233445566778899aabbccddeeff";
  auto key_of = [](int i) { return "rotating-key-" + std::to_string(i) + "-0123456789abcdef0123456789"; };
  auto file_text = [&](int i) {
    json a = json::array();
    a.push_back({{"tenant", "steady"}, {"key", "sha256:" + sha256_hex(steady)}, {"role", "user"}});
    a.push_back({{"tenant", "rotating"}, {"key", "sha256:" + sha256_hex(key_of(i))}, {"role", "user"}});
    return a.dump(2);
  };
  { std::ofstream(path) << file_text(0); }
  auto flags = default_flags();
  // The rotating key's expected 401s count as failed attempts of 127.0.0.1, the address every
  // client here shares: a burst this large keeps the throttle out of this test (HttpAccess tests it).
  flags.insert(flags.end(), {"--api-keys", path, "--auth-fail-burst", "1000000", "--log-requests", "0"});
  ServerProcess server(dir + "/store", flags, 1);
  ASSERT_TRUE(server.wait_ready()) << server.log();

  std::atomic<bool> stop{false};
  std::atomic<long> sent{0}, failed{0};
  std::mutex mu;
  std::string first_failure;
  std::vector<std::thread> load;
  for (int t = 0; t < 4; ++t) {
    load.emplace_back([&] {
      httplib::Client c = server.client();  // keep-alive: one connection per thread, as a pipeline's client
      while (!stop) {
        auto r = c.Get("/v1/jobs", bearer(steady));
        ++sent;
        if (!r || r->status != 200) {
          ++failed;
          std::lock_guard<std::mutex> lock(mu);
          if (first_failure.empty())
            first_failure = r ? std::to_string(r->status) + " " + r->body : httplib::to_string(r.error());
        }
      }
    });
  }
  // Each SIGHUP logs one line, "re-read" or "the old keys stay": wait for the next one.
  auto count_in_log = [&](const std::string& what) {
    const std::string log = server.log();
    std::size_t n = 0;
    for (std::size_t at = log.find(what); at != std::string::npos; at = log.find(what, at + 1)) ++n;
    return n;
  };
  auto reloads = [&] { return count_in_log("clshade-server: SIGHUP: "); };
  auto hup_and_wait = [&](std::size_t before) {
    server.signal(SIGHUP);
    for (int k = 0; k < 400 && reloads() == before; ++k) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    return reloads() > before;
  };
  auto status_of = [&](const std::string& key) {
    auto r = server.client().Get("/v1/jobs", bearer(key));
    return r ? r->status : -1;
  };
  const int rotations = 12;
  int torn_reads = 0;
  for (int i = 1; i <= rotations; ++i) {
    const std::string text = file_text(i);
    if (i % 2 == 0) {
      // In place, SIGHUP in the middle of the write: the server reads half a file.
      std::ofstream out(path, std::ios::trunc);
      out << text.substr(0, text.size() / 2) << std::flush;
      const std::size_t kept = count_in_log("the old keys stay");
      ASSERT_TRUE(hup_and_wait(reloads())) << server.log();
      EXPECT_EQ(count_in_log("the old keys stay"), kept + 1) << "rotation " << i << ": half a file was loaded";
      ++torn_reads;
      EXPECT_EQ(status_of(key_of(i - 1)), 200) << "rotation " << i << ": the old key stops before a new file loaded";
      EXPECT_EQ(status_of(key_of(i)), 401) << "rotation " << i;
      out << text.substr(text.size() / 2) << std::flush;
    } else {
      const std::string tmp = path + ".tmp";  // the way to rotate: a new file renamed over the old
      std::ofstream(tmp) << text;
      fs::rename(tmp, path);
    }
    ASSERT_TRUE(hup_and_wait(reloads())) << server.log();
    EXPECT_EQ(status_of(key_of(i)), 200) << "rotation " << i << ": the new key fails after its file was loaded";
    EXPECT_EQ(status_of(key_of(i - 1)), 401) << "rotation " << i << ": the old key still works";
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  stop = true;
  for (auto& t : load) t.join();
  EXPECT_EQ(failed.load(), 0) << "of " << sent.load() << " requests with the steady key; first: " << first_failure;
  EXPECT_GT(sent.load(), 100) << "the load did not run";
  std::cout << "[ rotation ] " << rotations << " rotations (" << rotations / 2 << " SIGHUPs mid-write), "
            << sent.load() << " requests with the steady key, " << failed.load() << " failed\n";
}

TEST_F(HttpAccess, CliSendsTheKey) {
#ifndef CLSHADE_CLI_EXE
  GTEST_SKIP() << "no CLI binary";
#else
  if (!fs::exists(CLSHADE_CLI_EXE)) GTEST_SKIP() << "no CLI binary at " << CLSHADE_CLI_EXE;
  const std::string port = std::to_string(server_->port());
  std::ofstream(dir_ + "/key.txt") << kAlpha << "\n";
  auto run = [&](const std::string& args) {
    const std::string cmd = std::string(CLSHADE_CLI_EXE) + " " + args + " info > " + dir_ + "/cli.out 2>&1";
    const int st = std::system(cmd.c_str());
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  };
  EXPECT_EQ(run("--server http://127.0.0.1:" + port), 2) << read_text(dir_ + "/cli.out");
  EXPECT_NE(read_text(dir_ + "/cli.out").find("API key"), std::string::npos) << read_text(dir_ + "/cli.out");
  EXPECT_EQ(run("--server http://127.0.0.1:" + port + " --api-key-file " + dir_ + "/key.txt"), 0)
      << read_text(dir_ + "/cli.out");
  EXPECT_NE(read_text(dir_ + "/cli.out").find("\"alpha\""), std::string::npos);
  EXPECT_EQ(run("--server http://clshade:" + std::string(kAlpha) + "@127.0.0.1:" + port), 0)
      << read_text(dir_ + "/cli.out");
  EXPECT_EQ(read_text(dir_ + "/cli.out").find(kAlpha), std::string::npos) << "the key is never printed";
#endif
}

// --- tenants: ownership of meshes, G-buffers and jobs (docs/api.md "Access") ---------------------

constexpr const char* kBeta = "beta-key-00112233445566778899aabbccddeeff";
constexpr const char* kGamma = "gamma-key-00112233445566778899aabbccddeeff";

class HttpTenants : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = test_out_dir();
    keys_.path = dir_ + "/keys.json";
    keys_.write({{"alpha", kAlpha, "user"}, {"beta", kBeta, "user"}, {"ops", kAdmin, "admin"}});
    auto flags = default_flags();
    flags.insert(flags.end(), {"--api-keys", keys_.path});
    server_ = std::make_unique<ServerProcess>(dir_ + "/store", flags, 2);
    ASSERT_TRUE(server_->wait_ready()) << server_->log();
  }
  httplib::Client as(const char* key) {
    auto c = server_->client();
    c.set_bearer_token_auth(key);
    return c;
  }
  // The same answer as for an object that does not exist: status and body byte for byte.
  static void expect_as_missing(const httplib::Result& other, const httplib::Result& missing, const std::string& what) {
    ASSERT_TRUE(other) << what;
    ASSERT_TRUE(missing) << what;
    EXPECT_EQ(other->status, missing->status) << what << ": " << other->body;
    EXPECT_EQ(other->body, missing->body) << what;
    EXPECT_EQ(other->get_header_value("Content-Type"), missing->get_header_value("Content-Type")) << what;
  }
  std::string dir_;
  KeyFile keys_;
  std::unique_ptr<ServerProcess> server_;
};

std::string upload_torus(httplib::Client& c, float r, int* status) {
  const std::vector<std::uint8_t> ply = write_ply(make_torus(r, 0.2f, 24, 12));
  auto res = c.Post("/v1/meshes?format=ply", std::string(ply.begin(), ply.end()), "application/octet-stream");
  *status = res ? res->status : -1;
  return res && (res->status == 200 || res->status == 201) ? body_json(res).value("id", std::string()) : "";
}

TEST_F(HttpTenants, MeshesAreSharedByContentAndOwnedByReference) {
  auto alpha = as(kAlpha), beta = as(kBeta), ops = as(kAdmin);
  int st = 0;
  const std::string id = upload_torus(alpha, 0.5f, &st);
  ASSERT_EQ(st, 201);
  const std::string missing = "sha256:" + std::string(64, 'a');
  EXPECT_EQ(alpha.Get("/v1/meshes/" + id)->status, 200);
  expect_as_missing(beta.Get("/v1/meshes/" + id), beta.Get("/v1/meshes/" + missing), "GET of another's mesh");
  expect_as_missing(beta.Delete("/v1/meshes/" + id), beta.Delete("/v1/meshes/" + missing), "DELETE of another's mesh");
  EXPECT_EQ(alpha.Get("/v1/meshes/" + id)->status, 200) << "beta's DELETE removed nothing";
  EXPECT_EQ(ops.Get("/v1/meshes/" + id)->status, 200) << "admins see every mesh";

  // A scene naming another tenant's mesh: the answer for an unknown id (sync render and job submit).
  json scene = test_scene();
  json unknown = scene;
  scene["objects"][0]["mesh"] = id;
  unknown["objects"][0]["mesh"] = missing;
  auto mine = alpha.Post("/v1/render", scene.dump(), "application/json");
  ASSERT_EQ(mine->status, 200) << mine->body;
  for (const char* route : {"/v1/render", "/v1/jobs"}) {
    auto other = beta.Post(route, scene.dump(), "application/json");
    auto none = beta.Post(route, unknown.dump(), "application/json");
    ASSERT_TRUE(other && none);
    EXPECT_EQ(other->status, 400) << route << ": " << other->body;
    EXPECT_EQ(body_json(other).value("path", std::string()), "/objects/0/mesh") << other->body;
    // The message names the id the scene gave (each the one it sent); everything else is the same.
    json a = body_json(other), b = body_json(none);
    EXPECT_EQ(a["error"], b["error"]);
    std::string ma = a.value("message", std::string()), mb = b.value("message", std::string());
    if (auto at = ma.find(id); at != std::string::npos) ma.replace(at, id.size(), missing);
    EXPECT_EQ(ma, mb) << route;
  }

  // The same bytes from beta: beta's own first reference (201, as for new bytes), one blob.
  std::string again = upload_torus(beta, 0.5f, &st);
  EXPECT_EQ(st, 201) << "no hint that another tenant holds these bytes";
  EXPECT_EQ(again, id);
  upload_torus(beta, 0.5f, &st);
  EXPECT_EQ(st, 200) << "beta holds it now";
  // alpha deletes its reference: gone for alpha, still there (and still rendering) for beta.
  EXPECT_EQ(alpha.Delete("/v1/meshes/" + id)->status, 204);
  expect_as_missing(alpha.Get("/v1/meshes/" + id), alpha.Get("/v1/meshes/" + missing), "after alpha's DELETE");
  EXPECT_EQ(beta.Get("/v1/meshes/" + id)->status, 200);
  auto still = beta.Post("/v1/render", scene.dump(), "application/json");
  ASSERT_EQ(still->status, 200) << still->body;
  EXPECT_EQ(still->body, mine->body) << "the same mesh renders the same image";
  EXPECT_EQ(alpha.Post("/v1/render", scene.dump(), "application/json")->status, 400);
  const std::string blob = server_->store() + "/meshes/" + id.substr(7) + ".mesh";
  EXPECT_TRUE(fs::exists(blob));
  // The last reference goes: so does the blob.
  EXPECT_EQ(beta.Delete("/v1/meshes/" + id)->status, 204);
  EXPECT_FALSE(fs::exists(blob));
  EXPECT_EQ(ops.Get("/v1/meshes/" + id)->status, 404);

  // An admin's DELETE drops every tenant's reference.
  upload_torus(alpha, 0.6f, &st);
  const std::string id2 = upload_torus(beta, 0.6f, &st);
  EXPECT_EQ(ops.Delete("/v1/meshes/" + id2)->status, 204);
  EXPECT_EQ(alpha.Get("/v1/meshes/" + id2)->status, 404);
  EXPECT_EQ(beta.Get("/v1/meshes/" + id2)->status, 404);
  EXPECT_FALSE(fs::exists(server_->store() + "/meshes/" + id2.substr(7) + ".mesh"));
}

TEST_F(HttpTenants, GbuffersAreOwnedAndRelightNeedsYourOwn) {
  auto alpha = as(kAlpha), beta = as(kBeta), ops = as(kAdmin);
  json scene = test_scene(40, 30, 1, "phong");
  scene["outputs"] = {{"channels", {"rgba", "p", "n", "id"}}, {"pixel_type", "float"}};
  auto r = alpha.Post("/v1/render", scene.dump(), "application/json");
  ASSERT_EQ(r->status, 200) << r->body;
  auto up = alpha.Post("/v1/gbuffers", r->body, "image/x-exr");
  ASSERT_EQ(up->status, 201) << up->body;
  const std::string id = body_json(up).value("id", std::string());
  const std::string missing = "sha256:" + std::string(64, 'b');
  expect_as_missing(beta.Get("/v1/gbuffers/" + id), beta.Get("/v1/gbuffers/" + missing), "GET of another's G-buffer");
  expect_as_missing(beta.Delete("/v1/gbuffers/" + id), beta.Delete("/v1/gbuffers/" + missing),
                    "DELETE of another's G-buffer");
  json shade = relight_request(scene, id, {{"channels", {"rgba"}}, {"pixel_type", "float"}});
  shade["shading"] = "phong";
  json shade_missing = shade;
  shade_missing["gbuffer"] = missing;
  auto own = alpha.Post("/v1/shade", shade.dump(), "application/json");
  ASSERT_EQ(own->status, 200) << own->body;
  expect_as_missing(beta.Post("/v1/shade", shade.dump(), "application/json"),
                    beta.Post("/v1/shade", shade_missing.dump(), "application/json"), "relight of another's G-buffer");
  expect_as_missing(beta.Post("/v1/jobs", shade.dump(), "application/json"),
                    beta.Post("/v1/jobs", shade_missing.dump(), "application/json"), "relight job on another's G-buffer");
  // A relight job holds its G-buffer: its owner's DELETE meanwhile does not break it.
  auto job = alpha.Post("/v1/jobs", {{"X-Clshade-Test-Hook", "slow:300"}}, shade.dump(), "application/json");
  ASSERT_EQ(job->status, 202) << job->body;
  const std::string job_id = body_json(job).value("id", std::string());
  const std::string blob = server_->store() + "/gbuffers/" + id.substr(7) + ".gbuf";
  EXPECT_EQ(alpha.Delete("/v1/gbuffers/" + id)->status, 204);
  EXPECT_TRUE(fs::exists(blob)) << "the unfinished job still holds it";
  const json job_end = wait_job(alpha, job_id);
  EXPECT_EQ(job_end.value("state", std::string()), "done") << job_end.dump();
  EXPECT_FALSE(fs::exists(blob)) << "the job finished: nobody holds it any more";
  up = alpha.Post("/v1/gbuffers", r->body, "image/x-exr");
  ASSERT_EQ(up->status, 201) << up->body;
  EXPECT_EQ(ops.Post("/v1/shade", shade.dump(), "application/json")->status, 200) << "admins relight anything";
  EXPECT_EQ(ops.Get("/v1/gbuffers/" + id)->status, 200);
  EXPECT_EQ(ops.Delete("/v1/gbuffers/" + id)->status, 204);
  EXPECT_EQ(alpha.Get("/v1/gbuffers/" + id)->status, 404);
}

TEST_F(HttpTenants, JobsBelongToTheirTenant) {
  auto alpha = as(kAlpha), beta = as(kBeta), ops = as(kAdmin);
  auto r = alpha.Post("/v1/jobs", test_scene(16, 16, 2).dump(), "application/json");
  ASSERT_EQ(r->status, 202) << r->body;
  const std::string id = body_json(r).value("id", std::string());
  ASSERT_EQ(wait_job(alpha, id).value("state", std::string()), "done");
  const std::string missing = "job-" + std::string(32, 'c');
  for (const std::string& tail : {std::string(), std::string("/result"), std::string("/frames/0")})
    expect_as_missing(beta.Get("/v1/jobs/" + id + tail), beta.Get("/v1/jobs/" + missing + tail), "GET job" + tail);
  expect_as_missing(beta.Delete("/v1/jobs/" + id), beta.Delete("/v1/jobs/" + missing), "DELETE of another's job");
  EXPECT_EQ(alpha.Get("/v1/jobs/" + id + "/result")->status, 200);
  EXPECT_EQ(ops.Get("/v1/jobs/" + id + "/frames/1")->status, 200) << "admins see every job";
  auto list_of = [&](httplib::Client& c) {
    std::vector<std::string> ids;
    auto l = c.Get("/v1/jobs");
    const json body = l && l->status == 200 ? body_json(l) : json::object();
    for (const json& j : body.value("jobs", json::array())) ids.push_back(j.value("id", std::string()));
    return ids;
  };
  EXPECT_EQ(list_of(alpha), std::vector<std::string>{id});
  EXPECT_TRUE(list_of(beta).empty());
  EXPECT_EQ(list_of(ops), std::vector<std::string>{id});
  EXPECT_EQ(ops.Delete("/v1/jobs/" + id)->status, 204) << "admins remove any tenant's finished job";
  EXPECT_EQ(alpha.Get("/v1/jobs/" + id)->status, 404);
}

TEST_F(HttpTenants, AQueuedJobKeepsItsMeshAfterItsOwnerDeletesIt) {
  auto alpha = as(kAlpha), ops = as(kAdmin);
  int st = 0;
  const std::string id = upload_torus(alpha, 0.45f, &st);
  ASSERT_EQ(st, 201);
  json scene = test_scene(16, 16, 3);
  scene["objects"][0]["mesh"] = id;
  auto r = alpha.Post("/v1/jobs", {{"X-Clshade-Test-Hook", "slow:300"}}, scene.dump(), "application/json");
  ASSERT_EQ(r->status, 202) << r->body;
  const std::string job = body_json(r).value("id", std::string());
  EXPECT_EQ(alpha.Delete("/v1/meshes/" + id)->status, 204);
  EXPECT_EQ(alpha.Get("/v1/meshes/" + id)->status, 404) << "gone for its owner at once";
  const std::string blob = server_->store() + "/meshes/" + id.substr(7) + ".mesh";
  EXPECT_TRUE(fs::exists(blob)) << "the unfinished job still holds it";
  const json end = wait_job(alpha, job);
  EXPECT_EQ(end.value("state", std::string()), "done") << end.dump();
  EXPECT_FALSE(fs::exists(blob)) << "the job finished: nobody holds it any more";
  EXPECT_EQ(ops.Get("/v1/meshes/" + id)->status, 404);
}

// References of jobs that will never release them (a replica died after writing them and before
// the job existed, or after the job ended and before release_all) are dropped at start-up, and the
// blobs only they held go; a young folder without a job may be another replica's submission in
// progress, and stays.
TEST_F(HttpTenants, LingeringJobReferencesAreSweptAtStart) {
  auto alpha = as(kAlpha);
  int st = 0;
  const std::string old_id = upload_torus(alpha, 0.41f, &st);
  ASSERT_EQ(st, 201);
  const std::string young_id = upload_torus(alpha, 0.43f, &st);
  ASSERT_EQ(st, 201);
  const std::string ended_id = upload_torus(alpha, 0.47f, &st);
  ASSERT_EQ(st, 201);
  // A job that really ran and ended; its reference is written again as if its replica had died
  // before releasing it.
  json scene = test_scene(16, 16, 1);
  scene["objects"][0]["mesh"] = ended_id;
  auto r = alpha.Post("/v1/jobs", scene.dump(), "application/json");
  ASSERT_EQ(r->status, 202) << r->body;
  const std::string ended_job = body_json(r).value("id", std::string());
  ASSERT_EQ(wait_job(alpha, ended_job).value("state", std::string()), "done");
  const std::string store = server_->store();
  auto fake_ref = [&](const std::string& job, const std::string& mesh_id) {
    const fs::path dir = fs::path(store) / "refs" / "jobs" / job / "meshes";
    fs::create_directories(dir);
    std::ofstream(dir / mesh_id.substr(7));
    return dir.parent_path();
  };
  const std::string gone_job = "job-" + std::string(31, '0') + "1", young_job = "job-" + std::string(31, '0') + "2";
  const fs::path old_dir = fake_ref(gone_job, old_id), young_dir = fake_ref(young_job, young_id);
  const fs::path ended_dir = fake_ref(ended_job, ended_id);
  fs::last_write_time(old_dir, fs::file_time_type::clock::now() - std::chrono::hours(1));
  for (const std::string& id : {old_id, young_id, ended_id}) EXPECT_EQ(alpha.Delete("/v1/meshes/" + id)->status, 204);
  auto blob = [&](const std::string& id) { return store + "/meshes/" + id.substr(7) + ".mesh"; };
  for (const std::string& id : {old_id, young_id, ended_id}) EXPECT_TRUE(fs::exists(blob(id))) << "a job reference holds it";

  server_.reset();  // a restart on the same store
  auto flags = default_flags();
  flags.insert(flags.end(), {"--api-keys", keys_.path});
  server_ = std::make_unique<ServerProcess>(store, flags, 1);
  ASSERT_TRUE(server_->wait_ready()) << server_->log();
  EXPECT_FALSE(fs::exists(old_dir)) << "an hour-old reference of a job that does not exist";
  EXPECT_FALSE(fs::exists(blob(old_id))) << "nobody holds it any more";
  EXPECT_FALSE(fs::exists(ended_dir)) << "the reference of a job that is done";
  EXPECT_FALSE(fs::exists(blob(ended_id)));
  EXPECT_TRUE(fs::exists(young_dir)) << "a young reference may be a submission in progress";
  EXPECT_TRUE(fs::exists(blob(young_id)));
  EXPECT_NE(server_->log().find("released the store references of 2 ended or missing jobs"), std::string::npos)
      << server_->log();
}

// Quotas from the key file's long form: beta is limited, alpha (defaults) is not.
// Textures belong to tenants like meshes: another tenant's answers as a missing one, the same
// bytes are one blob with a reference per tenant, admins see and delete every tenant's.
TEST_F(HttpTenants, TexturesAreOwnedLikeMeshes) {
  auto alpha = as(kAlpha), beta = as(kBeta), ops = as(kAdmin);
  const std::string png = checker_png(8, 3);
  auto r = alpha.Post("/v1/textures", png, "image/png");
  ASSERT_EQ(r->status, 201) << r->body;
  const std::string id = body_json(r).value("id", std::string());
  const std::string missing = "sha256:" + std::string(64, 'b');
  EXPECT_EQ(alpha.Get("/v1/textures/" + id)->status, 200);
  expect_as_missing(beta.Get("/v1/textures/" + id), beta.Get("/v1/textures/" + missing), "GET of another's texture");
  expect_as_missing(beta.Delete("/v1/textures/" + id), beta.Delete("/v1/textures/" + missing),
                    "DELETE of another's texture");
  EXPECT_EQ(alpha.Get("/v1/textures/" + id)->status, 200) << "beta's DELETE removed nothing";
  EXPECT_EQ(ops.Get("/v1/textures/" + id)->status, 200) << "admins see every texture";
  EXPECT_EQ(beta.Post("/v1/textures", png, "image/png")->status, 201) << "no hint that alpha holds these bytes";
  EXPECT_EQ(alpha.Delete("/v1/textures/" + id)->status, 204);
  EXPECT_EQ(alpha.Get("/v1/textures/" + id)->status, 404);
  EXPECT_EQ(beta.Get("/v1/textures/" + id)->status, 200) << "beta's reference keeps the blob";
  const std::string blob = server_->store() + "/textures/" + id.substr(7) + ".img";
  EXPECT_TRUE(fs::exists(blob));
  EXPECT_EQ(ops.Delete("/v1/textures/" + id)->status, 204);
  EXPECT_EQ(beta.Get("/v1/textures/" + id)->status, 404);
  EXPECT_FALSE(fs::exists(blob));
  // A scene naming another tenant's texture answers as one naming an unknown id.
  auto m = alpha.Post("/v1/meshes?format=obj", std::string(kQuadObj), "application/octet-stream");
  ASSERT_EQ(m->status, 201) << m->body;
  const std::string mesh = body_json(m).value("id", std::string());
  EXPECT_EQ(beta.Post("/v1/meshes?format=obj", std::string(kQuadObj), "application/octet-stream")->status, 201);
  const std::string png2 = checker_png(8, 5);
  r = alpha.Post("/v1/textures", png2, "image/png");
  ASSERT_EQ(r->status, 201) << r->body;
  const std::string id2 = body_json(r).value("id", std::string());
  EXPECT_EQ(alpha.Post("/v1/render", textured_scene(mesh, id2).dump(), "application/json")->status, 200);
  auto other = beta.Post("/v1/render", textured_scene(mesh, id2).dump(), "application/json");
  auto none = beta.Post("/v1/render", textured_scene(mesh, missing).dump(), "application/json");
  ASSERT_TRUE(other && none);
  EXPECT_EQ(other->status, 400) << other->body;
  EXPECT_EQ(body_json(other).value("path", std::string()), "/materials/tex/kd_texture") << other->body;
  std::string ma = body_json(other).value("message", std::string()), mb = body_json(none).value("message", std::string());
  if (auto at = ma.find(id2); at != std::string::npos) ma.replace(at, id2.size(), missing);
  EXPECT_EQ(ma, mb);
}

TEST(HttpQuotas, HitAndRecovered) {
  const std::string dir = test_out_dir();
  const json keys = {{"keys",
                      {{{"tenant", "alpha"}, {"key", "sha256:" + sha256_hex(kAlpha)}, {"role", "user"}},
                       {{"tenant", "beta"}, {"key", "sha256:" + sha256_hex(kBeta)}, {"role", "user"}},
                       {{"tenant", "ops"}, {"key", "sha256:" + sha256_hex(kAdmin)}, {"role", "admin"}},
                       {{"tenant", "gamma"}, {"key", "sha256:" + sha256_hex(kGamma)}, {"role", "user"}}}},
                     {"tenants",
                      {{"beta", {{"queued_jobs", 1}, {"concurrent_renders", 1}, {"store_bytes", 20000}}},
                       {"gamma", {{"requests_per_minute", 120}}}}}};
  std::ofstream(dir + "/keys.json") << keys.dump();
  auto flags = default_flags();
  flags.insert(flags.end(), {"--api-keys", dir + "/keys.json"});
  ServerProcess server(dir + "/store", flags, 2);
  ASSERT_TRUE(server.wait_ready()) << server.log();
  auto as = [&](const char* key) {
    auto c = server.client();
    c.set_bearer_token_auth(key);
    return c;
  };
  auto expect_quota = [](const httplib::Result& r, int status, const std::string& what) {
    ASSERT_TRUE(r) << what;
    EXPECT_EQ(r->status, status) << what << ": " << r->body;
    EXPECT_EQ(json::parse(r->body, nullptr, false).value("error", std::string()), "quota_exceeded") << r->body;
    EXPECT_EQ(r->get_header_value("Retry-After").empty(), status != 429) << what;
  };
  const std::string scene = test_scene(16, 16).dump();

  // concurrent_renders = 1: a second render of beta's waits for the first; alpha is not affected.
  {
    auto slow_client = as(kBeta);
    std::thread slow([&] {
      auto r = slow_client.Post("/v1/render", {{"X-Clshade-Test-Hook", "slow:1500"}}, scene, "application/json");
      EXPECT_TRUE(r && r->status == 200);
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    auto beta = as(kBeta), alpha = as(kAlpha);
    expect_quota(beta.Post("/v1/render", scene, "application/json"), 429, "second render of beta");
    EXPECT_EQ(alpha.Post("/v1/render", scene, "application/json")->status, 200) << "alpha has no such quota";
    slow.join();
    EXPECT_EQ(beta.Post("/v1/render", scene, "application/json")->status, 200) << "recovered";
  }
  // queued_jobs = 1: a second unfinished job is refused until the first is done.
  {
    auto beta = as(kBeta);
    auto r = beta.Post("/v1/jobs", {{"X-Clshade-Test-Hook", "slow:400"}}, test_scene(16, 16, 2).dump(),
                       "application/json");
    ASSERT_EQ(r->status, 202) << r->body;
    const std::string id = body_json(r).value("id", std::string());
    expect_quota(beta.Post("/v1/jobs", scene, "application/json"), 429, "second job of beta");
    EXPECT_EQ(as(kAlpha).Post("/v1/jobs", scene, "application/json")->status, 202);
    ASSERT_EQ(wait_job(beta, id).value("state", std::string()), "done");
    // (Its files count toward beta's store_bytes below: a DELETE of a finished job frees them.)
    EXPECT_EQ(beta.Delete("/v1/jobs/" + id)->status, 204);
    EXPECT_FALSE(fs::exists(server.store() + "/jobs/" + id));
    r = beta.Post("/v1/jobs", scene, "application/json");
    EXPECT_EQ(r->status, 202) << "recovered: " << r->body;
    const std::string second = body_json(r).value("id", std::string());
    ASSERT_EQ(wait_job(beta, second).value("state", std::string()), "done");
    EXPECT_EQ(beta.Delete("/v1/jobs/" + second)->status, 204);
  }
  auto job_bytes = [&](const std::string& id) {
    std::uint64_t n = 0;
    for (const auto& e : fs::recursive_directory_iterator(server.store() + "/jobs/" + id))
      if (e.is_regular_file()) n += e.file_size();
    return n;
  };
  // One torus (13856 bytes stored) fits, a second does not until the first goes.
  {
    auto beta = as(kBeta);
    int st = 0;
    const std::string first = upload_torus(beta, 0.5f, &st);
    ASSERT_EQ(st, 201);
    const std::vector<std::uint8_t> ply = write_ply(make_torus(0.6f, 0.2f, 24, 12));
    const std::string second(ply.begin(), ply.end());
    expect_quota(beta.Post("/v1/meshes?format=ply", second, "application/octet-stream"), 507, "over store_bytes");
    EXPECT_EQ(beta.Get("/v1/meshes/sha256:" + sha256_hex(second))->status, 404) << "nothing stored";
    EXPECT_EQ(as(kAlpha).Post("/v1/meshes?format=ply", second, "application/octet-stream")->status, 201);
    EXPECT_EQ(beta.Delete("/v1/meshes/" + first)->status, 204);
    EXPECT_EQ(beta.Post("/v1/meshes?format=ply", second, "application/octet-stream")->status, 201) << "recovered";
    EXPECT_EQ(beta.Delete("/v1/meshes/sha256:" + sha256_hex(second))->status, 204);
  }
  // A finished job's frames and result: over the quota, refusing uploads and submissions, until
  // the job is deleted. (A running job is never stopped by the quota; its next request is refused.)
  {
    auto beta = as(kBeta);
    auto r = beta.Post("/v1/jobs", test_scene(64, 64, 4).dump(), "application/json");
    ASSERT_EQ(r->status, 202) << r->body;
    const std::string id = body_json(r).value("id", std::string());
    ASSERT_EQ(wait_job(beta, id).value("state", std::string()), "done");
    const std::uint64_t held = job_bytes(id);
    const std::vector<std::uint8_t> ply = write_ply(make_torus(0.5f, 0.2f, 24, 12));
    const std::string torus(ply.begin(), ply.end());
    ASSERT_GT(held + 13856, 20000u) << "the job's files are too small to test the quota with";
    r = beta.Post("/v1/meshes?format=ply", torus, "application/octet-stream");
    expect_quota(r, 507, "upload over store_bytes by job files");
    EXPECT_NE(r->body.find(std::to_string(held) + " bytes of job files"), std::string::npos) << r->body;
    expect_quota(beta.Post("/v1/jobs", scene, "application/json"), 507, "job submission over store_bytes");
    EXPECT_EQ(as(kBeta).Delete("/v1/jobs/" + id)->status, 204);
    EXPECT_EQ(beta.Post("/v1/meshes?format=ply", torus, "application/octet-stream")->status, 201) << "recovered";
  }
  // requests_per_minute = 120: bursts of 12, then one every 0.5 s; open routes are not counted.
  {
    auto gamma = as(kGamma);
    int passed = 0;
    auto r = gamma.Get("/v1/info");
    for (; passed < 60 && r && r->status == 200; r = gamma.Get("/v1/info")) ++passed;
    EXPECT_GE(passed, 12) << "the burst is a tenth of a minute's requests";
    EXPECT_LT(passed, 60) << "never limited";
    expect_quota(r, 429, "gamma over requests_per_minute");
    EXPECT_EQ(r->get_header_value("Retry-After"), "1");
    EXPECT_EQ(gamma.Get("/healthz")->status, 200) << "open routes take no token";
    EXPECT_EQ(as(kAlpha).Get("/v1/info")->status, 200) << "other tenants are not affected";
    std::this_thread::sleep_for(std::chrono::milliseconds(600));
    EXPECT_EQ(gamma.Get("/v1/info")->status, 200) << "recovered";
  }
  // Every refusal is counted by tenant and quota.
  auto m = as(kAdmin).Get("/metrics");
  ASSERT_EQ(m->status, 200);
  for (const auto& [q, n] : std::vector<std::pair<std::string, int>>{
           {"concurrent_renders", 1}, {"queued_jobs", 1}, {"store_bytes", 3}})
    EXPECT_NE(m->body.find("clshade_quota_refusals_total{tenant=\"beta\",quota=\"" + q + "\"} " + std::to_string(n)),
              std::string::npos)
        << q << "\n" << m->body;
  EXPECT_NE(m->body.find("clshade_quota_refusals_total{tenant=\"gamma\",quota=\"requests_per_minute\"} 1"),
            std::string::npos)
      << m->body;
  EXPECT_EQ(m->body.find("tenant=\"alpha\""), std::string::npos);
}

// Secure by default: no keys on a non-loopback address is a refusal to start, unless asked for.
TEST(HttpAccessStart, RefusesAnonymousOnANonLoopbackAddress) {
  const std::string dir = test_out_dir();
  const std::string cmd = std::string(CLSHADE_SERVER_EXE) + " --listen 0.0.0.0:0 --store " + dir +
                          "/store --workers 1 --backend reference > " + dir + "/out.txt 2>&1";
  const int st = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(st));
  EXPECT_EQ(WEXITSTATUS(st), 2);
  const std::string out = read_text(dir + "/out.txt");
  EXPECT_NE(out.find("not a loopback address"), std::string::npos) << out;
  EXPECT_NE(out.find("--api-keys"), std::string::npos) << out;
  // --allow-anonymous starts it (the later --listen wins over the test default).
  ServerProcess s(dir + "/store2", {"--listen", "0.0.0.0:0", "--allow-anonymous"}, 1);
  ASSERT_TRUE(s.wait_ready()) << s.log();
  auto r = s.client().Get("/v1/info");
  ASSERT_EQ(r->status, 200);
  EXPECT_EQ(json::parse(r->body)["auth"]["mode"], "anonymous");
}

}  // namespace
