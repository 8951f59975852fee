// The job system's framing (coordinator/wire.h): Decode of any multi-frame
// message, as the coordinator's ROUTER (a routing frame first) and a DEALER
// receive it. Input: frames as in frames.h; the first byte of the first
// frame, when there is one, says how many routing frames lead (0 or 1).
// Checked: a message Decode accepts round-trips through Serialize, and a
// chunk it accepts is within kMaxChunkBytes.

#include <cstring>

#include <google/protobuf/stubs/logging.h>

#include "coordinator/blob_requests.h"
#include "coordinator/wire.h"
#include "tests/fuzz/frames.h"

using namespace matscan;

// libprotobuf logs a line for every string field that is not UTF-8: a
// finding for no one, and most of the run's time.
extern "C" int LLVMFuzzerInitialize(int*, char***) {
  google::protobuf::SetLogHandler(nullptr);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::vector<std::string> parts = fuzz::SplitFrames(data, size);
  std::vector<zmq::message_t> frames;
  for (const std::string& p : parts) frames.emplace_back(p.data(), p.size());
  for (size_t first : {size_t{0}, size_t{1}}) {
    if (first > frames.size()) break;
    Envelope e;
    const jobs::Refusal r = jobs::Decode(frames, first, &e);
    if (std::strcmp(jobs::RefusalName(r), "?") == 0) __builtin_trap();
    if (r != jobs::Refusal::kNone) continue;
    if (e.body_case() == Envelope::BODY_NOT_SET) __builtin_trap();
    if (e.has_upload_chunk()) {
      if (e.upload_chunk().data().size() > jobs::kMaxChunkBytes) __builtin_trap();
      const std::string why = jobs::CheckUploadChunk(e.upload_chunk(), 1ull << 30);
      const UploadChunk& c = e.upload_chunk();
      uint64_t end = 0;
      if (why.empty() && (__builtin_add_overflow(c.offset(), c.data().size(), &end) || end > c.size()))
        __builtin_trap();  // accepted a chunk beyond its blob
    }
    // What was accepted re-encodes to a message that decodes the same.
    const std::string again = e.SerializeAsString();
    std::vector<zmq::message_t> resent;
    resent.emplace_back(jobs::kProtocol, std::strlen(jobs::kProtocol));
    resent.emplace_back(again.data(), again.size());
    Envelope back;
    if (again.size() <= jobs::kMaxEnvelopeBytes) {
      if (jobs::Decode(resent, 0, &back) != jobs::Refusal::kNone) __builtin_trap();
      // (jobs.proto has no maps: serialization is deterministic.)
      if (back.SerializeAsString() != again) __builtin_trap();
    }
  }
  return 0;
}
