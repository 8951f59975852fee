#include "storage/job_store.h"

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <stdlib.h>
#include <sys/mount.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "storage/blob_store.h"
#include "storage/checksum.h"
#include "storage/database.h"
#include "storage/sqlite_db.h"  // internal: an older schema
#include "tests/coordinator/database_query.h"

namespace matscan::storage {
namespace {

class TempDir {
 public:
  TempDir() {
    char name[] = "/tmp/matscan_jobs_test_XXXXXX";
    path_ = ::mkdtemp(name);
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

void WriteAll(const std::string& path, const std::string& bytes) {
  FILE* f = std::fopen(path.c_str(), "wb");
  ASSERT_TRUE(f != nullptr) << path;
  std::fwrite(bytes.data(), 1, bytes.size(), f);
  std::fclose(f);
}

NewCapture Capture(JobStore& store, const std::string& object, const std::string& manifest_sha) {
  store.RecordBlob(manifest_sha, 10);
  store.RecordBlob(std::string(64, 'b'), 20);
  NewCapture c;
  c.batch = "evening";
  c.object = object;
  c.manifest_sha256 = manifest_sha;
  c.files = {{"v00_light0.png", std::string(64, 'b')}};
  return c;
}

TEST(JobStore, MigratesBesideTheTrainingSet) {
  TempDir dir;
  const std::string path = dir.path() + "/m.db";
  EXPECT_EQ(OpenDatabase(path)->SchemaVersion(), LatestSchemaVersion());
  EXPECT_GE(LatestSchemaVersion(), 3);
  auto store = OpenJobStore(path);
  EXPECT_TRUE(store->CountTasksByState().empty());
}

// A coordinator's database as matscan of schema 3 left it (a night under
// way: a task DONE, one LEASED, one PENDING) is migrated on open and goes on:
// nothing lost, the new columns empty, the leased task still leased.
TEST(JobStore, MigratesANightUnderWayFromSchemaThree) {
  TempDir dir;
  const std::string path = dir.path() + "/v3.db";
  const std::string m = std::string(64, 'a'), f = std::string(64, 'b');
  {
    internal::Connection v3(path, 3);
    ASSERT_EQ(v3.SchemaVersion(), 3);
    v3.Exec("INSERT INTO blobs (sha256, size) VALUES ('" + m + "', 10), ('" + f + "', 20);"
            "INSERT INTO batches (name) VALUES ('evening');"
            "INSERT INTO objects (batch_id, name, priority) VALUES (1, 'shoe-1', 3);"
            "INSERT INTO captures (object_id, manifest_sha256) VALUES (1, '" + m + "');"
            "INSERT INTO capture_files (capture_id, name, sha256) VALUES (1, 'v00_light0.png', '" + f + "');"
            "INSERT INTO tasks (object_id, kind, state, attempt, input, output) VALUES "
            "  (1, 'geometry', 'DONE', 1, x'01', x'02');"
            "INSERT INTO tasks (object_id, kind, state, attempt, lease_owner, lease_expires_ms, input) VALUES "
            "  (1, 'segment-view', 'LEASED', 1, 'w/1', 4102444800000, x'03');"
            "INSERT INTO tasks (object_id, kind, input) VALUES (1, 'segment-view', x'04');"
            "INSERT INTO workers (worker_id, incarnation, host, slots) VALUES ('w', 1, 'render-1', 2);");
  }
  auto store = OpenJobStore(path);
  EXPECT_EQ(OpenDatabase(path)->SchemaVersion(), LatestSchemaVersion());
  std::map<std::string, int64_t> by_state;
  for (const auto& [state, n] : store->CountTasksByState()) by_state[state] = n;
  EXPECT_EQ(by_state, (std::map<std::string, int64_t>{{"DONE", 1}, {"LEASED", 1}, {"PENDING", 1}}));
  const std::optional<ObjectInfo> object = store->Object(1);
  ASSERT_TRUE(object);
  EXPECT_EQ(object->name, "shoe-1");
  EXPECT_EQ(object->batch, "evening");
  EXPECT_EQ(object->state, "ACTIVE");
  EXPECT_EQ(object->train_material, "") << "a schema-3 object is no training scan";
  ASSERT_EQ(object->files.size(), 1u);
  EXPECT_EQ(object->files[0].sha256, f);
  const std::vector<LeasedTask> leased = store->LeasedTasks();
  ASSERT_EQ(leased.size(), 1u);
  EXPECT_EQ(leased[0].owner, "w/1");
  // The pending one runs and completes on the new schema, with its timings.
  std::optional<ClaimedTask> t = store->ClaimTask("w/2", 1000, 60000, {"segment-view"});
  ASSERT_TRUE(t);
  EXPECT_EQ(t->input, "\x04");
  EXPECT_TRUE(store->CompleteTask(t->id, t->attempt, "out", 0));
  EXPECT_EQ(store->CountObjectTasks(1, "segment-view", false), 2);
  EXPECT_EQ(store->CountObjectTasks(1, "segment-view", true), 1) << "the leased one is not DONE";
}

// Schema 6 splits the claim's index: PENDING tasks without a not-before
// time (tasks_ready) and those with one (tasks_backoff), so that a claim
// never reads the tasks still waiting. A database of schema 5 with tasks of
// every kind of wait is migrated on open, and the claims come in the same
// order as before: by priority, then by id, of the tasks whose time has come.
TEST(JobStore, MigratesTheClaimIndexesFromSchemaFiveAndClaimsInTheSameOrder) {
  TempDir dir;
  const std::string path = dir.path() + "/v5.db";
  {
    internal::Connection v5(path, 5);
    ASSERT_EQ(v5.SchemaVersion(), 5);
    v5.Exec("INSERT INTO tasks (id, kind, priority, not_before_ms, input) VALUES "
            "  (1, 'noop', 0, 500, x'01'),"      // its backoff ended at 500
            "  (2, 'noop', 0, 0, x'02'),"        // fresh
            "  (3, 'noop', 2, 5000, x'03'),"     // waits until 5000, the highest priority
            "  (4, 'noop', 1, 0, x'04'),"        // fresh
            "  (5, 'geometry', 1, 900, x'05'),"  // its backoff ended at 900
            "  (6, 'noop', 3, 0, x'06');"        // fresh, but DONE below
            "UPDATE tasks SET state = 'DONE' WHERE id = 6;");
  }
  auto store = OpenJobStore(path);
  EXPECT_EQ(OpenDatabase(path)->SchemaVersion(), LatestSchemaVersion());
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db, "SELECT group_concat(name, ' ') FROM (SELECT name FROM sqlite_master WHERE tbl_name = 'tasks' "
                     "AND name IN ('tasks_ready', 'tasks_backoff') ORDER BY name)", -1, &s, nullptr);
  ASSERT_EQ(sqlite3_step(s), SQLITE_ROW);
  EXPECT_STREQ(reinterpret_cast<const char*>(sqlite3_column_text(s, 0)), "tasks_backoff tasks_ready");
  sqlite3_finalize(s);
  sqlite3_close(db);

  auto claim = [&](int64_t now, std::vector<std::string> kinds) -> int64_t {
    std::optional<ClaimedTask> t = store->ClaimTask("w/1", now, 60000, kinds);
    return t ? t->id : 0;
  };
  EXPECT_EQ(claim(1000, {"geometry"}), 5) << "a kind whose only task's backoff has ended";
  EXPECT_EQ(claim(1000, {"geometry"}), 0);
  EXPECT_EQ(claim(1000, {}), 4);
  EXPECT_EQ(claim(1000, {"noop"}), 1) << "priority 0: the older one, whose backoff has ended";
  EXPECT_EQ(claim(1000, {}), 2);
  EXPECT_EQ(claim(4999, {}), 0) << "task 3 waits until 5000";
  EXPECT_EQ(claim(5000, {"noop"}), 3);
  EXPECT_EQ(claim(5000, {}), 0);
  // A failed attempt waits for its backoff, then is claimed again; a retried
  // task (not-before 0 again) at once.
  const int64_t a = store->AddTask(0, "noop", "a", 0);
  ASSERT_EQ(claim(6000, {}), a);
  RetryPolicy policy;
  policy.backoff_ms = 100;
  ASSERT_EQ(store->FailTask(a, 1, "flaky", true, 6000, policy), AfterFailure::kRetry);
  EXPECT_EQ(claim(6099, {}), 0);
  EXPECT_EQ(claim(6100, {}), a);
  // A task whose backoff has ended outranks a fresh one of lower priority.
  const int64_t high = store->AddTask(0, "noop", "high", 4);
  ASSERT_EQ(claim(7000, {}), high);
  ASSERT_EQ(store->FailTask(high, 1, "flaky", true, 7000, policy), AfterFailure::kRetry);
  const int64_t low = store->AddTask(0, "noop", "low", 1);
  const int64_t later = store->AddTask(0, "noop", "later", 1);
  EXPECT_EQ(claim(7050, {}), low) << "high waits until 7100";
  EXPECT_EQ(claim(7100, {}), high) << "its backoff has ended: priority 4 before the fresh priority 1";
  EXPECT_EQ(claim(7100, {}), later);
}

TEST(JobStore, ClaimsByPriorityThenAgeAndCountsAttempts) {
  auto store = OpenJobStore(":memory:");
  const int64_t a = store->AddTask(0, "noop", "a", 0);
  const int64_t b = store->AddTask(0, "noop", "b", 5);
  const int64_t c = store->AddTask(0, "noop", "c", 0);
  auto t1 = store->ClaimTask("w/1", 1000, 500, {});
  auto t2 = store->ClaimTask("w/1", 1000, 500, {});
  auto t3 = store->ClaimTask("w/1", 1000, 500, {});
  ASSERT_TRUE(t1 && t2 && t3);
  EXPECT_EQ(t1->id, b);
  EXPECT_EQ(t2->id, a);
  EXPECT_EQ(t3->id, c);
  EXPECT_EQ(t1->attempt, 1);
  EXPECT_EQ(t1->input, "b");
  EXPECT_FALSE(store->ClaimTask("w/1", 1000, 500, {}));
  const auto leased = store->LeasedTasks();
  ASSERT_EQ(leased.size(), 3u);
  EXPECT_EQ(leased[0].owner, "w/1");
  EXPECT_EQ(leased[0].expires_ms, 1500);
}

TEST(JobStore, ClaimHonoursKinds) {
  auto store = OpenJobStore(":memory:");
  store->AddTask(0, "geometry", "g", 0);
  const int64_t n = store->AddTask(0, "noop", "n", 0);
  auto t = store->ClaimTask("w/1", 0, 10, {"noop"});
  ASSERT_TRUE(t);
  EXPECT_EQ(t->id, n);
  EXPECT_FALSE(store->ClaimTask("w/1", 0, 10, {"fit"}));
}

TEST(JobStore, OneResultPerTaskAndLateAttemptsIgnored) {
  auto store = OpenJobStore(":memory:");
  const RetryPolicy policy{3, 100, 1000};
  const int64_t id = store->AddTask(0, "noop", "", 0);
  auto first = store->ClaimTask("w/1", 0, 10, {});
  ASSERT_TRUE(first);
  // The lease is lost (worker presumed dead): retried after the backoff.
  EXPECT_EQ(store->FailTask(id, 1, "lease expired", true, 50, policy), AfterFailure::kRetry);
  EXPECT_FALSE(store->ClaimTask("w/2", 149, 10, {})) << "claimed before the backoff";
  auto second = store->ClaimTask("w/2", 150, 10, {});
  ASSERT_TRUE(second);
  EXPECT_EQ(second->attempt, 2);
  EXPECT_FALSE(store->CompleteTask(id, 1, "late", 0)) << "a late result of attempt 1 was accepted";
  EXPECT_EQ(store->FailTask(id, 1, "late failure", true, 0, policy), AfterFailure::kStale);
  EXPECT_TRUE(store->CompleteTask(id, 2, "out", 0));
  EXPECT_FALSE(store->CompleteTask(id, 2, "again", 0));
  const auto info = store->Task(id);
  ASSERT_TRUE(info);
  EXPECT_EQ(info->state, "DONE");
  EXPECT_EQ(info->output, "out");
}

TEST(JobStore, PoisonTaskEndsDeadAfterMaxAttemptsWithItsError) {
  auto store = OpenJobStore(":memory:");
  const RetryPolicy policy{3, 1, 4};
  const int64_t id = store->AddTask(0, "noop", "", 0);
  int64_t now = 0;
  for (int attempt = 1; attempt <= 3; ++attempt) {
    now += 100;
    auto t = store->ClaimTask("w/1", now, 10, {});
    ASSERT_TRUE(t) << "attempt " << attempt;
    EXPECT_EQ(t->attempt, attempt);
    const AfterFailure after =
        store->FailTask(id, attempt, "boom " + std::to_string(attempt), true, now, policy);
    EXPECT_EQ(after, attempt < 3 ? AfterFailure::kRetry : AfterFailure::kDead);
  }
  EXPECT_FALSE(store->ClaimTask("w/1", now + 1000, 10, {}));
  EXPECT_EQ(store->Task(id)->state, "DEAD");
  EXPECT_EQ(store->Task(id)->last_error, "boom 3");
}

// An attempt not counted (its result refused for want of room) is retried
// even past max_attempts and leaves the next attempts their full count.
TEST(JobStore, AnUncountedFailureDoesNotCountTowardsMaxAttempts) {
  auto store = OpenJobStore(":memory:");
  RetryPolicy policy{2, 1, 4};
  RetryPolicy uncounted = policy;
  uncounted.counted = false;
  const int64_t id = store->AddTask(0, "noop", "", 0);
  int64_t now = 0;
  for (int attempt = 1; attempt <= 3; ++attempt) {
    now += 100;
    ASSERT_TRUE(store->ClaimTask("w/1", now, 10, {}));
    EXPECT_EQ(store->FailTask(id, attempt, "refused", true, now, uncounted), AfterFailure::kRetry);
  }
  now += 100;
  ASSERT_TRUE(store->ClaimTask("w/1", now, 10, {}));
  EXPECT_EQ(store->FailTask(id, 4, "boom", true, now, policy), AfterFailure::kRetry);
  now += 100;
  ASSERT_TRUE(store->ClaimTask("w/1", now, 10, {}));
  EXPECT_EQ(store->FailTask(id, 5, "boom", true, now, policy), AfterFailure::kDead);
}

TEST(JobStore, NotRetryableFailureIsDeadAtOnce) {
  auto store = OpenJobStore(":memory:");
  const int64_t id = store->AddTask(0, "noop", "", 0);
  ASSERT_TRUE(store->ClaimTask("w/1", 0, 10, {}));
  EXPECT_EQ(store->FailTask(id, 1, "bad input", false, 0, RetryPolicy{}), AfterFailure::kDead);
}

TEST(JobStore, CaptureStoredOnceAndObjectStateFollowsTasks) {
  auto store = OpenJobStore(":memory:");
  const CaptureIds first = store->AddCapture(Capture(*store, "shoe", std::string(64, 'a')));
  EXPECT_FALSE(first.duplicate);
  const CaptureIds again = store->AddCapture(Capture(*store, "shoe", std::string(64, 'a')));
  EXPECT_TRUE(again.duplicate);
  EXPECT_EQ(again.capture_id, first.capture_id);
  EXPECT_EQ(again.object_id, first.object_id);

  const int64_t t = store->AddTask(first.object_id, "geometry", "", 0);
  EXPECT_EQ(*store->ObjectState(first.object_id), "ACTIVE");
  ASSERT_TRUE(store->ClaimTask("w/1", 0, 10, {}));
  EXPECT_EQ(store->FailTask(t, 1, "x", false, 0, RetryPolicy{}), AfterFailure::kDead);
  EXPECT_EQ(*store->ObjectState(first.object_id), "FAILED");
  EXPECT_EQ(store->RetryObject(first.object_id), 1);
  EXPECT_EQ(*store->ObjectState(first.object_id), "ACTIVE");
  auto claimed = store->ClaimTask("w/1", 0, 10, {});
  ASSERT_TRUE(claimed);
  EXPECT_EQ(claimed->attempt, 2) << "attempt numbers go on after a retry";
  EXPECT_FALSE(store->CompleteTask(t, 1, "late", 0)) << "a result from before the retry was taken";
  // A retry gives max_attempts more: the second attempt failing is not the end.
  EXPECT_EQ(store->FailTask(t, 2, "again", true, 0, RetryPolicy{2, 0, 0}), AfterFailure::kRetry);
  claimed = store->ClaimTask("w/1", 0, 10, {});
  ASSERT_TRUE(claimed);
  EXPECT_EQ(store->FailTask(t, 3, "and again", true, 0, RetryPolicy{2, 0, 0}), AfterFailure::kDead);
  EXPECT_EQ(store->RetryObject(first.object_id), 1);
  claimed = store->ClaimTask("w/1", 0, 10, {});
  ASSERT_TRUE(claimed);
  EXPECT_TRUE(store->CompleteTask(t, 4, "", 0));
  EXPECT_EQ(*store->ObjectState(first.object_id), "DONE");
  EXPECT_FALSE(store->ObjectState(12345));
  EXPECT_FALSE(store->CancelObject(12345));
}

TEST(JobStore, CancelStopsAnObjectsTasks) {
  auto store = OpenJobStore(":memory:");
  const CaptureIds ids = store->AddCapture(Capture(*store, "bag", std::string(64, 'c')));
  const int64_t a = store->AddTask(ids.object_id, "noop", "", 0);
  store->AddTask(ids.object_id, "noop", "", 0);
  ASSERT_TRUE(store->ClaimTask("w/1", 0, 10, {}));
  EXPECT_EQ(store->CancelObject(ids.object_id), 2);
  EXPECT_EQ(*store->ObjectState(ids.object_id), "CANCELLED");
  EXPECT_FALSE(store->ClaimTask("w/1", 0, 10, {}));
  EXPECT_FALSE(store->CompleteTask(a, 1, "", 0)) << "a cancelled task took a result";
}

// A retry with nothing to retry changes nothing: a DONE object keeps its
// state and its done time.
TEST(JobStore, RetryOfADoneObjectLeavesItAsItWas) {
  TempDir dir;
  const std::string path = dir.path() + "/r.db";
  auto store = OpenJobStore(path);
  const CaptureIds ids = store->AddCapture(Capture(*store, "cup", std::string(64, 'd')));
  const int64_t t = store->AddTask(ids.object_id, "noop", "", 0);
  const std::optional<ClaimedTask> claimed = store->ClaimTask("w/1", 0, 10000, {});
  ASSERT_TRUE(claimed && claimed->id == t);
  ASSERT_TRUE(store->CompleteTask(t, claimed->attempt, "out", 5));
  ASSERT_EQ(*store->ObjectState(ids.object_id), "DONE");
  const std::string done_at = testing::QueryText(path, "SELECT updated_at FROM objects WHERE id = 1");
  ASSERT_FALSE(done_at.empty());
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  EXPECT_EQ(store->RetryObject(ids.object_id), 0);
  EXPECT_EQ(*store->ObjectState(ids.object_id), "DONE");
  EXPECT_EQ(testing::QueryText(path, "SELECT updated_at FROM objects WHERE id = 1"), done_at);
}

// Retry of one task, of every DEAD task (of a batch), cancel of a batch.
TEST(JobStore, RetryTaskDeadTasksAndCancelBatch) {
  auto store = OpenJobStore(":memory:");
  NewCapture morning = Capture(*store, "boot", std::string(64, 'c'));
  morning.batch = "morning";
  const int64_t boot = store->AddCapture(morning).object_id;
  const int64_t lamp = store->AddCapture(Capture(*store, "lamp", std::string(64, 'd'))).object_id;
  const int64_t vase = store->AddCapture(Capture(*store, "vase", std::string(64, 'e'))).object_id;
  const int64_t dead_boot = store->AddTask(boot, "geometry", "", 0);
  const int64_t dead_none = store->AddTask(0, "noop", "", 0);
  const int64_t done = store->AddTask(lamp, "geometry", "", 0);
  const int64_t pending = store->AddTask(vase, "geometry", "", 0);
  for (int64_t id : {dead_boot, dead_none, done}) {
    auto t = store->ClaimTask("w/1", 0, 1000, {});
    ASSERT_TRUE(t && t->id == id);
    if (id == done) {
      ASSERT_TRUE(store->CompleteTask(id, t->attempt, "out", 0));
    } else {
      ASSERT_EQ(store->FailTask(id, t->attempt, "poison", false, 0, {}), AfterFailure::kDead);
    }
  }
  EXPECT_EQ(store->RetryTask(done).value().was, "DONE");
  EXPECT_EQ(store->Task(done)->state, "DONE") << "a DONE task is never retried";
  EXPECT_EQ(store->RetryTask(pending).value().was, "PENDING");
  EXPECT_FALSE(store->RetryTask(999));

  EXPECT_FALSE(store->RetryDeadTasks("nosuch"));
  const auto in_morning = store->RetryDeadTasks("morning");
  ASSERT_TRUE(in_morning);
  EXPECT_EQ(in_morning->tasks, 1);
  EXPECT_EQ(in_morning->objects, 1);
  EXPECT_EQ(store->Task(dead_boot)->state, "PENDING");
  EXPECT_EQ(store->Task(dead_none)->state, "DEAD");
  EXPECT_EQ(*store->ObjectState(boot), "ACTIVE");
  const auto all = store->RetryDeadTasks("");
  ASSERT_TRUE(all);
  EXPECT_EQ(all->tasks, 1);
  EXPECT_EQ(all->objects, 0) << "a task of no object";
  auto again = store->ClaimTask("w/1", 0, 1000, {"noop"});
  ASSERT_TRUE(again && again->id == dead_none);
  EXPECT_EQ(again->attempt, 2);
  ASSERT_EQ(store->FailTask(dead_none, 2, "poison", true, 0, {}), AfterFailure::kRetry)
      << "fresh attempts: 1 of 3 since the retry";
  EXPECT_EQ(store->RetryTask(dead_none).value().was, "PENDING");

  EXPECT_FALSE(store->CancelBatch("nosuch"));
  const auto cancelled = store->CancelBatch("evening");
  ASSERT_TRUE(cancelled);
  EXPECT_EQ(cancelled->objects, 1) << "only vase is ACTIVE; lamp is DONE";
  EXPECT_EQ(cancelled->tasks, 1);
  EXPECT_EQ(*store->ObjectState(vase), "CANCELLED");
  EXPECT_EQ(*store->ObjectState(lamp), "DONE");
  EXPECT_EQ(*store->ObjectState(boot), "ACTIVE");
  EXPECT_EQ(store->RetryTask(pending).value().was, "CANCELLED");
  EXPECT_EQ(store->Task(pending)->state, "PENDING");
}

TEST(JobStore, CaptureNeedsStoredBlobs) {
  auto store = OpenJobStore(":memory:");
  NewCapture c;
  c.batch = "b";
  c.object = "o";
  c.manifest_sha256 = std::string(64, 'd');
  EXPECT_THROW(store->AddCapture(c), StorageError);
}

TEST(JobStore, GroupCommitIsAllOrNothingAndDurable) {
  TempDir dir;
  const std::string path = dir.path() + "/g.db";
  {
    auto store = OpenJobStore(path);
    store->Begin();
    for (int i = 0; i < 100; ++i) store->AddTask(0, "noop", std::to_string(i), 0);
    store->Rollback();
    store->Begin();
    for (int i = 0; i < 10; ++i) store->AddTask(0, "noop", std::to_string(i), 0);
    ASSERT_TRUE(store->ClaimTask("w/1", 0, 1000, {}));
    store->Commit();
  }
  auto store = OpenJobStore(path);
  const auto counts = store->CountTasksByState();
  ASSERT_EQ(counts.size(), 2u);
  EXPECT_EQ(counts[0], (std::pair<std::string, int64_t>{"LEASED", 1}));
  EXPECT_EQ(counts[1], (std::pair<std::string, int64_t>{"PENDING", 9}));
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db, "PRAGMA integrity_check", -1, &s, nullptr);
  ASSERT_EQ(sqlite3_step(s), SQLITE_ROW);
  EXPECT_STREQ(reinterpret_cast<const char*>(sqlite3_column_text(s, 0)), "ok");
  sqlite3_finalize(s);
  sqlite3_close(db);
}

// (state, count) by a full GROUP BY on another connection: what
// CountTasksByState must agree with (it keeps counts instead of scanning).
std::vector<std::pair<std::string, int64_t>> CountByScan(const std::string& path) {
  sqlite3* db = nullptr;
  std::vector<std::pair<std::string, int64_t>> out;
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) return out;
  sqlite3_stmt* s = nullptr;
  sqlite3_prepare_v2(db, "SELECT state, count(*) FROM tasks GROUP BY state ORDER BY state", -1, &s,
                     nullptr);
  while (sqlite3_step(s) == SQLITE_ROW) {
    out.emplace_back(reinterpret_cast<const char*>(sqlite3_column_text(s, 0)),
                     sqlite3_column_int64(s, 1));
  }
  sqlite3_finalize(s);
  sqlite3_close(db);
  return out;
}

// task_counts (per batch, kind and state; the dashboard's) against the
// same counts by a full scan, both as text rows.
std::pair<std::string, std::string> PerBatchCounts(const std::string& path) {
  sqlite3* db = nullptr;
  std::pair<std::string, std::string> out;
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) return out;
  const auto rows = [&](const char* sql) {
    std::string text;
    sqlite3_stmt* s = nullptr;
    sqlite3_prepare_v2(db, sql, -1, &s, nullptr);
    while (sqlite3_step(s) == SQLITE_ROW) {
      for (int i = 0; i < 4; ++i) text += std::string(reinterpret_cast<const char*>(sqlite3_column_text(s, i))) + " ";
      text += "\n";
    }
    sqlite3_finalize(s);
    return text;
  };
  out.first = rows("SELECT batch_id, kind, state, n FROM task_counts WHERE n > 0 ORDER BY 1, 2, 3");
  out.second = rows(
      "SELECT coalesce(o.batch_id, 0), t.kind, t.state, count(*) FROM tasks t LEFT JOIN objects o "
      "ON o.id = t.object_id GROUP BY 1, 2, 3 ORDER BY 1, 2, 3");
  sqlite3_close(db);
  return out;
}

