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

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace matscan::storage
