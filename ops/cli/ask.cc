#include "ops/cli/ask.h"

#include <chrono>

#include "coordinator/client_connection.h"
#include "ops/cli/args.h"

namespace matscan::cli {

Envelope Ask(const std::string& endpoint, const jobs::CurveKeys& keys, const Envelope& request) {
  try {
    jobs::ClientConnection c(endpoint, std::chrono::seconds(5), std::chrono::seconds(15), keys);
    Envelope reply = c.Call(request);
    if (reply.has_error()) {
      throw Failure(Error::Code_Name(reply.error().code()) + ": " + reply.error().message());
    }
    return reply;
  } catch (const jobs::ClientError& e) {
    throw Failure(e.what());
  }
}

}  // namespace matscan::cli