TEST(JobStore, TaskCountsStayInStepWithTheTableThroughRandomTransitions) {
  TempDir dir;
  const std::string path = dir.path() + "/c.db";
  std::mt19937 rng(7);
  const RetryPolicy policy{2, 0, 0};
  std::vector<int64_t> objects;
  for (int round = 0; round < 3; ++round) {  // reopened: counts initialised from the table
    auto store = OpenJobStore(path);
    // Counted at the first call (below, after changes since the open), in a
    // savepoint or turn that may be rolled back.
    if (round == 0) {
      ASSERT_TRUE(store->CountTasksByState().empty());
    }
    for (int turn = 0; turn < 60; ++turn) {
      const size_t objects_before = objects.size();
      store->Begin();
      for (int op = 0; op < 8; ++op) {
        const bool undo = rng() % 10 == 0;  // a request that failed: its savepoint rolled back
        store->Savepoint();
        if (rng() % 4 == 0) store->CountTasksByState();
        switch (rng() % 7) {
          case 0: {
            const std::string sha = Sha256Hex(std::to_string(round * 10000 + turn * 100 + op));
            NewCapture c = Capture(*store, "o", sha);
            if (rng() % 2) c.batch = "rush";  // task_counts per batch
            const int64_t object = store->AddCapture(c).object_id;
            if (!undo) objects.push_back(object);
            [[fallthrough]];
          }
          case 1:
            store->AddTask(objects.empty() || rng() % 2 ? 0 : objects[rng() % objects.size()],
                           "noop", "", 0);
            break;
          case 2:
          case 3: {
            const auto t = store->ClaimTask("w/1", 0, 1000, {});
            if (t && rng() % 2) store->CompleteTask(t->id, t->attempt, "out", 0);
            break;
          }
          case 4: {
            const auto leased = store->LeasedTasks();
            if (!leased.empty()) {
              const LeasedTask& t = leased[rng() % leased.size()];
              store->FailTask(t.id, t.attempt, "boom", rng() % 3 != 0, 0, policy);
            }
            break;
          }
          case 5:
            if (!objects.empty()) store->CancelObject(objects[rng() % objects.size()]);
            break;
          case 6:
            if (!objects.empty()) store->RetryObject(objects[rng() % objects.size()]);
            break;
        }
        if (undo) {
          store->RollbackToSavepoint();
        } else {
          store->ReleaseSavepoint();
        }
      }
      if (rng() % 8 == 0) {
        store->Rollback();  // a turn the database failed
        objects.resize(objects_before);
      } else {
        store->Commit();
      }
      ASSERT_EQ(store->CountTasksByState(), CountByScan(path))
          << "round " << round << " turn " << turn;
      const auto [kept, scanned] = PerBatchCounts(path);
      ASSERT_EQ(kept, scanned) << "round " << round << " turn " << turn;
    }
  }
  EXPECT_GT(CountByScan(path).size(), 3u) << "the mix reached too few states to mean much";
}

