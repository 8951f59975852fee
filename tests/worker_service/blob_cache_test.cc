// The worker's blob cache: pins keep a task's files through trims forced by
// other tasks, the bound holds when nothing is pinned, eviction is least
// recently used first, one download per missing blob however many threads
// want it, corrupt downloads and corrupt leftovers are refused.

#include "worker/service/blob_cache.h"

#include <gtest/gtest.h>
#include <stdlib.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <random>
#include <sstream>
#include <thread>
#include <vector>

#include "storage/checksum.h"

namespace matscan::service {
namespace {

namespace fs = std::filesystem;

class TempDir {
 public:
  TempDir() {
    char name[] = "/tmp/matscan_blob_cache_test_XXXXXX";
    path_ = ::mkdtemp(name);
  }
  ~TempDir() { fs::remove_all(path_); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

uint64_t DirBytes(const std::string& dir) {
  uint64_t total = 0;
  for (const auto& e : fs::directory_iterator(dir)) total += e.file_size();
  return total;
}

// A fake coordinator: blobs by SHA-256, served in chunks, counting requests.
class Server {
 public:
  explicit Server(uint64_t chunk = 16) : chunk_(chunk) {}
  std::string Add(const std::string& bytes) {
    const std::string sha = Sha256Hex(bytes);
    blobs_[sha] = bytes;
    downloads_[sha];  // created here: fetch() runs on many threads
    return sha;
  }
  BlobCache::Fetch fetch() {
    return [this](const std::string& sha, uint64_t offset, uint64_t* size) {
      if (offset == 0) ++downloads_.at(sha);
      if (delay_ms_) std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms_));
      const std::string& b = blobs_.at(sha);
      *size = b.size();
      std::string out = b.substr(offset, chunk_);
      if (corrupt_ && !out.empty()) out[0] ^= 1;
      return out;
    };
  }
  int downloads(const std::string& sha) { return downloads_.at(sha).load(); }
  int delay_ms_ = 0;
  bool corrupt_ = false;

