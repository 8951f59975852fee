#pragma once
// A coordinator's database at catalogue scale, for the job-system
// benchmarks (status_benchmark.cc, scale_benchmark.cc): the schema by
// storage::OpenJobStore, the rows by bulk SQL in one transaction
// (synchronous OFF while generating), no ANALYZE (the coordinator never runs
// it, so the plans are those without statistics).
//
// `batches` batches of objects, `tasks_per_object` tasks each (with 10: the
// geometry, 8 segment-view and the material-map tasks; with more, a
// segment-cloud and fit-region tasks before the material-map, as the planner
// makes them), 3 to 7 regions with a material per DONE object (a quarter of
// the objects with leather). Batches 1..batches-1 ended last nights (DONE, 1%
// FAILED, 0.5% cancelled); the last batch ("bench-live") is tonight's: 30%
// DONE over the last 30 minutes, 20 running (half their tasks DONE), the rest
// uploaded. Its not-yet-run tasks are PENDING but wait (priority -1, not
// before tomorrow), so a worker runs only what a benchmark submits.

#include <sqlite3.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "storage/job_store.h"

namespace matscan::bench {

inline int64_t WallMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

inline void Exec(sqlite3* db, const std::string& sql) {
  char* error = nullptr;
  if (sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &error) != SQLITE_OK) {
    const std::string e = error ? error : "?";
    sqlite3_free(error);
    throw std::runtime_error(e + " in " + sql.substr(0, 80));
  }
}

