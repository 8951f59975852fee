// matscan-worker: runs tasks for a coordinator (worker/service/worker_service.h).

#include <pthread.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <thread>

#include "ops/cli/args.h"
#include "ops/cli/key_flags.h"
#include "worker/service/worker_service.h"

namespace {

std::atomic<bool> g_stop{false};

// SIGINT and SIGTERM are blocked in every thread and taken by one thread
// that waits for them, so that they interrupt no system call: an EINTR in a
// ZeroMQ send or receive would end the worker with "Interrupted system
// call" instead of handing its tasks back. Called before any other thread
// starts (threads inherit the mask).
void TakeStopSignalsInOneThread() {
  sigset_t stops;
  sigemptyset(&stops);
  sigaddset(&stops, SIGINT);
  sigaddset(&stops, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &stops, nullptr);
  std::thread([stops] {
    int signal = 0;
    while (sigwait(&stops, &signal) == 0) g_stop.store(true);
  }).detach();
}

const char kHelp[] =
    "usage: matscan-worker --coordinator ENDPOINT [--slots N] [--prefetch N] [--cache-mb M] "
    "[--cache-dir DIR]\n"
    "                      [--id NAME] [--heartbeat-ms N] [--liveness N] [--time-limit-s N]\n"
    "                      [--server-key F.pub --key F.key]\n\n"
    "Runs tasks for a matscan-coordinator (proto/PROTOCOL.md): up to --slots at once,\n"
    "one thread each. Stateless: inputs are fetched by SHA-256 over the same\n"
    "connection into a size-bounded local cache, outputs stored back the same way.\n"
    "Reconnects with exponential backoff and jitter when the coordinator goes quiet\n"
    "(heartbeat 1 s, liveness 3); after a coordinator restart its running tasks keep\n"
    "their leases. SIGTERM/SIGINT hand the running tasks back (the coordinator\n"
    "re-issues them) and exit. Task kinds: noop, geometry, segment-view,\n"
    "segment-cloud, fit-region, material-map (proto/PROTOCOL.md section 10).\n\n"
    "  --coordinator EP   the coordinator, e.g. tcp://127.0.0.1:5600 (required)\n"
    "  --slots N          tasks run at once [1]\n"
    "  --prefetch N       tasks held queued beyond those (credit = slots + prefetch) [0]\n"
    "  --cache-mb M       the blob cache's size [1024]\n"
    "  --cache-dir DIR    the blob cache [/tmp/matscan-worker-PID]\n"
    "  --id NAME          the worker's name [host:pid]\n"
    "  --heartbeat-ms N   [1000]   --liveness N [3]\n"
    "  --time-limit-s N   a task's time limit: past it its lease is not renewed [3600]\n"
    MATSCAN_KEY_FLAGS_HELP "\n"
    "example:\n"
    "  matscan-worker --coordinator tcp://10.0.0.5:5600 --slots 2 --cache-mb 4096 \\\n"
    "      --server-key coordinator.pub --key worker-1.key\n\n"
    "exit status: 0 stopped by a signal, 1 failure, 2 bad usage\n";

int Run(const std::vector<std::string>& argv) {
  using namespace matscan;
  if (cli::PrintHelpIfAsked(argv, kHelp)) return 0;
  cli::Args args(argv);
  service::WorkerOptions o;
  o.endpoint = args.Require("--coordinator");
  o.curve = cli::ClientKeyFlags(args);
  o.slots = static_cast<int>(args.Int("--slots", o.slots));
  o.prefetch = static_cast<int>(args.Int("--prefetch", o.prefetch));
  o.cache_bytes = static_cast<uint64_t>(args.Int("--cache-mb", 1024)) << 20;
  o.cache_dir = args.Value("--cache-dir", "");
  o.worker_id = args.Value("--id", "");
  o.heartbeat_ms = static_cast<int>(args.Int("--heartbeat-ms", o.heartbeat_ms));
  o.liveness = static_cast<int>(args.Int("--liveness", o.liveness));
  o.time_limit_s = static_cast<int>(args.Int("--time-limit-s", o.time_limit_s));
  args.Finish();
  if (const std::string e = o.Check(); !e.empty()) throw cli::UsageError(e);
  TakeStopSignalsInOneThread();
  std::signal(SIGPIPE, SIG_IGN);
  const service::WorkerStats s = service::RunWorker(o, g_stop);
  std::fprintf(stderr, "matscan-worker: stopped after %llu tasks (%llu failed), %llu sessions\n",
               static_cast<unsigned long long>(s.tasks_run),
               static_cast<unsigned long long>(s.tasks_failed),
               static_cast<unsigned long long>(s.sessions));
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  const int rc = matscan::cli::RunProgram("matscan-worker", Run, argc, argv);
  // Tasks handed back may still be on their threads: leave without waiting.
  std::fflush(nullptr);
  std::_Exit(rc);
}
