#pragma once
// The CURVE flags of every program that talks to a coordinator (matscan
// submit|status|cancel|retry, matscan-worker, matscan-rig-agent):
// --server-key FILE.pub and --key FILE.key, defaulting to $MATSCAN_SERVER_KEY
// and $MATSCAN_KEY (coordinator/curve.h).

#include <cstdlib>
#include <string>

#include "coordinator/curve.h"
#include "ops/cli/args.h"

// Their lines of a --help text.
#define MATSCAN_KEY_FLAGS_HELP                                                                    \
  "  --server-key F.pub the coordinator's CURVE public key [$MATSCAN_SERVER_KEY]\n"               \
  "  --key F.key        this client's CURVE secret key (matscan keys generate) [$MATSCAN_KEY];\n" \
  "                     neither: plaintext (a loopback coordinator without keys)\n"

namespace matscan::cli {

// The client keys the flags (or the environment) name; none = plaintext.
// One without the other is bad usage (exit 2); a bad key file a Failure.
inline jobs::CurveKeys ClientKeyFlags(Args& args) {
  const auto from_env = [](const char* name) {
    const char* v = std::getenv(name);
    return std::string(v ? v : "");
  };
  const std::string server = args.Value("--server-key", from_env("MATSCAN_SERVER_KEY"));
  const std::string key = args.Value("--key", from_env("MATSCAN_KEY"));
  if (server.empty() != key.empty()) {
    throw UsageError(server.empty() ? "--key needs --server-key (the coordinator's public key)"
                                    : "--server-key needs --key (this client's secret key)");
  }
  try {
    return jobs::LoadClientKeys(server, key);
  } catch (const jobs::KeyError& e) {
    throw Failure(e.what());
  }
}

}  // namespace matscan::cli
