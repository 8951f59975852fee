// The operator's dashboard at catalogue scale (issue 12's goal: `matscan
// status` and `matscan objects --material leather` in <= 100 ms on 100,000
// objects and 10^6 tasks while the coordinator commits results).
//
// Generates a coordinator's database (schema by storage::OpenJobStore, rows
// by bulk SQL: 10 batches of objects, 10 tasks each, ~5 regions with a
// material per DONE object), then starts the real matscan-coordinator on it
// with a real matscan-worker and a client that keeps submitting no-op objects
// into the live batch, so results are committed (group commit,
// synchronous=FULL) the whole time the reads are timed. Prints, median of
// --runs runs each:
//   - storage::ReadDashboard on the file (the SQL part of `status --data`),
//   - the whole `matscan status --data DIR` process,
//   - the SQL of `matscan objects --material leather` (regions_by_material),
//     and the `matscan objects` process when the build has that command,
// against the 100 ms goal; then EXPLAIN QUERY PLAN of every statement the
// dashboard ran (captured as they ran, with their parameters), each judged:
// an index lookup, a covering-index scan, or a full scan of a table.
//
// usage: matscan_status_benchmark [--objects N] [--runs N] [--dir DIR (kept)]

#include <sqlite3.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <filesystem>
#include <map>
#include <mutex>
#include <regex>
#include <set>
#include <thread>

#include "tests/bench/goal.h"
#include "tests/bench/jobs/catalogue_db.h"
#include "storage/dashboard.h"
#include "storage/job_store.h"
#include "tests/child_process.h"
#include "tests/coordinator/coordinator_process.h"

using namespace matscan;
using namespace matscan::testing;
using Clock = std::chrono::steady_clock;

namespace {

constexpr double kGoalMs = 100;
constexpr int kTasksPerObject = 10;  // geometry, 8 segment-view, material-map
constexpr int kBatches = 10;

using bench::Generated;
using bench::WallMs;

// The database of catalogue_db.h: 10 batches, 10 tasks an object.
Generated Generate(const std::string& path, int objects) {
  bench::CatalogueShape shape;
  shape.objects = objects;
  shape.tasks_per_object = kTasksPerObject;
  shape.batches = kBatches;
  return bench::GenerateCatalogue(path, shape);
}

// Every statement any connection of this process runs, as it ran (bound
// parameters expanded): registered for every connection opened from now on.
std::mutex g_trace_mutex;
std::vector<std::string> g_traced;
std::atomic<bool> g_tracing{false};

int OnTrace(unsigned, void*, void* stmt, void*) {
  if (!g_tracing) return 0;
  char* sql = sqlite3_expanded_sql(static_cast<sqlite3_stmt*>(stmt));
  if (sql) {
    std::lock_guard<std::mutex> lock(g_trace_mutex);
    g_traced.push_back(sql);
  }
  sqlite3_free(sql);
  return 0;
}

int TraceEveryConnection(sqlite3* db, const char**, const struct sqlite3_api_routines*) {
  sqlite3_trace_v2(db, SQLITE_TRACE_STMT, OnTrace, nullptr);
  return SQLITE_OK;
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}

// The wall time of running `argv` to its end, stdout and stderr to `log`; -1
// when it failed.
double TimeProcess(const std::vector<std::string>& argv, const std::string& log) {
  const auto t0 = Clock::now();
  const int code = RunToExit(argv, log);
  const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  return code == 0 ? ms : -1;
}

// The objects with a region of a material, as `matscan objects --material`
// asks: as written, and with the join order fixed (CROSS JOIN: SQLite keeps
// regions first, so regions_by_material drives it); the plans show why.
const char kLeatherSql[] =
    "SELECT DISTINCT o.id, o.name, b.name AS batch, o.state FROM regions r JOIN objects o ON o.id = r.object_id "
    "JOIN batches b ON b.id = o.batch_id WHERE r.material = ?1 ORDER BY o.id";
const char kLeatherCrossSql[] =
    "SELECT DISTINCT o.id, o.name, b.name AS batch, o.state FROM regions r CROSS JOIN objects o ON o.id = r.object_id "
    "JOIN batches b ON b.id = o.batch_id WHERE r.material = ?1 ORDER BY o.id";

// Runs a leather query to its end on a read-only connection: its rows.
int64_t LeatherQuery(const std::string& path, const char* sql, double* ms) {
  const auto t0 = Clock::now();
  sqlite3* db = nullptr;
  sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr);
  sqlite3_busy_timeout(db, 5000);
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db, sql, -1, &s, nullptr);
  sqlite3_bind_text(s, 1, "leather", -1, SQLITE_STATIC);
  int64_t rows = 0;
  while (sqlite3_step(s) == SQLITE_ROW) ++rows;
  sqlite3_finalize(s);
  sqlite3_close(db);
  *ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  return rows;
}

