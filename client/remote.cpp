// Remote mode of the CLI over HTTP or HTTPS (cpp-httplib client, Debian's build has OpenSSL): upload, render, submit [--wait], jobs,
// fetch, cancel, info. "part:NAME" meshes given with --mesh NAME=PATH are uploaded first and
// replaced by their ids. A .gltf/.glb scene is uploaded to POST /v1/scenes and rendered by a glTF
// wrapper (docs/api.md) carrying --size, --camera, --channels, --pixel-type. Server errors print the
// server's message; 4xx exit 2, anything else 1.
#include "client/remote.h"

#include "client/args.h"

#include <cctype>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <thread>

#include <unistd.h>

#include <httplib.h>
#include <nlohmann/json.hpp>

namespace clshade {
namespace {

using json = nlohmann::json;
constexpr int kOk = 0, kFailure = 1, kBadRequest = 2;

// A failure with its exit code, printed as "clshade: <message>".
struct RemoteError : std::runtime_error {
  int code;
  RemoteError(int c, const std::string& m) : std::runtime_error(m), code(c) {}
};

const char* kRemoteHelp = R"(remote mode: clshade --server URL COMMAND (or CLSHADE_SERVER=URL)

  upload MESH                        upload a mesh file; prints its id (sha256:...)
  render SCENE -o OUT [--mesh NAME=PATH]...
                                     render on the server; OUT.png asks for the preview
  render SCENE.gltf|SCENE.glb -o OUT [--size WxH] [--camera N] [--channels a,b] [--pixel-type T]
                                     upload the glTF scene (POST /v1/scenes), then render it by a
                                     wrapper; the server's light rig lights a file without lights
  submit SCENE [--mesh NAME=PATH]... [--wait] [-o OUT]
                                     start a background job and print its id; --wait shows progress
                                     (a bar on a terminal, plain lines otherwise) and downloads the
                                     result to OUT
  jobs                               list the server's jobs
  fetch JOB -o OUT [--frame N]       download a job's result (or one frame)
  cancel JOB                         cancel a queued or running job (a finished one is left alone)
  delete JOB                         cancel an unfinished job, or remove a finished one and its
                                     files (its result and frames are gone then)
  info                               version, backend, device and limits of the server

exit codes: 0 success, 2 bad request (the server's message names the JSON path), 1 other errors
)";

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw RemoteError(kBadRequest, path + ": cannot open");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void write_file(const std::string& path, const std::string& data) {
  const std::string tmp = path + ".part";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw RemoteError(kFailure, path + ": cannot write");
    out.write(data.data(), static_cast<std::streamsize>(data.size()));
    if (!out) throw RemoteError(kFailure, path + ": write failed");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw RemoteError(kFailure, path + ": " + ec.message());
}

// Whether OBJ text has an `mtllib` statement (the first word of a line).
bool names_mtllib(const std::string& obj) {
  std::size_t at = 0;
  while (at < obj.size()) {
    std::size_t end = obj.find('\n', at);
    if (end == std::string::npos) end = obj.size();
    std::size_t i = at;
    while (i < end && (obj[i] == ' ' || obj[i] == '\t')) ++i;
    if (obj.compare(i, 6, "mtllib") == 0 && i + 6 < end && (obj[i + 6] == ' ' || obj[i + 6] == '\t')) return true;
    at = end + 1;
  }
  return false;
}

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

class Remote {
 public:
  Remote(const std::string& url, const std::string& api_key, const std::string& ca_cert)
      : Remote(split_user_info(url), api_key, ca_cert) {}

