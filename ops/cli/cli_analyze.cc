// matscan analyze: the whole per-object analysis in one process - geometry,
// per-view stack segmentation, point-cloud segmentation and HAC, per-region
// fit and classification - and the material map with its pictures.

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <mutex>

#include "ops/cli/cli.h"
#include "ops/cli/region_table.h"
#include "ops/cli/storage_call.h"
#include "proto/message_io.h"
#include "storage/checksum.h"
#include "storage/database.h"
#include "storage/results.h"
#include "worker/analysis/cloud_segmentation.h"
#include "worker/analysis/map_output.h"
#include "worker/analysis/region_analysis.h"
#include "worker/analysis/view_segmentation.h"
#include "worker/geometry/dataset_builder.h"
#include "worker/geometry/dataset_views.h"
#include "worker/geometry/parallel.h"
#include "worker/segmentation/image_io.h"

namespace matscan::cli {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

const char kHelp[] =
    "usage: matscan analyze --capture DIR --db TRAINING.db --out OUTDIR [--dataset F] [--method 1|2]\n"
    "                       [--min-region-points N] [--figures] [--threads N] [--json]\n"
    "       matscan analyze --capture DIR --db TRAINING.db --out OUTDIR --train MATERIAL [--family F]\n"
    "                       [--dataset F] [--json]\n\n"
    "The whole analysis of one scanned object (thesis ch. 8, 9): the geometry (the\n"
    "capture Dataset, unless --dataset gives it), every view's light frames segmented\n"
    "as an image stack on the object's pixels, the point cloud segmented (Method 1:\n"
    "image segments that share points and look alike joined; Method 2: graph\n"
    "segmentation of the mesh), HAC over the segments, and every region fitted to\n"
    "the reflectance model and classified against the training set. Prints one line\n"
    "per region and the object's material shares; progress on stderr.\n\n"
    "  --capture DIR   the capture directory (matscan-rig-agent --out) (required)\n"
    "  --db D          the training set's database [$MATSCAN_DB or ./matscan.db]\n"
    "  --out OUTDIR    where to write (created) (required):\n"
    "                    dataset.pb, material_map.pb, materials.ply (x y z nx ny nz red\n"
    "                    green blue region material; colours by material),\n"
    "                    view_K.png (regions in their material's colour, a legend)\n"
    "  --dataset F     use this Dataset of the capture instead of building it\n"
    "  --method M      1 (default) or 2\n"
    "  --min-region-points N  the size rule: smaller regions are unknown, not fitted [100]\n"
    "  --t T           Method 1: image segments join below this chromaticity distance [0.02]\n"
    "  --brightness-ratio R  Method 1: ...and within this brightness ratio [1.6]\n"
    "  --dark-brightness B  Method 1: segments both darker (r+g+b) compare brightness only [0.03]\n"
    "  --min-segment-points N  Method 1: image segments of fewer mapped points take no part [8]\n"
    "  --k K           the per-view stack segmentation's k [10]\n"
    "  --hac-threshold S  HAC similarity (SSD/n of log-encoded strips) [0.99]\n"
    "  --max-fit-observations N  fit a region on at most N observations, evenly taken [50000]\n"
    "  --figures       also segmentation_view_K.png: original, single-image, mean,\n"
    "                  median and max stack segmentations (thesis Figs. 8-4 - 8-6)\n"
    "  --threads N     threads (default: one per core)\n"
    "  --json          print the regions, shares and timings as JSON\n"
    "  --train M       a training scan instead (what `matscan submit --train M` runs on\n"
    "                  the job system): the capture shows a sample of material M - a\n"
    "                  swatch, or better a ball, which shows every orientation - and\n"
    "                  the largest region is fitted and added to the database as a\n"
    "                  sample of M (the material is created when new; the database\n"
    "                  too); nothing is classified. A capture already a sample of M is\n"
    "                  refused. --json prints {material, points, observations, rmse,\n"
    "                  samples, seconds}\n"
    "  --family F      with --train: the family of a new material (an existing one\n"
    "                  keeps its own)\n\n"
    "examples:\n"
    "  matscan train import --default --db training.db\n"
    "  matscan analyze --capture scans/shoe-0001 --db training.db --out shoe_analysis\n"
    "  matscan analyze --capture scans/shoe-0001 --dataset shoe.pb --db training.db --out a2 --method 2 --json\n"
    "  matscan analyze --capture scans/ball-wood --db training.db --out wood_scan --train wood --family tile\n\n"
    "exit status: 0 analysed, 1 bad input (capture, Dataset, training set) or unwritable output, 2 bad usage\n";

// Stage progress on stderr: a bar redrawn in place on a terminal, plain
// lines otherwise (logs, pipes).
class Progress {
 public:
  Progress() : tty_(isatty(2) != 0) {}
  void Start(const std::string& stage, size_t total) {
    std::lock_guard<std::mutex> lock(mutex_);
    stage_ = stage, total_ = total, done_ = 0, t0_ = Clock::now();
    if (tty_) Draw();
    else std::fprintf(stderr, "analyze: %s...\n", stage.c_str());
  }
  void Step() {
    std::lock_guard<std::mutex> lock(mutex_);
    ++done_;
    if (tty_) Draw();
  }
  double Finish(const std::string& detail) {
    std::lock_guard<std::mutex> lock(mutex_);
    const double s = Since(t0_);
    if (tty_) std::fprintf(stderr, "\r\033[K");
    std::fprintf(stderr, "analyze: %s: %s (%.2f s)\n", stage_.c_str(), detail.c_str(), s);
    return s;
  }

