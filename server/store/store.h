// The on-disk store shared by the server and its workers: content-addressed meshes and G-buffers,
// job folders, and a tmp/ folder on the same file system so every write is "temp name + rename"
// (a reader never sees a half-written file, also after kill -9).
#pragma once
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "render/limits.h"
#include "render/mesh/mesh.h"

namespace clshade::server {

// Writes `data` to `path` atomically: a unique file in `tmp_dir`, then rename(2).
// Throws std::runtime_error (logged by the caller, never sent to a client).
void write_file_atomic(const std::string& path, std::string_view data, const std::string& tmp_dir);
// Reads a whole file; false if missing, unreadable or larger than max_bytes.
bool read_whole_file(const std::string& path, std::string& out, std::uint64_t max_bytes);
bool file_exists(const std::string& path);
std::uint64_t file_size(const std::string& path);  // 0 if missing

// The stored form of a validated mesh ("CLSM" v2: counts, flags, positions, normals, [vertex colours],
// indices; host order). deserialize_mesh also reads v1 files (no flags, no colours).
std::string serialize_mesh(const Mesh& mesh);
// Reads it back and re-validates every invariant; throws MeshError("stored mesh", ...).
Mesh deserialize_mesh(std::string_view bytes, const Limits& limits);

class Store {
 public:
  // Creates root/{meshes,gbuffers,jobs,tmp} and removes tmp/ files older than 10 minutes (left-overs
  // of a crash; newer ones may be in use by another replica sharing the store).
  explicit Store(std::string root, bool clean_tmp = true);

  const std::string& root() const { return root_; }
  std::string tmp_dir() const { return root_ + "/tmp"; }
  std::string jobs_dir() const { return root_ + "/jobs"; }
  // kind is "meshes" or "gbuffers"; hex the 64-digit sha256.
  std::string blob_path(std::string_view kind, std::string_view hex) const;
  std::string meta_path(std::string_view kind, std::string_view hex) const;

  // Stores blob + metadata (blob first, so metadata implies the blob). False if it already existed.
  bool put(std::string_view kind, std::string_view hex, std::string_view blob, const nlohmann::json& meta);
  std::optional<nlohmann::json> meta(std::string_view kind, std::string_view hex) const;
  bool remove(std::string_view kind, std::string_view hex);

 private:
  std::string root_;
};

}  // namespace clshade::server
