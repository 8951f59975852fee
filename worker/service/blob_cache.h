#pragma once
// The worker's local cache of the coordinator's blobs, by SHA-256, bounded in
// size (least recently used evicted first). No ZeroMQ here: the bytes come
// from a fetch function the caller injects (the worker's connection; tests
// their own).
//
//   DIR/blobs/<sha>   a verified blob
//   DIR/tmp/<sha>.N   a download in progress (verified, then renamed in)
//
// An in-memory index (sha -> size, last use, pins) is built once at start:
// files an earlier run left in blobs/ are adopted and verified by their
// SHA-256 on first use (a mismatch is removed and fetched again); tmp/ is
// emptied. Nothing rescans the directory afterwards.
//
// A task reads its blobs through a Pins object: every path it was given stays
// valid until the Pins is released (the task ended), so a trim forced by
// another task's fetch never removes a file in use. Trimming evicts only
// unpinned blobs, least recently used first; when everything is pinned the
// cache exceeds its bound until pins are released, rather than failing a
// task. Several threads may fetch at once: a blob missing from the cache is
// downloaded by one of them while the others wait for it, and is refused
// (nothing cached, the caller gets an exception) if its bytes do not hash to
// its name. Thread safe.

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <set>
#include <string>

namespace matscan::service {

class BlobCache {
 public:
  // Returns the bytes of blob `sha` from `offset` (at most one chunk; at
  // least one byte unless offset is the end) and sets *size to the blob's
  // total size. Throws on failure.
  using Fetch = std::function<std::string(const std::string& sha, uint64_t offset, uint64_t* size)>;

  // The blobs one task uses: pinned until Release() or destruction.
  class Pins {
   public:
    explicit Pins(BlobCache& cache) : cache_(cache) {}
    ~Pins() { Release(); }
    Pins(const Pins&) = delete;
    Pins& operator=(const Pins&) = delete;
    // A file holding the blob's verified bytes, fetched with `fetch` if it is
    // not cached; valid until Release(). Throws std::runtime_error naming the
    // blob (not a SHA-256, a fetch that failed, bytes that do not hash to it).
    std::string Path(const std::string& sha, const Fetch& fetch);
    void Release();

   private:
    BlobCache& cache_;
    std::set<std::string> held_;
  };

  // Creates DIR/blobs and DIR/tmp as needed and indexes what DIR/blobs holds.
  BlobCache(std::string dir, uint64_t max_bytes);
  BlobCache(const BlobCache&) = delete;
  BlobCache& operator=(const BlobCache&) = delete;

  const std::string& dir() const { return dir_; }
  uint64_t bytes() const;  // the cached blobs' total size
  size_t blobs() const;    // how many are cached
  bool Contains(const std::string& sha) const;
  uint64_t bytes_fetched() const;  // bytes downloaded since start

 private:
  enum class State { kReady, kBusy, kUnverified };  // kBusy: being fetched or verified
  struct Entry {
    State state = State::kBusy;
    uint64_t size = 0;
    uint64_t last_use = 0;  // a tick of use_clock_
    int pins = 0;
  };

  // Pins the blob (fetching or verifying it first as needed); its path.
  std::string Acquire(const std::string& sha, const Fetch& fetch);
  void Unpin(const std::string& sha);
  // Downloads to tmp/, verifies, renames into blobs/; the size. Unlocked.
  uint64_t Download(const std::string& sha, const Fetch& fetch);
  // Evicts unpinned ready blobs, least recently used first, to the bound.
  void TrimLocked();
  void Touch(const std::string& sha, Entry& e);  // most recently used
  std::string PathOf(const std::string& sha) const { return dir_ + "/blobs/" + sha; }

  std::string dir_;
  uint64_t max_bytes_;
  mutable std::mutex mu_;
  std::condition_variable changed_;  // an entry left kBusy
  std::map<std::string, Entry> entries_;
  // Unpinned, not busy entries by last use: the eviction order.
  std::set<std::pair<uint64_t, std::string>> evictable_;
  uint64_t total_ = 0;  // sizes of the entries that are not busy
  uint64_t use_clock_ = 0;
  uint64_t next_tmp_ = 0;
  uint64_t fetched_ = 0;
};

}  // namespace matscan::service