TEST(BlobStore, PutIsContentAddressedAndIdempotent) {
  TempDir dir;
  BlobStore blobs(dir.path() + "/data");
  const std::string sha = blobs.Put("hello");
  EXPECT_EQ(sha, Sha256Hex("hello"));
  EXPECT_EQ(blobs.Put("hello"), sha);
  EXPECT_EQ(blobs.Read(sha), "hello");
  EXPECT_EQ(blobs.ReadRange(sha, 1, 3), "ell");
  EXPECT_EQ(blobs.ReadRange(sha, 3, 100), "lo");
  EXPECT_EQ(*blobs.StoredSize(sha), 5u);
  EXPECT_FALSE(blobs.StoredSize(Sha256Hex("other")));
  EXPECT_THROW(blobs.PathOf("../etc/passwd"), BlobError);
  EXPECT_EQ(Sha256OfFile(blobs.PathOf(sha)), sha);
}

TEST(BlobStore, ChunkedUploadResumesAndVerifies) {
  TempDir dir;
  std::string bytes;
  for (int i = 0; i < 10000; ++i) bytes += static_cast<char>(i * 7);
  const std::string sha = Sha256Hex(bytes);
  {
    BlobStore blobs(dir.path());
    EXPECT_EQ(blobs.Received(sha), 0u);
    EXPECT_TRUE(blobs.Append(sha, bytes.size(), 0, bytes.substr(0, 4000)));
    EXPECT_FALSE(blobs.Append(sha, bytes.size(), 1000, bytes.substr(1000, 10)))
        << "an out-of-place chunk";
    EXPECT_FALSE(blobs.Append(sha, 4005, 4000, bytes.substr(4000, 10))) << "beyond the size";
  }
  BlobStore reopened(dir.path());  // a restart: the .part is where it was
  EXPECT_EQ(reopened.Received(sha), 4000u);
  EXPECT_TRUE(reopened.Append(sha, bytes.size(), 4000, bytes.substr(4000)));
  EXPECT_TRUE(reopened.Finish(sha, bytes.size()));
  EXPECT_EQ(reopened.Read(sha), bytes);
  EXPECT_EQ(reopened.Received(sha), 0u);

  const std::string wrong = Sha256Hex("not these bytes");
  EXPECT_TRUE(reopened.Append(wrong, 5, 0, "abcde"));
  EXPECT_FALSE(reopened.Finish(wrong, 5));
  EXPECT_FALSE(reopened.StoredSize(wrong));
  EXPECT_EQ(reopened.Received(wrong), 0u) << "a bad upload must start again";
}

