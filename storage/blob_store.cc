#include "storage/blob_store.h"

#include <fcntl.h>
#include <openssl/evp.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <memory>

#include "storage/checksum.h"

namespace matscan::storage {
namespace {

std::string Errno() { return std::strerror(errno); }

// A failed system call, `err` its errno: BlobStoreFull for want of space
// (ENOSPC, EDQUOT: of a write, a mkdir, an open that creates, a rename, an
// fsync that writes back), BlobError otherwise.
[[noreturn]] void Fail(const std::string& what, int err) {
  const std::string message = what + " (" + std::strerror(err) + ")";
  if (err == ENOSPC || err == EDQUOT) throw BlobStoreFull(message);
  throw BlobError(message);
}

// True when the directory was created (it did not exist).
bool MakeDir(const std::string& path) {
  if (::mkdir(path.c_str(), 0755) == 0) return true;
  if (errno != EEXIST) Fail(path + ": cannot create directory", errno);
  return false;
}

void FsyncDir(const std::string& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) Fail(dir + ": cannot open directory", errno);
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  if (rc != 0) Fail(dir + ": fsync failed", err);
}

// A blob's fan-out directory, made durable: a new one is an entry of blobs/
// that a power loss would take with it (and the acknowledged blob inside).
void MakeFanoutDir(const std::string& blobs, const std::string& dir) {
  if (MakeDir(dir)) FsyncDir(blobs);
}

void WriteAll(int fd, const char* data, size_t size, const std::string& path) {
  size_t done = 0;
  while (done < size) {
    const ssize_t n = ::write(fd, data + done, size - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) Fail(path + ": write failed", errno);
    if (n == 0) throw BlobError(path + ": write failed (wrote nothing)");
    done += static_cast<size_t>(n);
  }
}

std::optional<uint64_t> FileSize(const std::string& path) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) return std::nullopt;
  return static_cast<uint64_t>(st.st_size);
}

struct Fd {
  int fd;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

}  // namespace

bool IsSha256Hex(const std::string& s) {
  if (s.size() != 64) return false;
  for (char c : s) {
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  }
  return true;
}

std::string Sha256OfFile(const std::string& path) {
  Fd f{::open(path.c_str(), O_RDONLY | O_CLOEXEC)};
  if (f.fd < 0) throw BlobError(path + ": cannot open (" + Errno() + ")");
  std::unique_ptr<EVP_MD_CTX, void (*)(EVP_MD_CTX*)> ctx(EVP_MD_CTX_new(), EVP_MD_CTX_free);
  if (!ctx || EVP_DigestInit_ex(ctx.get(), EVP_sha256(), nullptr) != 1)
    throw BlobError("SHA-256 failed");
  std::string buffer(1 << 20, '\0');
  for (;;) {
    const ssize_t n = ::read(f.fd, buffer.data(), buffer.size());
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw BlobError(path + ": read failed (" + Errno() + ")");
    if (n == 0) break;
    EVP_DigestUpdate(ctx.get(), buffer.data(), static_cast<size_t>(n));
  }
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int length = 0;
  EVP_DigestFinal_ex(ctx.get(), digest, &length);
  static const char kHex[] = "0123456789abcdef";
  std::string out;
  for (unsigned int i = 0; i < length; ++i) {
    out += kHex[digest[i] >> 4];
    out += kHex[digest[i] & 15];
  }
  return out;
}

