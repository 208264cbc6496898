// LruCache: values by key (a stored blob's SHA-256 hex), most recently used first, within a byte
// bound and an entry bound. The one shape of a worker's caches: decoded meshes, textures and
// G-buffers (server/worker/worker.cpp) and parsed glTF files (GltfAssetCache, server/drake).
#pragma once
#include <cstddef>
#include <cstdint>
#include <limits>
#include <list>
#include <string>
#include <utility>

namespace clshade::server {

// What put does with a value larger than the byte bound.
enum class LruOversize {
  skip,        // not kept: it serves its own request only
  keep_alone,  // kept, alone: every other entry goes (meshes: a job's next frame needs it again)
};

template <class V>
class LruCache {
 public:
  static constexpr std::size_t kNoEntryBound = std::numeric_limits<std::size_t>::max();

  explicit LruCache(std::uint64_t max_bytes, LruOversize oversize = LruOversize::skip,
                    std::size_t max_entries = kNoEntryBound)
      : max_bytes_(max_bytes), max_entries_(max_entries), oversize_(oversize) {}

  // The value under `key`, now the most recent, or nullptr; counts a hit or a miss. The pointer
  // lasts until the next put. A linear search: the bounds keep a worker's entries few.
  const V* get(const std::string& key) {
    for (auto it = lru_.begin(); it != lru_.end(); ++it)
      if (it->key == key) {
        lru_.splice(lru_.begin(), lru_, it);
        ++hits_;
        return &lru_.front().value;
      }
    ++misses_;
    return nullptr;
  }

  // Keeps `value` (counted as `bytes`) as the most recent entry under a key not in the cache, then
  // drops the least recent entries beyond either bound (counted as evictions); an entry bound of 0
  // keeps nothing, and a value over the byte bound is kept as the oversize rule says. Returns
  // whether it was kept.
  bool put(std::string key, V value, std::uint64_t bytes) {
    if (max_entries_ == 0 || (bytes > max_bytes_ && oversize_ == LruOversize::skip)) return false;
    lru_.push_front({std::move(key), std::move(value), bytes});
    bytes_ += bytes;
    while (lru_.size() > 1 && (bytes_ > max_bytes_ || lru_.size() > max_entries_)) {
      bytes_ -= lru_.back().bytes;
      lru_.pop_back();
      ++evictions_;
    }
    return true;
  }

  void set_max_bytes(std::uint64_t max_bytes) { max_bytes_ = max_bytes; }  // applies from the next put
  std::uint64_t bytes() const { return bytes_; }
  std::size_t size() const { return lru_.size(); }
  // Counters since construction (the worker's /metrics figures).
  std::uint64_t hits() const { return hits_; }
  std::uint64_t misses() const { return misses_; }
  std::uint64_t evictions() const { return evictions_; }

 private:
  struct Entry {
    std::string key;
    V value;
    std::uint64_t bytes;
  };
  std::uint64_t max_bytes_;
  std::size_t max_entries_;
  LruOversize oversize_;
  std::list<Entry> lru_;  // front: most recent
  std::uint64_t bytes_ = 0, hits_ = 0, misses_ = 0, evictions_ = 0;
};

}  // namespace clshade::server