// EXPLAIN QUERY PLAN of `sql` with the verdict: every SCAN of a table
// without an index is a full scan.
void PrintPlan(sqlite3* db, const std::string& sql, int* full_scans) {
  std::string oneline = sql;
  std::replace(oneline.begin(), oneline.end(), '\n', ' ');
  std::printf("\n%s\n", oneline.c_str());
  sqlite3_stmt* s = nullptr;
  if (sqlite3_prepare_v2(db, ("EXPLAIN QUERY PLAN " + sql).c_str(), -1, &s, nullptr) != SQLITE_OK) {
    std::printf("  (cannot explain: %s)\n", sqlite3_errmsg(db));
    return;
  }
  bool full = false;
  while (sqlite3_step(s) == SQLITE_ROW) {
    const std::string detail = reinterpret_cast<const char*>(sqlite3_column_text(s, 3));
    std::printf("  %s\n", detail.c_str());
    if (detail.rfind("SCAN ", 0) == 0 && detail.find(" USING ") == std::string::npos &&
        detail.find("CONSTANT ROW") == std::string::npos) {
      // batches and workers are a few rows (one per evening, per machine).
      const bool small = detail == "SCAN batches" || detail == "SCAN b" || detail == "SCAN workers" ||
                         detail == "SCAN task_counts";
      std::printf("    ^ full scan%s\n",
                  small ? " of a small table (a row per batch, per worker, or per batch, kind and state)" : "");
      if (!small) full = true;
    }
  }
  sqlite3_finalize(s);
  *full_scans += full;
}

uint64_t FileSize(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0 ? static_cast<uint64_t>(st.st_size) : 0;
}

}  // namespace