TEST(BlobStore, ChunksOfAnUploadInProgressCostOneWriteEach) {
  TempDir dir;
  std::string bytes;
  for (int i = 0; i < 100 * 100; ++i) bytes += static_cast<char>(i * 13);
  const std::string sha = Sha256Hex(bytes);
  BlobStore blobs(dir.path());
  ASSERT_TRUE(blobs.Append(sha, bytes.size(), 0, bytes.substr(0, 100)));
  const BlobStore::IoCounts first = blobs.io_counts();
  for (uint64_t offset = 100; offset < bytes.size(); offset += 100) {
    EXPECT_EQ(blobs.Received(sha), offset);
    ASSERT_TRUE(blobs.Append(sha, bytes.size(), offset, bytes.substr(offset, 100)));
  }
  EXPECT_EQ(blobs.io_counts().opens, first.opens) << "the .part was opened again per chunk";
  EXPECT_EQ(blobs.io_counts().stats, first.stats) << "the .part's size was read again per chunk";
  EXPECT_FALSE(blobs.Append(sha, bytes.size(), 100, "x")) << "an out-of-place chunk";
  EXPECT_TRUE(blobs.Finish(sha, bytes.size()));
  EXPECT_EQ(blobs.Read(sha), bytes);
  EXPECT_EQ(blobs.Received(sha), 0u);
  // Started again after a discard (another size): from 0, not the old offset.
  const std::string other = Sha256Hex("abcdef");
  ASSERT_TRUE(blobs.Append(other, 6, 0, "abc"));
  blobs.Discard(other);
  EXPECT_EQ(blobs.Received(other), 0u);
  EXPECT_FALSE(blobs.Append(other, 6, 3, "def"));
  ASSERT_TRUE(blobs.Append(other, 6, 0, "abc"));
  ASSERT_TRUE(blobs.Append(other, 6, 3, "def"));
  EXPECT_TRUE(blobs.Finish(other, 6));
}


