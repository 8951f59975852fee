#pragma once
// The dashboard (storage/dashboard.h) as the STATUS reply carries it
// (proto/jobs.proto `Dashboard`): one conversion, used by the coordinator for
// its reply and by `matscan status --data` for the database read directly,
// so both print the same thing.

#include "jobs.pb.h"
#include "storage/dashboard.h"

namespace matscan::jobs {

void ToProto(const storage::Dashboard& dashboard, Dashboard* out);

}  // namespace matscan::jobs