 private:
  void Draw() {
    const int width = 30;
    const int filled = total_ ? static_cast<int>(width * done_ / total_) : 0;
    std::fprintf(stderr, "\r\033[K%-24s [%s%s] %zu/%zu", stage_.c_str(), std::string(filled, '#').c_str(),
                 std::string(width - filled, ' ').c_str(), done_, total_);
    std::fflush(stderr);
  }
  bool tty_;
  std::mutex mutex_;
  std::string stage_;
  size_t total_ = 0, done_ = 0;
  Clock::time_point t0_;
};

}  // namespace

int RunAnalyze(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kHelp)) return 0;
  Args args(argv);
  const std::string capture = args.Require("--capture");
  const std::string db_path = DatabasePath(args);
  const std::string out_dir = args.Require("--out");
  const std::optional<std::string> dataset_path = args.Value("--dataset");
  const long long method = args.Int("--method", 1);
  const long long min_points = args.Int("--min-region-points", 100);
  const bool figures = args.Flag("--figures");
  const long long threads = args.Int("--threads", 0);
  analysis::Method1Options method1;
  method1.max_chroma_distance = args.Double("--t", method1.max_chroma_distance);
  method1.max_brightness_ratio = args.Double("--brightness-ratio", method1.max_brightness_ratio);
  method1.dark_brightness = args.Double("--dark-brightness", method1.dark_brightness);
  method1.min_segment_points = static_cast<int>(args.Int("--min-segment-points", method1.min_segment_points));
  analysis::ViewSegmentationOptions view_options;
  view_options.stack.k = args.Double("--k", view_options.stack.k);
  analysis::SegmentHacOptions hac_options;
  hac_options.hac.threshold = args.Double("--hac-threshold", hac_options.hac.threshold);
  const long long max_fit = args.Int("--max-fit-observations", 50000);
  const bool json = args.Flag("--json");
  const std::string train = args.Optional("--train");
  const std::string family = args.Optional("--family");
  args.Finish();
  if (!family.empty() && train.empty()) throw UsageError("--family needs --train");
  if (method != 1 && method != 2) throw UsageError("--method must be 1 or 2");
  if (min_points < 1) throw UsageError("--min-region-points must be >= 1");
  if (threads < 0) throw UsageError("--threads must be >= 0");
  if (max_fit < 0) throw UsageError("--max-fit-observations must be >= 0");
  analysis::RegionAnalysisOptions region_options;
  region_options.min_region_points = static_cast<int>(min_points);
  region_options.threads = static_cast<int>(threads);
  region_options.max_fit_observations = static_cast<int>(max_fit);
  const analysis::Method2Options method2;
  for (const std::string& e : {view_options.Check(), method1.Check(), hac_options.Check(), region_options.Check()}) {
    if (!e.empty()) throw UsageError(e);
  }

  const auto t_all = Clock::now();
  std::map<std::string, double> seconds;
  Progress progress;

  // Inputs first, so a bad one fails before the work.
  if (train.empty() && !fs::exists(db_path)) {
    throw Failure(db_path + ": no such training database (matscan train import --default --db " + db_path + ")");
  }
  // A training scan creates its database only when it stores the sample.
  TrainingSet training;
  std::unique_ptr<storage::Database> db;
  if (train.empty() || fs::exists(db_path)) {
    try {
      db = storage::OpenDatabase(db_path);
      training = db->LoadTrainingSet();
    } catch (const storage::StorageError& e) {
      throw Failure(e.what());
    } catch (const std::exception& e) {
      throw Failure(db_path + ": " + e.what());
    }
  }
  if (train.empty() && training.materials_size() == 0) {
    throw Failure(db_path + ": the training set has no materials (matscan train import --default --db " + db_path + ")");
  }
  CaptureManifest manifest;
  try {
    manifest = geometry::ReadCaptureManifest(capture);
  } catch (const std::runtime_error& e) {
    throw Failure(e.what());
  }
  if (manifest.state() != CaptureManifest::COMPLETE) {
    throw Failure(capture + "/capture.txtpb: state is " + CaptureManifest::State_Name(manifest.state()) +
                  (manifest.abort_reason().empty() ? "" : " (" + manifest.abort_reason() + ")") +
                  ", not COMPLETE");
  }
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) throw Failure(out_dir + ": cannot create the output directory: " + ec.message());

  // 1. Geometry.
  Dataset dataset;
  if (dataset_path) {
    progress.Start("reading the dataset", 1);
    try {
      ReadMessage(*dataset_path, &dataset);
      geometry::CheckDataset(dataset);
      analysis::CheckDatasetMatchesCapture(dataset, manifest);
    } catch (const MessageIoError& e) {
      throw Failure(e.what());
    } catch (const std::invalid_argument& e) {
      throw Failure(*dataset_path + ": " + e.what() + " (not a Dataset of " + capture + ")");
    }
    seconds["geometry"] = progress.Finish(std::to_string(dataset.points_size() / 3) + " points");
  } else {
    progress.Start("geometry", 1);
    try {
      dataset = geometry::BuildDataset(capture, geometry::DatasetOptions());
    } catch (const std::runtime_error& e) {
      throw Failure(e.what());
    }
    seconds["geometry"] = progress.Finish(std::to_string(dataset.points_size() / 3) + " points, " +
                                          std::to_string(dataset.triangles_size() / 3) + " triangles");
  }
  if (dataset.points_size() == 0) {
    throw Failure((dataset_path ? *dataset_path : capture) + ": the point cloud is empty (no 3D points to analyse)");
  }
  WriteMessage(out_dir + "/dataset.pb", dataset);

  // 2. Per-view stack segmentation (the views in parallel).
  const int views = dataset.views_size();
  std::vector<ViewSegmentation> view_segs(views);
  std::vector<analysis::ViewSegmentationImages> view_images(views);
  progress.Start("view segmentation", views);
  geometry::ParallelFor(
      views,
      [&](size_t v) {
        std::vector<segmentation::RgbImage> frames;
        try {
          frames = analysis::ReadViewLightFrames(capture, manifest, static_cast<int>(v));
          view_segs[v] = analysis::SegmentView(dataset, static_cast<int>(v), frames, view_options, &view_images[v]);
        } catch (const std::exception& e) {
          throw Failure(e.what());
        }
        if (figures) {
          const segmentation::Mask mask = analysis::ObjectMask(
              dataset.views(static_cast<int>(v)), view_images[v].mean.width, view_images[v].mean.height,
              view_options.mask_dilation);
          segmentation::WriteRgbImage(out_dir + "/segmentation_view_" + std::to_string(v) + ".png",
                                      analysis::SegmentationFigure(frames, mask));
        }
        progress.Step();
      },
      static_cast<int>(threads));
  size_t image_segments = 0;
  for (const ViewSegmentation& v : view_segs) image_segments += v.num_segments();
  seconds["view segmentation"] = progress.Finish(std::to_string(image_segments) + " image segments in " +
                                                 std::to_string(views) + " views");

  // 3. Point-cloud segmentation.
  progress.Start(method == 1 ? "cloud segmentation (method 1)" : "cloud segmentation (method 2)", 1);
  const PointSegmentation segments = method == 1 ? analysis::SegmentCloudMethod1(dataset, view_segs, method1)
                                                 : analysis::SegmentCloudMethod2(dataset, method2);
  seconds["cloud segmentation"] = progress.Finish(
      std::to_string(segments.num_segments()) + " segments; points seen in no segmentation: " +
      std::to_string(segments.unseen_points_filled()) + " took a neighbour's segment, " +
      std::to_string(segments.unseen_points_alone()) + " alone");

  // 4. HAC on the segments.
  progress.Start("HAC", 1);
  PointSegmentation merged;
  try {
    merged = analysis::ClusterSegments(dataset, segments, hac_options);
  } catch (const std::runtime_error& e) {
    throw Failure(e.what());
  }
  seconds["hac"] = progress.Finish(std::to_string(segments.num_segments()) + " segments -> " +
                                   std::to_string(merged.num_segments()));

  if (!train.empty()) {
    // 5'. A training scan: the largest region is the sample.
    progress.Start("fit the sample", 1);
    const analysis::RegionPlan plan = analysis::PlanRegions(dataset, merged);
    // Only the largest region's observations, capped as the job system's
    // segment-cloud task caps them (the same observations, evenly taken).
    std::vector<uint32_t> largest(plan.point_region.size());
    for (size_t i = 0; i < largest.size(); ++i) largest[i] = plan.point_region[i] == 0 ? 0 : 1;
    const std::vector<RegionObservations> observations = geometry::ObservationsOfRegions(
        dataset, largest, 1, static_cast<size_t>(region_options.max_fit_observations));
    MapRegion region;
    TrainingSample sample;
    try {
      sample = analysis::FitTrainingSample(observations[0], plan.points[0], region_options, &region);
    } catch (const std::invalid_argument& e) {
      throw Failure(capture + ": " + e.what());
    }
    // Named by the capture's manifest, as the job system names its samples:
    // the same capture is one sample, however often it is scanned.
    sample.set_source("scan of object " + manifest.object() + " (capture " +
                      Sha256Hex(ReadFileToString(capture + "/capture.txtpb")).substr(0, 12) + ")");
    progress.Finish(std::to_string(plan.points[0]) + " points");
    for (const Material& m : training.materials()) {
      for (const TrainingSample& s : m.samples()) {
        if (m.name() == train && s.source() == sample.source()) {
          throw Failure(db_path + ": '" + train + "' already has the sample of this capture (" + s.source() + ")");
        }
      }
    }
    if (!db) db = StorageCall([&] { return storage::OpenDatabase(db_path); });
    const long long samples = AddTrainingSample(*db, db_path, train, family, "training scans", sample);
    if (json) {
      std::printf("{\"material\": %s, \"points\": %u, \"observations\": %llu, \"rmse\": %.6f, \"samples\": %lld, "
                  "\"seconds\": %.3f}\n",
                  JsonString(train).c_str(), plan.points[0], static_cast<unsigned long long>(sample.observations()),
                  sample.rmse(), samples, Since(t_all));
    } else {
      std::printf("%s: a sample of '%s' from the largest region (%u of %d points, %llu observations fitted, rmse %.4f);"
                  " %s has %lld sample%s of it\nwrote %s/dataset.pb\n",
                  manifest.object().c_str(), train.c_str(), plan.points[0], dataset.points_size() / 3,
                  static_cast<unsigned long long>(sample.observations()), sample.rmse(), db_path.c_str(), samples,
                  samples == 1 ? "" : "s", out_dir.c_str());
    }
    return 0;
  }

  // 5. Per-region fit and classification.
  progress.Start("fit and classify", 1);
  MaterialMap map;
  try {
    map = analysis::BuildMaterialMap(dataset, merged, training, region_options);
  } catch (const std::invalid_argument& e) {
    throw Failure(db_path + ": " + e.what());
  }
  map.set_method(method == 1 ? "image-segments" : "mesh-graph");
  map.set_segments_before_hac(segments.num_segments());
  map.set_segments_after_hac(merged.num_segments());
  size_t fitted = 0;
  for (const MapRegion& r : map.regions()) fitted += r.fitted();
  seconds["fit and classify"] =
      progress.Finish(std::to_string(map.regions_size()) + " regions, " + std::to_string(fitted) + " fitted");

  // 6. Outputs.
  progress.Start("writing", views);
  WriteMessage(out_dir + "/material_map.pb", map);
  try {
    geometry::WritePly(out_dir + "/materials.ply", analysis::CloudOfMap(dataset, map));
    for (int v = 0; v < views; ++v) {
      segmentation::WriteRgbImage(out_dir + "/view_" + std::to_string(v) + ".png",
                                  analysis::ViewPicture(dataset, map, v, view_images[v].mean, view_images[v].labels));
      progress.Step();
    }
  } catch (const std::runtime_error& e) {
    throw Failure(e.what());
  }
  seconds["writing"] = progress.Finish(out_dir);
  const double total = Since(t_all);

  const size_t n = static_cast<size_t>(dataset.points_size() / 3);
  std::vector<storage::RegionRow> rows;
  for (const MapRegion& r : map.regions()) rows.push_back(storage::RegionRowOf(r));
  if (json) {
    // The regions and shares as `matscan show --json` prints them.
    std::printf("{\"object\": %s, \"method\": %s, \"points\": %zu, \"image_segments\": %zu, "
                "\"segments_before_hac\": %u, \"segments_after_hac\": %u, \"min_region_points\": %lld,\n \"regions\": %s,\n"
                " \"shares\": %s",
                JsonString(map.object()).c_str(), JsonString(map.method()).c_str(), n, image_segments,
                map.segments_before_hac(), map.segments_after_hac(), min_points, RegionsJson(rows).c_str(),
                SharesJson(rows).c_str());
    bool first = true;
    std::printf(",\n \"seconds\": {");
    for (const auto& [stage, s] : seconds) {
      std::printf("%s%s: %.3f", first ? "" : ", ", JsonString(stage).c_str(), s);
      first = false;
    }
    std::printf(", \"total\": %.3f}}\n", total);
  } else {
    std::printf("%s: %zu points, %zu image segments, %u point-cloud segments (%s), %u after HAC, %d regions\n\n",
                map.object().c_str(), n, image_segments, map.segments_before_hac(), map.method().c_str(),
                map.segments_after_hac(), map.regions_size());
    PrintRegionTable(rows);
    std::printf("\n");
    PrintMaterialShares(map.object(), rows);
    std::printf("\ntime: ");
    for (const auto& [stage, s] : seconds) std::printf("%s %.2f s, ", stage.c_str(), s);
    std::printf("total %.2f s\nwrote %s/{dataset.pb, material_map.pb, materials.ply, view_*.png}\n", total,
                out_dir.c_str());
  }
  return 0;
}

}  // namespace matscan::cli
