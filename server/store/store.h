// The on-disk store shared by the server and its workers: content-addressed meshes and G-buffers,
// job folders, and a tmp/ folder on the same file system so every write is "temp name + rename"
// (a reader never sees a half-written file, also after kill -9).
#pragma once
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "render/limits.h"
#include "render/mesh/mesh.h"
#include "render/mesh/mesh_file.h"  // the stored mesh format (serialize_mesh, deserialize_mesh)

namespace clshade::server {

// Writes `data` to `path` atomically: a unique file in `tmp_dir`, then rename(2).
// Throws std::runtime_error (logged by the caller, never sent to a client).
void write_file_atomic(const std::string& path, std::string_view data, const std::string& tmp_dir);
// Reads a whole file; false if missing, unreadable or larger than max_bytes.
bool read_whole_file(const std::string& path, std::string& out, std::uint64_t max_bytes);
bool file_exists(const std::string& path);
std::uint64_t file_size(const std::string& path);  // 0 if missing

// Who holds a reference to a blob: a tenant, or an unfinished job (so a mesh a queued job needs
// survives its owner's DELETE). Holders name folders under store/refs/.
std::string tenant_holder(const std::string& tenant);  // "tenants/<tenant>"
std::string job_holder(const std::string& job_id);     // "jobs/<id>"
// store_root/refs/<holder>/<kind>/<hex>: an empty file, present while `holder` holds the blob.
std::string ref_path(const std::string& store_root, std::string_view holder, std::string_view kind,
                     std::string_view hex);
// store_root/<kind>/<hex><ext>: where a blob of `kind` ("meshes", "gbuffers", "textures", "scenes") is.
std::string blob_path(const std::string& store_root, std::string_view kind, std::string_view hex);
// True when one of `holders` holds the blob (what the worker checks before reading one).
bool held_by_any(const std::string& store_root, const std::vector<std::string>& holders, std::string_view kind,
                 std::string_view hex);

class Store {
 public:
  // Creates root/{meshes,gbuffers,jobs,tmp} and removes tmp/ files older than 10 minutes (left-overs
  // of a crash; newer ones may be in use by another replica sharing the store).
  explicit Store(std::string root, bool clean_tmp = true);

  const std::string& root() const { return root_; }
  std::string tmp_dir() const { return root_ + "/tmp"; }
  std::string jobs_dir() const { return root_ + "/jobs"; }
  // kind is "meshes", "gbuffers", "textures" or "scenes"; hex the 64-digit sha256.
  std::string blob_path(std::string_view kind, std::string_view hex) const;
  std::string meta_path(std::string_view kind, std::string_view hex) const;

  // Stores blob + metadata (blob first, so metadata implies the blob). False if it already existed.
  bool put(std::string_view kind, std::string_view hex, std::string_view blob, const nlohmann::json& meta);
  std::optional<nlohmann::json> meta(std::string_view kind, std::string_view hex) const;
  bool remove(std::string_view kind, std::string_view hex);

  // References (store/refs/). Blobs are shared by content; each holder has its own reference, and
  // a blob is removed when its last reference goes. Every change below runs under one lock (flock on
  // refs/.lock, so replicas sharing the store agree), so a new reference never races a removal.
  bool holds(std::string_view holder, std::string_view kind, std::string_view hex) const;
  // put() and a reference for `holder`; true if the holder did not hold it before.
  bool put_held(std::string_view holder, std::string_view kind, std::string_view hex, std::string_view blob,
                const nlohmann::json& meta);
  // A reference for `holder` to a stored blob; false (nothing written) if the blob is not stored.
  bool hold(std::string_view holder, std::string_view kind, std::string_view hex);
  // Drops the holder's reference (false if it held none); the blob goes once nobody holds it.
  bool release(std::string_view holder, std::string_view kind, std::string_view hex);
  // Drops every reference of `holder` (a finished job), removing blobs nobody holds any more.
  void release_all(std::string_view holder);
  // Admin delete: drops every tenant's reference; the blob goes unless a job still holds it (then
  // it goes with that job's reference). False if the blob is not stored.
  bool remove_tenant_refs(std::string_view kind, std::string_view hex);
  // Bytes of the blobs `holder` references (each counted in full, shared or not).
  std::uint64_t held_bytes(std::string_view holder) const;

  // Folders (a job's): the bytes of the regular files under `dir` (0 if missing), and its removal:
  // one rename(2) into tmp/ takes it out of sight (a reader finds all of it or nothing, also after
  // kill -9, and the tmp/ clean-up finishes an interrupted removal), then it is deleted. False if
  // `dir` was not there.
  static std::uint64_t tree_bytes(const std::string& dir);
  bool remove_tree(const std::string& dir) const;

 private:
  bool referenced(std::string_view kind, std::string_view hex) const;  // by any holder; caller holds the lock
  void collect(std::string_view kind, std::string_view hex);            // remove if unreferenced; lock held
  std::string root_;
};

}  // namespace clshade::server
