#include "coordinator/zap_handler.h"

#include <cerrno>
#include <cstdio>
#include <vector>

#include "coordinator/curve.h"
#include "coordinator/wire.h"

namespace matscan::coordinator {
namespace {

bool SameFile(const struct stat& a, const struct stat& b) {
  return a.st_ino == b.st_ino && a.st_dev == b.st_dev && a.st_size == b.st_size &&
         a.st_mtim.tv_sec == b.st_mtim.tv_sec && a.st_mtim.tv_nsec == b.st_mtim.tv_nsec;
}

}  // namespace

ZapHandler::ZapHandler(zmq::context_t& context, std::string allow_list_path)
    : path_(std::move(allow_list_path)), socket_(context, zmq::socket_type::rep) {
  socket_.set(zmq::sockopt::linger, 0);
  socket_.bind("inproc://zeromq.zap.01");
  Refresh();
  if (!seen_) {
    std::fprintf(stderr,
                 "matscan-coordinator: no %s yet: no client is allowed (matscan keys allow)\n",
                 path_.c_str());
  }
}

void ZapHandler::Refresh() {
  struct stat now {};
  const bool exists = ::stat(path_.c_str(), &now) == 0;
  if (!exists) {
    if (seen_ || allowed_.size())
      std::fprintf(stderr, "matscan-coordinator: %s is gone: no client is allowed\n",
                   path_.c_str());
    allowed_.clear();
    seen_ = false;
    return;
  }
  if (seen_ && SameFile(now, stat_)) return;
  stat_ = now;
  seen_ = true;
  allowed_.clear();
  try {
    for (const jobs::AllowedKey& k : jobs::ReadAllowList(path_)) allowed_[k.key] = k.name;
    std::fprintf(stderr, "matscan-coordinator: %s: %zu client keys allowed\n", path_.c_str(),
                 allowed_.size());
  } catch (const jobs::KeyError& e) {
    // A broken list allows nobody (a revoked key must not stay in), until it is fixed.
    allowed_.clear();
    std::fprintf(stderr, "matscan-coordinator: %s; no client is allowed until it is fixed\n",
                 e.what());
  }
}

std::optional<bool> ZapHandler::AnswerOne() {
  std::vector<zmq::message_t> frames;
  if (!jobs::ReceiveFrames(socket_, &frames)) return std::nullopt;
  // version, request id, domain, address, identity, mechanism, credentials...
  const auto text = [&](size_t i) { return i < frames.size() ? frames[i].to_string() : ""; };
  std::string key;
  bool ok = false;
  if (text(0) == "1.0" && text(2) == jobs::kZapDomain && text(5) == "CURVE" && frames.size() == 7 &&
      frames[6].size() == 32) {
    char z85[jobs::kZ85KeyChars + 1];
    if (zmq_z85_encode(z85, static_cast<const uint8_t*>(frames[6].data()), 32)) {
      Refresh();
      ok = Allows(z85);
      if (ok) key = z85;
    }
  }
  const std::vector<std::string> reply = {
      "1.0", text(1), ok ? "200" : "400", ok ? "OK" : "client key not allowed", key, ""};
  for (size_t i = 0; i < reply.size(); ++i) {
    socket_.send(zmq::buffer(reply[i]),
                 i + 1 < reply.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
  }
  return ok;
}

}  // namespace matscan::coordinator
