#include "ops/cli/dashboard_view.h"

#include <chrono>
#include <cmath>
#include <ctime>
#include <map>
#include <vector>

#include "coordinator/dashboard_proto.h"
#include "ops/cli/ask.h"
#include "ops/cli/cli.h"
#include "ops/cli/key_flags.h"
#include "ops/cli/table.h"
#include "storage/dashboard.h"
#include "storage/database.h"

namespace matscan::cli {
namespace {

int64_t WallMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// Local wall-clock time of `ms`, "%H:%M:%S" (with the date too when `date`).
std::string ClockTime(int64_t ms, bool date = false) {
  const std::time_t t = static_cast<std::time_t>(ms / 1000);
  std::tm tm{};
  localtime_r(&t, &tm);
  char buffer[64];
  std::strftime(buffer, sizeof buffer, date ? "%Y-%m-%d %H:%M:%S %Z" : "%H:%M:%S", &tm);
  return buffer;
}

// "45s", "5m50s", "2h05m", "3d04h".
std::string Duration(int64_t ms) {
  const int64_t s = std::max<int64_t>(0, (ms + 500) / 1000);
  char buffer[32];
  if (s < 60) {
    std::snprintf(buffer, sizeof buffer, "%llds", static_cast<long long>(s));
  } else if (s < 3600) {
    std::snprintf(buffer, sizeof buffer, "%lldm%02llds", static_cast<long long>(s / 60),
                  static_cast<long long>(s % 60));
  } else if (s < 86400) {
    std::snprintf(buffer, sizeof buffer, "%lldh%02lldm", static_cast<long long>(s / 3600),
                  static_cast<long long>(s % 3600 / 60));
  } else {
    std::snprintf(buffer, sizeof buffer, "%lldd%02lldh", static_cast<long long>(s / 86400),
                  static_cast<long long>(s % 86400 / 3600));
  }
  return buffer;
}

std::string EstimatedEnd(const Dashboard& d, const DashboardBatch& b) {
  const DashboardObjects& o = b.objects();
  if (o.uploaded() + o.running() == 0) return "ended";
  if (b.estimated_end_ms() == 0) return "unknown";
  return ClockTime(b.estimated_end_ms()) + " (in " + Duration(b.estimated_end_ms() - d.now_ms()) + ")";
}

std::string OneDecimal(double v) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.1f", v);
  return buffer;
}

Cell Count(uint64_t n, Style nonzero = Style::kPlain) {
  return Cell::Number(static_cast<int64_t>(n), n > 0 ? nonzero : Style::kPlain);
}

void AddBatchRow(Table& t, const Dashboard& d, const DashboardBatch& b) {
  const DashboardObjects& o = b.objects();
  const uint64_t total = o.uploaded() + o.running() + o.done() + o.failed() + o.cancelled();
  t.AddRow({Cell::Text(b.name()), Count(total), Count(o.uploaded()), Count(o.running(), Style::kYellow),
            Count(o.done(), Style::kGreen), Count(o.failed(), Style::kRed), Count(o.cancelled()),
            Count(b.tasks_finished()), Count(b.objects_finished()),
            Cell::Text(b.objects_per_minute() > 0 ? OneDecimal(b.objects_per_minute()) : "-"),
            Cell::Text(EstimatedEnd(d, b))});
}

// "[####......] 12/20" for ended of total.
std::string Progress(uint64_t done, uint64_t total) {
  return Bar(done, total, 20) + " " + std::to_string(done) + "/" + std::to_string(total);
}

std::string Shortened(const std::string& s, size_t max) {
  if (CodePoints(s) <= max) return s;
  std::string out;
  size_t points = 0;
  for (char c : s) {
    if ((static_cast<unsigned char>(c) & 0xC0) != 0x80 && ++points > max - 3) break;
    out += c;
  }
  return out + "...";
}

std::string ObjectName(uint64_t id, const std::string& name) {
  if (id == 0) return "-";
  return name + " (" + std::to_string(id) + ")";
}

void FailureTable(std::string& out, const char* title, const google::protobuf::RepeatedPtrField<DashboardFailure>& rows,
                  uint64_t total, bool colour) {
  out += "\n" + std::string(title) + ": " + std::to_string(total);
  if (total > static_cast<uint64_t>(rows.size())) out += " (the newest " + std::to_string(rows.size()) + ")";
  out += "\n";
  if (rows.empty()) return;
  Table t({{"task"}, {"object"}, {"batch"}, {"kind"}, {"state"}, {"attempts"}, {"last error"}});
  for (const DashboardFailure& f : rows) {
    t.AddRow({Cell::Number(static_cast<int64_t>(f.task_id())), Cell::Text(ObjectName(f.object_id(), f.object())),
              Cell::Text(f.batch().empty() ? "-" : f.batch()), Cell::Text(f.kind()),
              Cell::Text(f.state(), f.state() == "DEAD" ? Style::kRed : Style::kYellow),
              Cell::Number(static_cast<int64_t>(f.attempts())), Cell::Text(Shortened(f.last_error(), 80))});
  }
  out += t.Text(colour);
}

}  // namespace

