#include "worker/tasks/tasks.h"

#include <sys/stat.h>
#include <cerrno>
#include <optional>
#include <unistd.h>

#include <chrono>
#include <set>
#include <stdexcept>
#include <system_error>
#include <thread>

#include "analysis.pb.h"
#include "capture.pb.h"
#include "jobs.pb.h"
#include "proto/message_io.h"
#include "worker/analysis/cloud_segmentation.h"
#include "worker/analysis/map_output.h"
#include "worker/analysis/region_analysis.h"
#include "worker/analysis/view_segmentation.h"
#include "worker/geometry/dataset_builder.h"
#include "worker/geometry/ply.h"
#include "worker/reflectance/observation_match.h"
#include "worker/segmentation/image_io.h"

namespace matscan::tasks {
namespace {

TaskOutcome Fail(const std::string& error, bool retryable) {
  TaskOutcome o;
  o.error = error;
  o.retryable = retryable;
  return o;
}

TaskOutcome Noop(const std::string& input) {
  NoopInput in;
  if (!in.ParseFromString(input)) return Fail("noop: the input is not a NoopInput", false);
  if (in.sleep_ms() > 0) std::this_thread::sleep_for(std::chrono::milliseconds(in.sleep_ms()));
  if (in.fail()) return Fail("noop: failing as asked", true);
  TaskOutcome o;
  o.ok = true;
  NoopOutput out;
  char host[256] = "";
  ::gethostname(host, sizeof host - 1);
  out.set_worker_id(std::string(host) + ":" + std::to_string(::getpid()));
  o.output = out.SerializeAsString();
  return o;
}

// A task's input is bad: another attempt would fail the same way.
class BadInput : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

template <typename M>
M ParseInput(const std::string& input, const char* kind, const char* type) {
  M m;
  if (!m.ParseFromString(input)) throw BadInput(std::string(kind) + ": the input is not a " + type);
  return m;
}

// A blob's bytes parsed as `M`; a blob that does not parse is a bad input.
template <typename M>
M ReadBlob(BlobAccess& blobs, const std::string& sha, const char* what) {
  if (sha.empty()) throw BadInput(std::string(what) + ": no blob named");
  const std::string path = blobs.Path(sha);
  M m;
  if (!m.ParseFromString(ReadFileToString(path))) {
    throw BadInput(std::string(what) + ": blob " + sha + " is not a " + M().GetTypeName());
  }
  return m;
}

// Stores a file the task wrote (a PNG, a PLY) as a blob.
std::string PutFile(BlobAccess& blobs, const std::string& path) { return blobs.Put(ReadFileToString(path)); }

void MakeDir(const std::string& dir) {
  if (::mkdir(dir.c_str(), 0755) != 0 && errno != EEXIST) throw std::runtime_error(dir + ": cannot create");
}

// The capture rebuilt as a directory of links into the blob cache (only the
// files in `only`, when given), so the stages read it exactly as `matscan
// dataset` and `matscan analyze` read a capture on disk.
std::string LinkCapture(BlobAccess& blobs, const std::string& scratch, const std::string& manifest_sha,
                        const google::protobuf::RepeatedPtrField<CaptureFile>& files,
                        const std::set<std::string>* only) {
  MakeDir(scratch);
  const std::string dir = scratch + "/capture";
  MakeDir(dir);
  auto place = [&](const std::string& sha, const std::string& name) {
    if (name.empty() || name.find('/') != std::string::npos || name == "." || name == "..") {
      throw BadInput("'" + name + "' is not a plain file name");
    }
    const std::string from = blobs.Path(sha);
    const std::string to = dir + "/" + name;
    if (::link(from.c_str(), to.c_str()) != 0 && ::symlink(from.c_str(), to.c_str()) != 0) {
      throw std::runtime_error(to + ": cannot link the cached blob");
    }
  };
  place(manifest_sha, "capture.txtpb");
  for (const CaptureFile& f : files) {
    if (!only || only->count(f.name())) place(f.sha256(), f.name());
  }
  return dir;
}

TaskOutcome Done(const google::protobuf::Message& output) {
  TaskOutcome o;
  o.ok = true;
  o.output = output.SerializeAsString();
  return o;
}

double Since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

analysis::RegionAnalysisOptions RegionOptions(const AnalysisSettings& s) {
  analysis::RegionAnalysisOptions o;
  o.min_region_points = static_cast<int>(s.min_region_points());
  o.max_fit_observations = static_cast<int>(s.max_fit_observations());
  o.threads = 1;  // one region per task; the worker's slots are its parallelism
  if (const std::string e = o.Check(); !e.empty()) throw BadInput("settings: " + e);
  return o;
}

TaskOutcome Geometry(const std::string& input, BlobAccess& blobs, const std::string& scratch) {
  const auto in = ParseInput<GeometryInput>(input, "geometry", "GeometryInput");
  const std::string dir = LinkCapture(blobs, scratch, in.manifest_sha256(), in.files(), nullptr);
  Dataset d;
  geometry::DatasetReport report;
  try {
    geometry::DatasetOptions options;
    options.threads = 1;  // one task per slot: the worker's slots are its parallelism
    d = geometry::BuildDataset(dir, options, &report);
  } catch (const std::system_error&) {
    throw;  // a thread or the system failed: another attempt may succeed
  } catch (const std::exception& e) {
    // The capture itself is bad (incomplete, corrupt, no points).
    throw BadInput(e.what());
  }
  GeometryOutput out;
  out.set_dataset_sha256(blobs.Put(d.SerializeAsString()));
  out.set_points(report.fused_points);
  out.set_views(static_cast<uint32_t>(report.views.size()));
  return Done(out);
}

TaskOutcome SegmentViewTask(const std::string& input, BlobAccess& blobs, const std::string& scratch) {
  const auto t0 = std::chrono::steady_clock::now();
  const auto in = ParseInput<SegmentViewInput>(input, "segment-view", "SegmentViewInput");
  const auto dataset = ReadBlob<Dataset>(blobs, in.dataset_sha256(), "dataset");
  const auto manifest_text = ReadFileToString(blobs.Path(in.manifest_sha256()));
  CaptureManifest manifest;
  std::vector<segmentation::RgbImage> frames;
  analysis::ViewSegmentationImages images;
  ViewSegmentation seg;
  try {
    FromText(manifest_text, &manifest, "capture.txtpb");
    const std::vector<std::string> names = analysis::ViewLightFrameFiles(manifest, static_cast<int>(in.view()));
    const std::set<std::string> only(names.begin(), names.end());
    const std::string dir = LinkCapture(blobs, scratch, in.manifest_sha256(), in.files(), &only);
    frames = analysis::ReadViewLightFrames(dir, manifest, static_cast<int>(in.view()));
    seg = analysis::SegmentView(dataset, static_cast<int>(in.view()), frames, analysis::ViewSegmentationOptions{},
                                &images);
  } catch (const MessageIoError& e) {
    throw BadInput(e.what());
  } catch (const std::invalid_argument& e) {
    throw BadInput(e.what());
  }
  SegmentViewOutput out;
  out.set_segmentation_sha256(blobs.Put(seg.SerializeAsString()));
  segmentation::WriteLabelImage(scratch + "/labels.png", images.labels);
  segmentation::WriteRgbImage(scratch + "/mean.png", images.mean);
  out.set_labels_sha256(PutFile(blobs, scratch + "/labels.png"));
  out.set_mean_sha256(PutFile(blobs, scratch + "/mean.png"));
  out.set_segments(seg.num_segments());
  out.set_view(in.view());
  out.set_seconds(Since(t0));
  return Done(out);
}

TaskOutcome SegmentCloudTask(const std::string& input, BlobAccess& blobs) {
  const auto t0 = std::chrono::steady_clock::now();
  const auto in = ParseInput<SegmentCloudInput>(input, "segment-cloud", "SegmentCloudInput");
  const auto dataset = ReadBlob<Dataset>(blobs, in.dataset_sha256(), "dataset");
  const analysis::RegionAnalysisOptions options = RegionOptions(in.settings());
  const uint32_t method = in.settings().method();
  if (method != 1 && method != 2) throw BadInput("settings: method must be 1 or 2");
  if (in.view_segmentation_sha256_size() != dataset.views_size()) {
    throw BadInput("view_segmentation_sha256: " + std::to_string(in.view_segmentation_sha256_size()) +
                   " segmentations for " + std::to_string(dataset.views_size()) + " views");
  }
  std::vector<ViewSegmentation> views;
  for (const std::string& sha : in.view_segmentation_sha256()) {
    views.push_back(ReadBlob<ViewSegmentation>(blobs, sha, "view segmentation"));
  }
  PointSegmentation segments, merged;
  try {
    segments = method == 1 ? analysis::SegmentCloudMethod1(dataset, views, analysis::Method1Options{})
                           : analysis::SegmentCloudMethod2(dataset, analysis::Method2Options{});
    merged = analysis::ClusterSegments(dataset, segments, analysis::SegmentHacOptions{});
  } catch (const std::invalid_argument& e) {
    throw BadInput(e.what());
  } catch (const std::system_error&) {
    throw;  // a thread or the system failed: another attempt may succeed
  } catch (const std::runtime_error& e) {
    throw BadInput(e.what());  // HAC refuses (too many segments): the same every time
  }
  const analysis::RegionPlan plan = analysis::PlanRegions(dataset, merged);
  std::vector<uint64_t> totals;
  std::vector<RegionObservations> observations = analysis::ObservationsOfPlan(dataset, plan, options, &totals);
  SegmentCloudOutput out;
  out.set_segmentation_sha256(blobs.Put(merged.SerializeAsString()));
  out.set_segments_before_hac(segments.num_segments());
  out.set_segments_after_hac(merged.num_segments());
  out.set_method(method == 1 ? "image-segments" : "mesh-graph");
  for (size_t r = 0; r < plan.points.size(); ++r) {
    RegionRef* ref = out.add_regions();
    ref->set_id(static_cast<uint32_t>(r + 1));
    ref->set_points(plan.points[r]);
    if (plan.points[r] >= static_cast<uint32_t>(options.min_region_points)) {
      ref->set_observations(totals[r]);
      ref->set_observations_sha256(blobs.Put(observations[r].SerializeAsString()));
    } else {
      *ref->mutable_unfitted() = analysis::UnfittedRegion(plan.points[r], options);
      ref->mutable_unfitted()->set_id(ref->id());
    }
    RegionObservations().Swap(&observations[r]);
  }
  out.set_seconds(Since(t0));
  return Done(out);
}

TaskOutcome FitRegionTask(const std::string& input, BlobAccess& blobs) {
  const auto in = ParseInput<FitRegionInput>(input, "fit-region", "FitRegionInput");
  const analysis::RegionAnalysisOptions options = RegionOptions(in.settings());
  RegionObservations observations;
  if (!in.region().observations_sha256().empty()) {
    observations = ReadBlob<RegionObservations>(blobs, in.region().observations_sha256(), "observations");
  }
  FitRegionOutput out;
  if (in.train()) {
    MapRegion* r = out.mutable_region();
    try {
      *out.mutable_sample() = analysis::FitTrainingSample(observations, in.region().points(), options, r);
    } catch (const std::invalid_argument& e) {
      throw BadInput(e.what());  // no sample, invalid observations, a failed fit: the same every time
    }
    r->set_id(in.region().id());
    r->set_observations(in.region().observations());
    return Done(out);
  }
  TrainingSet training;
  if (!in.training_sha256().empty()) training = ReadBlob<TrainingSet>(blobs, in.training_sha256(), "training set");
  std::optional<TrainingIndex> index;
  try {
    index.emplace(training);
  } catch (const std::invalid_argument& e) {
    throw BadInput(e.what());
  }
  MapRegion r;
  try {
    r = analysis::AnalyzeRegion(observations, in.region().points(), *index, analysis::MaterialTable(training), options);
  } catch (const std::invalid_argument& e) {
    throw BadInput(e.what());  // invalid observations or signature: the same every time
  }
  r.set_id(in.region().id());
  r.set_observations(in.region().observations());  // before the fit's cap, as matscan analyze reports it
  *out.mutable_region() = std::move(r);
  return Done(out);
}

TaskOutcome MaterialMapTask(const std::string& input, BlobAccess& blobs, const std::string& scratch) {
  const auto in = ParseInput<MaterialMapInput>(input, "material-map", "MaterialMapInput");
  const auto dataset = ReadBlob<Dataset>(blobs, in.dataset_sha256(), "dataset");
  const auto merged = ReadBlob<PointSegmentation>(blobs, in.segmentation_sha256(), "segmentation");
  const analysis::RegionAnalysisOptions options = RegionOptions(in.settings());
  TrainingSet training;
  if (!in.training_sha256().empty()) training = ReadBlob<TrainingSet>(blobs, in.training_sha256(), "training set");
  if (in.labels_sha256_size() != dataset.views_size() || in.mean_sha256_size() != dataset.views_size()) {
    throw BadInput("labels_sha256, mean_sha256: not one per view");
  }
  MaterialMap map;
  try {
    const analysis::RegionPlan plan = analysis::PlanRegions(dataset, merged);
    map = analysis::AssembleMaterialMap(dataset, plan, {in.regions().begin(), in.regions().end()},
                                        analysis::MaterialTable(training), in.method(), options);
  } catch (const std::invalid_argument& e) {
    throw BadInput(e.what());
  }
  map.set_segments_before_hac(in.segments_before_hac());
  map.set_segments_after_hac(in.segments_after_hac());
  MakeDir(scratch);
  MaterialMapOutput out;
  out.set_map_sha256(blobs.Put(map.SerializeAsString()));
  geometry::WritePly(scratch + "/materials.ply", analysis::CloudOfMap(dataset, map));
  out.set_ply_sha256(PutFile(blobs, scratch + "/materials.ply"));
  for (int v = 0; v < dataset.views_size(); ++v) {
    segmentation::LabelImage labels;
    segmentation::RgbImage mean;
    try {
      labels = segmentation::ReadLabelImage(blobs.Path(in.labels_sha256(v)));
      mean = segmentation::ReadRgbImage(blobs.Path(in.mean_sha256(v)));
    } catch (const segmentation::ImageIoError& e) {
      throw BadInput(e.what());  // a blob that is not the image it should be (verified bytes: not transient)
    }
    const std::string path = scratch + "/view_" + std::to_string(v) + ".png";
    segmentation::WriteRgbImage(path, analysis::ViewPicture(dataset, map, v, mean, labels));
    out.add_picture_sha256(PutFile(blobs, path));
  }
  out.set_points(static_cast<uint32_t>(map.point_region_size()));
  out.set_regions(static_cast<uint32_t>(map.regions_size()));
  return Done(out);
}

}  // namespace

std::vector<std::string> Kinds() {
  return {"noop", "geometry", "segment-view", "segment-cloud", "fit-region", "material-map"};
}

TaskOutcome RunTask(const std::string& kind, const std::string& input, BlobAccess& blobs,
                    const std::string& scratch) {
  try {
    if (kind == "noop") return Noop(input);
    if (kind == "geometry") return Geometry(input, blobs, scratch);
    if (kind == "segment-view") return SegmentViewTask(input, blobs, scratch);
    if (kind == "segment-cloud") return SegmentCloudTask(input, blobs);
    if (kind == "fit-region") return FitRegionTask(input, blobs);
    if (kind == "material-map") return MaterialMapTask(input, blobs, scratch);
    return Fail("no task kind '" + kind + "' in this worker", false);
  } catch (const BadInput& e) {
    return Fail(kind + ": " + e.what(), false);
  } catch (const std::exception& e) {
    return Fail(kind + ": " + e.what(), true);
  }
}

}  // namespace matscan::tasks