 private:
  uint64_t chunk_;
  std::map<std::string, std::string> blobs_;
  std::map<std::string, std::atomic<int>> downloads_;
};

std::string Bytes(char c, size_t n) { return std::string(n, c); }

TEST(BlobCache, PinnedBlobSurvivesTrimForcedByOtherFetches) {
  TempDir dir;
  Server server;
  BlobCache cache(dir.path(), 100);
  const std::string a = server.Add(Bytes('a', 40));
  BlobCache::Pins task1(cache);
  const std::string path = task1.Path(a, server.fetch());
  {
    BlobCache::Pins task2(cache);
    for (char c : std::string("bcdef")) task2.Path(server.Add(Bytes(c, 40)), server.fetch());
  }
  for (char c : std::string("ghij")) {
    BlobCache::Pins other(cache);
    other.Path(server.Add(Bytes(c, 40)), server.fetch());
  }
  ASSERT_TRUE(fs::exists(path)) << "a trim removed a blob a running task holds";
  EXPECT_EQ(ReadFile(path), Bytes('a', 40));
  EXPECT_TRUE(cache.Contains(a));
  EXPECT_EQ(server.downloads(a), 1);
  EXPECT_LE(cache.bytes(), 100u);
  task1.Release();
}

TEST(BlobCache, EverythingPinnedExceedsTheBoundUntilReleased) {
  TempDir dir;
  Server server;
  BlobCache cache(dir.path(), 100);
  {
    BlobCache::Pins task(cache);
    std::vector<std::string> paths;
    for (char c : std::string("abcd"))
      paths.push_back(task.Path(server.Add(Bytes(c, 40)), server.fetch()));
    for (const std::string& p : paths) EXPECT_TRUE(fs::exists(p));
    EXPECT_EQ(cache.bytes(), 160u);
  }
  BlobCache::Pins next(cache);
  next.Path(server.Add(Bytes('e', 40)), server.fetch());
  EXPECT_LE(cache.bytes(), 100u);
  EXPECT_LE(DirBytes(dir.path() + "/blobs"), 100u);
}

TEST(BlobCache, BoundHoldsWhenNothingIsPinned) {
  TempDir dir;
  Server server;
  BlobCache cache(dir.path(), 1000);
  for (int i = 0; i < 60; ++i) {
    BlobCache::Pins task(cache);
    const std::string sha = server.Add(Bytes(static_cast<char>('A' + i), 30 + i));
    EXPECT_EQ(ReadFile(task.Path(sha, server.fetch())), Bytes(static_cast<char>('A' + i), 30 + i));
    task.Release();
    EXPECT_LE(cache.bytes(), 1000u);
    EXPECT_LE(DirBytes(dir.path() + "/blobs"), 1000u);
  }
  EXPECT_EQ(DirBytes(dir.path() + "/blobs"), cache.bytes());
}

TEST(BlobCache, EvictsLeastRecentlyUsedFirst) {
  TempDir dir;
  Server server;
  BlobCache cache(dir.path(), 120);
  const std::string a = server.Add(Bytes('a', 40)), b = server.Add(Bytes('b', 40)),
                    c = server.Add(Bytes('c', 40)), d = server.Add(Bytes('d', 40));
  for (const std::string& sha : {a, b, c, a}) {  // a used again: b is now the oldest
    BlobCache::Pins task(cache);
    task.Path(sha, server.fetch());
  }
  EXPECT_EQ(server.downloads(a), 1) << "the second use of a was not a cache hit";
  {
    BlobCache::Pins task(cache);
    task.Path(d, server.fetch());
  }
  EXPECT_TRUE(cache.Contains(a));
  EXPECT_FALSE(cache.Contains(b));
  EXPECT_TRUE(cache.Contains(c));
  EXPECT_TRUE(cache.Contains(d));
}

TEST(BlobCache, ConcurrentFetchOfOneBlobDownloadsOnce) {
  TempDir dir;
  Server server(1000);
  server.delay_ms_ = 20;
  BlobCache cache(dir.path(), 1 << 20);
  const std::string bytes = Bytes('x', 10000);
  const std::string sha = server.Add(bytes);
  std::vector<std::thread> threads;
  std::atomic<int> good{0};
  for (int t = 0; t < 8; ++t) {
    threads.emplace_back([&] {
      BlobCache::Pins task(cache);
      if (ReadFile(task.Path(sha, server.fetch())) == bytes) ++good;
    });
  }
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(good.load(), 8);
  EXPECT_EQ(server.downloads(sha), 1);
  EXPECT_EQ(cache.bytes_fetched(), bytes.size());
  EXPECT_TRUE(fs::is_empty(dir.path() + "/tmp"));
}

TEST(BlobCache, ManyThreadsOverATightBoundNeverLoseAPinnedFile) {
  TempDir dir;
  Server server(64);
  std::vector<std::string> shas, contents;
  for (int i = 0; i < 20; ++i) {
    contents.push_back(Bytes(static_cast<char>('a' + i), 100 + 10 * i));
    shas.push_back(server.Add(contents.back()));
  }
  BlobCache cache(dir.path(), 600);
  std::atomic<int> bad{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < 8; ++t) {
    threads.emplace_back([&, t] {
      std::mt19937 rng(t);
      for (int task = 0; task < 40; ++task) {
        BlobCache::Pins pins(cache);
        std::vector<std::pair<std::string, int>> held;
        for (int k = 0; k < 3; ++k) {
          const int i = static_cast<int>(rng() % shas.size());
          held.emplace_back(pins.Path(shas[i], server.fetch()), i);
        }
        for (const auto& [path, i] : held) {  // every file of the task intact until it ends
          if (ReadFile(path) != contents[i]) ++bad;
        }
      }
    });
  }
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(bad.load(), 0);
  EXPECT_LE(cache.bytes(), 600u);
  EXPECT_EQ(DirBytes(dir.path() + "/blobs"), cache.bytes());
  EXPECT_TRUE(fs::is_empty(dir.path() + "/tmp"));
}

TEST(BlobCache, CorruptDownloadIsRefused) {
  TempDir dir;
  Server server;
  BlobCache cache(dir.path(), 1 << 20);
  const std::string sha = server.Add(Bytes('q', 50));
  server.corrupt_ = true;
  {
    BlobCache::Pins task(cache);
    EXPECT_THROW(task.Path(sha, server.fetch()), std::runtime_error);
  }
  EXPECT_FALSE(cache.Contains(sha));
  EXPECT_FALSE(fs::exists(dir.path() + "/blobs/" + sha));
  EXPECT_TRUE(fs::is_empty(dir.path() + "/tmp"));
  server.corrupt_ = false;
  BlobCache::Pins task(cache);
  EXPECT_EQ(ReadFile(task.Path(sha, server.fetch())), Bytes('q', 50));
}

TEST(BlobCache, FilesOfAnEarlierRunAreAdoptedAndVerified) {
  TempDir dir;
  Server server;
  const std::string good = server.Add(Bytes('g', 40)), bad = server.Add(Bytes('b', 40));
  fs::create_directories(dir.path() + "/blobs");
  fs::create_directories(dir.path() + "/tmp");
  std::ofstream(dir.path() + "/blobs/" + good) << Bytes('g', 40);
  std::ofstream(dir.path() + "/blobs/" + bad) << Bytes('b', 20);  // torn
  std::ofstream(dir.path() + "/blobs/not-a-sha") << "junk";
  std::ofstream(dir.path() + "/tmp/" + good + ".3") << "half";
  BlobCache cache(dir.path(), 1 << 20);
  EXPECT_TRUE(fs::is_empty(dir.path() + "/tmp"));
  EXPECT_FALSE(fs::exists(dir.path() + "/blobs/not-a-sha"));
  BlobCache::Pins task(cache);
  EXPECT_EQ(ReadFile(task.Path(good, server.fetch())), Bytes('g', 40));
  EXPECT_EQ(server.downloads(good), 0) << "an intact blob of an earlier run was fetched again";
  EXPECT_EQ(ReadFile(task.Path(bad, server.fetch())), Bytes('b', 40));
  EXPECT_EQ(server.downloads(bad), 1);
}

}  // namespace
}  // namespace matscan::service
