// The coordinator's upload intake: a sequence of UploadChunk/BlobQuery
// envelopes through the checks the coordinator makes (coordinator/
// blob_requests.h) into a real BlobStore, as Coordinator's OnChunk and
// ReplyBlobState do. Input: envelope bodies as frames (frames.h), each sent
// after the protocol signature. The store lives in a temporary folder
// (tmpfs when there is one), emptied for every input.
// Checked: an accepted chunk lies within its blob; an Append that succeeds
// leaves Received() at its end; a blob stored hashes to its name and has
// its size; a blob refused leaves nothing behind.

#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>

#include <google/protobuf/stubs/logging.h>

#include "coordinator/blob_requests.h"
#include "coordinator/wire.h"
#include "storage/blob_store.h"
#include "storage/checksum.h"
#include "tests/fuzz/frames.h"

using namespace matscan;
namespace fs = std::filesystem;

namespace {

constexpr uint64_t kMaxBlobBytes = 1 << 20;  // small: the fuzzer's files stay small

// Made once, removed at exit (never destroyed: the exit handler needs it).
const std::string& Root() {
  static const std::string* root = [] {
    const std::string base =
        fs::is_directory("/dev/shm") ? "/dev/shm" : fs::temp_directory_path().string();
    auto* t = new std::string(base + "/matscan-fuzz-upload.XXXXXX");
    if (!::mkdtemp(t->data())) std::abort();
    std::atexit([] {
      std::error_code ec;
      fs::remove_all(Root(), ec);
    });
    return t;
  }();
  return *root;
}

// ReplyBlobState's side effects: a .part for another size is discarded, a
// complete one is finished.
void Query(storage::BlobStore& blobs, const std::string& sha, uint64_t size) {
  if (blobs.StoredSize(sha) == size || size == 0) return;
  const uint64_t received = blobs.Received(sha);
  if (received > size) {
    blobs.Discard(sha);
  } else if (received == size) {
    if (blobs.Finish(sha, size, storage::Durability::kAtSync)) {
      if (Sha256Hex(blobs.Read(sha)) != sha) __builtin_trap();
    }
  }
}

void Chunk(storage::BlobStore& blobs, const UploadChunk& c) {
  if (!jobs::CheckUploadChunk(c, kMaxBlobBytes).empty()) return;
  uint64_t end = 0;
  if (__builtin_add_overflow(c.offset(), c.data().size(), &end) || end > c.size()) __builtin_trap();
  if (!blobs.Uploading(c.sha256()) && blobs.StoredSize(c.sha256()) == c.size()) return;
  if (!blobs.Append(c.sha256(), c.size(), c.offset(), c.data())) return Query(blobs, c.sha256(), c.size());
  if (blobs.Received(c.sha256()) != end) __builtin_trap();
  if (end < c.size()) return;
  if (blobs.Finish(c.sha256(), c.size(), storage::Durability::kAtSync)) {
    const std::string stored = blobs.Read(c.sha256());
    if (stored.size() != c.size() || Sha256Hex(stored) != c.sha256()) __builtin_trap();
  } else if (blobs.Uploading(c.sha256()) || blobs.Received(c.sha256()) != 0) {
    __builtin_trap();  // a refused blob leaves nothing behind
  }
}

}  // namespace

// libprotobuf logs a line for every string field that is not UTF-8: a
// finding for no one, and most of the run's time.
extern "C" int LLVMFuzzerInitialize(int*, char***) {
  google::protobuf::SetLogHandler(nullptr);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string& root = Root();
  std::error_code ec;
  fs::remove_all(root + "/blobs", ec);
  fs::remove_all(root + "/incoming", ec);
  storage::BlobStore blobs(root);
  for (const std::string& body : fuzz::SplitFrames(data, size)) {
    std::vector<zmq::message_t> frames;
    frames.emplace_back(jobs::kProtocol, std::strlen(jobs::kProtocol));
    frames.emplace_back(body.data(), body.size());
    Envelope e;
    if (jobs::Decode(frames, 0, &e) != jobs::Refusal::kNone) continue;
    try {
      if (e.has_upload_chunk()) {
        Chunk(blobs, e.upload_chunk());
      } else if (e.has_blob_query()) {
        const BlobQuery& q = e.blob_query();
        if (jobs::CheckBlobRequest(q.request_id(), q.sha256(), q.size(), kMaxBlobBytes).empty())
          Query(blobs, q.sha256(), q.size());
      }
    } catch (const storage::BlobError&) {
      // A disk error is the coordinator's to report, not a finding here.
    }
  }
  return 0;
}
