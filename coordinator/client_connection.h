#pragma once
// The client half of the protocol (proto/PROTOCOL.md §8) over one DEALER:
// requests with request ids, retried on a fresh socket when a reply is late
// (the coordinator restarted, the network dropped: MDP's rule, a socket that
// may replay to a dead peer is never reused), until a deadline. Used by the
// upload of captures, and by workers fetching inputs and storing outputs.
// Not thread safe: one per thread.

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>

#include "coordinator/curve.h"
#include "jobs.pb.h"

namespace zmq {
class context_t;
class socket_t;
}  // namespace zmq

namespace matscan::jobs {

struct MonitoredDealer;  // coordinator/wire.h

class ClientError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class ClientConnection {
 public:
  // `give_up_after` bounds every Call (each gets the whole budget). With
  // `curve` enabled every socket is a CURVE client (coordinator/curve.h).
  ClientConnection(std::string endpoint, std::chrono::milliseconds reply_timeout,
                   std::chrono::milliseconds give_up_after, CurveKeys curve = {});
  ~ClientConnection();
  ClientConnection(const ClientConnection&) = delete;
  ClientConnection& operator=(const ClientConnection&) = delete;

  // Sends `request` (its request id set here) until the reply with that id
  // arrives. An ERROR reply is returned as such. Throws ClientError when no
  // reply came within give_up_after, or at once when a reply is late and the
  // handshake failed (our CURVE key refused, CURVE on one side only).
  Envelope Call(Envelope request);

  struct BlobUpload {
    bool already_stored = false;
    uint64_t resumed = 0;  // bytes the coordinator held before
    uint64_t sent = 0;
  };
  // Stores the blob `sha256` of `size` bytes, whose bytes `read(offset,
  // length)` returns, resuming where the coordinator's copy ends. Throws
  // ClientError naming `what` on a refusal or a failed read.
  BlobUpload UploadBlob(const std::string& sha256, uint64_t size,
                        const std::function<std::string(uint64_t, uint64_t)>& read,
                        size_t chunk_bytes, const std::string& what);

  // Bytes [offset, offset + length) of a stored blob (fewer at its end) and
  // the blob's size. Throws ClientError (NOT_FOUND etc.).
  std::string Fetch(const std::string& sha256, uint64_t offset, uint32_t length, uint64_t* size);

  int reconnects() const { return reconnects_; }
  const std::string& endpoint() const { return endpoint_; }

 private:
  std::string endpoint_;
  std::chrono::milliseconds reply_timeout_, give_up_after_;
  CurveKeys curve_;
  std::unique_ptr<zmq::context_t> context_;
  std::unique_ptr<MonitoredDealer> dealer_;
  uint64_t next_id_ = 1;
  int reconnects_ = 0;
};

// ERROR STORAGE_FULL (proto/PROTOCOL.md §7.4) is a wait, not a refusal:
// Wait() sleeps (250 ms, doubling to 2 s) and says whether to send again,
// until `give_up_after` has passed since the first refusal.
class StorageFullWait {
 public:
  explicit StorageFullWait(std::chrono::milliseconds give_up_after);
  bool Wait();

 private:
  std::chrono::milliseconds give_up_after_;
  std::chrono::milliseconds pause_{250};
  bool waiting_ = false;
  std::chrono::steady_clock::time_point since_;
};

// The request id of a client request or reply (0 for other messages).
uint64_t RequestIdOf(const Envelope& e);

}  // namespace matscan::jobs