int main(int argc, char** argv) {
  int objects = 100000, runs = 15;
  std::string keep;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--objects" && i + 1 < argc) {
      objects = std::max(kBatches * 100, std::atoi(argv[++i]));
    } else if (a == "--runs" && i + 1 < argc) {
      runs = std::max(1, std::atoi(argv[++i]));
    } else if (a == "--dir" && i + 1 < argc) {
      keep = argv[++i];
    } else if (a.rfind("--benchmark_", 0) != 0) {
      std::fprintf(stderr, "usage: matscan_status_benchmark [--objects N] [--runs N] [--dir DIR]\n");
      return 2;
    }
  }
  TempDir temp;
  const std::string dir = keep.empty() ? temp.path() : keep;
  const std::string data = dir + "/data";
  std::filesystem::remove_all(data);
  std::filesystem::create_directories(data);
  const std::string path = data + "/matscan.db";

  const auto g0 = Clock::now();
  const Generated g = Generate(path, objects);
  std::printf("database: %lld objects, %lld tasks, %lld regions (%lld objects with leather), %.0f MB; generated in %.1f s\n",
              static_cast<long long>(g.objects), static_cast<long long>(g.tasks), static_cast<long long>(g.regions),
              static_cast<long long>(g.leather_objects), FileSize(path) / 1e6,
              std::chrono::duration<double>(Clock::now() - g0).count());

  // The writer: the real coordinator on this database, a real worker (2
  // slots), and a client keeping ~50 no-op objects of 10 tasks (10 ms each)
  // queued in the live batch.
  CoordinatorProcess coordinator(data, {"--heartbeat-ms", "500"});
  ChildIo io;
  io.stdout_path = io.stderr_path = dir + "/worker.log";
  Child worker({MATSCAN_WORKER_PATH, "--coordinator", coordinator.endpoint(), "--id", "bench-w", "--slots", "2",
                "--cache-dir", dir + "/cache"},
               io);
  std::atomic<bool> stop{false};
  std::thread writer([&] {
    // 5 objects of 10 tasks every 250 ms: 200 tasks/s, about what the worker
    // runs (2 slots, 10 ms a task), so there is always work queued.
    Peer client(coordinator.endpoint());
    uint64_t request = 1;
    int next = 0;
    while (!stop) {
      for (int k = 0; k < 5; ++k) {
        Envelope s;
        SubmitTasks* t = s.mutable_submit_tasks();
        t->set_request_id(request);
        t->set_kind("noop");
        t->set_batch("bench-live");
        t->set_object("noop-" + std::to_string(++next));
        NoopInput input;
        input.set_sleep_ms(10);
        for (int i = 0; i < kTasksPerObject; ++i) t->add_inputs(input.SerializeAsString());
        if (!client.Request(s, request++)) std::fprintf(stderr, "the writer's SUBMIT_TASKS got no answer\n");
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(250));
    }
  });
  // Let the worker start committing results.
  std::this_thread::sleep_for(std::chrono::seconds(3));
  const std::string db_for_count = path;
  auto done_now = [&] {
    sqlite3* db = nullptr;
    sqlite3_open_v2(db_for_count.c_str(), &db, SQLITE_OPEN_READONLY, nullptr);
    sqlite3_busy_timeout(db, 5000);
    sqlite3_stmt* s = nullptr;
    sqlite3_prepare_v2(db, "SELECT sum(n) FROM task_counts WHERE state = 'DONE'", -1, &s, nullptr);
    int64_t n = sqlite3_step(s) == SQLITE_ROW ? sqlite3_column_int64(s, 0) : 0;
    sqlite3_finalize(s);
    sqlite3_close(db);
    return n;
  };
  const int64_t done_before = done_now();
  const auto timed_from = Clock::now();

  sqlite3_auto_extension(reinterpret_cast<void (*)()>(TraceEveryConnection));
  std::vector<double> sql_ms, cli_ms, leather_ms, leather_cross_ms, objects_cli_ms;
  storage::Dashboard last;
  for (int i = 0; i < runs; ++i) {
    storage::DashboardOptions options;
    options.now_ms = WallMs();
    g_tracing = i == 0;
    const auto t0 = Clock::now();
    last = storage::ReadDashboard(path, options);
    sql_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
    g_tracing = false;
    cli_ms.push_back(TimeProcess({MATSCAN_CLI_PATH, "status", "--data", data}, dir + "/status.out"));
    double ms = 0;
    const int64_t rows = LeatherQuery(path, kLeatherSql, &ms);
    leather_ms.push_back(ms);
    if (LeatherQuery(path, kLeatherCrossSql, &ms) != rows) std::printf("the two leather queries disagree\n");
    leather_cross_ms.push_back(ms);
    if (i == 0) std::printf("objects --material leather: %lld objects\n", static_cast<long long>(rows));
  }
  const bool have_objects = RunToExit({MATSCAN_CLI_PATH, "objects", "--help"}, dir + "/objects-help.out") == 0;
  if (have_objects) {
    for (int i = 0; i < runs; ++i) {
      objects_cli_ms.push_back(
          TimeProcess({MATSCAN_CLI_PATH, "objects", "--data", data, "--material", "leather"}, dir + "/objects.out"));
    }
  }
  const double seconds = std::chrono::duration<double>(Clock::now() - timed_from).count();
  const int64_t committed = done_now() - done_before;
  stop = true;
  writer.join();

  std::printf("while the coordinator committed %lld task results in %.1f s (%.0f/s, one group commit per turn, "
              "synchronous=FULL; a real worker running no-op objects of the live batch)\n",
              static_cast<long long>(committed), seconds, committed / seconds);
  std::printf("dashboard: %lld objects running, %lld uploaded, %lld done in bench-live; %lld tasks finished in the "
              "last 5 min; %zu workers\n",
              static_cast<long long>(last.batches.back().objects.running),
              static_cast<long long>(last.batches.back().objects.uploaded),
              static_cast<long long>(last.batches.back().objects.done),
              static_cast<long long>(last.overall.tasks_finished), last.workers.size());
  const auto row = [](const char* what, const std::vector<double>& v) {
    const double m = Median(v);
    const bool failed = std::any_of(v.begin(), v.end(), [](double x) { return x < 0; });
    std::printf("%-58s median %7.1f ms (min %6.1f, max %6.1f, %zu runs)  %s the %.0f ms goal%s\n", what, m,
                *std::min_element(v.begin(), v.end()), *std::max_element(v.begin(), v.end()), v.size(),
                m <= kGoalMs ? "within" : "OVER", kGoalMs, failed ? "  (A RUN FAILED)" : "");
  };
  std::printf("\n");
  row("status: storage::ReadDashboard (open + every read)", sql_ms);
  row("status: the `matscan status --data DIR` process", cli_ms);
  using matscan::bench::Fmt;
  matscan::bench::Goal("status", "`matscan status --data` on 100,000 objects, 10^6 tasks, while committing",
                       Fmt("%.1f ms", Median(cli_ms)), "-", "-", "<= 100 ms", Median(cli_ms) <= kGoalMs);
  row("objects --material leather: the SQL, JOIN as written", leather_ms);
  row("objects --material leather: the SQL, regions first", leather_cross_ms);
  if (have_objects) {
    row("objects --material leather: the `matscan objects` process", objects_cli_ms);
    matscan::bench::Goal("status", "`matscan objects --material leather` (the table, first 100)",
                         Fmt("%.1f ms", Median(objects_cli_ms)), "-", "-", "<= 100 ms", Median(objects_cli_ms) <= kGoalMs);
  } else {
    std::printf("objects --material leather: the `matscan objects` process: skipped, this build has no `matscan "
                "objects` command yet\n");
  }
  std::printf("database after the run: %.0f MB (+ %.0f MB of WAL)\n", FileSize(path) / 1e6,
              FileSize(path + "-wal") / 1e6);

  std::printf("\nquery plans of every statement `matscan status` ran (parameters as they were bound):\n");
  sqlite3* db = nullptr;
  sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr);
  int full_scans = 0;
  std::set<std::string> seen;
  for (const std::string& sql : g_traced) {
    // The per-object reads repeat for each running object: one of each is enough.
    const std::string shape = std::regex_replace(sql, std::regex("[0-9]+"), "N");
    if (sql.rfind("PRAGMA", 0) == 0 || sql == "BEGIN" || sql == "COMMIT" || !seen.insert(shape).second) continue;
    PrintPlan(db, sql, &full_scans);
  }
  std::printf("\nand of `matscan objects --material leather`'s SQL, as written and regions first:\n");
  for (const char* sql : {kLeatherSql, kLeatherCrossSql}) {
    std::string leather = sql;
    leather.replace(leather.find("?1"), 2, "'leather'");
    PrintPlan(db, leather, &full_scans);
  }
  sqlite3_close(db);
  std::printf("\n%d statement(s) with a full scan of a large table\n", full_scans);
  worker.Terminate(std::chrono::seconds(20));
  coordinator.Terminate();
  return 0;
}
