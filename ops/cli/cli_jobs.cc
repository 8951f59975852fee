// matscan status | cancel | retry: ask a coordinator (proto/PROTOCOL.md §8.4, §8.5);
// status also reads its database directly (ops/cli/dashboard_view.h).

#include <chrono>
#include <cstdio>
#include <thread>

#include "ops/cli/ask.h"
#include "ops/cli/cli.h"
#include "ops/cli/dashboard_view.h"
#include "ops/cli/table.h"
#include "ops/cli/key_flags.h"
#include "proto/message_io.h"

namespace matscan::cli {
namespace {

const char kStatusHelp[] =
    "usage: matscan status (--coordinator ENDPOINT | --data DIR) [--batch B] [--json]\n"
    "       matscan status --coordinator ENDPOINT [--object ID] [--wait [--timeout-s N]] [--json]\n"
    "                      [--server-key F.pub --key F.key]\n\n"
    "The operator's dashboard, per batch and overall: objects by state (uploaded:\n"
    "ACTIVE but no task started yet; running; done; failed; cancelled), tasks by kind\n"
    "and state, the connected workers (host, slots, current tasks, last heartbeat),\n"
    "what finished in the last 5 minutes (tasks and objects), each batch's estimated\n"
    "end (its unfinished objects / its objects finished per minute over those 5\n"
    "minutes; unknown without a rate), the running objects' progress (tasks done of\n"
    "those planned so far, stage), and the DEAD tasks and those being retried with\n"
    "their last error. From a live coordinator (--coordinator, with its counters:\n"
    "peers dropped by reason, results accepted and stale, ...) or from its database\n"
    "while it is down (--data DIR, read-only; the same reads, the same output).\n"
    "With --object: that object's state and tasks (kind, state, attempt, last error)\n"
    "instead. With --wait it first waits until no task is PENDING or LEASED (every\n"
    "object submitted so far is DONE, FAILED or cancelled; with --object: that object\n"
    "is), printing the tasks by state every few seconds on stderr.\n\n"
    "  --coordinator ENDPOINT  ask a running coordinator\n"
    "  --data DIR   read DIR/matscan.db directly (read-only; --db FILE: any file)\n"
    "  --batch B    only batch B\n"
    "  --json       the STATUS reply as JSON (proto/PROTOCOL.md §8.4; with --data only its\n"
    "               dashboard is set)\n"
    MATSCAN_KEY_FLAGS_HELP "\n"
    "examples:\n"
    "  matscan status --coordinator tcp://127.0.0.1:5600\n"
    "  matscan status --data /var/lib/matscan --batch evening --json\n"
    "  matscan status --coordinator tcp://127.0.0.1:5600 --object 3\n"
    "  matscan status --coordinator tcp://127.0.0.1:5600 --wait --timeout-s 3600\n\n"
    "exit status: 0 answered, 1 no answer, no such database, batch or object, or --wait timed out,\n"
    "2 bad usage\n";

const char kCancelHelp[] =
    "usage: matscan cancel --coordinator ENDPOINT --object ID [--server-key F.pub --key F.key]\n\n"
    "Cancels an object: its tasks that are not DONE stop being run (a running one's\n"
    "result is ignored). `matscan retry` runs them again.\n\n"
    MATSCAN_KEY_FLAGS_HELP "\n"
    "exit status: 0 done, 1 no answer or no such object, 2 bad usage\n";

const char kRetryHelp[] =
    "usage: matscan retry --coordinator ENDPOINT --object ID [--server-key F.pub --key F.key]\n\n"
    "Puts an object's DEAD and CANCELLED tasks back to PENDING with fresh attempts.\n\n"
    MATSCAN_KEY_FLAGS_HELP "\n"
    "exit status: 0 done, 1 no answer or no such object, 2 bad usage\n";

uint64_t ObjectFlag(Args& args, bool required) {
  const long long id = args.Int("--object", 0);
  if (id < 0 || (required && id == 0)) throw UsageError("--object must be an object id >= 1");
  return static_cast<uint64_t>(id);
}

int CancelOrRetry(const std::vector<std::string>& argv, bool cancel) {
  if (PrintHelpIfAsked(argv, cancel ? kCancelHelp : kRetryHelp)) return 0;
  Args args(argv);
  const std::string endpoint = args.Require("--coordinator");
  const uint64_t object = ObjectFlag(args, true);
  const jobs::CurveKeys keys = ClientKeyFlags(args);
  args.Finish();
  Envelope e;
  if (cancel) {
    e.mutable_cancel()->set_object_id(object);
  } else {
    e.mutable_retry()->set_object_id(object);
  }
  const Envelope r = Ask(endpoint, keys, e);
  std::printf("object %llu: %u tasks %s\n", static_cast<unsigned long long>(object),
              r.done().tasks_changed(), cancel ? "cancelled" : "back to PENDING");
  return 0;
}

}  // namespace

int RunStatus(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kStatusHelp)) return 0;
  Args args(argv);
  const DashboardSource source = DashboardSource::FromFlags(args);
  const uint64_t object = ObjectFlag(args, false);
  const bool json = args.Flag("--json");
  const bool wait = args.Flag("--wait");
  const long long timeout_s = args.Int("--timeout-s", 86400);
  args.Finish();
  if (timeout_s < 1) throw UsageError("--timeout-s must be >= 1");
  if (!source.live() && (object != 0 || wait)) throw UsageError("--object and --wait need --coordinator");
  // With --object the object's tasks, else the dashboard (read once, at the end of a --wait).
  const bool dashboard = object == 0;
  StatusReply s = source.Fetch(object, dashboard && !wait);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(timeout_s);
  auto last_print = std::chrono::steady_clock::now();
  while (wait) {
    uint64_t runnable = 0;
    std::string line;
    for (const Counter& c : s.tasks_by_state()) {
      if (c.name() == "PENDING" || c.name() == "LEASED") runnable += c.value();
      line += " " + c.name() + " " + std::to_string(c.value());
    }
    if (object != 0 ? s.object_state() != "ACTIVE" : runnable == 0) break;
    const auto now = std::chrono::steady_clock::now();
    if (now > deadline) throw Failure("--wait: still running after " + std::to_string(timeout_s) + " s:" + line);
    if (now - last_print > std::chrono::seconds(5)) {
      std::fprintf(stderr, "matscan status: waiting; tasks:%s\n", line.c_str());
      last_print = now;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
    s = source.Fetch(object, false);
  }
  if (wait && dashboard) s = source.Fetch(object, true);
  if (json) {
    std::printf("%s\n", ToJson(s, false).c_str());
    return 0;
  }
  if (dashboard) {
    ViewOptions view;
    view.colour = ColourEnabled(stdout);
    view.title = "matscan status";
    view.source = source.Describe();
    std::string text = DashboardText(s.dashboard(), view);
    if (source.live()) {
      text += "\ncoordinator counters:";
      for (const Counter& c : s.counters()) text += " " + c.name() + "=" + std::to_string(c.value());
      text += "\n";
    }
    std::fputs(text.c_str(), stdout);
    return 0;
  }
  std::printf("workers: %u\ntasks:", s.workers());
  for (const Counter& c : s.tasks_by_state())
    std::printf(" %s %llu", c.name().c_str(), static_cast<unsigned long long>(c.value()));
  std::printf("\ncounters:");
  for (const Counter& c : s.counters())
    std::printf(" %s=%llu", c.name().c_str(), static_cast<unsigned long long>(c.value()));
  std::printf("\n");
  std::printf("object %llu: %s\n", static_cast<unsigned long long>(object), s.object_state().c_str());
  for (const TaskStatus& t : s.tasks()) {
    std::printf("  task %llu %-10s %-9s attempt %u%s%s\n", static_cast<unsigned long long>(t.task_id()),
                t.kind().c_str(), t.state().c_str(), t.attempt(), t.last_error().empty() ? "" : "  last error: ",
                t.last_error().c_str());
  }
  return 0;
}

int RunCancel(const std::vector<std::string>& argv) { return CancelOrRetry(argv, true); }
int RunRetry(const std::vector<std::string>& argv) { return CancelOrRetry(argv, false); }

}  // namespace matscan::cli
