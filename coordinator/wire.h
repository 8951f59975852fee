#pragma once
// The job system's framing (proto/PROTOCOL.md, "Wire protocol"): a message is
// two ZeroMQ frames, the signature kProtocol and one serialized Envelope
// (proto/jobs.proto). On the coordinator's ROUTER a routing-id frame comes
// first. Shared by the coordinator, the workers and the clients.

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>
#include <zmq.hpp>

#include "coordinator/curve.h"
#include "jobs.pb.h"

namespace matscan::jobs {

inline constexpr char kProtocol[] = "MATSCAN-JOBS/1";

// Limits every side agrees on.
inline constexpr size_t kMaxChunkBytes = 1 << 20;  // UploadChunk.data
inline constexpr size_t kMaxEnvelopeBytes =
    kMaxChunkBytes + (64 << 10);  // one Envelope, serialized
// ZMQ_MAXMSGSIZE: a larger frame makes libzmq drop the connection.
inline constexpr int64_t kMaxFrameBytes = 4 << 20;

// Why an incoming message was refused (the peer is then dropped).
enum class Refusal { kNone, kMalformed, kUnknown, kOversized };
const char* RefusalName(Refusal r);

// Splits [protocol, envelope] into `out`; kNone when it is well formed.
// Malformed: not two frames, another signature, an unparsable envelope.
// Unknown: no body this protocol knows (e.g. a newer one's). Oversized: an
// envelope beyond kMaxEnvelopeBytes or a chunk beyond kMaxChunkBytes.
Refusal Decode(const std::vector<zmq::message_t>& frames, size_t first, Envelope* out);

// Sends [protocol, envelope] on a DEALER (no routing frame). Throws
// zmq::error_t; false when it would block (high-water mark) with `dontwait`.
bool Send(zmq::socket_t& socket, const Envelope& envelope, bool dontwait = false);

// Every frame of the next message waiting on `socket`, without waiting for one;
// false when none is waiting.
bool ReceiveFrames(zmq::socket_t& socket, std::vector<zmq::message_t>* frames);

// Receives one message on a DEALER within `timeout` (< 0 = forever); false on
// timeout. Refusals are returned as such (the caller decides).
bool Receive(zmq::socket_t& socket, std::chrono::milliseconds timeout, Envelope* out,
             Refusal* refusal);

// A DEALER set up the protocol's way: linger 0, MAXMSGSIZE, CURVE with
// `curve` (when enabled), connected. With `monitor` (an inproc:// endpoint)
// its failed handshakes are reported there from before it connects.
zmq::socket_t ConnectDealer(zmq::context_t& context, const std::string& endpoint,
                            const CurveKeys& curve = {}, const std::string& monitor = "");

// A ConnectDealer DEALER and a PAIR receiving its failed handshakes: libzmq
// retries a refused handshake for ever, and only these events say why.
struct MonitoredDealer {
  MonitoredDealer(zmq::context_t& context, const std::string& endpoint, const CurveKeys& curve);
  // "" when no handshake failed since the last call; else one line (our key
  // refused by the coordinator's allow-list, or CURVE on one side only).
  std::string HandshakeFailure();

  CurveKeys curve;
  zmq::socket_t socket;
  zmq::socket_t monitor;
};

}  // namespace matscan::jobs
