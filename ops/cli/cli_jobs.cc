// matscan status | cancel | retry: ask a coordinator (proto/PROTOCOL.md §8.4, §8.5).

#include <chrono>
#include <cstdio>
#include <thread>

#include "coordinator/client_connection.h"
#include "ops/cli/cli.h"
#include "ops/cli/key_flags.h"
#include "proto/message_io.h"

namespace matscan::cli {
namespace {

const char kStatusHelp[] =
    "usage: matscan status --coordinator ENDPOINT [--object ID] [--json] [--wait [--timeout-s N]]\n"
    "                      [--server-key F.pub --key F.key]\n\n"
    "Prints the coordinator's tasks by state, its workers and counters (peers\n"
    "dropped by reason, results accepted and stale, ...), and with --object that\n"
    "object's state and tasks (kind, state, attempt, last error). With --wait it\n"
    "first waits until no task is PENDING or LEASED (every object submitted so far\n"
    "is DONE, FAILED or cancelled; with --object: that object is), printing the\n"
    "tasks by state every few seconds on stderr.\n\n"
    MATSCAN_KEY_FLAGS_HELP "\n"
    "examples:\n"
    "  matscan status --coordinator tcp://127.0.0.1:5600 --object 3\n"
    "  matscan status --coordinator tcp://127.0.0.1:5600 --wait --timeout-s 3600\n\n"
    "exit status: 0 answered, 1 no answer, no such object or --wait timed out, 2 bad usage\n";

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
  const std::string endpoint = args.Require("--coordinator");
  const uint64_t object = ObjectFlag(args, false);
  const jobs::CurveKeys keys = ClientKeyFlags(args);
  const bool json = args.Flag("--json");
  const bool wait = args.Flag("--wait");
  const long long timeout_s = args.Int("--timeout-s", 86400);
  args.Finish();
  if (timeout_s < 1) throw UsageError("--timeout-s must be >= 1");
  Envelope e;
  e.mutable_status()->set_object_id(object);
  Envelope r = Ask(endpoint, keys, e);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(timeout_s);
  auto last_print = std::chrono::steady_clock::now();
  for (; wait; r = Ask(endpoint, keys, e)) {
    const StatusReply& s = r.status_reply();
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
  }
  const StatusReply& s = r.status_reply();
  if (json) {
    std::printf("%s\n", ToJson(s, false).c_str());
    return 0;
  }
  std::printf("workers: %u\ntasks:", s.workers());
  for (const Counter& c : s.tasks_by_state())
    std::printf(" %s %llu", c.name().c_str(), static_cast<unsigned long long>(c.value()));
  std::printf("\ncounters:");
  for (const Counter& c : s.counters())
    std::printf(" %s=%llu", c.name().c_str(), static_cast<unsigned long long>(c.value()));
  std::printf("\n");
  if (object != 0) {
    std::printf("object %llu: %s\n", static_cast<unsigned long long>(object),
                s.object_state().c_str());
    for (const TaskStatus& t : s.tasks()) {
      std::printf("  task %llu %-10s %-9s attempt %u%s%s\n",
                  static_cast<unsigned long long>(t.task_id()), t.kind().c_str(), t.state().c_str(),
                  t.attempt(),
                  t.last_error().empty() ? "" : "  last error: ", t.last_error().c_str());
    }
  }
  return 0;
}

int RunCancel(const std::vector<std::string>& argv) { return CancelOrRetry(argv, true); }
int RunRetry(const std::vector<std::string>& argv) { return CancelOrRetry(argv, false); }

}  // namespace matscan::cli