DashboardSource DashboardSource::FromFlags(Args& args) {
  DashboardSource s;
  const bool data = args.Has("--data") || args.Has("--db");
  if (args.Has("--coordinator")) {
    if (data) throw UsageError("--coordinator and --data are exclusive");
    s.endpoint_ = args.Require("--coordinator");
    s.keys_ = ClientKeyFlags(args);
  } else if (data) {
    s.database_ = ReadDatabasePath(args);
  } else {
    throw UsageError("--coordinator ENDPOINT or --data DIR is required");
  }
  s.batch_ = args.Value("--batch", "");
  if (args.Has("--batch") && s.batch_.empty()) throw UsageError("--batch must name a batch");
  return s;
}

std::string DashboardSource::Describe() const {
  return live() ? "coordinator " + endpoint_ : "database " + database_;
}

StatusReply DashboardSource::Fetch(uint64_t object_id, bool dashboard) const {
  if (live()) {
    Envelope e;
    e.mutable_status()->set_object_id(object_id);
    e.mutable_status()->set_dashboard(dashboard);
    e.mutable_status()->set_batch(batch_);
    return Ask(endpoint_, keys_, e).status_reply();
  }
  if (object_id != 0) throw UsageError("--object needs --coordinator");
  storage::DashboardOptions options;
  options.batch = batch_;
  options.now_ms = WallMs();
  StatusReply r;
  try {
    jobs::ToProto(storage::ReadDashboard(database_, options), r.mutable_dashboard());
  } catch (const storage::StorageError& e) {
    throw Failure(e.what());
  }
  return r;
}

std::string Bar(uint64_t done, uint64_t total, int width) {
  const int filled = total == 0 ? 0 : static_cast<int>(std::min<uint64_t>(done, total) * width / total);
  return "[" + std::string(filled, '#') + std::string(width - filled, '.') + "]";
}

bool BatchEnded(const Dashboard& d) {
  const DashboardObjects& o = d.overall().objects();
  return o.uploaded() + o.running() == 0;
}

