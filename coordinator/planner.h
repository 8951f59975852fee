#pragma once
// The task graph of one object (proto/PROTOCOL.md "Task graph"): geometry ->
// segment-view (one per view) -> segment-cloud -> fit-region (one per region
// the size rule lets be fitted) -> material-map, whose result the coordinator
// stores as the object's results; a training scan ends with one fit-region
// whose sample goes into the training set. Each stage is added when the one
// before it is DONE, in the same transaction as that result, so a restart
// never finds a stage half planned. It reads and composes task messages and
// stores rows: no image maths, no sockets.

#include <cstdint>
#include <functional>
#include <stdexcept>
#include <string>

#include "jobs.pb.h"

namespace matscan::storage {
class JobStore;
class BlobStore;
}  // namespace matscan::storage

namespace matscan::coordinator {

// A task's output does not make sense (it does not parse, names no blob, or
// does not fit the rest of the graph): the task failed, not the coordinator.
class PlanError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// An output names a blob the coordinator does not hold (e.g. one that was
// lost in a crash before it was durable): not the task's fault; it runs again.
class BlobMissing : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// True when the coordinator holds the blob, which is then durable and
// recorded in the open transaction (the coordinator's MakeBlobDurable).
using BlobCheck = std::function<bool(const std::string& sha256)>;

// The defaults of `matscan analyze`.
AnalysisSettings DefaultAnalysisSettings();

class Planner {
 public:
  // `held` says whether a blob an output names is held (and makes it durable).
  Planner(storage::JobStore& store, storage::BlobStore& blobs, AnalysisSettings settings, BlobCheck held)
      : store_(store), blobs_(blobs), settings_(std::move(settings)), held_(std::move(held)) {}

  // The first task of an acknowledged capture: its geometry. Returns its id.
  int64_t PlanCapture(int64_t object_id, int64_t capture_id, const std::string& manifest_sha256,
                      const google::protobuf::RepeatedPtrField<CaptureFile>& files, int priority);

  // After task `task_id` (of `kind`, of object `object_id`) was accepted as
  // DONE with `output`: adds what follows; returns the number of tasks added.
  // Throws PlanError for a bad output, BlobMissing when it names a blob the
  // coordinator lacks, StorageError when the database fails.
  // `input` is the task's own input, which its output is checked against.
  int After(int64_t object_id, int64_t task_id, const std::string& kind, const std::string& input,
            const std::string& output);

 private:
  int AfterGeometry(int64_t object_id, const std::string& output);
  int AfterSegmentView(int64_t object_id);
  int AfterSegmentCloud(int64_t object_id, const std::string& output);
  int AfterFitRegion(int64_t object_id, const std::string& output);
  // Once every region is analysed: the material-map task. `training_sha` is
  // the training set's snapshot when no fit-region task names one.
  int PlanMaterialMap(int64_t object_id, const std::string& training_sha);
  int AfterMaterialMap(int64_t object_id, const std::string& output);
  // A blob the coordinator stores itself (the training set's snapshot).
  std::string PutBlob(const std::string& bytes);
  // Throws PlanError when `sha256` is no SHA-256, BlobMissing when the
  // coordinator does not hold it; `what` names the output and its field.
  void RequireBlob(const std::string& sha256, const std::string& what);

  storage::JobStore& store_;
  storage::BlobStore& blobs_;
  AnalysisSettings settings_;
  BlobCheck held_;
};

}  // namespace matscan::coordinator
