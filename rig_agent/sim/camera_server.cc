#include "rig_agent/sim/camera_server.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <zmq.hpp>

#include "camera.pb.h"
#include "rig_agent/sim/image_io.h"

namespace matscan {
namespace {

uint64_t Mix(uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

int64_t NowMicros() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string FrameLogLine(uint64_t request_id, int64_t timestamp_us, double exposure_ms, const RigSnapshot& s,
                         const std::string& error) {
  std::string out = "{\"request_id\": " + std::to_string(request_id) + ", \"timestamp_us\": " +
                    std::to_string(timestamp_us);
  char buf[256];
  std::snprintf(buf, sizeof(buf),
                ", \"exposure_ms\": %.6g, \"sim_time_s\": %.9g, \"angle_deg\": %.9g, \"velocity_deg_s\": %.9g, "
                "\"position\": %d, \"status\": %u, \"fault_code\": %u, \"last_done_seq\": %u",
                exposure_ms, s.time_s, s.angle_deg, s.velocity_deg_s, s.position, s.status, s.fault_code,
                s.last_done_seq);
  out += buf;
  out += ", \"light_levels\": [";
  for (size_t i = 0; i < s.light_levels.size(); ++i) {
    std::snprintf(buf, sizeof(buf), "%s%.9g", i ? ", " : "", s.light_levels[i]);
    out += buf;
  }
  out += "], \"light_on\": [";
  for (size_t i = 0; i < s.light_on.size(); ++i) out += std::string(i ? ", " : "") + (s.light_on[i] ? "true" : "false");
  out += std::string("], \"projector_on\": ") + (s.projector_on ? "true" : "false") +
         ", \"projector_pattern\": " + std::to_string(s.projector_pattern) + ", \"projector_shown\": [";
  for (size_t i = 0; i < s.projector.size(); ++i) {
    std::snprintf(buf, sizeof(buf), "%s{\"pattern\": %d, \"weight\": %.9g}", i ? ", " : "", s.projector[i].pattern,
                  s.projector[i].weight);
    out += buf;
  }
  out += std::string("], \"emergency_stop\": ") + (s.emergency_stop ? "true" : "false") + ", \"error\": \"";
  for (char c : error) {
    if (c == '"' || c == '\\') out += '\\';
    out += (c >= 0x20 ? c : ' ');
  }
  return out + "\"}\n";
}

}  // namespace

std::string CameraServerOptions::Check() const {
  if (endpoint.empty()) return "endpoint is empty";
  if (max_request_bytes < 16 || max_request_bytes > (1 << 20)) return "max_request_bytes must be in 16..1048576";
  if (png_compression < 0 || png_compression > 9) return "png_compression must be in 0..9";
  if (!(max_exposure_ms > 0)) return "max_exposure_ms must be > 0";
  if (!(reply_delay_ms >= 0 && reply_delay_ms <= 600000)) return "reply_delay_ms must be in 0..600000";
  return "";
}

struct CameraServer::Impl {
  zmq::context_t context{1};
  zmq::socket_t socket{context, zmq::socket_type::rep};
  FILE* log = nullptr;
  ~Impl() {
    if (log) std::fclose(log);
  }
};

CameraServer::CameraServer(RigModel* model, Renderer* renderer, const CameraServerOptions& options)
    : model_(model), renderer_(renderer), options_(options), impl_(std::make_unique<Impl>()) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("CameraServerOptions." + e);
  try {
    impl_->socket.set(zmq::sockopt::linger, 0);
    impl_->socket.set(zmq::sockopt::maxmsgsize, options.max_request_bytes);
    impl_->socket.bind(options.endpoint);
    endpoint_ = impl_->socket.get(zmq::sockopt::last_endpoint);
  } catch (const zmq::error_t& e) {
    throw std::runtime_error("camera: cannot bind " + options.endpoint + " (" + e.what() + ")");
  }
  if (!options.frame_log.empty()) {
    impl_->log = std::fopen(options.frame_log.c_str(), "a");
    if (!impl_->log) throw std::runtime_error("camera: cannot open frame log " + options.frame_log);
  }
  thread_ = std::thread([this] { Loop(); });
}

CameraServer::~CameraServer() { Stop(); }

void CameraServer::Stop() {
  if (stopping_.exchange(true)) return;
  if (thread_.joinable()) thread_.join();
  impl_->socket.close();
}

void CameraServer::Loop() {
  zmq::socket_t& socket = impl_->socket;
  while (!stopping_) {
    zmq::pollitem_t items[] = {{socket.handle(), 0, ZMQ_POLLIN, 0}};
    try {
      zmq::poll(items, 1, std::chrono::milliseconds(100));
    } catch (const zmq::error_t&) {
      continue;  // EINTR
    }
    if (!(items[0].revents & ZMQ_POLLIN)) continue;
    // A REP socket must answer every request it took, whatever it held.
    std::string payload;
    bool multipart = false;
    try {
      zmq::message_t part;
      if (!socket.recv(part, zmq::recv_flags::dontwait)) continue;
      payload = part.to_string();
      while (part.more()) {
        multipart = true;
        if (!socket.recv(part, zmq::recv_flags::none)) break;
      }
    } catch (const zmq::error_t&) {
      continue;
    }
    const RigSnapshot snapshot = model_->Snapshot();  // the trigger
    const auto triggered = std::chrono::steady_clock::now();
    const int64_t timestamp = NowMicros();
    CaptureRequest request;
    CaptureReply reply;
    reply.set_timestamp_us(timestamp);
    std::string error;
    if (multipart || !request.ParseFromString(payload)) {
      error = "malformed CaptureRequest";
    } else if (!std::isfinite(request.exposure_ms()) || request.exposure_ms() < 0 ||
               request.exposure_ms() > options_.max_exposure_ms) {
      error = "exposure_ms must be in 0.." + std::to_string(static_cast<int>(options_.max_exposure_ms)) +
              " (0 = the calibration's reference exposure)";
    }
    reply.set_request_id(request.request_id());
    if (error.empty()) {
      try {
        RigView view;
        view.table_angle_deg = snapshot.angle_deg;
        view.light_levels = snapshot.light_levels;
        view.projector = snapshot.projector;
        view.exposure_ms = request.exposure_ms();
        view.noise_seed = Mix(options_.seed ^ Mix(request.request_id()));
        const Frame frame = renderer_->Render(view);
        reply.set_png(EncodePng(frame, options_.png_compression));
        ++captures_;
      } catch (const std::exception& e) {
        error = std::string("render failed: ") + e.what();
      }
    }
    reply.set_error(error);
    if (impl_->log) {
      const std::string line = FrameLogLine(request.request_id(), timestamp, request.exposure_ms(), snapshot, error);
      std::fputs(line.c_str(), impl_->log);
      std::fflush(impl_->log);
    }
    const std::string bytes = reply.SerializeAsString();
    const auto due = triggered + std::chrono::duration<double, std::milli>(options_.reply_delay_ms);
    while (!stopping_ && std::chrono::steady_clock::now() < due) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    try {
      socket.send(zmq::buffer(bytes), zmq::send_flags::none);
    } catch (const zmq::error_t&) {
      // The requester vanished; REP drops the reply and serves the next one.
    }
  }
}

}  // namespace matscan