BlobStore::BlobStore(const std::string& root) : root_(root) {
  MakeDir(root_);
  MakeDir(root_ + "/blobs");
  MakeDir(root_ + "/incoming");
  struct stat blobs, incoming;
  if (::stat((root_ + "/blobs").c_str(), &blobs) != 0 || ::stat((root_ + "/incoming").c_str(), &incoming) != 0) {
    throw BlobError(root_ + ": cannot stat blobs/ or incoming/ (" + Errno() + ")");
  }
  if (blobs.st_dev != incoming.st_dev) {
    throw BlobError(root_ + ": blobs/ and incoming/ are on different filesystems (a blob is renamed from one to the other)");
  }
  blobs_fd_ = ::open((root_ + "/blobs").c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (blobs_fd_ < 0) throw BlobError(root_ + "/blobs: cannot open directory (" + Errno() + ")");
}

BlobStore::~BlobStore() {
  for (const auto& [sha, u] : uploads_) ::close(u.fd);
  if (blobs_fd_ >= 0) ::close(blobs_fd_);
}

BlobStore::Upload* BlobStore::OpenUpload(const std::string& sha256, bool create) {
  if (auto it = uploads_.find(sha256); it != uploads_.end()) return &it->second;
  const std::string part = PartPath(sha256);
  ++io_.opens;
  const int fd =
      ::open(part.c_str(), O_WRONLY | O_APPEND | O_CLOEXEC | (create ? O_CREAT : 0), 0644);
  if (fd < 0) {
    if (errno == ENOENT && !create) return nullptr;
    Fail(part + ": cannot open", errno);
  }
  struct stat st;
  ++io_.stats;
  if (::fstat(fd, &st) != 0) {
    const std::string reason = Errno();
    ::close(fd);
    throw BlobError(part + ": cannot stat (" + reason + ")");
  }
  if (uploads_.size() >= kMaxOpenUploads)
    CloseUpload(uploads_.begin()->first);  // any: reopened on need
  return &(uploads_[sha256] = Upload{fd, static_cast<uint64_t>(st.st_size)});
}

void BlobStore::CloseUpload(const std::string& sha256) {
  auto it = uploads_.find(sha256);
  if (it == uploads_.end()) return;
  ::close(it->second.fd);
  uploads_.erase(it);
}

std::string BlobStore::PathIn(const std::string& root, const std::string& sha256) {
  if (!IsSha256Hex(sha256))
    throw BlobError("'" + sha256 + "' is not a SHA-256 (64 lowercase hex digits)");
  return root + "/blobs/" + sha256.substr(0, 2) + "/" + sha256;
}

std::string BlobStore::PartPath(const std::string& sha256) const {
  if (!IsSha256Hex(sha256))
    throw BlobError("'" + sha256 + "' is not a SHA-256 (64 lowercase hex digits)");
  return root_ + "/incoming/" + sha256 + ".part";
}

std::optional<uint64_t> BlobStore::StoredSize(const std::string& sha256) const {
  return FileSize(PathOf(sha256));
}

std::string BlobStore::Put(const std::string& bytes, Durability durability) {
  const std::string sha = Sha256Hex(bytes);
  const std::string path = PathOf(sha);
  // An existing file is trusted only if it holds these bytes: one left by a
  // power loss before its Sync may be short or torn.
  if (FileSize(path) == bytes.size() && ReadFileRange(path, 0, bytes.size()) == bytes) {
    if (durability == Durability::kNow) {
      // It may be an upload's, not yet synced: durable now, as promised.
      Fd f{::open(path.c_str(), O_RDONLY | O_CLOEXEC)};
      if (f.fd < 0 || ::fsync(f.fd) != 0) throw BlobError(path + ": fsync failed (" + Errno() + ")");
      FsyncDir(root_ + "/blobs/" + sha.substr(0, 2));
    } else {
      unsynced_.push_back(sha);
    }
    return sha;
  }
  const std::string dir = root_ + "/blobs/" + sha.substr(0, 2);
  MakeFanoutDir(root_ + "/blobs", dir);
  const std::string tmp = root_ + "/incoming/" + sha + ".put." + std::to_string(::getpid());
  // On any failure the temporary file goes: a full disk is not kept full.
  struct Unlink {
    const std::string& path;
    bool armed = true;
    ~Unlink() {
      if (armed) ::unlink(path.c_str());
    }
  } unlink_tmp{tmp};
  {
    Fd f{::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644)};
    if (f.fd < 0) Fail(tmp + ": cannot create", errno);
    WriteAll(f.fd, bytes.data(), bytes.size(), tmp);
    if (durability == Durability::kNow && ::fsync(f.fd) != 0) Fail(tmp + ": fsync failed", errno);
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) Fail(path + ": cannot rename into place", errno);
  unlink_tmp.armed = false;
  if (durability == Durability::kNow) {
    FsyncDir(dir);
  } else {
    unsynced_.push_back(sha);
  }
  return sha;
}

std::string BlobStore::Read(const std::string& sha256) const {
  const std::optional<uint64_t> size = StoredSize(sha256);
  if (!size) throw BlobError(PathOf(sha256) + ": no such blob");
  return ReadRange(sha256, 0, *size);
}

std::string BlobStore::ReadRange(const std::string& sha256, uint64_t offset,
                                 uint64_t length) const {
  return ReadFileRange(PathOf(sha256), offset, length);
}