 private:
  struct UrlParts {
    std::string url;       // without user info
    std::string user, password;
  };
  // "http://user:pass@host:port" -> the URL without "user:pass@", and its parts (percent-decoded).
  static UrlParts split_user_info(const std::string& url) {
    UrlParts p{url, "", ""};
    const auto scheme = url.find("://");
    if (scheme == std::string::npos) return p;
    const auto host_start = scheme + 3;
    const auto path = url.find('/', host_start);
    const auto at = url.rfind('@', path == std::string::npos ? std::string::npos : path);
    if (at == std::string::npos || at < host_start) return p;
    const std::string info = url.substr(host_start, at - host_start);
    const auto colon = info.find(':');
    p.user = percent_decode(info.substr(0, colon));
    p.password = colon == std::string::npos ? "" : percent_decode(info.substr(colon + 1));
    p.url = url.substr(0, host_start) + url.substr(at + 1);
    return p;
  }
  static std::string percent_decode(const std::string& s) {
    std::string out;
    for (std::size_t i = 0; i < s.size(); ++i) {
      if (s[i] == '%' && i + 2 < s.size() && std::isxdigit(static_cast<unsigned char>(s[i + 1])) &&
          std::isxdigit(static_cast<unsigned char>(s[i + 2]))) {
        out += static_cast<char>(std::stoi(s.substr(i + 1, 2), nullptr, 16));
        i += 2;
      } else {
        out += s[i];
      }
    }
    return out;
  }
  Remote(const UrlParts& u, const std::string& api_key, const std::string& ca_cert) : url_(u.url), cli_(u.url) {
    if (!cli_.is_valid())
      throw RemoteError(kBadRequest, "--server " + u.url + ": not an http:// or https://HOST:PORT URL");
    if (!ca_cert.empty()) {
      if (!std::ifstream(ca_cert)) throw RemoteError(kBadRequest, "--cacert " + ca_cert + ": cannot open");
      cli_.set_ca_cert_path(ca_cert);
    }
    cli_.enable_server_certificate_verification(true);  // httplib's default too; said here on purpose
    if (!api_key.empty()) cli_.set_bearer_token_auth(api_key);
    else if (!u.user.empty() || !u.password.empty()) cli_.set_basic_auth(u.user, u.password);
    cli_.set_connection_timeout(10, 0);
    cli_.set_read_timeout(3600, 0);
    cli_.set_write_timeout(600, 0);
  }

 public:
  // Sends a request; a non-2xx answer throws RemoteError with the server's message.
  httplib::Result send(const std::string& method, const std::string& path, const std::string& body = "",
                       const std::string& content_type = "", const httplib::Headers& headers = {}) {
    httplib::Result r = method == "GET"      ? cli_.Get(path, headers)
                        : method == "DELETE" ? cli_.Delete(path, headers)
                                             : cli_.Post(path, headers, body, content_type);
    if (!r) throw RemoteError(kFailure, url_ + ": " + httplib::to_string(r.error()));
    if (r->status >= 200 && r->status < 300) return r;
    std::string message = "HTTP " + std::to_string(r->status);
    const json j = json::parse(r->body, nullptr, false);
    if (j.is_object() && j.contains("message") && j["message"].is_string()) {
      message = j["message"].get<std::string>();
      if (j.contains("error") && j["error"].is_string()) message += " [" + j["error"].get<std::string>() + "]";
    }
    if (r->has_header("Retry-After")) message += " (retry after " + r->get_header_value("Retry-After") + " s)";
    const bool bad_request = r->status >= 400 && r->status < 500 && r->status != 408 && r->status != 429;
    throw RemoteError(bad_request ? kBadRequest : kFailure, message);
  }

  json send_json(const std::string& method, const std::string& path, const std::string& body = "",
                 const std::string& content_type = "") {
    auto r = send(method, path, body, content_type);
    const json j = json::parse(r->body, nullptr, false);
    if (j.is_discarded()) throw RemoteError(kFailure, "the server sent malformed JSON");
    return j;
  }

  // POST /v1/scenes: the glTF at `path` (JSON or GLB, by its magic); returns its id.
  std::string upload_scene(const std::string& path) {
    const std::string bytes = read_file(path);
    const bool binary = bytes.size() >= 4 && bytes.compare(0, 4, "glTF") == 0;
    const json j = send_json("POST", "/v1/scenes", bytes, binary ? "model/gltf-binary" : "model/gltf+json");
    return j.at("id").get<std::string>();
  }

  std::string upload_mesh(const std::string& path) {
    std::string query;
    for (const char* ext : {"obj", "ply", "stl", "gltf", "glb"})
      if (ends_with(path, std::string(".") + ext)) query = std::string("?format=") + ext;
    const std::string bytes = read_file(path);
    // A server never reads a path, so an OBJ's mtllib (and with it usemtl, Kd, Ks, map_Kd, ...) is
    // ignored there (docs/scene.md): say so rather than let the image differ from a local render.
    if (query == "?format=obj" && names_mtllib(bytes))
      std::cerr << "clshade: warning: " << path << " names an mtllib: a server ignores OBJ materials (the "
                << "mesh renders in the scene's materials); render locally, or upload a .glb to keep them\n";
    const json j = send_json("POST", "/v1/meshes" + query, bytes, "application/octet-stream");
    return j.at("id").get<std::string>();
  }

