// matscan-coordinator: the job system's coordinator (coordinator/coordinator.h).

#include <csignal>
#include <cstdio>

#include "coordinator/coordinator.h"
#include "ops/cli/args.h"

namespace {

std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop.store(true); }

const char kHelp[] =
    "usage: matscan-coordinator --data DIR [--bind tcp://HOST:PORT] [--curve] [--heartbeat-ms N]\n"
    "                           [--liveness N] [--lease-ms N] [--max-attempts N] [--backoff-ms N]\n"
    "                           [--max-db-mb N]\n\n"
    "The job system's coordinator: one ZeroMQ ROUTER (proto/PROTOCOL.md), one SQLite\n"
    "file DIR/matscan.db and a content-addressed blob store under DIR\n"
    "(storage/SCHEMA.md). Takes uploads and captures from rig agents and `matscan\n"
    "submit`, plans each capture's tasks, leases them to workers within their\n"
    "credit and records the results. Prints `coordinator ENDPOINT` once bound.\n"
    "SIGTERM/SIGINT stop it cleanly; leases in flight stay in the database and a\n"
    "restart on the same endpoint resumes them.\n\n"
    "Security: when DIR/keys/coordinator.key exists (`matscan keys generate --data\n"
    "DIR`) every connection is CURVE-encrypted and only clients whose public key is\n"
    "in DIR/keys/allowed (`matscan keys allow`) get an answer; others get nothing\n"
    "and are counted (zap_refused). The list is re-read when it changes. Without\n"
    "that key only loopback and ipc:// are bound.\n\n"
    "  --data DIR         the data directory (created if missing)\n"
    "  --bind ENDPOINT    tcp://HOST:PORT, port 0 = ephemeral [tcp://127.0.0.1:0];\n"
    "                     loopback or ipc:// only unless CURVE keys are configured\n"
    "  --curve            require CURVE: fail when DIR/keys/coordinator.key is missing\n"
    "  --heartbeat-ms N   heartbeat interval [1000]\n"
    "  --liveness N       heartbeats a worker may miss before it is dead [3]\n"
    "  --lease-ms N       a task's lease, renewed by PROGRESS: the per-task time limit [30000]\n"
    "  --max-attempts N   attempts before a task is DEAD [3]\n"
    "  --backoff-ms N     wait before attempt 2, doubled per attempt [1000]\n"
    "  --max-db-mb N      the database file may not grow beyond N MiB (PRAGMA max_page_count;\n"
    "                     a file already larger keeps its size): what needs more is refused\n"
    "                     with ERROR STORAGE_FULL, nothing is lost, and the coordinator serves\n"
    "                     on; restart it with a larger N (or free space) and peers send the\n"
    "                     refused work again [0 = no limit but the disk's]\n\n"
    "example:\n"
    "  matscan-coordinator --data /var/lib/matscan --bind tcp://127.0.0.1:5600\n"
    "  matscan keys generate --data /var/lib/matscan\n"
    "  matscan-coordinator --data /var/lib/matscan --bind tcp://0.0.0.0:5600 --curve\n\n"
    "exit status: 0 stopped by a signal, 1 failure, 2 bad usage\n";

int Run(const std::vector<std::string>& argv) {
  using namespace matscan;
  if (cli::PrintHelpIfAsked(argv, kHelp)) return 0;
  cli::Args args(argv);
  coordinator::CoordinatorOptions options;
  options.data_dir = args.Require("--data");
  options.bind = args.Value("--bind", options.bind);
  options.curve = args.Flag("--curve");
  options.heartbeat_ms = static_cast<int>(args.Int("--heartbeat-ms", options.heartbeat_ms));
  options.liveness = static_cast<int>(args.Int("--liveness", options.liveness));
  options.lease_ms = static_cast<int>(args.Int("--lease-ms", options.lease_ms));
  options.max_attempts = static_cast<int>(args.Int("--max-attempts", options.max_attempts));
  options.backoff_ms = static_cast<int>(args.Int("--backoff-ms", options.backoff_ms));
  const long long max_db_mb = args.Int("--max-db-mb", 0);
  if (max_db_mb < 0 || max_db_mb > (1ll << 20)) throw cli::UsageError("--max-db-mb must be in 0..1048576");
  options.max_db_bytes = static_cast<uint64_t>(max_db_mb) << 20;
  args.Finish();
  if (const std::string e = options.Check(); !e.empty()) throw cli::UsageError(e);

  std::signal(SIGINT, OnSignal);
  std::signal(SIGTERM, OnSignal);
  std::signal(SIGPIPE, SIG_IGN);
  coordinator::Coordinator server(options);
  if (server.curve()) std::fprintf(stderr, "matscan-coordinator: CURVE on (ZAP domain matscan)\n");
  std::printf("coordinator %s\n", server.endpoint().c_str());
  std::fflush(stdout);
  server.Run(g_stop);
  std::fprintf(stderr, "matscan-coordinator: stopped\n");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return matscan::cli::RunProgram("matscan-coordinator", Run, argc, argv);
}
