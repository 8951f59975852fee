#include "coordinator/blob_requests.h"

#include "storage/blob_store.h"

namespace matscan::jobs {

std::string CheckBlobRequest(uint64_t request_id, const std::string& sha, uint64_t size,
                             uint64_t max_blob_bytes) {
  if (request_id == 0) return "request_id must be > 0";
  if (!storage::IsSha256Hex(sha)) return "sha256 must be 64 lowercase hex digits";
  if (size > max_blob_bytes) {
    return "size " + std::to_string(size) + " exceeds the limit of " + std::to_string(max_blob_bytes);
  }
  return "";
}

std::string CheckUploadChunk(const UploadChunk& c, uint64_t max_blob_bytes) {
  if (std::string e = CheckBlobRequest(c.request_id(), c.sha256(), c.size(), max_blob_bytes);
      !e.empty()) {
    return e;
  }
  // offset + data size could wrap around: compare against what is left.
  if (c.data().empty() || c.offset() > c.size() || c.data().size() > c.size() - c.offset()) {
    return "chunk: data must be non-empty and within size";
  }
  return "";
}

}  // namespace matscan::jobs
