// matscan dataset / export-cloud / observations: from a capture directory to
// the Dataset, and out of a Dataset.

#include <cstdio>
#include <sstream>

#include "ops/cli/cli.h"
#include "proto/message_io.h"
#include "worker/geometry/dataset_builder.h"
#include "worker/geometry/dataset_views.h"

namespace matscan::cli {
namespace {

const char kDatasetHelp[] =
    "usage: matscan dataset --capture DIR --out dataset.pb|.json [--voxel M] [--min-height M] [--json]\n\n"
    "Turns a complete turntable capture (a directory with capture.txtpb and its\n"
    "frames, as matscan-rig-agent --out writes it) into the capture Dataset of thesis\n"
    "Figure 7-1: per view the gray code is decoded (OpenCV) and triangulated against\n"
    "the calibrated projector; the views are fused in the object frame (duplicates\n"
    "merged per voxel), normals and a triangle mesh estimated (PCL), and for every\n"
    "view the visible points (facing the camera, not occluded) get their pixels and\n"
    "their colours under each light. Frames are checked against their SHA-256.\n\n"
    "  --capture DIR   the capture directory (required)\n"
    "  --out F         the Dataset (.pb or .json; .pb is far smaller) (required)\n"
    "  --voxel M       fusion voxel edge in metres [0.001]\n"
    "  --min-height M  drop points within M of the table's surface (the table) [0.002]\n"
    "  --normal-neighbours K  neighbours of each normal estimate [64]\n"
    "  --json          print the report as JSON\n\n"
    "example:\n"
    "  matscan dataset --capture scans/shoe-0001 --out shoe.pb\n\n"
    "exit status: 0 written, 1 the capture is incomplete, aborted, altered or unusable, 2 bad usage\n";

const char kExportHelp[] =
    "usage: matscan export-cloud --dataset F --ply out.ply\n\n"
    "Writes the Dataset's points as a binary PLY (x y z nx ny nz red green blue region\n"
    "material, the mesh's faces), colours the mean observed colour. Opens in MeshLab\n"
    "and CloudCompare.\n\n"
    "example:\n"
    "  matscan export-cloud --dataset shoe.pb --ply shoe.ply\n";

const char kObservationsHelp[] =
    "usage: matscan observations --dataset F --out region.pb|.json [--points i,j,...]\n\n"
    "Writes the RegionObservations of some points of a Dataset (default: all): every\n"
    "colour observation with the light and view directions in the point's local frame\n"
    "(eq. 6.7) and the irradiance - the input of matscan fit and classify.\n\n"
    "example:\n"
    "  matscan observations --dataset swatch.pb --out swatch_obs.pb && matscan fit --observations swatch_obs.pb\n";

Dataset ReadDataset(const std::string& path) {
  Dataset d;
  try {
    ReadMessage(path, &d);
    geometry::CheckDataset(d);
  } catch (const MessageIoError& e) {
    throw Failure(e.what());
  } catch (const std::invalid_argument& e) {
    throw Failure(path + ": " + e.what());
  }
  return d;
}

}  // namespace

int RunDataset(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kDatasetHelp)) return 0;
  Args args(argv);
  const std::string capture = args.Require("--capture");
  const std::string out = args.Require("--out");
  geometry::DatasetOptions options;
  options.fusion.voxel_size = args.Double("--voxel", options.fusion.voxel_size);
  options.min_height = args.Double("--min-height", options.min_height);
  options.surface.normal_neighbours = static_cast<int>(args.Int("--normal-neighbours", options.surface.normal_neighbours));
  const bool json = args.Flag("--json");
  args.Finish();
  if (std::string e = options.Check(); !e.empty()) throw UsageError(e);
  FormatForPath(out);  // a bad extension fails before the work
  geometry::DatasetReport report;
  Dataset d;
  try {
    d = geometry::BuildDataset(capture, options, &report);
  } catch (const std::runtime_error& e) {
    throw Failure(e.what());
  }
  WriteMessage(out, d);
  const size_t bytes = d.ByteSizeLong();
  if (json) {
    std::printf("{\"object\": \"%s\", \"views\": %zu, \"fused_points\": %zu, \"triangles\": %zu, "
                "\"bytes\": %zu, \"seconds\": %.3f}\n",
                d.object().c_str(), report.views.size(), report.fused_points, report.triangles, bytes,
                report.total_seconds);
  } else {
    for (size_t v = 0; v < report.views.size(); ++v) {
      const auto& r = report.views[v];
      std::printf("view %zu at %7.2f deg: %8zu pixels decoded, %7zu points, %7zu visible after fusion\n", v,
                  r.angle_deg, r.decoded_pixels, r.points, r.visible);
    }
    std::printf("fused: %zu points (%zu outliers removed), %zu triangles; %s: %.1f MB; %.2f s (views %.2f s wall, frame "
                "reading %.2f thread-s; surface %.2f, visibility %.2f)\n",
                report.fused_points, report.outliers, report.triangles, out.c_str(), bytes / 1e6, report.total_seconds,
                report.decode_seconds, report.read_seconds, report.surface_seconds, report.visibility_seconds);
  }
  return 0;
}

int RunExportCloud(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kExportHelp)) return 0;
  Args args(argv);
  const std::string dataset = args.Require("--dataset");
  const std::string ply = args.Require("--ply");
  args.Finish();
  const geometry::PlyCloud cloud = geometry::CloudOfDataset(ReadDataset(dataset));
  try {
    geometry::WritePly(ply, cloud);
  } catch (const std::runtime_error& e) {
    throw Failure(e.what());
  }
  std::printf("wrote %s: %zu points, %zu faces\n", ply.c_str(), cloud.vertices.size(), cloud.faces.size());
  return 0;
}

int RunObservations(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kObservationsHelp)) return 0;
  Args args(argv);
  const std::string dataset = args.Require("--dataset");
  const std::string out = args.Require("--out");
  std::vector<uint32_t> points;
  if (std::optional<std::string> list = args.Value("--points")) {
    std::stringstream s(*list);
    std::string item;
    while (std::getline(s, item, ',')) {
      char* end = nullptr;
      const unsigned long v = std::strtoul(item.c_str(), &end, 10);
      if (item.empty() || *end != '\0') throw UsageError("--points: '" + item + "' is not a point id");
      points.push_back(static_cast<uint32_t>(v));
    }
  }
  args.Finish();
  RegionObservations obs;
  try {
    obs = geometry::ObservationsOfPoints(ReadDataset(dataset), points);
  } catch (const std::invalid_argument& e) {
    throw Failure(dataset + ": " + e.what());
  }
  WriteMessage(out, obs);
  std::printf("wrote %s: %d observations\n", out.c_str(), obs.observations_size());
  return 0;
}

}  // namespace matscan::cli
