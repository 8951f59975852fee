#include "worker/service/blob_cache.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <stdexcept>

#include "storage/blob_store.h"

namespace matscan::service {
namespace {

namespace fs = std::filesystem;

void WriteAll(int fd, const std::string& data, const std::string& path) {
  size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = ::write(fd, data.data() + done, data.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw std::runtime_error(path + ": write failed (" + std::strerror(errno) + ")");
    done += static_cast<size_t>(n);
  }
}

}  // namespace

std::string BlobCache::Pins::Path(const std::string& sha, const Fetch& fetch) {
  if (held_.count(sha)) return cache_.PathOf(sha);
  std::string path = cache_.Acquire(sha, fetch);
  held_.insert(sha);
  return path;
}

void BlobCache::Pins::Release() {
  for (const std::string& sha : held_) cache_.Unpin(sha);
  held_.clear();
}

BlobCache::BlobCache(std::string dir, uint64_t max_bytes)
    : dir_(std::move(dir)), max_bytes_(max_bytes) {
  fs::create_directories(dir_ + "/blobs");
  fs::create_directories(dir_ + "/tmp");
  std::error_code ec;
  // Downloads an earlier run left unfinished are of no use.
  for (const auto& e : fs::directory_iterator(dir_ + "/tmp")) fs::remove_all(e.path(), ec);
  // Blobs it left are adopted, to be verified on first use (hashing a whole
  // cache at start would delay the worker's READY by seconds).
  for (const auto& e : fs::directory_iterator(dir_ + "/blobs")) {
    const std::string name = e.path().filename().string();
    if (!storage::IsSha256Hex(name) || !e.is_regular_file(ec)) {
      fs::remove_all(e.path(), ec);
      continue;
    }
    Entry& entry = entries_[name];
    entry.state = State::kUnverified;
    entry.size = e.file_size(ec);
    entry.last_use = ++use_clock_;
    evictable_.insert({entry.last_use, name});
    total_ += entry.size;
  }
  std::lock_guard<std::mutex> lock(mu_);
  TrimLocked();
}

uint64_t BlobCache::bytes() const {
  std::lock_guard<std::mutex> lock(mu_);
  return total_;
}

size_t BlobCache::blobs() const {
  std::lock_guard<std::mutex> lock(mu_);
  return entries_.size();
}

bool BlobCache::Contains(const std::string& sha) const {
  std::lock_guard<std::mutex> lock(mu_);
  const auto it = entries_.find(sha);
  return it != entries_.end() && it->second.state != State::kBusy;
}

uint64_t BlobCache::bytes_fetched() const {
  std::lock_guard<std::mutex> lock(mu_);
  return fetched_;
}

void BlobCache::Touch(const std::string& sha, Entry& e) {
  evictable_.erase({e.last_use, sha});
  e.last_use = ++use_clock_;
  if (e.pins == 0 && e.state != State::kBusy) evictable_.insert({e.last_use, sha});
}

std::string BlobCache::Acquire(const std::string& sha, const Fetch& fetch) {
  if (!storage::IsSha256Hex(sha)) throw std::runtime_error("'" + sha + "' is not a SHA-256");
  const std::string path = PathOf(sha);
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    auto it = entries_.find(sha);
    if (it != entries_.end() && it->second.state == State::kBusy) {
      changed_.wait(lock);  // another thread fetches or verifies it: wait, then look again
      continue;
    }
    bool verify = false;
    if (it == entries_.end()) {
      it = entries_.emplace(sha, Entry{}).first;
    } else if (it->second.state == State::kUnverified) {
      verify = true;
      evictable_.erase({it->second.last_use, sha});
      total_ -= it->second.size;
      it->second.state = State::kBusy;
    } else {
      ++it->second.pins;
      Touch(sha, it->second);
      return path;
    }
    // This thread makes the blob ready; the others wait on kBusy.
    uint64_t size = 0;
    try {
      lock.unlock();
      bool intact = false;
      if (verify) {
        std::error_code ec;
        try {
          intact = storage::Sha256OfFile(path) == sha;
        } catch (const storage::BlobError&) {
        }
        if (intact) size = fs::file_size(path, ec);
        if (!intact) fs::remove(path, ec);
      }
      if (!intact) size = Download(sha, fetch);
      lock.lock();
    } catch (...) {
      if (!lock.owns_lock()) lock.lock();
      entries_.erase(sha);
      changed_.notify_all();
      throw;
    }
    Entry& e = entries_.at(sha);
    e.state = State::kReady;
    e.size = size;
    e.pins = 1;
    total_ += size;
    Touch(sha, e);
    TrimLocked();
    changed_.notify_all();
    return path;
  }
}

void BlobCache::Unpin(const std::string& sha) {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = entries_.find(sha);
  if (it == entries_.end() || it->second.pins == 0) return;
  --it->second.pins;
  Touch(sha, it->second);  // used until now
  TrimLocked();            // a fetch while everything was pinned may have left it over
}

uint64_t BlobCache::Download(const std::string& sha, const Fetch& fetch) {
  std::string tmp;
  {
    std::lock_guard<std::mutex> lock(mu_);
    tmp = dir_ + "/tmp/" + sha + "." + std::to_string(next_tmp_++);
  }
  int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw std::runtime_error(tmp + ": cannot create (" + std::strerror(errno) + ")");
  uint64_t size = 0, offset = 0;
  try {
    do {
      uint64_t this_size = 0;
      const std::string data = fetch(sha, offset, &this_size);
      if (offset == 0) size = this_size;
      if (this_size != size)
        throw std::runtime_error("blob " + sha + ": its size changed during the fetch");
      if (data.empty() && offset < size) {
        throw std::runtime_error("blob " + sha + ": empty reply at offset " +
                                 std::to_string(offset));
      }
      if (offset + data.size() > size)
        throw std::runtime_error("blob " + sha + ": more bytes than its size");
      WriteAll(fd, data, tmp);
      offset += data.size();
      std::lock_guard<std::mutex> lock(mu_);
      fetched_ += data.size();
    } while (offset < size);
    ::close(fd);
    fd = -1;
    // No fsync: a cache loses nothing it cannot fetch again, and a torn file
    // of a power loss fails the verification of its first use.
    if (storage::Sha256OfFile(tmp) != sha)
      throw std::runtime_error("blob " + sha + ": the bytes fetched do not hash to it");
    fs::rename(tmp, PathOf(sha));
  } catch (...) {
    if (fd >= 0) ::close(fd);
    ::unlink(tmp.c_str());
    throw;
  }
  return size;
}

void BlobCache::TrimLocked() {
  while (total_ > max_bytes_ && !evictable_.empty()) {
    const std::string sha = evictable_.begin()->second;
    evictable_.erase(evictable_.begin());
    auto it = entries_.find(sha);
    ::unlink(PathOf(sha).c_str());
    total_ -= it->second.size;
    entries_.erase(it);
  }
}

}  // namespace matscan::service