 private:
  std::string url_;
  httplib::Client cli_;
};

struct Options {
  std::vector<std::string> positional;
  std::string output;
  std::vector<std::pair<std::string, std::string>> meshes;  // NAME, PATH
  bool wait = false, quiet = false;
  int frame = -1;
  // glTF scenes only: the wrapper's width, height, gltf_camera and outputs.
  int width = 0, height = 0, camera = -1;
  std::string channels, pixel_type;
  bool gltf_options = false;  // any of them was given
};

// A whole non-negative number for `flag`, at most `max`.
int parse_count(const std::string& flag, const std::string& v, int max) {
  const std::optional<int> n = parse_int_arg(v, 0, max);
  if (!n) throw RemoteError(kBadRequest, flag + ": expected a whole number up to " + std::to_string(max) + " (got \"" + v + "\")");
  return *n;
}

Options parse_options(const std::vector<std::string>& args) {
  Options o;
  for (std::size_t i = 1; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= args.size()) throw RemoteError(kBadRequest, a + " needs a value");
      return args[++i];
    };
    if (a == "-o" || a == "--output") o.output = value();
    else if (a == "--mesh") {
      const std::string v = value();
      const auto eq = v.find('=');
      if (eq == std::string::npos || eq == 0 || eq + 1 == v.size())
        throw RemoteError(kBadRequest, "--mesh needs NAME=PATH (got \"" + v + "\")");
      o.meshes.emplace_back(v.substr(0, eq), v.substr(eq + 1));
    } else if (a == "--wait") o.wait = true;
    else if (a == "-q" || a == "--quiet") o.quiet = true;
    else if (a == "--frame") {
      o.frame = parse_count(a, value(), 999999999);
    } else if (a == "--size") {
      const std::string v = value();
      const auto x = v.find('x');
      if (x == std::string::npos) throw RemoteError(kBadRequest, "--size: expected WIDTHxHEIGHT (got \"" + v + "\")");
      o.width = parse_count(a, v.substr(0, x), 1 << 20);
      o.height = parse_count(a, v.substr(x + 1), 1 << 20);
      o.gltf_options = true;
    } else if (a == "--camera") {
      o.camera = parse_count(a, value(), 1 << 20);
      o.gltf_options = true;
    } else if (a == "--channels") {
      o.channels = value();
      o.gltf_options = true;
    } else if (a == "--pixel-type") {
      o.pixel_type = value();
      o.gltf_options = true;
    } else if (a == "--lights") {
      throw RemoteError(kBadRequest, "--lights is for local renders: a server lights a glTF without lights with its "
                                     "own rig (clshade-server --default-lights)");
    } else if (a == "-h" || a == "--help") {
      std::cout << kRemoteHelp;
      throw RemoteError(kOk, "");
    } else if (!a.empty() && a[0] == '-' && a != "-") throw RemoteError(kBadRequest, "unknown option " + a);
    else o.positional.push_back(a);
  }
  return o;
}

bool is_gltf_path(const std::string& path) { return ends_with(path, ".gltf") || ends_with(path, ".glb"); }

// The glTF wrapper for SCENE.gltf / .glb (docs/api.md, "Uploaded once, rendered many times"): the
// file uploaded to POST /v1/scenes (the same bytes again are the same id), then {"gltf": id, ...}
// with the options given; the server checks every value and names its path.
std::string prepare_gltf_wrapper(Remote& remote, const Options& o) {
  if (!o.meshes.empty()) throw RemoteError(kBadRequest, "--mesh is for JSON scenes (a glTF brings its meshes)");
  const std::string id = remote.upload_scene(o.positional[0]);
  if (!o.quiet) std::cerr << "uploaded " << o.positional[0] << " as " << id << "\n";
  json w = {{"gltf", id}};
  if (o.width > 0) {
    w["width"] = o.width;
    w["height"] = o.height;
  }
  if (o.camera >= 0) w["gltf_camera"] = o.camera;
  if (!o.channels.empty() || !o.pixel_type.empty()) {
    json outputs = json::object();
    if (!o.channels.empty()) {
      outputs["channels"] = json::array();
      std::stringstream ss(o.channels);
      for (std::string item; std::getline(ss, item, ',');) outputs["channels"].push_back(item);
    }
    if (!o.pixel_type.empty()) outputs["pixel_type"] = o.pixel_type;
    w["outputs"] = outputs;
  }
  return w.dump();
}