std::string DashboardText(const Dashboard& d, const ViewOptions& view) {
  std::string out = view.title + "  " + ClockTime(d.now_ms(), true) + "  (" + view.source + ")\n\n";

  const DashboardObjects& all = d.overall().objects();
  const uint64_t total = all.uploaded() + all.running() + all.done() + all.failed() + all.cancelled();
  const uint64_t ended = total - all.uploaded() - all.running();
  out += (d.batch().empty() ? std::string("all batches") : "batch " + d.batch()) + "  " + Bar(ended, total, 40) +
         " " + std::to_string(ended) + "/" + std::to_string(total) + " objects ended, estimated end " +
         EstimatedEnd(d, d.overall()) + "\n\n";

  const std::string window = Duration(d.window_ms());
  Table batches({{"batch"}, {"objects"}, {"uploaded"}, {"running"}, {"done"}, {"failed"}, {"cancelled"},
                 {"tasks/" + window}, {"objects/" + window}, {"objects/min", Align::kRight}, {"estimated end"}});
  for (const DashboardBatch& b : d.batches()) AddBatchRow(batches, d, b);
  if (d.batch().empty() && d.batches_size() != 1) AddBatchRow(batches, d, d.overall());
  out += batches.Text(view.colour);
  out += "estimated end: now + the batch's uploaded and running objects / its objects finished (done or failed)\n"
         "per minute over the last " + window + " (or since its first object started, if later); unknown until one\n"
         "finishes in that window\n";

  // Tasks by kind and state: one row per kind, a column per state present.
  static const char* kStates[] = {"WAITING", "PENDING", "LEASED", "DONE", "DEAD", "CANCELLED"};
  std::vector<std::string> kinds;
  std::map<std::pair<std::string, std::string>, uint64_t> count;
  std::map<std::string, bool> present;
  for (const DashboardTaskCount& c : d.tasks()) {
    if (kinds.empty() || kinds.back() != c.kind()) kinds.push_back(c.kind());
    count[{c.kind(), c.state()}] += c.count();
    present[c.state()] = true;
  }
  out += "\ntasks by kind and state";
  if (!d.batch().empty()) out += " (batch " + d.batch() + ")";
  out += ":" + std::string(kinds.empty() ? " none\n" : "\n");
  if (!kinds.empty()) {
    std::vector<Column> columns = {{"kind"}};
    for (const char* s : kStates) {
      if (present[s]) columns.push_back({s});
    }
    columns.push_back({"total"});
    Table tasks(std::move(columns));
    for (const std::string& kind : kinds) {
      std::vector<Cell> row = {Cell::Text(kind)};
      uint64_t sum = 0;
      for (const char* s : kStates) {
        if (!present[s]) continue;
        const uint64_t n = count[{kind, s}];
        sum += n;
        row.push_back(Count(n, std::string(s) == "DEAD" ? Style::kRed : Style::kPlain));
      }
      row.push_back(Count(sum));
      tasks.AddRow(std::move(row));
    }
    out += tasks.Text(view.colour);
  }

  out += "\nworkers: " + std::to_string(d.workers_size()) + " connected\n";
  if (d.workers_size() > 0) {
    Table workers({{"worker"}, {"host"}, {"slots"}, {"current tasks"}, {"last heartbeat", Align::kRight}});
    for (const DashboardWorker& w : d.workers()) {
      std::string current;
      for (const DashboardTask& t : w.tasks()) {
        if (!current.empty()) current += ", ";
        current += std::to_string(t.task_id()) + " " + t.kind();
        if (t.object_id() != 0) current += " (" + t.object() + ")";
        if (t.started_ms() > 0) current += " " + Duration(d.now_ms() - t.started_ms());
      }
      workers.AddRow({Cell::Text(w.worker_id()), Cell::Text(w.host()), Cell::Number(static_cast<int64_t>(w.slots())),
                      Cell::Text(current.empty() ? "idle" : Shortened(current, 70), current.empty() ? Style::kDim : Style::kPlain),
                      Cell::Text(Duration(d.now_ms() - w.last_seen_ms()) + " ago")});
    }
    out += workers.Text(view.colour);
  }

  out += "\nrunning objects: " + std::to_string(d.running_total());
  if (d.running_total() > static_cast<uint64_t>(d.running_size())) {
    out += " (the first " + std::to_string(d.running_size()) + " started)";
  }
  out += "\n";
  if (d.running_size() > 0) {
    Table running({{"object"}, {"name"}, {"batch"}, {"stage"}, {"tasks done/planned"}, {"for", Align::kRight}});
    for (const DashboardObject& o : d.running()) {
      running.AddRow({Cell::Number(static_cast<int64_t>(o.object_id())), Cell::Text(o.name()), Cell::Text(o.batch()),
                      Cell::Text(o.stage().empty() ? "-" : o.stage()),
                      Cell::Text(Progress(o.tasks_done(), o.tasks_planned())),
                      Cell::Text(o.started_ms() > 0 ? Duration(d.now_ms() - o.started_ms()) : "-")});
    }
    out += running.Text(view.colour);
  }

  FailureTable(out, "DEAD tasks", d.dead(), d.dead_total(), view.colour);
  FailureTable(out, "tasks being retried after a failed attempt", d.retrying(), d.retrying_total(), view.colour);
  return out;
}

std::string DashboardLine(const Dashboard& d) {
  std::string out = ClockTime(d.now_ms());
  const auto add = [&](const DashboardBatch& b) {
    const DashboardObjects& o = b.objects();
    const uint64_t total = o.uploaded() + o.running() + o.done() + o.failed() + o.cancelled();
    out += " " + b.name() + ": " + std::to_string(o.done()) + "/" + std::to_string(total) + " done, " +
           std::to_string(o.running()) + " running, " + std::to_string(o.uploaded()) + " uploaded, " +
           std::to_string(o.failed()) + " failed, " + std::to_string(o.cancelled()) + " cancelled; " +
           std::to_string(b.tasks_finished()) + " tasks in " + Duration(d.window_ms()) + "; end " +
           EstimatedEnd(d, b) + ";";
  };
  if (d.batches_size() == 1) {
    add(d.batches(0));
  } else {
    add(d.overall());
  }
  out.pop_back();
  return out;
}

}  // namespace matscan::cli
