#pragma once
// The checks of a blob request (BlobQuery, UploadChunk, BlobFetch) before the
// coordinator touches its blob store: pure functions of the message, so that
// they can be tested and fuzzed without a coordinator.

#include <cstdint>
#include <string>

#include "jobs.pb.h"

namespace matscan::jobs {

// Empty when a request naming blob `sha` of `size` bytes is acceptable; else
// the BAD_REQUEST message: request_id 0, a name that is not 64 lowercase hex
// digits, a size beyond `max_blob_bytes`.
std::string CheckBlobRequest(uint64_t request_id, const std::string& sha, uint64_t size,
                             uint64_t max_blob_bytes);

// CheckBlobRequest, then the chunk itself: non-empty and wholly within the
// blob (offset + data size <= size, without wrapping around 2^64).
std::string CheckUploadChunk(const UploadChunk& chunk, uint64_t max_blob_bytes);

}  // namespace matscan::jobs
