#pragma once
// One request to a coordinator and its reply, for the CLI's commands that ask
// one (status, watch, cancel, retry): an ERROR reply or no answer is a
// Failure (exit 1) naming the code and message.

#include <string>

#include "coordinator/curve.h"
#include "jobs.pb.h"

namespace matscan::cli {

Envelope Ask(const std::string& endpoint, const jobs::CurveKeys& keys, const Envelope& request);

}  // namespace matscan::cli
