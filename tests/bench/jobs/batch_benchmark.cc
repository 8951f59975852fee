// A catalogue batch through the whole job system: the scenes are captured
// once on the simulated rig (real matscan-rig-sim and matscan-rig-agent), then
// the same captures are submitted as one batch to a fresh matscan-coordinator
// with 1 worker and again with 2 (one slot each), and each run is timed from
// the first upload to the last object's material map. Issue 11's goal: 2
// workers >= 1.8x faster than 1. Also objects per hour per worker core.
//
// usage: matscan_batch_benchmark [--scenes a,b,c] [--size WxH]

#include <sqlite3.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <sstream>
#include <algorithm>
#include <exception>
#include <thread>

#include "tests/child_process.h"
#include "tests/coordinator/coordinator_process.h"
#include "tests/coordinator/database_query.h"
#include "tests/rig_agent/scan_fixture.h"

namespace matscan::testing {
namespace {

namespace fs = std::filesystem;

struct BatchRun {
  double seconds = 0;
  int64_t done = 0, objects = 0, tasks = 0;
  double task_seconds = 0;  // the sum of every task's run time
  double first_task = 0;    // from the first upload to the first task's start
  double after_last = 0;    // from the last task's end to the batch seen done
};

BatchRun RunBatch(const std::string& root, const std::vector<std::string>& captures, const std::string& training_db,
                  int workers, const std::string& name) {
  const std::string dir = root + "/runs/" + name;
  fs::remove_all(dir);
  fs::create_directories(dir + "/data");
  fs::copy_file(training_db, dir + "/data/matscan.db");
  CoordinatorProcess coordinator(dir + "/data", {"--heartbeat-ms", "500"});
  std::vector<std::unique_ptr<Child>> children;
  for (int w = 0; w < workers; ++w) {
    ChildIo io;
    io.stdout_path = io.stderr_path = dir + "/worker" + std::to_string(w) + ".log";
    children.push_back(std::make_unique<Child>(
        std::vector<std::string>{MATSCAN_WORKER_PATH, "--coordinator", coordinator.endpoint(), "--slots", "1",
                                 "--cache-dir", dir + "/cache" + std::to_string(w), "--cache-mb", "1024"},
        io));
  }
  const auto t0 = std::chrono::steady_clock::now();
  const int64_t t0_ms = std::chrono::duration_cast<std::chrono::milliseconds>(
                            std::chrono::system_clock::now().time_since_epoch()).count();
  std::vector<std::string> submit = {MATSCAN_CLI_PATH, "submit", "--coordinator", coordinator.endpoint(), "--batch",
                                     "catalogue"};
  submit.insert(submit.end(), captures.begin(), captures.end());
  if (RunToExit(submit, dir + "/submit.log") != 0) throw std::runtime_error(ReadFileToString(dir + "/submit.log"));
  if (RunToExit({MATSCAN_CLI_PATH, "status", "--coordinator", coordinator.endpoint(), "--wait", "--timeout-s", "7200"},
                dir + "/status.log") != 0) {
    throw std::runtime_error(ReadFileToString(dir + "/status.log"));
  }
  BatchRun r;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const int64_t end_ms = t0_ms + static_cast<int64_t>(r.seconds * 1e3);
  for (auto& c : children) c->Terminate(std::chrono::seconds(20));
  coordinator.Terminate();
  const std::string db = dir + "/data/matscan.db";
  r.objects = QueryInt(db, "SELECT count(*) FROM objects");
  r.done = QueryInt(db, "SELECT count(*) FROM objects WHERE state = 'DONE'");
  r.tasks = QueryInt(db, "SELECT count(*) FROM tasks");
  r.task_seconds = QueryInt(db, "SELECT coalesce(sum(finished_ms - started_ms), 0) FROM tasks WHERE state = 'DONE'") / 1e3;
  r.first_task = (QueryInt(db, "SELECT coalesce(min(started_ms), 0) FROM tasks") - t0_ms) / 1e3;
  r.after_last = (end_ms - QueryInt(db, "SELECT coalesce(max(finished_ms), 0) FROM tasks")) / 1e3;
  return r;
}

}  // namespace
}  // namespace matscan::testing