TEST(BlobStore, AtSyncBlobsAreVisibleAtOnceAndDurableAtTheNextSync) {
  TempDir dir;
  BlobStore blobs(dir.path());
  std::string bytes(5000, 'x');
  const std::string sha = Sha256Hex(bytes);
  ASSERT_TRUE(blobs.Append(sha, bytes.size(), 0, bytes));
  ASSERT_TRUE(blobs.Finish(sha, bytes.size(), Durability::kAtSync));
  EXPECT_EQ(blobs.Read(sha), bytes) << "stored at once, durable later";
  const std::string put = blobs.Put("manifest", Durability::kAtSync);
  EXPECT_EQ(blobs.unsynced(), 2u);
  EXPECT_TRUE(blobs.Finish(sha, bytes.size()) == false) << "no upload is open any more";
  blobs.Sync();
  EXPECT_EQ(blobs.unsynced(), 0u);
  blobs.Sync();  // nothing pending: nothing to do
  EXPECT_TRUE(blobs.Put("durable") == Sha256Hex("durable"));
  EXPECT_EQ(blobs.unsynced(), 0u) << "kNow is durable when Put returns";
  EXPECT_EQ(blobs.Read(put), "manifest");
}

TEST(BlobStore, ATornFileIsNotTrustedNorKept) {
  TempDir dir;
  BlobStore blobs(dir.path());
  const std::string sha = blobs.Put("the real bytes");
  EXPECT_TRUE(blobs.VerifyOrRemove(sha));
  // What a power loss before its Sync can leave: the name, other bytes of the same size.
  WriteAll(blobs.PathOf(sha), "the fake bytes");
  EXPECT_FALSE(blobs.VerifyOrRemove(sha));
  EXPECT_FALSE(blobs.StoredSize(sha)) << "a torn file is removed";
  EXPECT_FALSE(blobs.VerifyOrRemove(sha)) << "a missing one is not stored either";
  WriteAll(blobs.PathOf(sha), "torn");
  EXPECT_EQ(blobs.Put("the real bytes"), sha) << "Put replaces a file that differs";
  EXPECT_EQ(blobs.Read(sha), "the real bytes");
}

