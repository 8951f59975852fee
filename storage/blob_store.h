#pragma once
// Content-addressed blob store under a data directory: a blob's name is the
// SHA-256 of its bytes (64 lowercase hex digits), so a file uploaded twice is
// stored once.
//
//   ROOT/blobs/ab/abcdef...   a stored blob (verified, renamed in, made durable)
//   ROOT/incoming/<sha>.part  a blob still arriving, appended chunk by chunk
//
// Durability: a blob stored with Durability::kNow is fsynced, renamed in and
// its directory fsynced before Finish()/Put() return (three fsyncs). One
// stored with kAtSync is verified and renamed in at once but becomes durable
// only at the next Sync(): one syncfs(2) of the store's filesystem for every
// blob stored since, however many (a capture is hundreds of frames; an fsync
// costs milliseconds). Until then a power loss can leave its file missing,
// short or torn: a file found in blobs/ that no caller recorded must be
// checked (VerifyOrRemove) before it is trusted.
//
// An upload resumes at the size of its .part file, whichever side was
// restarted. The bytes are verified against the name before the blob becomes
// visible; a .part whose bytes do not hash to its name (e.g. torn by a power
// loss) is discarded and the upload starts again. Knows nothing of SQLite:
// the caller records stored blobs (JobStore::RecordBlob) after Finish().
// Every failure throws BlobError naming the path.
//
// Uploads in progress are kept open (fd and bytes received, in memory), so a
// chunk continuing one costs one write: no stat, no open. A restart finds
// them again from the .part's size on their next chunk. Not thread safe (the
// coordinator's loop owns it); at most kMaxOpenUploads are kept open at once.

#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <vector>

namespace matscan::storage {

class BlobError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A write, mkdir, open, rename or fsync failed for lack of space (ENOSPC,
// EDQUOT). What was written of an upload stays a valid prefix of its .part:
// it resumes from there; Put leaves no temporary file behind.
class BlobStoreFull : public BlobError {
 public:
  using BlobError::BlobError;
};

// True for 64 lowercase hex digits.
bool IsSha256Hex(const std::string& s);

enum class Durability { kNow, kAtSync };

class BlobStore {
 public:
  // Creates ROOT, ROOT/blobs and ROOT/incoming as needed.
  explicit BlobStore(const std::string& root);
  ~BlobStore();
  BlobStore(const BlobStore&) = delete;
  BlobStore& operator=(const BlobStore&) = delete;

  const std::string& root() const { return root_; }
  std::string PathOf(const std::string& sha256) const { return PathIn(root_, sha256); }
  // Where a store rooted at `root` keeps the blob (nothing is created: for
  // readers of a store another process writes). Throws BlobError for a bad name.
  static std::string PathIn(const std::string& root, const std::string& sha256);
  // The stored blob's size, or nothing if it is not stored.
  std::optional<uint64_t> StoredSize(const std::string& sha256) const;

  // Stores `bytes` durably (temporary file, fsync, rename, fsync of the
  // directory); returns its SHA-256. Storing an existing blob changes nothing.
  // An existing file of that name is compared first and replaced if it differs.
  std::string Put(const std::string& bytes, Durability durability = Durability::kNow);
  // The whole blob, or `length` bytes from `offset` (fewer at its end).
  std::string Read(const std::string& sha256) const;
  std::string ReadRange(const std::string& sha256, uint64_t offset, uint64_t length) const;
  // `length` bytes of any file from `offset` (fewer at its end).
  static std::string ReadFileRange(const std::string& path, uint64_t offset, uint64_t length);

  // Bytes of an upload received so far (0 when none is in progress).
  uint64_t Received(const std::string& sha256) const;
  // True while an upload of it is open here (so it is not stored yet: a
  // caller may skip asking whether it is).
  bool Uploading(const std::string& sha256) const { return uploads_.count(sha256) > 0; }
  // Appends `data` at `offset`, which must equal Received() (else nothing is
  // written and false is returned). Never beyond `size`.
  bool Append(const std::string& sha256, uint64_t size, uint64_t offset, const std::string& data);
  // With every byte received: verifies the SHA-256, fsyncs, renames the blob
  // into place and fsyncs its directory. False (and the .part discarded) when
  // the bytes do not hash to `sha256` or their count is not `size`.
  bool Finish(const std::string& sha256, uint64_t size, Durability durability = Durability::kNow);
  // Makes every blob stored with kAtSync since the last Sync() durable (their
  // bytes and their names): one syncfs of the filesystem of blobs/, on a
  // descriptor open since the store was, so that a write error of any time
  // since is reported. On an error the pending blobs cannot be trusted (the
  // kernel may have dropped the failed pages): they are removed, to be sent
  // again, and BlobError is thrown.
  void Sync();
  // Blobs stored with kAtSync and not yet made durable by Sync().
  size_t unsynced() const { return unsynced_.size(); }
  // True when the stored file hashes to its name. A file that does not (torn
  // by a power loss before its Sync) is removed, and false returned; so is a
  // missing one. Reads the whole file.
  bool VerifyOrRemove(const std::string& sha256);
  // Counts a stored file (e.g. one just verified) as not durable yet: the
  // next Sync() covers it.
  void MarkUnsynced(const std::string& sha256) { unsynced_.push_back(sha256); }
  // Forgets an upload in progress (its .part), e.g. one begun for another size.
  void Discard(const std::string& sha256);

  // Files opened and stat() calls so far: the cost of the upload path.
  struct IoCounts {
    uint64_t opens = 0, stats = 0;
  };
  IoCounts io_counts() const { return io_; }

 private:
  struct Upload {
    int fd = -1;  // the .part, O_APPEND
    uint64_t received = 0;
  };
  static constexpr size_t kMaxOpenUploads = 64;

  std::string PartPath(const std::string& sha256) const;
  // The open upload, opened (and its size read) when it is not; nothing when
  // its .part does not exist and `create` is false.
  Upload* OpenUpload(const std::string& sha256, bool create);
  void CloseUpload(const std::string& sha256);

  std::string root_;
  int blobs_fd_ = -1;  // ROOT/blobs, for syncfs
  std::unordered_map<std::string, Upload> uploads_;
  std::vector<std::string> unsynced_;
  mutable IoCounts io_;
};

// SHA-256 of a file's bytes, streamed (hex); throws BlobError naming it.
std::string Sha256OfFile(const std::string& path);

}  // namespace matscan::storage
