#pragma once
// Reading the job system's results (SCHEMA.md, version 4) for the operator
// CLI: a read-only connection (SQLITE_OPEN_READONLY, WAL: it never blocks the
// coordinator writing, and works while the coordinator is down). Failures
// throw StorageError with one line.

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "analysis.pb.h"
#include "storage/job_store.h"

namespace matscan::storage {

struct StoredObject {
  int64_t id = 0;
  std::string name, batch, state;
  int priority = 0;
  std::string train_material;  // a training scan when non-empty
  std::string created_at, updated_at;
  bool has_result = false;     // the analysis is stored (the rest below)
  int64_t points = 0;
  int regions = 0, segments_before_hac = 0, segments_after_hac = 0;
  std::string method, dataset_sha256, map_sha256, ply_sha256;
  std::vector<std::string> pictures;  // per view
};

// Which objects `ResultsReader::Objects` lists; every field set narrows it.
struct ObjectFilter {
  std::string batch;     // the batch's name ("" any)
  std::string state;     // ACTIVE, DONE, FAILED or CANCELLED ("" any)
  std::string material;  // objects with a region answered this material ("" any)
  double min_share = 0;  // with material: its share of the object's points is >= this
  int64_t limit = 0;     // the first this many by id (0 = every one)
  // Throws StorageError naming the field: a state that is not one of the
  // four, min_share outside 0..1 or set without a material.
  void Check() const;
};

// One line of `matscan objects`.
struct ObjectSummary {
  int64_t id = 0;
  std::string name, batch, state;
  bool has_result = false;  // the material map is stored (points .. main_share)
  int64_t points = 0;
  int regions = 0;
  std::string main_material;  // the material of most points ("unknown" too)
  double main_share = 0;
  double material_share = 0;  // the filter's material's share (with a material filter)
  std::string done_at;        // when it became DONE ("" unless DONE)
};

// One line of `matscan batch list`.
struct BatchSummary {
  int64_t id = 0;
  std::string name, created_at;
  int64_t objects = 0, active = 0, done = 0, failed = 0, cancelled = 0;
  std::string done_at;  // when its last object ended ("" while one is ACTIVE, or it has none)
};

// A map region as it is stored: `material` is the answer (the material, or
// "unknown"), `nearest` the nearest material compared in any case.
RegionRow RegionRowOf(const MapRegion& region);

class ResultsReader {
 public:
  // Throws StorageError when `path` does not exist (it is never created) or
  // is not a matscan database of version 4 or later.
  explicit ResultsReader(const std::string& path);
  ~ResultsReader();
  ResultsReader(const ResultsReader&) = delete;
  ResultsReader& operator=(const ResultsReader&) = delete;

  // An object by id (all digits) or by name (the newest of that name).
  std::optional<StoredObject> FindObject(const std::string& id_or_name);
  std::vector<RegionRow> Regions(int64_t object_id);

  // Per task kind of the object (view `stage_timings`): DONE tasks, the sum
  // of their run times and the stage's wall time, in graph order.
  struct StageTiming {
    std::string kind;
    int tasks = 0;
    double task_seconds = 0, wall_seconds = 0;
  };
  std::vector<StageTiming> StageTimings(int64_t object_id);

  // The objects `filter` selects, by id. Indexed: the material filter reads
  // regions_by_material, the batch filter objects_by_batch, the state filter
  // objects_by_state (the plans: ExplainObjects). Throws StorageError for a
  // filter that fails Check() and, naming it, for a batch that does not exist.
  std::vector<ObjectSummary> Objects(const ObjectFilter& filter);
  // EXPLAIN QUERY PLAN of the statement Objects runs for `filter`: one
  // line per step ("SEARCH o USING INDEX objects_by_state (state=?)").
  std::vector<std::string> ExplainObjects(const ObjectFilter& filter);
  // Every batch, by id, with its objects by state.
  std::vector<BatchSummary> Batches();
  // The objects' ids and names that begin with `prefix` (plain text, no
  // wildcards), ids first then the names (each once), at most `limit` of
  // each (0: all): for completing an OBJECT on a command line.
  std::vector<std::string> ObjectKeys(const std::string& prefix = "", int64_t limit = 0);


 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace matscan::storage