// Reads SCENE (or "-"), uploads the --mesh files and replaces "part:NAME" references by their ids;
// a glTF scene becomes a wrapper (prepare_gltf_wrapper).
std::string prepare_scene(Remote& remote, const Options& o) {
  if (o.positional.size() != 1) throw RemoteError(kBadRequest, "give exactly one SCENE.json");
  if (is_gltf_path(o.positional[0])) return prepare_gltf_wrapper(remote, o);
  if (o.gltf_options)
    throw RemoteError(kBadRequest, "--size, --camera, --channels and --pixel-type are for .gltf/.glb scenes");
  std::string text;
  if (o.positional[0] == "-") {
    std::ostringstream ss;
    ss << std::cin.rdbuf();
    text = ss.str();
  } else {
    text = read_file(o.positional[0]);
  }
  if (o.meshes.empty()) return text;  // sent as written: the server reports any problem
  json scene = json::parse(text, nullptr, false);
  if (scene.is_discarded() || !scene.is_object() || !scene.contains("objects") || !scene["objects"].is_array())
    return text;
  std::map<std::string, std::string> ids;
  for (const auto& [name, path] : o.meshes) {
    ids[name] = remote.upload_mesh(path);
    if (!o.quiet) std::cerr << "uploaded " << path << " as " << ids[name] << "\n";
  }
  for (auto& obj : scene["objects"]) {
    if (!obj.is_object() || !obj.contains("mesh") || !obj["mesh"].is_string()) continue;
    const std::string ref = obj["mesh"].get<std::string>();
    if (ref.rfind("part:", 0) != 0) continue;
    const auto it = ids.find(ref.substr(5));
    if (it != ids.end()) obj["mesh"] = it->second;
  }
  return scene.dump();
}

void write_result(const httplib::Result& r, const std::string& out, bool quiet) {
  write_file(out, r->body);
  if (quiet) return;
  std::cout << "wrote " << out << " (" << r->body.size() << " bytes";
  if (r->has_header("X-Clshade-Backend"))
    std::cout << ", " << r->get_header_value("X-Clshade-Backend") << " on " << r->get_header_value("X-Clshade-Device");
  std::cout << ")\n";
  if (r->has_header("Server-Timing")) std::cout << "timing: " << r->get_header_value("Server-Timing") << "\n";
}

httplib::Headers accept_for(const std::string& out) {
  if (ends_with(out, ".png")) return {{"Accept", "image/png"}};
  return {{"Accept", "image/x-exr"}};
}

// Polls a job until it ends; a progress bar on a terminal, a line per change otherwise.
json wait_for_job(Remote& remote, const std::string& id, bool quiet) {
  const bool tty = ::isatty(STDERR_FILENO);
  const auto start = std::chrono::steady_clock::now();
  int last_done = -1;
  std::string last_state;
  for (;;) {
    const json j = remote.send_json("GET", "/v1/jobs/" + id);
    const std::string state = j.value("state", std::string());
    const int done = j.value("frames_done", 0), total = j.value("frames_total", 0);
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const double rate = elapsed > 0 ? done / elapsed : 0;
    if (!quiet && (done != last_done || state != last_state || tty)) {
      char eta[32] = "?";
      if (rate > 0 && total > done) std::snprintf(eta, sizeof eta, "%.0fs", (total - done) / rate);
      else if (total == done) std::snprintf(eta, sizeof eta, "0s");
      if (tty) {
        const int width = 30;
        const int fill = total > 0 ? done * width / total : 0;
        std::fprintf(stderr, "\r[%s%s] %d/%d frames  %.2f fps  ETA %s  %-9s", std::string(fill, '#').c_str(),
                     std::string(width - fill, ' ').c_str(), done, total, rate, eta, state.c_str());
      } else {
        std::fprintf(stderr, "job %s: %s, %d/%d frames, %.2f fps, ETA %s\n", id.c_str(), state.c_str(), done,
                     total, rate, eta);
      }
      std::fflush(stderr);
    }
    last_done = done;
    last_state = state;
    if (state == "done" || state == "failed" || state == "cancelled") {
      if (!quiet && tty) std::fprintf(stderr, "\n");
      return j;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(tty ? 200 : 500));
  }
}