// A tmpfs of `options` (root only), unmounted when done.
class Tmpfs {
 public:
  Tmpfs(const std::string& dir, const std::string& options) : dir_(dir) {
    std::filesystem::create_directories(dir);
    mounted_ = ::mount("tmpfs", dir.c_str(), "tmpfs", 0, options.c_str()) == 0;
  }
  ~Tmpfs() {
    if (mounted_) ::umount2(dir_.c_str(), MNT_DETACH);
  }
  bool mounted() const { return mounted_; }

 private:
  std::string dir_;
  bool mounted_ = false;
};

size_t EntriesIn(const std::string& dir) {
  size_t n = 0;
  for ([[maybe_unused]] const auto& e : std::filesystem::directory_iterator(dir)) ++n;
  return n;
}

// No room for the bytes (write's ENOSPC) or for a new file or directory
// (mkdir's or open's ENOSPC: no inodes left) is BlobStoreFull, and a Put
// that fails leaves no temporary file in incoming/.
TEST(BlobStore, AFullFilesystemIsBlobStoreFullAndLeavesNoTemporaryFile) {
  TempDir dir;
  {
    Tmpfs fs(dir.path() + "/bytes", "size=1m");
    if (!fs.mounted()) GTEST_SKIP() << "cannot mount a tmpfs (needs root)";
    BlobStore blobs(dir.path() + "/bytes/data");
    ASSERT_EQ(blobs.Put("small"), Sha256Hex("small"));
    {
      std::FILE* filler = std::fopen((dir.path() + "/bytes/filler").c_str(), "wb");
      ASSERT_TRUE(filler);
      const std::string block(4096, 'f');
      while (std::fwrite(block.data(), 1, block.size(), filler) == block.size() &&
             std::fflush(filler) == 0) {
      }
      std::fclose(filler);
    }
    EXPECT_THROW(blobs.Put(std::string(300000, 'x')), BlobStoreFull);
    EXPECT_EQ(EntriesIn(dir.path() + "/bytes/data/incoming"), 0u) << "the temporary file was left";
    std::filesystem::remove(dir.path() + "/bytes/filler");
    EXPECT_EQ(blobs.Put(std::string(300000, 'x')), Sha256Hex(std::string(300000, 'x')));
  }
  {
    Tmpfs fs(dir.path() + "/inodes", "size=4m,nr_inodes=64");
    if (!fs.mounted()) GTEST_SKIP() << "cannot mount a tmpfs (needs root)";
    BlobStore blobs(dir.path() + "/inodes/data");
    std::vector<std::string> fillers;
    for (int i = 0; i < 1000; ++i) {
      const std::string path = dir.path() + "/inodes/f" + std::to_string(i);
      std::FILE* f = std::fopen(path.c_str(), "wb");
      if (!f) break;
      std::fclose(f);
      fillers.push_back(path);
    }
    ASSERT_LT(fillers.size(), 1000u) << "the inodes never ran out";
    EXPECT_THROW(blobs.Put("needs a new directory"), BlobStoreFull);
    EXPECT_EQ(EntriesIn(dir.path() + "/inodes/data/incoming"), 0u);
    for (const std::string& f : fillers) std::filesystem::remove(f);
    EXPECT_EQ(blobs.Read(blobs.Put("needs a new directory")), "needs a new directory");
  }
}

}  // namespace
}  // namespace matscan::storage
