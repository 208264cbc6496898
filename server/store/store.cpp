// Store implementation: POSIX file I/O, atomic renames, the CLSM mesh serialization.
#include "server/store/store.h"
#include "server/json_text.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <stdexcept>

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include "render/error.h"

namespace clshade::server {
namespace fs = std::filesystem;
namespace {

// A reference file's name: 64 lower-case hex digits (anything else in refs/ is not ours).
bool is_blob_name(const std::string& name) {
  return name.size() == 64 && std::all_of(name.begin(), name.end(), [](char c) {
           return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f');
         });
}

std::string unique_name() {
  static std::atomic<std::uint64_t> counter{0};
  static const std::uint64_t salt = std::random_device{}();
  return std::to_string(::getpid()) + "-" + std::to_string(salt % 1000000007ull) + "-" +
         std::to_string(counter.fetch_add(1));
}

}  // namespace

void write_file_atomic(const std::string& path, std::string_view data, const std::string& tmp_dir) {
  const std::string tmp = tmp_dir + "/" + unique_name() + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) throw std::runtime_error("cannot create " + tmp + ": " + std::strerror(errno));
  const char* p = data.data();
  std::size_t left = data.size();
  while (left > 0) {
    const ssize_t k = ::write(fd, p, left);
    if (k < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      ::close(fd);
      ::unlink(tmp.c_str());
      throw std::runtime_error("cannot write " + tmp + ": " + std::strerror(err));
    }
    p += k;
    left -= static_cast<std::size_t>(k);
  }
  if (::close(fd) != 0 || ::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw std::runtime_error("cannot store " + path + ": " + std::strerror(err));
  }
}

bool read_whole_file(const std::string& path, std::string& out, std::uint64_t max_bytes) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode) || static_cast<std::uint64_t>(st.st_size) > max_bytes) {
    ::close(fd);
    return false;
  }
  out.assign(static_cast<std::size_t>(st.st_size), '\0');
  std::size_t got = 0;
  while (got < out.size()) {
    const ssize_t k = ::read(fd, out.data() + got, out.size() - got);
    if (k < 0 && errno == EINTR) continue;
    if (k <= 0) {
      ::close(fd);
      return false;
    }
    got += static_cast<std::size_t>(k);
  }
  ::close(fd);
  return true;
}

bool file_exists(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode);
}

std::uint64_t file_size(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) return 0;
  return static_cast<std::uint64_t>(st.st_size);
}

// Version 2 (current): magic "CLSM", u32 version, u64 vertices, u64 triangles, u32 flags (bit 0:
// vertex colours), u32 reserved (0), then positions, normals, [colours], indices, little-endian.
// Version 1 (meshes stored before vertex colours): the same without flags and reserved, no colours;
// still read.
Store::Store(std::string root, bool clean_tmp) : root_(std::move(root)) {
  for (const char* sub : {"meshes", "gbuffers", "textures", "scenes", "jobs", "tmp", "refs/tenants", "refs/jobs"})
    fs::create_directories(fs::path(root_) / sub);
  if (clean_tmp) {  // left-overs of a crash; recent files may belong to another replica sharing the store
    std::error_code ec;
    const auto now = fs::file_time_type::clock::now();
    for (const auto& e : fs::directory_iterator(fs::path(root_) / "tmp", ec)) {
      const auto t = fs::last_write_time(e.path(), ec);
      if (!ec && now - t > std::chrono::minutes(10)) fs::remove_all(e.path(), ec);
    }
  }
}

std::string blob_path(const std::string& store_root, std::string_view kind, std::string_view hex) {
  // G-buffers: the ready-to-shade CLSG form; textures: the uploaded PNG or JPEG as it came; scenes:
  // the uploaded glTF or GLB as it came.
  const char* ext = kind == "meshes" ? ".mesh" : kind == "textures" ? ".img" : kind == "scenes" ? ".scene" : ".gbuf";
  return store_root + "/" + std::string(kind) + "/" + std::string(hex) + ext;
}

std::string Store::blob_path(std::string_view kind, std::string_view hex) const {
  return server::blob_path(root_, kind, hex);
}

std::string Store::meta_path(std::string_view kind, std::string_view hex) const {
  return root_ + "/" + std::string(kind) + "/" + std::string(hex) + ".json";
}

bool Store::put(std::string_view kind, std::string_view hex, std::string_view blob, const nlohmann::json& meta) {
  const bool existed = file_exists(meta_path(kind, hex));
  write_file_atomic(blob_path(kind, hex), blob, tmp_dir());
  write_file_atomic(meta_path(kind, hex), json_text(meta), tmp_dir());
  return !existed;
}

std::optional<nlohmann::json> Store::meta(std::string_view kind, std::string_view hex) const {
  std::string text;
  if (!file_exists(blob_path(kind, hex)) || !read_whole_file(meta_path(kind, hex), text, 1 << 20))
    return std::nullopt;
  auto j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return std::nullopt;
  return j;
}

bool Store::remove(std::string_view kind, std::string_view hex) {
  const bool had = ::unlink(meta_path(kind, hex).c_str()) == 0;
  ::unlink(blob_path(kind, hex).c_str());
  return had;
}

// --- references -----------------------------------------------------------------------------------

std::string tenant_holder(const std::string& tenant) { return "tenants/" + tenant; }
std::string job_holder(const std::string& job_id) { return "jobs/" + job_id; }

