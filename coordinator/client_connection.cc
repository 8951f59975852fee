#include "coordinator/client_connection.h"

#include <algorithm>
#include <thread>
#include <zmq.hpp>

#include "coordinator/wire.h"

namespace matscan::jobs {
namespace {

using Clock = std::chrono::steady_clock;

void SetRequestId(Envelope& e, uint64_t id) {
  switch (e.body_case()) {
    case Envelope::kBlobQuery:
      return e.mutable_blob_query()->set_request_id(id);
    case Envelope::kUploadChunk:
      return e.mutable_upload_chunk()->set_request_id(id);
    case Envelope::kBlobFetch:
      return e.mutable_blob_fetch()->set_request_id(id);
    case Envelope::kSubmit:
      return e.mutable_submit()->set_request_id(id);
    case Envelope::kSubmitTasks:
      return e.mutable_submit_tasks()->set_request_id(id);
    case Envelope::kStatus:
      return e.mutable_status()->set_request_id(id);
    case Envelope::kCancel:
      return e.mutable_cancel()->set_request_id(id);
    case Envelope::kRetry:
      return e.mutable_retry()->set_request_id(id);
    default:
      throw ClientError("not a client request: " + e.ShortDebugString().substr(0, 100));
  }
}

}  // namespace

uint64_t RequestIdOf(const Envelope& e) {
  switch (e.body_case()) {
    case Envelope::kBlobState:
      return e.blob_state().request_id();
    case Envelope::kBlobData:
      return e.blob_data().request_id();
    case Envelope::kSubmitAck:
      return e.submit_ack().request_id();
    case Envelope::kStatusReply:
      return e.status_reply().request_id();
    case Envelope::kDone:
      return e.done().request_id();
    case Envelope::kError:
      return e.error().request_id();
    default:
      return 0;
  }
}

ClientConnection::ClientConnection(std::string endpoint, std::chrono::milliseconds reply_timeout,
                                   std::chrono::milliseconds give_up_after, CurveKeys curve)
    : endpoint_(std::move(endpoint)),
      reply_timeout_(reply_timeout),
      give_up_after_(give_up_after),
      curve_(std::move(curve)),
      context_(std::make_unique<zmq::context_t>(1)) {}

ClientConnection::~ClientConnection() {
  dealer_.reset();
  context_.reset();
}

Envelope ClientConnection::Call(Envelope request) {
  const auto deadline = Clock::now() + give_up_after_;
  for (int attempt = 0;; ++attempt) {
    if (Clock::now() > deadline) {
      throw ClientError("coordinator " + endpoint_ + ": no reply within " +
                        std::to_string(give_up_after_.count()) + " ms" +
                        (curve_.enabled() ? " (is --server-key its public key?)" : ""));
    }
    if (!dealer_) dealer_ = std::make_unique<MonitoredDealer>(*context_, endpoint_, curve_);
    const uint64_t id = next_id_++;
    SetRequestId(request, id);
    Send(dealer_->socket, request);
    const auto until = std::min(deadline, Clock::now() + reply_timeout_);
    while (Clock::now() < until) {
      Envelope reply;
      Refusal refusal;
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now());
      if (!Receive(dealer_->socket, std::max(left, std::chrono::milliseconds(1)), &reply, &refusal))
        break;
      if (refusal != Refusal::kNone) continue;
      if (reply.has_disconnect()) break;  // our session is over: a new socket
      if (RequestIdOf(reply) == id) return reply;
    }
    // A refused handshake is retried by libzmq forever: say why instead.
    if (const std::string why = dealer_->HandshakeFailure(); !why.empty())
      throw ClientError("coordinator " + endpoint_ + ": " + why);
    dealer_.reset();
    ++reconnects_;
    std::this_thread::sleep_for(
        std::chrono::milliseconds(std::min(1000, 100 << std::min(attempt, 3))));
  }
}

StorageFullWait::StorageFullWait(std::chrono::milliseconds give_up_after) : give_up_after_(give_up_after) {}

bool StorageFullWait::Wait() {
  const auto now = std::chrono::steady_clock::now();
  if (!waiting_) {
    waiting_ = true;
    since_ = now;
  }
  if (now - since_ >= give_up_after_) return false;
  std::this_thread::sleep_for(std::min(pause_, std::chrono::duration_cast<std::chrono::milliseconds>(
                                                   give_up_after_ - (now - since_))));
  pause_ = std::min(pause_ * 2, std::chrono::milliseconds(2000));
  return true;
}

ClientConnection::BlobUpload ClientConnection::UploadBlob(
    const std::string& sha256, uint64_t size,
    const std::function<std::string(uint64_t, uint64_t)>& read, size_t chunk_bytes,
    const std::string& what) {
  BlobUpload out;
  Envelope query;
  query.mutable_blob_query()->set_sha256(sha256);
  query.mutable_blob_query()->set_size(size);
  Envelope state = Call(query);
  bool first = true;
  StorageFullWait full(give_up_after_);
  for (int bad_checksums = 0;;) {
    if (state.has_error()) {
      if (state.error().code() == Error::BAD_CHECKSUM && ++bad_checksums < 3) {
        state = Call(query);
        continue;
      }
      if (state.error().code() == Error::STORAGE_FULL && full.Wait()) {
        state = Call(query);  // where to resume: what was written before the refusal is kept
        continue;
      }
      throw ClientError(what + ": the coordinator refused it (" +
                        Error::Code_Name(state.error().code()) + ": " + state.error().message() +
                        ")");
    }
    if (!state.has_blob_state())
      throw ClientError(what + ": unexpected reply " + state.ShortDebugString());
    const BlobState& s = state.blob_state();
    if (s.stored()) {
      out.already_stored = first;
      return out;
    }
    if (first) out.resumed = s.received();
    first = false;
    const uint64_t offset = s.received();
    if (offset >= size) {  // every byte arrived but it is not stored yet: ask again
      state = Call(query);
      continue;
    }
    const uint64_t length = std::min<uint64_t>(chunk_bytes, size - offset);
    std::string data = read(offset, length);
    if (data.size() != length) throw ClientError(what + ": changed while it was uploaded");
    Envelope chunk;
    UploadChunk* u = chunk.mutable_upload_chunk();
    u->set_sha256(sha256);
    u->set_size(size);
    u->set_offset(offset);
    u->set_data(std::move(data));
    out.sent += length;
    state = Call(chunk);
  }
}

std::string ClientConnection::Fetch(const std::string& sha256, uint64_t offset, uint32_t length,
                                    uint64_t* size) {
  Envelope request;
  BlobFetch* f = request.mutable_blob_fetch();
  f->set_sha256(sha256);
  f->set_offset(offset);
  f->set_length(length);
  Envelope reply = Call(request);
  if (reply.has_error()) {
    throw ClientError("blob " + sha256 + ": " + Error::Code_Name(reply.error().code()) + ": " +
                      reply.error().message());
  }
  if (!reply.has_blob_data() || reply.blob_data().offset() != offset) {
    throw ClientError("blob " + sha256 + ": unexpected reply " +
                      reply.ShortDebugString().substr(0, 200));
  }
  if (size) *size = reply.blob_data().size();
  return std::move(*reply.mutable_blob_data()->mutable_data());
}

}  // namespace matscan::jobs
