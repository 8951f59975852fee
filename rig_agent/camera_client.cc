#include "rig_agent/camera_client.h"

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <zmq.hpp>

#include "camera.pb.h"

namespace matscan::rig {

struct CameraClient::Impl {
  zmq::context_t context{1};
  std::unique_ptr<zmq::socket_t> socket;
};

std::string CameraClientOptions::Check() const {
  if (endpoint.empty()) return "endpoint is empty";
  if (reply_timeout.count() <= 0) return "reply_timeout must be > 0";
  if (attempts < 1) return "attempts must be >= 1";
  return "";
}

CameraClient::CameraClient(CameraClientOptions options) : options_(std::move(options)), impl_(new Impl) {
  if (std::string e = options_.Check(); !e.empty()) throw std::invalid_argument("camera client options: " + e);
}

CameraClient::~CameraClient() {
  impl_->socket.reset();
  impl_->context.close();
}

CapturedImage CameraClient::Capture(double exposure_ms, const std::function<void()>& waiting,
                                    std::chrono::milliseconds waiting_every) {
  std::string last = "no reply";
  for (int attempt = 0; attempt < options_.attempts; ++attempt) {
    if (!impl_->socket) {
      impl_->socket = std::make_unique<zmq::socket_t>(impl_->context, zmq::socket_type::req);
      impl_->socket->set(zmq::sockopt::linger, 0);
      impl_->socket->set(zmq::sockopt::maxmsgsize, static_cast<int64_t>(options_.max_reply_bytes));
      try {
        impl_->socket->connect(options_.endpoint);
      } catch (const zmq::error_t& e) {
        impl_->socket.reset();
        throw CameraError("camera " + options_.endpoint + ": " + e.what());
      }
    }
    CaptureRequest request;
    request.set_request_id(next_id_++);
    request.set_exposure_ms(exposure_ms);
    const std::string bytes = request.SerializeAsString();
    // A signal (the operator's SIGINT) interrupts a ZeroMQ call, not the
    // capture: the call is made again, and `waiting` decides.
    bool ready = false;
    try {
      for (;;) {
        try {
          impl_->socket->send(zmq::buffer(bytes), zmq::send_flags::none);
          break;
        } catch (const zmq::error_t& e) {
          if (e.num() != EINTR) throw;
        }
      }
      const auto deadline = std::chrono::steady_clock::now() + options_.reply_timeout;
      for (;;) {
        auto slice = std::max(std::chrono::milliseconds(0), std::chrono::duration_cast<std::chrono::milliseconds>(
                                                                deadline - std::chrono::steady_clock::now()));
        if (waiting) slice = std::min(slice, waiting_every);
        zmq::pollitem_t item{static_cast<void*>(*impl_->socket), 0, ZMQ_POLLIN, 0};
        try {
          zmq::poll(&item, 1, slice);
        } catch (const zmq::error_t& e) {
          if (e.num() != EINTR) throw;
        }
        if (item.revents & ZMQ_POLLIN) {
          ready = true;
          break;
        }
        if (std::chrono::steady_clock::now() >= deadline) break;
        if (waiting) waiting();
      }
    } catch (const zmq::error_t& e) {
      impl_->socket.reset();
      throw CameraError("camera " + options_.endpoint + ": " + e.what());
    } catch (...) {
      impl_->socket.reset();  // the request is abandoned: a REQ socket cannot send again before it receives
      throw;
    }
    if (!ready) {
      last = "no reply within " + std::to_string(options_.reply_timeout.count()) + " ms";
      impl_->socket.reset();  // a REQ socket that waits forever: start a new one
      continue;
    }
    zmq::message_t message;
    if (!impl_->socket->recv(message, zmq::recv_flags::dontwait)) {  // it is there: POLLIN
      last = "receive failed";
      impl_->socket.reset();
      continue;
    }
    CaptureReply reply;
    if (!reply.ParseFromArray(message.data(), static_cast<int>(message.size()))) {
      throw CameraError("camera " + options_.endpoint + ": the reply is not a CaptureReply");
    }
    if (reply.request_id() != request.request_id()) {
      throw CameraError("camera " + options_.endpoint + ": reply to request " + std::to_string(reply.request_id()) +
                        ", expected " + std::to_string(request.request_id()));
    }
    if (!reply.error().empty()) throw CameraError("camera " + options_.endpoint + ": " + reply.error());
    if (reply.png().empty()) throw CameraError("camera " + options_.endpoint + ": the reply has no image");
    return {reply.png(), reply.timestamp_us(), reply.request_id()};
  }
  throw CameraError("camera " + options_.endpoint + ": " + last + " after " + std::to_string(options_.attempts) +
                    " attempts");
}

}  // namespace matscan::rig