std::string ref_path(const std::string& store_root, std::string_view holder, std::string_view kind,
                     std::string_view hex) {
  return store_root + "/refs/" + std::string(holder) + "/" + std::string(kind) + "/" + std::string(hex);
}

bool held_by_any(const std::string& store_root, const std::vector<std::string>& holders, std::string_view kind,
                 std::string_view hex) {
  for (const std::string& h : holders)
    if (file_exists(ref_path(store_root, h, kind, hex))) return true;
  return false;
}

namespace {

// The store-wide reference lock: flock(2) on refs/.lock (separate open()s conflict, so it serialises
// threads of this process as well as replicas sharing the store).
class RefLock {
 public:
  explicit RefLock(const std::string& root) {
    fd_ = ::open((root + "/refs/.lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd_ < 0) throw std::runtime_error("cannot open " + root + "/refs/.lock: " + std::strerror(errno));
    while (::flock(fd_, LOCK_EX) != 0 && errno == EINTR) {
    }
  }
  ~RefLock() { ::close(fd_); }  // closing the last descriptor releases the lock
  RefLock(const RefLock&) = delete;
  RefLock& operator=(const RefLock&) = delete;

 private:
  int fd_ = -1;
};

void make_ref(const std::string& root, std::string_view holder, std::string_view kind, std::string_view hex,
              const std::string& tmp_dir) {
  const std::string path = ref_path(root, holder, kind, hex);
  if (file_exists(path)) return;
  fs::create_directories(fs::path(path).parent_path());
  write_file_atomic(path, "", tmp_dir);
}

}  // namespace

bool Store::holds(std::string_view holder, std::string_view kind, std::string_view hex) const {
  return file_exists(ref_path(root_, holder, kind, hex)) && file_exists(blob_path(kind, hex));
}

bool Store::put_held(std::string_view holder, std::string_view kind, std::string_view hex, std::string_view blob,
                     const nlohmann::json& meta) {
  RefLock lock(root_);
  const bool had = holds(holder, kind, hex);
  put(kind, hex, blob, meta);
  make_ref(root_, holder, kind, hex, tmp_dir());
  return !had;
}

bool Store::hold(std::string_view holder, std::string_view kind, std::string_view hex) {
  RefLock lock(root_);
  if (!meta(kind, hex)) return false;
  make_ref(root_, holder, kind, hex, tmp_dir());
  return true;
}

bool Store::release(std::string_view holder, std::string_view kind, std::string_view hex) {
  RefLock lock(root_);
  const bool had = ::unlink(ref_path(root_, holder, kind, hex).c_str()) == 0;
  if (had) collect(kind, hex);
  return had;
}

void Store::release_all(std::string_view holder) {
  RefLock lock(root_);
  const fs::path dir = fs::path(root_) / "refs" / std::string(holder);
  std::error_code ec;
  for (const char* kind : {"meshes", "gbuffers", "textures", "scenes"})
    for (const auto& e : fs::directory_iterator(dir / kind, ec)) {
      const std::string hex = e.path().filename().string();
      fs::remove(e.path(), ec);
      if (is_blob_name(hex)) collect(kind, hex);
    }
  fs::remove_all(dir, ec);
}

bool Store::remove_tenant_refs(std::string_view kind, std::string_view hex) {
  RefLock lock(root_);
  if (!meta(kind, hex)) return false;
  std::error_code ec;
  for (const auto& t : fs::directory_iterator(fs::path(root_) / "refs" / "tenants", ec))
    fs::remove(t.path() / std::string(kind) / std::string(hex), ec);
  collect(kind, hex);
  return true;
}

std::uint64_t Store::held_bytes(std::string_view holder) const {
  std::uint64_t bytes = 0;
  std::error_code ec;
  const fs::path dir = fs::path(root_) / "refs" / std::string(holder);
  for (const char* kind : {"meshes", "gbuffers", "textures", "scenes"})
    for (const auto& e : fs::directory_iterator(dir / kind, ec)) bytes += file_size(blob_path(kind, e.path().filename().string()));
  return bytes;
}

std::uint64_t Store::tree_bytes(const std::string& dir) {
  std::uint64_t bytes = 0;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec); !ec && it != fs::recursive_directory_iterator();
       it.increment(ec)) {
    std::error_code fec;
    if (!it->is_regular_file(fec)) continue;
    const std::uintmax_t n = it->file_size(fec);
    if (!fec) bytes += n;
  }
  return bytes;
}

bool Store::remove_tree(const std::string& dir) const {
  const std::string gone = tmp_dir() + "/" + unique_name() + ".removed";
  if (::rename(dir.c_str(), gone.c_str()) != 0) {
    if (errno == ENOENT) return false;
    throw std::runtime_error("cannot remove " + dir + ": " + std::strerror(errno));
  }
  std::error_code ec;
  fs::remove_all(gone, ec);  // what an error leaves here, the tmp/ clean-up removes later
  return true;
}

bool Store::referenced(std::string_view kind, std::string_view hex) const {
  std::error_code ec;
  for (const char* group : {"tenants", "jobs"})
    for (const auto& h : fs::directory_iterator(fs::path(root_) / "refs" / group, ec))
      if (file_exists((h.path() / std::string(kind) / std::string(hex)).string())) return true;
  return false;
}

void Store::collect(std::string_view kind, std::string_view hex) {
  if (!referenced(kind, hex)) remove(kind, hex);
}

}  // namespace clshade::server
