#pragma once
// What `matscan status` and `matscan watch` show: where the dashboard comes
// from (a live coordinator's STATUS reply, or the database file read
// directly; both the same storage read, storage/dashboard.h) and how it is
// printed (aligned tables through ops/cli/table.h, progress bars, one-line
// summaries when stdout is not a terminal).

#include <cstdint>
#include <string>

#include "coordinator/curve.h"
#include "jobs.pb.h"
#include "ops/cli/args.h"

namespace matscan::cli {

class DashboardSource {
 public:
  // --coordinator ENDPOINT (with the CURVE key flags) or --data DIR / --db
  // FILE (exactly one: UsageError otherwise), and --batch B.
  static DashboardSource FromFlags(Args& args);

  bool live() const { return !endpoint_.empty(); }
  // "coordinator tcp://..." or "database DIR/matscan.db".
  std::string Describe() const;
  // A STATUS reply with its dashboard; `object_id` != 0 adds that object's
  // tasks (a live coordinator only). The database read directly fills only
  // the dashboard (no coordinator counters). Failure when the coordinator does
  // not answer, the database cannot be read or the batch does not exist.
  StatusReply Fetch(uint64_t object_id = 0, bool dashboard = true) const;

 private:
  std::string endpoint_;
  jobs::CurveKeys keys_;
  std::string database_;
  std::string batch_;
};

struct ViewOptions {
  bool colour = false;   // SGR styles (a terminal, NO_COLOR unset)
  std::string title;     // the first line's command name, e.g. "matscan status"
  std::string source;    // DashboardSource::Describe()
};

// The whole dashboard as aligned text: batches (objects by state, throughput,
// estimated end), tasks by kind and state, workers, running objects with
// their progress bars, failures. Lines end in '\n'.
std::string DashboardText(const Dashboard& d, const ViewOptions& view);

// One line: the time and, per batch shown, objects done of all, running,
// failed, the last window's throughput and the estimated end.
std::string DashboardLine(const Dashboard& d);

// True when no object of the dashboard's batches is ACTIVE (uploaded or running).
bool BatchEnded(const Dashboard& d);

// "[#####.....]": `width` cells, `done` of `total` filled (an empty bar when
// total is 0).
std::string Bar(uint64_t done, uint64_t total, int width);

}  // namespace matscan::cli
