#pragma once
// The coordinator's ZAP handler (ZeroMQ RFC 27): answers the CURVE
// handshakes of its ROUTER, accepting only the client keys of the allow-list
// (coordinator/curve.h). The allow-list file is re-read whenever its inode,
// size or mtime changes, so `matscan keys allow|revoke` take effect without a
// restart. The ZAP user id of an accepted peer is its key, so the
// coordinator can also ignore the messages of a connection whose key was
// revoked after its handshake (Allows()).
//
// It is polled by the coordinator's own loop, not run on a thread: the
// coordinator is single-threaded (its counters need no locks) and a handshake
// waits at most one turn. Include only where zmq.hpp is included anyway.

#include <sys/stat.h>

#include <map>
#include <optional>
#include <string>
#include <zmq.hpp>

namespace matscan::coordinator {

class ZapHandler {
 public:
  // Binds the REP socket at inproc://zeromq.zap.01 of `context`: before any
  // CURVE server socket of that context binds (without a handler libzmq would
  // let every key in).
  ZapHandler(zmq::context_t& context, std::string allow_list_path);

  zmq::socket_t& socket() { return socket_; }
  // Answers one waiting request: true accepted, false refused, nullopt when
  // none was waiting.
  std::optional<bool> AnswerOne();
  // Re-reads the allow-list if its file changed (one stat).
  void Refresh();
  // Whether `key` (Z85; a message's User-Id) is allowed as of the last Refresh().
  bool Allows(const std::string& key) const { return allowed_.count(key) > 0; }

 private:
  std::string path_;
  zmq::socket_t socket_;
  std::map<std::string, std::string> allowed_;  // Z85 key -> name
  bool seen_ = false;                           // stat_ is valid
  struct stat stat_ {};
};

}  // namespace matscan::coordinator
