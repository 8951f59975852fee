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
    "usage: matscan cancel --coordinator ENDPOINT (OBJECT | --object ID | --batch B) [--json]\n"
    "                      [--server-key F.pub --key F.key]\n\n"
    "Cancels an object (OBJECT or --object: an object id), or every ACTIVE object of\n"
    "a batch (--batch): their tasks that are not DONE stop being run (a running one's\n"
    "result is ignored) and the objects are CANCELLED. `matscan retry --object` runs\n"
    "an object's cancelled tasks again. One transaction on the coordinator, committed\n"
    "before it answers (proto/PROTOCOL.md §8.5).\n\n"
    "  --coordinator EP  the coordinator, e.g. tcp://127.0.0.1:5600 (required)\n"
    "  --object ID       the object (the same as OBJECT)\n"
    "  --batch B         every ACTIVE object of batch B\n"
    "  --json            the reply as JSON (tasks_changed, objects_changed)\n"
    MATSCAN_KEY_FLAGS_HELP "\n"
    "examples:\n"
    "  matscan cancel 12 --coordinator tcp://127.0.0.1:5600\n"
    "  matscan cancel --batch evening --coordinator tcp://127.0.0.1:5600 --json\n\n"
    "exit status: 0 done, 1 no answer or no such object or batch, 2 bad usage\n";

const char kRetryHelp[] =
    "usage: matscan retry --coordinator ENDPOINT (TASK | --object ID | --dead [--batch B]) [--json]\n"
    "                     [--server-key F.pub --key F.key]\n\n"
    "Puts tasks back to PENDING with fresh attempts (--max-attempts more; attempt\n"
    "numbers go on, so a late result from before stays stale): TASK, one DEAD or\n"
    "CANCELLED task by its id (a DONE task is refused: its result is stored and it\n"
    "never runs again; a PENDING or LEASED one has nothing to retry); --object, an\n"
    "object's DEAD and CANCELLED tasks; --dead, every DEAD task (of batch B with\n"
    "--batch). Their objects are ACTIVE again. One transaction on the coordinator,\n"
    "committed before it answers (proto/PROTOCOL.md §8.5).\n\n"
    "  --coordinator EP  the coordinator, e.g. tcp://127.0.0.1:5600 (required)\n"
    "  --object ID       the object's DEAD and CANCELLED tasks\n"
    "  --dead            every DEAD task\n"
    "  --batch B         with --dead: only those of batch B's objects\n"
    "  --json            the reply as JSON (tasks_changed, objects_changed)\n"
    MATSCAN_KEY_FLAGS_HELP "\n"
    "examples:\n"
    "  matscan retry 4711 --coordinator tcp://127.0.0.1:5600\n"
    "  matscan retry --object 12 --coordinator tcp://127.0.0.1:5600\n"
    "  matscan retry --dead --batch evening --coordinator tcp://127.0.0.1:5600\n\n"
    "exit status: 0 done, 1 no answer, no such task, object or batch, or a task that\n"
    "cannot be retried (DONE, PENDING, LEASED), 2 bad usage\n";

uint64_t ObjectFlag(Args& args, bool required) {
  const long long id = args.Int("--object", 0);
  if (id < 0 || (required && id == 0)) throw UsageError("--object must be an object id >= 1");
  return static_cast<uint64_t>(id);
}

// An id given as the command's one positional word or as --object.
uint64_t TargetId(Args& args, const char* what) {
  const uint64_t flag = ObjectFlag(args, false);
  const std::vector<std::string> words = args.Positionals();
  if (words.size() > 1) throw UsageError("give one " + std::string(what) + " (got " + std::to_string(words.size()) + ")");
  if (words.empty()) return flag;
  if (flag != 0) throw UsageError(std::string(what) + " and --object are exclusive");
  const std::string& w = words[0];
  if (w.empty() || w.size() > 18 || w.find_first_not_of("0123456789") != std::string::npos || std::stoll(w) == 0) {
    throw UsageError(std::string(what) + " must be an id >= 1 (got '" + w + "')");
  }
  return static_cast<uint64_t>(std::stoll(w));
}

void PrintDone(const Done& d, bool json, const std::string& text) {
  if (json) {
    std::printf("{\"tasks_changed\": %u, \"objects_changed\": %u}\n", d.tasks_changed(), d.objects_changed());
  } else {
    std::printf("%s\n", text.c_str());
  }
}

std::string Count(uint32_t n, const char* one, const char* many) {
  return std::to_string(n) + " " + (n == 1 ? one : many);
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

int RunCancel(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kCancelHelp)) return 0;
  Args args(argv);
  const std::string endpoint = args.Require("--coordinator");
  const std::string batch = args.Optional("--batch");
  const bool json = args.Flag("--json");
  const jobs::CurveKeys keys = ClientKeyFlags(args);
  const uint64_t object = TargetId(args, "OBJECT");
  args.Finish();
  if ((object != 0) == !batch.empty()) throw UsageError("give OBJECT, --object ID or --batch B (one of them)");
  Envelope e;
  e.mutable_cancel()->set_object_id(object);
  e.mutable_cancel()->set_batch(batch);
  const Done d = Ask(endpoint, keys, e).done();
  if (object != 0) {
    PrintDone(d, json, "object " + std::to_string(object) + ": " + std::to_string(d.tasks_changed()) + " tasks cancelled");
  } else {
    PrintDone(d, json, "batch " + batch + ": " + Count(d.objects_changed(), "object", "objects") + " cancelled, " +
                           std::to_string(d.tasks_changed()) + " tasks cancelled");
  }
  return 0;
}

int RunRetry(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kRetryHelp)) return 0;
  Args args(argv);
  const std::string endpoint = args.Require("--coordinator");
  const bool dead = args.Flag("--dead");
  const std::string batch = args.Optional("--batch");
  const bool json = args.Flag("--json");
  const jobs::CurveKeys keys = ClientKeyFlags(args);
  const bool by_object = args.Has("--object");
  const uint64_t id = TargetId(args, "TASK");
  args.Finish();
  if ((id != 0) + dead != 1) throw UsageError("give TASK, --object ID or --dead (one of them)");
  if (!batch.empty() && !dead) throw UsageError("--batch goes with --dead");
  Envelope e;
  RetryRequest* r = e.mutable_retry();
  if (by_object) {
    r->set_object_id(id);
  } else {
    r->set_task_id(id);
  }
  r->set_dead(dead);
  r->set_batch(batch);
  const Done d = Ask(endpoint, keys, e).done();
  if (by_object) {
    PrintDone(d, json, "object " + std::to_string(id) + ": " + std::to_string(d.tasks_changed()) + " tasks back to PENDING");
  } else if (id != 0) {
    PrintDone(d, json, "task " + std::to_string(id) + ": back to PENDING with fresh attempts");
  } else {
    PrintDone(d, json, Count(d.tasks_changed(), "DEAD task", "DEAD tasks") + (batch.empty() ? "" : " of batch " + batch) +
                           " back to PENDING (" + Count(d.objects_changed(), "object", "objects") + ")");
  }
  return 0;
}

}  // namespace matscan::cli