int run_remote(const std::string& url, const std::string& api_key, const std::string& ca_cert,
               const std::vector<std::string>& args) {
  if (args.empty() || args[0] == "-h" || args[0] == "--help" || args[0] == "help") {
    std::cout << kRemoteHelp;
    return args.empty() ? kBadRequest : kOk;
  }
  const std::string cmd = args[0];
  const Options o = parse_options(args);
  Remote remote(url, api_key, ca_cert);

  if (cmd == "upload") {
    if (o.positional.size() != 1) throw RemoteError(kBadRequest, "upload needs exactly one MESH file");
    std::cout << remote.upload_mesh(o.positional[0]) << "\n";
    return kOk;
  }
  if (cmd == "render") {
    if (o.output.empty()) throw RemoteError(kBadRequest, "render needs -o OUT.exr");
    const std::string scene = prepare_scene(remote, o);
    auto r = remote.send("POST", "/v1/render", scene, "application/json", accept_for(o.output));
    write_result(r, o.output, o.quiet);
    return kOk;
  }
  if (cmd == "submit") {
    const std::string scene = prepare_scene(remote, o);
    const json job = remote.send_json("POST", "/v1/jobs", scene, "application/json");
    const std::string id = job.at("id").get<std::string>();
    std::cout << id << "\n" << std::flush;
    if (!o.wait) return kOk;
    const json end = wait_for_job(remote, id, o.quiet);
    const std::string state = end.value("state", std::string());
    if (state != "done") {
      std::string msg = "job " + id + " " + state;
      if (end.contains("error") && end["error"].is_object())
        msg += ": " + end["error"].value("message", std::string()) + " [" + end["error"].value("error", std::string()) + "]";
      throw RemoteError(kFailure, msg);
    }
    if (!o.output.empty()) write_result(remote.send("GET", "/v1/jobs/" + id + "/result", "", "", accept_for(o.output)),
                                        o.output, o.quiet);
    return kOk;
  }
  if (cmd == "jobs") {
    const json j = remote.send_json("GET", "/v1/jobs");
    for (const auto& job : j.value("jobs", json::array()))
      std::printf("%s  %-9s %d/%d  %s\n", job.value("id", std::string()).c_str(),
                  job.value("state", std::string()).c_str(), job.value("frames_done", 0), job.value("frames_total", 0),
                  job.value("created", std::string()).c_str());
    return kOk;
  }
  if (cmd == "fetch") {
    if (o.positional.size() != 1 || o.output.empty()) throw RemoteError(kBadRequest, "fetch needs JOB -o OUT.exr");
    const std::string path = "/v1/jobs/" + o.positional[0] +
                             (o.frame >= 0 ? "/frames/" + std::to_string(o.frame) : std::string("/result"));
    write_result(remote.send("GET", path, "", "", accept_for(o.output)), o.output, o.quiet);
    return kOk;
  }
  if (cmd == "cancel" || cmd == "delete") {
    if (o.positional.size() != 1) throw RemoteError(kBadRequest, cmd + " needs JOB");
    const std::string path = "/v1/jobs/" + o.positional[0];
    if (cmd == "cancel") {  // DELETE of a finished job removes it: only sent while it is unfinished
      const std::string state = remote.send_json("GET", path).value("state", std::string());
      if (state == "done" || state == "failed" || state == "cancelled") {
        std::cout << o.positional[0] << " " << state << "\n";
        return kOk;
      }
    }
    auto r = remote.send("DELETE", path);
    std::string outcome = "removed";  // 204
    if (r->status != 204) {
      const json j = json::parse(r->body, nullptr, false);
      if (!j.is_object()) throw RemoteError(kFailure, "the server sent malformed JSON");
      outcome = j.value("state", std::string());
    }
    std::cout << o.positional[0] << " " << outcome << "\n";
    return kOk;
  }
  if (cmd == "info") {
    std::cout << remote.send_json("GET", "/v1/info").dump(2) << "\n";
    return kOk;
  }
  throw RemoteError(kBadRequest, "unknown remote command " + cmd + " (see clshade --server URL --help)");
}

}  // namespace

int remote_main(const std::string& server_url, const std::string& api_key, const std::string& ca_cert,
                const std::vector<std::string>& args) {
  try {
    return run_remote(server_url, api_key, ca_cert, args);
  } catch (const RemoteError& e) {
    if (e.code != kOk) std::cerr << "clshade: " << e.what() << "\n";
    return e.code;
  } catch (const std::exception& e) {
    std::cerr << "clshade: " << e.what() << "\n";
    return kFailure;
  }
}

}  // namespace clshade
