#include "coordinator/wire.h"

#include <atomic>
#include <cstring>

namespace matscan::jobs {

const char* RefusalName(Refusal r) {
  switch (r) {
    case Refusal::kNone:
      return "none";
    case Refusal::kMalformed:
      return "malformed";
    case Refusal::kUnknown:
      return "unknown";
    case Refusal::kOversized:
      return "oversized";
  }
  return "?";
}

Refusal Decode(const std::vector<zmq::message_t>& frames, size_t first, Envelope* out) {
  if (frames.size() != first + 2) return Refusal::kMalformed;
  const zmq::message_t& signature = frames[first];
  if (signature.size() != std::strlen(kProtocol) ||
      std::memcmp(signature.data(), kProtocol, signature.size()) != 0) {
    return Refusal::kMalformed;
  }
  const zmq::message_t& body = frames[first + 1];
  if (body.size() > kMaxEnvelopeBytes) return Refusal::kOversized;
  out->Clear();
  if (!out->ParseFromArray(body.data(), static_cast<int>(body.size()))) return Refusal::kMalformed;
  if (out->body_case() == Envelope::BODY_NOT_SET) return Refusal::kUnknown;
  if (out->has_upload_chunk() && out->upload_chunk().data().size() > kMaxChunkBytes)
    return Refusal::kOversized;
  return Refusal::kNone;
}

bool Send(zmq::socket_t& socket, const Envelope& envelope, bool dontwait) {
  const std::string body = envelope.SerializeAsString();
  const zmq::send_flags more =
      dontwait ? zmq::send_flags::sndmore | zmq::send_flags::dontwait : zmq::send_flags::sndmore;
  if (!socket.send(zmq::buffer(kProtocol, std::strlen(kProtocol)), more)) return false;
  socket.send(zmq::buffer(body), dontwait ? zmq::send_flags::dontwait : zmq::send_flags::none);
  return true;
}

bool ReceiveFrames(zmq::socket_t& socket, std::vector<zmq::message_t>* frames) {
  frames->clear();
  zmq::message_t first;
  if (!socket.recv(first, zmq::recv_flags::dontwait)) return false;
  bool more = first.more();
  frames->push_back(std::move(first));
  while (more) {  // the rest of a message arrives with its first frame
    zmq::message_t m;
    (void)socket.recv(m, zmq::recv_flags::none);
    more = m.more();
    frames->push_back(std::move(m));
  }
  return true;
}

bool Receive(zmq::socket_t& socket, std::chrono::milliseconds timeout, Envelope* out,
             Refusal* refusal) {
  zmq::pollitem_t item{static_cast<void*>(socket), 0, ZMQ_POLLIN, 0};
  zmq::poll(&item, 1, timeout);
  if (!(item.revents & ZMQ_POLLIN)) return false;
  std::vector<zmq::message_t> frames;
  if (!ReceiveFrames(socket, &frames)) return false;
  *refusal = Decode(frames, 0, out);
  return true;
}

namespace {

// A DEALER with the protocol's options and `curve`, not connected yet; its
// handshake failures reported on inproc endpoint `monitor` when not empty.
zmq::socket_t Dealer(zmq::context_t& context, const CurveKeys& curve, const std::string& monitor) {
  zmq::socket_t socket(context, zmq::socket_type::dealer);
  socket.set(zmq::sockopt::linger, 0);
  socket.set(zmq::sockopt::maxmsgsize, kMaxFrameBytes);
  ApplyClient(socket, curve);
  if (!monitor.empty() && zmq_socket_monitor(socket.handle(), monitor.c_str(),
                                             ZMQ_EVENT_HANDSHAKE_FAILED_AUTH |
                                                 ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL) != 0) {
    throw zmq::error_t();
  }
  return socket;
}

}  // namespace

zmq::socket_t ConnectDealer(zmq::context_t& context, const std::string& endpoint,
                            const CurveKeys& curve, const std::string& monitor) {
  zmq::socket_t socket = Dealer(context, curve, monitor);
  socket.connect(endpoint);
  return socket;
}

namespace {

// Unique within the process (every context's inproc names are its own, but
// one context may hold many dealers).
std::string MonitorEndpoint() {
  static std::atomic<uint64_t> next{0};
  return "inproc://matscan-dealer-monitor-" + std::to_string(++next);
}

}  // namespace

MonitoredDealer::MonitoredDealer(zmq::context_t& context, const std::string& endpoint,
                                 const CurveKeys& keys)
    : curve(keys), monitor(context, zmq::socket_type::pair) {
  const std::string events = MonitorEndpoint();
  socket = Dealer(context, curve, events);
  // The monitor's reader before the connection: an event the monitor
  // sends with no reader yet is dropped, and a handshake refused at once
  // (a loaded machine) would go unseen until the caller's deadline.
  monitor.set(zmq::sockopt::linger, 0);
  monitor.connect(events);
  socket.connect(endpoint);
}

std::string MonitoredDealer::HandshakeFailure() {
  std::vector<zmq::message_t> frames;
  while (ReceiveFrames(monitor, &frames)) {
    // An event: [uint16 event, uint32 value] and the endpoint.
    if (frames.empty() || frames[0].size() < 6) continue;
    uint16_t event = 0;
    std::memcpy(&event, frames[0].data(), sizeof event);
    if (event == ZMQ_EVENT_HANDSHAKE_FAILED_AUTH) {
      return "the coordinator refused this client's CURVE key " + curve.public_key +
             " (not on its allow-list: matscan keys allow)";
    }
    if (event == ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL) {
      return curve.enabled() ? "the CURVE handshake failed (a coordinator without keys, or "
                               "--server-key is not its public key)"
                             : "the coordinator requires CURVE (give --server-key and --key)";
    }
  }
  return "";
}

}  // namespace matscan::jobs