struct Stmt {
  Stmt(sqlite3* db, const char* sql) {
    if (sqlite3_prepare_v2(db, sql, -1, &s, nullptr) != SQLITE_OK) throw std::runtime_error(sqlite3_errmsg(db));
  }
  ~Stmt() { sqlite3_finalize(s); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;
  void Run() {
    if (sqlite3_step(s) != SQLITE_DONE) throw std::runtime_error(sqlite3_errmsg(sqlite3_db_handle(s)));
    sqlite3_reset(s);
  }
  sqlite3_stmt* s = nullptr;
};

// The materials of a catalogue object by its type: two of eight types have
// leather (shoes and bags), so about a quarter of the objects do.
inline const std::vector<std::vector<const char*>>& CatalogueTypes() {
  static const std::vector<std::vector<const char*>> types = {
      {"leather", "cotton", "unknown"},  // shoe
      {"ceramic", "metal", "wood"},      // mug
      {"wood", "metal", "unknown"},      // toy
      {"leather", "metal", "cotton"},    // bag
      {"wool", "cotton", "velvet"},      // cushion
      {"glass", "metal", "unknown"},     // lamp
      {"ceramic", "wood", "unknown"},    // bowl
      {"polyester", "cotton", "wool"},   // jacket
  };
  return types;
}

// Task k of an object's `count` (count >= 10).
inline const char* CatalogueTaskKind(int k, int count) {
  if (k == 0) return "geometry";
  if (k <= 8) return "segment-view";
  if (k == count - 1) return "material-map";
  if (k == 9) return "segment-cloud";
  return "fit-region";
}

struct CatalogueShape {
  int objects = 100000;
  int tasks_per_object = 10;  // >= 10
  int batches = 10;
};

struct Generated {
  int64_t objects = 0, tasks = 0, regions = 0, leather_objects = 0;
};

inline Generated GenerateCatalogue(const std::string& path, const CatalogueShape& shape) {
  if (shape.tasks_per_object < 10) throw std::invalid_argument("tasks_per_object must be >= 10");
  if (shape.batches < 1 || shape.objects < shape.batches) throw std::invalid_argument("objects must be >= batches >= 1");
  const int tasks_per_object = shape.tasks_per_object, batches = shape.batches;
  storage::OpenJobStore(path);  // the schema, at the latest version
  sqlite3* db = nullptr;
  sqlite3_open(path.c_str(), &db);
  sqlite3_busy_timeout(db, 5000);
  Exec(db, "PRAGMA synchronous = OFF");
  Exec(db, "BEGIN");
  std::mt19937 rng(12);
  const int64_t now = WallMs();
  Generated g;
  {
    Stmt batch(db, "INSERT INTO batches (id, name) VALUES (?1, ?2)");
    for (int b = 1; b <= batches; ++b) {
      const std::string name = b == batches ? "bench-live" : "night-" + std::to_string(b);
      sqlite3_bind_int(batch.s, 1, b);
      sqlite3_bind_text(batch.s, 2, name.c_str(), -1, SQLITE_TRANSIENT);
      batch.Run();
    }
    Stmt object(db,
                "INSERT INTO objects (id, batch_id, name, state, started_ms, finished_ms) VALUES (?1, ?2, ?3, ?4, ?5, "
                "?6)");
    Stmt task(db,
              "INSERT INTO tasks (object_id, kind, state, priority, attempt, not_before_ms, input, output, last_error, "
              "started_ms, finished_ms) VALUES (?1, ?2, ?3, ?4, ?5, ?6, zeroblob(120), ?7, ?8, ?9, ?10)");
    Stmt region(db,
                "INSERT INTO regions (object_id, region, points, observations, fitted, material, status, confidence, "
                "distance, nearest, fit_ms) VALUES (?1, ?2, ?3, ?4, 1, ?5, ?6, ?7, ?8, ?5, 300)");
    const int per_batch = shape.objects / batches;
    for (int64_t id = 1; id <= shape.objects; ++id) {
      const int b = std::min<int>(batches, static_cast<int>((id - 1) / per_batch) + 1);
      const int64_t index_in_batch = (id - 1) % per_batch;
      const bool live = b == batches;
      std::string state = "DONE";
      int64_t start = 0, end = 0;
      int done_tasks = tasks_per_object;
      if (!live) {
        start = now - (batches - b) * 86400000LL - (per_batch - index_in_batch) * 3000;
        end = start + 20000;
        const int r = static_cast<int>(rng() % 1000);
        if (r < 10) state = "FAILED";
        if (r >= 10 && r < 15) state = "CANCELLED";
      } else if (index_in_batch < per_batch * 3 / 10) {
        end = now - 30 * 60000 + 30 * 60000 * index_in_batch / std::max(1, per_batch * 3 / 10);
        start = end - 20000;
      } else if (index_in_batch < per_batch * 3 / 10 + 20) {
        state = "ACTIVE";
        start = now - 60000;
        done_tasks = tasks_per_object / 2;
      } else {
        state = "ACTIVE";
        done_tasks = 0;
      }
      sqlite3_bind_int64(object.s, 1, id);
      sqlite3_bind_int(object.s, 2, b);
      const std::string name = "object-" + std::to_string(id);
      sqlite3_bind_text(object.s, 3, name.c_str(), -1, SQLITE_TRANSIENT);
      sqlite3_bind_text(object.s, 4, state.c_str(), -1, SQLITE_TRANSIENT);
      if (start) {
        sqlite3_bind_int64(object.s, 5, start);
      } else {
        sqlite3_bind_null(object.s, 5);
      }
      if (state == "DONE" || state == "FAILED") {
        sqlite3_bind_int64(object.s, 6, end);
      } else {
        sqlite3_bind_null(object.s, 6);
      }
      object.Run();
      ++g.objects;
      for (int k = 0; k < tasks_per_object; ++k) {
        std::string ts = k < done_tasks ? "DONE" : "PENDING";
        if (state == "FAILED" && k == tasks_per_object - 1) ts = "DEAD";
        if (state == "CANCELLED" && k >= tasks_per_object / 2) ts = "CANCELLED";
        const bool ran = ts == "DONE" || ts == "DEAD";
        sqlite3_bind_int64(task.s, 1, id);
        sqlite3_bind_text(task.s, 2, CatalogueTaskKind(k, tasks_per_object), -1, SQLITE_STATIC);
        sqlite3_bind_text(task.s, 3, ts.c_str(), -1, SQLITE_TRANSIENT);
        sqlite3_bind_int(task.s, 4, ts == "PENDING" ? -1 : 0);
        sqlite3_bind_int(task.s, 5, ran ? (ts == "DEAD" ? 3 : 1) : 0);
        sqlite3_bind_int64(task.s, 6, ts == "PENDING" ? now + 86400000LL : 0);
        if (ts == "DONE") {
          sqlite3_bind_zeroblob(task.s, 7, 80);
        } else {
          sqlite3_bind_null(task.s, 7);
        }
        sqlite3_bind_text(task.s, 8, ts == "DEAD" ? "fit failed: no convergence after 3 starts" : "", -1,
                          SQLITE_STATIC);
        const int64_t t_end = start + (end > start ? (end - start) * (k + 1) / tasks_per_object : 0);
        if (ran) {
          sqlite3_bind_int64(task.s, 9, t_end - 1500);
          sqlite3_bind_int64(task.s, 10, t_end);
        } else {
          sqlite3_bind_null(task.s, 9);
          sqlite3_bind_null(task.s, 10);
        }
        task.Run();
        ++g.tasks;
      }
      if (state == "DONE") {
        const auto& materials = CatalogueTypes()[static_cast<size_t>(id) % CatalogueTypes().size()];
        const int n = 3 + static_cast<int>(rng() % 5);  // 3..7 regions, ~5
        bool leather = false;
        for (int r = 1; r <= n; ++r) {
          const char* m = materials[rng() % materials.size()];
          leather |= std::string(m) == "leather";
          const bool unknown = std::string(m) == "unknown";
          sqlite3_bind_int64(region.s, 1, id);
          sqlite3_bind_int(region.s, 2, r);
          sqlite3_bind_int(region.s, 3, 20000 / r);
          sqlite3_bind_int(region.s, 4, 100000 / r);
          sqlite3_bind_text(region.s, 5, m, -1, SQLITE_STATIC);
          sqlite3_bind_text(region.s, 6, unknown ? "unknown" : "known", -1, SQLITE_STATIC);
          sqlite3_bind_double(region.s, 7, 0.5 + 0.5 * (rng() % 100) / 100.0);
          sqlite3_bind_double(region.s, 8, 0.01 * (rng() % 30));
          region.Run();
          ++g.regions;
        }
        g.leather_objects += leather;
      }
    }
  }  // the statements are finalized before the commit and the close
  Exec(db, "COMMIT");
  sqlite3_close(db);
  return g;
}

}  // namespace matscan::bench
