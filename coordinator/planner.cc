#include "coordinator/planner.h"

#include <algorithm>
#include <map>
#include <vector>

#include "analysis.pb.h"
#include "signature.pb.h"
#include "storage/blob_store.h"
#include "storage/checksum.h"
#include "storage/job_store.h"
#include "storage/results.h"

namespace matscan::coordinator {
namespace {

constexpr const char* kGeometry = "geometry";
constexpr const char* kSegmentView = "segment-view";
constexpr const char* kSegmentCloud = "segment-cloud";
constexpr const char* kFitRegion = "fit-region";
constexpr const char* kMaterialMap = "material-map";

template <typename M>
M Parse(const std::string& bytes, const std::string& what) {
  M m;
  if (!m.ParseFromString(bytes)) throw PlanError(what + ": not a " + M().GetTypeName());
  return m;
}

std::vector<const storage::TaskInfo*> OfKind(const std::vector<storage::TaskInfo>& tasks, const std::string& kind) {
  std::vector<const storage::TaskInfo*> out;
  for (const storage::TaskInfo& t : tasks) {
    if (t.kind == kind) out.push_back(&t);
  }
  return out;
}

bool IsStatus(const std::string& s) { return s == "known" || s == "ambiguous" || s == "unknown"; }

// The one DONE task of a stage that has exactly one (geometry, segment-cloud).
const storage::TaskInfo& Single(const std::vector<storage::TaskInfo>& tasks, const std::string& kind) {
  const auto of_kind = OfKind(tasks, kind);
  if (of_kind.size() != 1 || of_kind[0]->state != "DONE") {
    throw PlanError("the object's " + kind + " task is not DONE");
  }
  return *of_kind[0];
}

}  // namespace

AnalysisSettings DefaultAnalysisSettings() {
  AnalysisSettings s;
  s.set_method(1);
  s.set_min_region_points(100);
  s.set_max_fit_observations(50000);
  return s;
}

std::string Planner::PutBlob(const std::string& bytes) {
  const std::string sha = blobs_.Put(bytes);
  store_.RecordBlob(sha, bytes.size());
  return sha;
}

void Planner::RequireBlob(const std::string& sha256, const std::string& what) {
  if (!storage::IsSha256Hex(sha256)) throw PlanError(what + ": '" + sha256 + "' is not a SHA-256");
  if (!held_(sha256)) {
    throw BlobMissing(what + ": names blob " + sha256 +
                      ", which the coordinator does not hold (lost before it was durable?)");
  }
}

int64_t Planner::PlanCapture(int64_t object_id, int64_t capture_id, const std::string& manifest_sha256,
                             const google::protobuf::RepeatedPtrField<CaptureFile>& files, int priority) {
  GeometryInput input;
  input.set_capture_id(static_cast<uint64_t>(capture_id));
  input.set_manifest_sha256(manifest_sha256);
  *input.mutable_files() = files;
  return store_.AddTask(object_id, kGeometry, input.SerializeAsString(), priority);
}

int Planner::After(int64_t object_id, int64_t task_id, const std::string& kind, const std::string& input,
                   const std::string& output) {
  if (object_id <= 0) return 0;  // a task of no object (noop)
  // Each output is checked against its own task's input here, so a bad one
  // fails the task that made it (and a retry runs that task again).
  const std::string what = kind + " task " + std::to_string(task_id) + "'s output";
  if (kind == kGeometry) return AfterGeometry(object_id, output);
  if (kind == kSegmentView) {
    const auto out = Parse<SegmentViewOutput>(output, what);
    const auto in = Parse<SegmentViewInput>(input, kind + " task's input");
    if (out.view() != in.view()) {
      throw PlanError(what + ": view " + std::to_string(out.view()) + ", the task's " + std::to_string(in.view()));
    }
    for (const std::string* sha : {&out.segmentation_sha256(), &out.labels_sha256(), &out.mean_sha256()}) {
      RequireBlob(*sha, what);
    }
    return AfterSegmentView(object_id);
  }
  if (kind == kSegmentCloud) return AfterSegmentCloud(object_id, output);
  if (kind == kFitRegion) {
    const auto out = Parse<FitRegionOutput>(output, what);
    const auto in = Parse<FitRegionInput>(input, kind + " task's input");
    if (out.region().id() != in.region().id() || out.region().points() != in.region().points()) {
      throw PlanError(what + ": region " + std::to_string(out.region().id()) + " of " +
                      std::to_string(out.region().points()) + " points, the task's " + std::to_string(in.region().id()) +
                      " of " + std::to_string(in.region().points()));
    }
    if (in.train() && (!out.has_sample() || !out.sample().has_signature())) {
      throw PlanError(what + ": a training scan's sample is missing");
    }
    if (!in.train() && !IsStatus(out.region().classification().status())) {
      throw PlanError(what + ": status '" + out.region().classification().status() + "' is not known, ambiguous or unknown");
    }
    return AfterFitRegion(object_id, output);
  }
  if (kind == kMaterialMap) return AfterMaterialMap(object_id, output);
  return 0;
}

int Planner::AfterGeometry(int64_t object_id, const std::string& output) {
  const auto out = Parse<GeometryOutput>(output, "geometry output");
  RequireBlob(out.dataset_sha256(), "geometry output: its Dataset");
  if (out.views() == 0 || out.views() > 4096) throw PlanError("geometry output: views must be in 1..4096");
  const std::optional<storage::ObjectInfo> object = store_.Object(object_id);
  if (!object) throw PlanError("no object " + std::to_string(object_id));
  if (store_.CountObjectTasks(object_id, kSegmentView, false) > 0) return 0;
  for (uint32_t v = 0; v < out.views(); ++v) {
    SegmentViewInput in;
    in.set_dataset_sha256(out.dataset_sha256());
    in.set_view(v);
    in.set_manifest_sha256(object->manifest_sha256);
    for (const storage::NamedBlob& f : object->files) {
      CaptureFile* file = in.add_files();
      file->set_name(f.name);
      file->set_sha256(f.sha256);
    }
    *in.mutable_settings() = settings_;
    store_.AddTask(object_id, kSegmentView, in.SerializeAsString(), object->priority);
  }
  return static_cast<int>(out.views());
}

int Planner::AfterSegmentView(int64_t object_id) {
  // Counted first: the object's tasks (with their inputs and outputs) are
  // read only when this result completes the stage.
  if (store_.CountObjectTasks(object_id, kSegmentView, true) > 0 ||
      store_.CountObjectTasks(object_id, kSegmentCloud, false) > 0) {
    return 0;
  }
  const std::vector<storage::TaskInfo> tasks = store_.ObjectTasks(object_id);
  const auto views = OfKind(tasks, kSegmentView);
  const auto geometry = Parse<GeometryOutput>(Single(tasks, kGeometry).output, "geometry output");
  std::map<uint32_t, std::string> by_view;
  for (const storage::TaskInfo* t : views) {
    const auto out = Parse<SegmentViewOutput>(t->output, "segment-view output");
    by_view[out.view()] = out.segmentation_sha256();
  }
  if (by_view.size() != geometry.views() || by_view.rbegin()->first + 1 != geometry.views()) {
    throw PlanError("segment-view outputs: " + std::to_string(by_view.size()) + " distinct views of " +
                    std::to_string(geometry.views()));
  }
  SegmentCloudInput in;
  in.set_dataset_sha256(geometry.dataset_sha256());
  for (const auto& [view, sha] : by_view) in.add_view_segmentation_sha256(sha);
  *in.mutable_settings() = settings_;
  const std::optional<storage::ObjectInfo> object = store_.Object(object_id);
  store_.AddTask(object_id, kSegmentCloud, in.SerializeAsString(), object ? object->priority : 0);
  return 1;
}

int Planner::AfterSegmentCloud(int64_t object_id, const std::string& output) {
  const auto out = Parse<SegmentCloudOutput>(output, "segment-cloud output");
  RequireBlob(out.segmentation_sha256(), "segment-cloud output: its segmentation");
  for (int r = 0; r < out.regions_size(); ++r) {
    const RegionRef& region = out.regions(r);
    if (region.id() != static_cast<uint32_t>(r + 1)) throw PlanError("segment-cloud output: regions not numbered 1..R");
    if (region.observations_sha256().empty() && !IsStatus(region.unfitted().classification().status())) {
      throw PlanError("segment-cloud output: region " + std::to_string(region.id()) + " has neither observations nor an unfitted answer");
    }
    if (!region.observations_sha256().empty()) {
      RequireBlob(region.observations_sha256(),
                  "segment-cloud output: region " + std::to_string(region.id()) + "'s observations");
    }
  }
  const std::optional<storage::ObjectInfo> object = store_.Object(object_id);
  if (!object) throw PlanError("no object " + std::to_string(object_id));
  if (store_.CountObjectTasks(object_id, kFitRegion, false) > 0) return 0;
  if (!object->train_material.empty()) {
    // A training scan: the sample is the largest region.
    if (out.regions_size() == 0) throw PlanError("segment-cloud output: no regions");
    FitRegionInput in;
    *in.mutable_region() = out.regions(0);
    *in.mutable_settings() = settings_;
    in.set_train(true);
    store_.AddTask(object_id, kFitRegion, in.SerializeAsString(), object->priority);
    return 1;
  }
  // The training set as it is now, for every region of the object alike.
  const TrainingSet training = store_.Training().LoadTrainingSet();
  const std::string training_sha = training.materials_size() > 0 ? PutBlob(training.SerializeAsString()) : "";
  int added = 0;
  for (const RegionRef& region : out.regions()) {
    if (region.observations_sha256().empty()) continue;
    FitRegionInput in;
    *in.mutable_region() = region;
    in.set_training_sha256(training_sha);
    *in.mutable_settings() = settings_;
    store_.AddTask(object_id, kFitRegion, in.SerializeAsString(), object->priority);
    ++added;
  }
  if (added == 0) return PlanMaterialMap(object_id, training_sha);  // nothing to fit: the map at once
  return added;
}

int Planner::AfterFitRegion(int64_t object_id, const std::string& output) {
  const std::optional<storage::ObjectInfo> object = store_.Object(object_id);
  if (!object) throw PlanError("no object " + std::to_string(object_id));
  if (!object->train_material.empty()) {
    const auto out = Parse<FitRegionOutput>(output, "fit-region output");  // checked in After
    storage::Database& training = store_.Training();
    if (!training.FindMaterial(object->train_material)) {
      training.AddMaterial(object->train_material, object->train_family, "training scans");
    }
    TrainingSample sample = out.sample();
    sample.set_source("scan of object " + object->name + " (capture " + object->manifest_sha256.substr(0, 12) + ")");
    training.AddSample(object->train_material, sample);
    return 0;
  }
  return PlanMaterialMap(object_id, "");
}

int Planner::PlanMaterialMap(int64_t object_id, const std::string& training_sha) {
  if (store_.CountObjectTasks(object_id, kFitRegion, true) > 0 ||
      store_.CountObjectTasks(object_id, kMaterialMap, false) > 0) {
    return 0;
  }
  const std::optional<storage::ObjectInfo> object = store_.Object(object_id);
  const std::vector<storage::TaskInfo> tasks = store_.ObjectTasks(object_id);
  const auto fits = OfKind(tasks, kFitRegion);
  const auto geometry = Parse<GeometryOutput>(Single(tasks, kGeometry).output, "geometry output");
  const auto cloud = Parse<SegmentCloudOutput>(Single(tasks, kSegmentCloud).output, "segment-cloud output");
  MaterialMapInput in;
  in.set_dataset_sha256(geometry.dataset_sha256());
  in.set_segmentation_sha256(cloud.segmentation_sha256());
  in.set_method(cloud.method());
  in.set_segments_before_hac(cloud.segments_before_hac());
  in.set_segments_after_hac(cloud.segments_after_hac());
  in.set_training_sha256(training_sha);
  std::map<uint32_t, MapRegion> regions;
  for (const RegionRef& r : cloud.regions()) {
    if (r.observations_sha256().empty()) regions[r.id()] = r.unfitted();
  }
  for (const storage::TaskInfo* t : fits) {
    auto out = Parse<FitRegionOutput>(t->output, "fit-region output");
    const auto input = Parse<FitRegionInput>(t->input, "fit-region input");
    if (out.region().id() != input.region().id()) throw PlanError("fit-region output: the region's id differs from its input's");
    in.set_training_sha256(input.training_sha256());  // one snapshot for every region of the object
    regions[out.region().id()] = std::move(*out.mutable_region());
  }
  if (regions.size() != static_cast<size_t>(cloud.regions_size())) {
    throw PlanError("fit-region outputs: " + std::to_string(regions.size()) + " regions of " +
                    std::to_string(cloud.regions_size()));
  }
  for (auto& [id, region] : regions) *in.add_regions() = std::move(region);
  std::map<uint32_t, SegmentViewOutput> views;
  for (const storage::TaskInfo* t : OfKind(tasks, kSegmentView)) {
    auto out = Parse<SegmentViewOutput>(t->output, "segment-view output");
    views[out.view()] = std::move(out);
  }
  for (const auto& [view, out] : views) {
    in.add_labels_sha256(out.labels_sha256());
    in.add_mean_sha256(out.mean_sha256());
  }
  *in.mutable_settings() = settings_;
  store_.AddTask(object_id, kMaterialMap, in.SerializeAsString(), object ? object->priority : 0);
  return 1;
}

int Planner::AfterMaterialMap(int64_t object_id, const std::string& output) {
  const auto out = Parse<MaterialMapOutput>(output, "material-map output");
  for (const std::string* sha : {&out.map_sha256(), &out.ply_sha256()}) RequireBlob(*sha, "material-map output");
  for (const std::string& sha : out.picture_sha256()) RequireBlob(sha, "material-map output: a picture");
  const std::vector<storage::TaskInfo> tasks = store_.ObjectTasks(object_id);
  const auto geometry = Parse<GeometryOutput>(Single(tasks, kGeometry).output, "geometry output");
  const auto map = Parse<MaterialMap>(blobs_.Read(out.map_sha256()), "material-map output's map");
  if (out.picture_sha256_size() != static_cast<int>(geometry.views())) {
    throw PlanError("material-map output: " + std::to_string(out.picture_sha256_size()) + " pictures for " +
                    std::to_string(geometry.views()) + " views");
  }
  for (int r = 0; r < map.regions_size(); ++r) {
    if (map.regions(r).id() != static_cast<uint32_t>(r + 1)) throw PlanError("material map: regions not numbered 1..R");
    if (!IsStatus(map.regions(r).classification().status())) {
      throw PlanError("material map: region " + std::to_string(r + 1) + "'s status '" +
                      map.regions(r).classification().status() + "' is not known, ambiguous or unknown");
    }
  }
  storage::ObjectResult result;
  result.points = map.point_region_size();
  result.segments_before_hac = static_cast<int>(map.segments_before_hac());
  result.segments_after_hac = static_cast<int>(map.segments_after_hac());
  result.method = map.method();
  result.dataset_sha256 = geometry.dataset_sha256();
  result.map_sha256 = out.map_sha256();
  result.ply_sha256 = out.ply_sha256();
  result.pictures.assign(out.picture_sha256().begin(), out.picture_sha256().end());
  result.point_regions.resize(4 * static_cast<size_t>(map.point_region_size()));
  for (int i = 0; i < map.point_region_size(); ++i) {
    const uint32_t r = map.point_region(i);
    if (r < 1 || r > static_cast<uint32_t>(map.regions_size())) throw PlanError("material map: a point's region is out of range");
    for (int b = 0; b < 4; ++b) result.point_regions[4 * static_cast<size_t>(i) + b] = static_cast<char>((r >> (8 * b)) & 0xff);
  }
  for (const MapRegion& r : map.regions()) result.regions.push_back(storage::RegionRowOf(r));
  store_.StoreObjectResult(object_id, result);
  return 0;
}

}  // namespace matscan::coordinator