int main(int argc, char** argv) {
  using namespace matscan::testing;
  std::string scenes = "mug,wooden_toy,hemisphere_on_sphere,orange";
  std::string size = "320x240";
  for (int i = 1; i + 1 < argc; i += 2) {
    if (std::string(argv[i]) == "--scenes") scenes = argv[i + 1];
    if (std::string(argv[i]) == "--size") size = argv[i + 1];
  }
  const int width = std::stoi(size.substr(0, size.find('x')));
  const int height = std::stoi(size.substr(size.find('x') + 1));
  const std::string root = (fs::temp_directory_path() / ("matscan_batch_bench_" + std::to_string(::getpid()))).string();
  fs::remove_all(root);
  fs::create_directories(root);
  std::vector<std::string> captures;
  std::stringstream list(scenes);
  for (std::string scene; std::getline(list, scene, ',');) {
    const std::string dir = root + "/" + scene;
    fs::create_directories(dir);
    Capture(scene + ".txtpb", width, height, dir, false, false);
    captures.push_back(dir + "/capture");
  }
  const std::string training = root + "/training.db";
  if (RunToExit({MATSCAN_CLI_PATH, "train", "import", "--default", "--db", training}, root + "/train.log") != 0) {
    std::fprintf(stderr, "%s", matscan::ReadFileToString(root + "/train.log").c_str());
    return 1;
  }
  std::printf("a catalogue batch of %zu objects (%s at %s) through matscan-coordinator + matscan-worker (1 slot each),\n"
              "from the first upload to the last material map, every transition committed\n\n",
              captures.size(), scenes.c_str(), size.c_str());
  const BatchRun one = RunBatch(root, captures, training, 1, "one");
  const BatchRun two = RunBatch(root, captures, training, 2, "two");
  // The peer: what this machine gives two processes at once on this very
  // work - two independent 1-worker batches (two coordinators) side by side.
  // On a shared 2-core machine that is often well below 2x.
  BatchRun pair_a, pair_b;
  std::exception_ptr failed;
  std::thread a([&] {
    try {
      pair_a = RunBatch(root, captures, training, 1, "pair_a");
    } catch (...) {
      failed = std::current_exception();
    }
  });
  try {
    pair_b = RunBatch(root, captures, training, 1, "pair_b");
  } catch (...) {
    a.join();
    throw;
  }
  a.join();
  if (failed) std::rethrow_exception(failed);
  std::printf("| workers | objects done | tasks | wall s | task s (sum) | workers busy | first task at s | after last task s "
              "| objects/hour/worker core |\n|---|---|---|---|---|---|---|---|---|\n");
  for (const auto& [n, r] : {std::pair<int, BatchRun>{1, one}, {2, two}}) {
    std::printf("| %d | %lld/%lld | %lld | %.1f | %.1f | %.0f%% | %.1f | %.1f | %.0f |\n", n,
                static_cast<long long>(r.done), static_cast<long long>(r.objects), static_cast<long long>(r.tasks),
                r.seconds, r.task_seconds, 100 * r.task_seconds / (n * r.seconds), r.first_task, r.after_last,
                3600.0 * r.done / r.seconds / n);
  }
  const double speedup = one.seconds / two.seconds;
  const double machine = 2 * one.seconds / std::max(pair_a.seconds, pair_b.seconds);
  std::printf("| 2 x 1 (two batches side by side) | %lld/%lld | %lld | %.1f, %.1f | %.1f | | | | |\n",
              static_cast<long long>(pair_a.done + pair_b.done), static_cast<long long>(pair_a.objects + pair_b.objects),
              static_cast<long long>(pair_a.tasks + pair_b.tasks), pair_a.seconds, pair_b.seconds,
              pair_a.task_seconds + pair_b.task_seconds);
  std::printf("\n2 workers vs 1: %.2fx faster (goal >= 1.8x)%s\n", speedup, speedup >= 1.8 ? "" : "  MISSED");
  std::printf("this machine's own scaling for two processes on this work (the peer): %.2fx; "
              "the job system reaches %.0f%% of it\n", machine, 100 * speedup / machine);
  fs::remove_all(root);
  for (const BatchRun* r : std::initializer_list<const BatchRun*>{&one, &two, &pair_a, &pair_b}) {
    if (r->objects != static_cast<int64_t>(captures.size()) || r->done != r->objects) return 1;
  }
  return 0;
}