std::string BlobStore::ReadFileRange(const std::string& path, uint64_t offset, uint64_t length) {
  Fd f{::open(path.c_str(), O_RDONLY | O_CLOEXEC)};
  if (f.fd < 0) throw BlobError(path + ": cannot open (" + Errno() + ")");
  std::string out(length, '\0');
  size_t done = 0;
  while (done < length) {
    const ssize_t n =
        ::pread(f.fd, out.data() + done, length - done, static_cast<off_t>(offset + done));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw BlobError(path + ": read failed (" + Errno() + ")");
    if (n == 0) break;
    done += static_cast<size_t>(n);
  }
  out.resize(done);
  return out;
}

uint64_t BlobStore::Received(const std::string& sha256) const {
  if (auto it = uploads_.find(sha256); it != uploads_.end()) return it->second.received;
  ++io_.stats;
  return FileSize(PartPath(sha256)).value_or(0);
}

bool BlobStore::Append(const std::string& sha256, uint64_t size, uint64_t offset,
                       const std::string& data) {
  if (offset + data.size() > size) return false;
  // Only the first chunk of an upload creates its .part.
  if (!Uploading(sha256) && offset != Received(sha256)) return false;
  Upload* u = OpenUpload(sha256, true);
  if (offset != u->received) return false;
  try {
    WriteAll(u->fd, data.data(), data.size(), PartPath(sha256));
  } catch (const BlobError&) {
    CloseUpload(sha256);  // how much was written is unknown now: read it again from the file
    throw;
  }
  u->received += data.size();
  return true;
}

void BlobStore::Discard(const std::string& sha256) {
  CloseUpload(sha256);
  ::unlink(PartPath(sha256).c_str());
}

bool BlobStore::Finish(const std::string& sha256, uint64_t size, Durability durability) {
  const std::string part = PartPath(sha256);
  const std::string path = PathOf(sha256);
  const Upload* u = OpenUpload(sha256, false);
  if (!u || u->received != size || Sha256OfFile(part) != sha256) {
    Discard(sha256);
    return false;
  }
  const int rc = durability == Durability::kNow ? ::fsync(u->fd) : 0;
  const int err = errno;
  CloseUpload(sha256);
  if (rc != 0) Fail(part + ": fsync failed", err);
  const std::string dir = root_ + "/blobs/" + sha256.substr(0, 2);
  MakeFanoutDir(root_ + "/blobs", dir);
  if (std::rename(part.c_str(), path.c_str()) != 0)
    Fail(path + ": cannot rename into place", errno);
  if (durability == Durability::kNow) {
    FsyncDir(dir);
    FsyncDir(root_ + "/incoming");
  } else {
    unsynced_.push_back(sha256);
  }
  return true;
}

void BlobStore::Sync() {
  if (unsynced_.empty()) return;
  std::string failure;
  if (::syncfs(blobs_fd_) != 0) {
    if (errno != ENOSYS) {
      failure = root_ + "/blobs: syncfs failed (" + Errno() + ")";
    } else {
      // No syncfs: each file, then the directories that name them.
      std::vector<std::string> dirs = {root_ + "/incoming"};
      for (const std::string& sha : unsynced_) {
        Fd f{::open(PathOf(sha).c_str(), O_RDONLY | O_CLOEXEC)};
        if (f.fd < 0 || ::fsync(f.fd) != 0) {
          failure = PathOf(sha) + ": fsync failed (" + Errno() + ")";
          break;
        }
        dirs.push_back(root_ + "/blobs/" + sha.substr(0, 2));
      }
      std::sort(dirs.begin(), dirs.end());
      dirs.erase(std::unique(dirs.begin(), dirs.end()), dirs.end());
      for (size_t i = 0; failure.empty() && i < dirs.size(); ++i) {
        try {
          FsyncDir(dirs[i]);
        } catch (const BlobError& e) {
          failure = e.what();
        }
      }
    }
  }
  if (!failure.empty()) {
    // A failed write's pages may be gone and the error reported once: asking
    // again would say all is well. What was pending is not kept.
    for (const std::string& sha : unsynced_) ::unlink(PathOf(sha).c_str());
    const size_t lost = unsynced_.size();
    unsynced_.clear();
    throw BlobError(failure + "; " + std::to_string(lost) + " blob(s) not yet durable removed, to be sent again");
  }
  unsynced_.clear();
}

bool BlobStore::VerifyOrRemove(const std::string& sha256) {
  const std::string path = PathOf(sha256);
  if (!FileSize(path)) return false;
  if (Sha256OfFile(path) == sha256) return true;
  if (::unlink(path.c_str()) != 0 && errno != ENOENT)
    throw BlobError(path + ": torn, and cannot be removed (" + Errno() + ")");
  return false;
}

}  // namespace matscan::storage
