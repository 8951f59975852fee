// matscan evaluate: a material map against the truth of the simulated
// scene it was captured from (the renderer's material of every pixel).

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>

#include "analysis.pb.h"
#include "ops/cli/cli.h"
#include "proto/message_io.h"
#include "rig_agent/sim/dataset_truth.h"
#include "worker/analysis/evaluation.h"
#include "worker/geometry/dataset_views.h"

namespace matscan::cli {
namespace {

const char kHelp[] =
    "usage: matscan evaluate --map material_map.pb --dataset dataset.pb --truth SCENE [--json]\n\n"
    "Judges a material map (matscan analyze) against the truth: the simulated scene\n"
    "the capture was rendered from. Every view's material ids are rendered at the\n"
    "Dataset's turntable angles and camera size; a point's true material is the one\n"
    "most of its pixels show. Prints per-point accuracy (a point is correct when its\n"
    "material is its true material, or its true material is not in the training set\n"
    "and the answer is unknown), per-material precision and recall, the confusion\n"
    "table and the over-merged regions (points of two true materials, the smaller\n"
    "share above 5%). The truth never reaches the analysis.\n\n"
    "  --map F      the MaterialMap\n"
    "  --dataset F  the Dataset the map was made from\n"
    "  --truth S    the scene (.txtpb) of the simulated capture\n"
    "  --json       print the numbers as JSON\n\n"
    "example:\n"
    "  matscan evaluate --map out/material_map.pb --dataset out/dataset.pb --truth rig_agent/sim/scenes/shoe.txtpb\n";

}  // namespace

int RunEvaluate(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kHelp)) return 0;
  Args args(argv);
  const std::string map_path = args.Require("--map");
  const std::string dataset_path = args.Require("--dataset");
  const std::string truth_path = args.Require("--truth");
  const bool json = args.Flag("--json");
  args.Finish();
  MaterialMap map;
  Dataset d;
  try {
    ReadMessage(map_path, &map);
    ReadMessage(dataset_path, &d);
    geometry::CheckDataset(d);
  } catch (const MessageIoError& e) {
    throw Failure(e.what());
  } catch (const std::invalid_argument& e) {
    throw Failure(dataset_path + ": " + e.what());
  }
  if (map.point_region_size() * 3 != d.points_size()) {
    throw Failure(map_path + ": point_region has " + std::to_string(map.point_region_size()) + " points, " +
                  dataset_path + " " + std::to_string(d.points_size() / 3));
  }
  const analysis::MapEvaluation e = analysis::EvaluateMap(map, [&] {
    try {
      return MaterialTruthOfPoints(d, truth_path);
    } catch (const std::runtime_error& e) {
      throw Failure(e.what());
    }
  }());
  if (json) {
    std::printf("{\"points\": %zu, \"correct\": %zu, \"accuracy\": %.4f, \"over_merged\": %zu, "
                "\"outside_training_all_unknown\": %s, \"materials\": {",
                e.points, e.correct, e.accuracy(), e.over_merged.size(), e.outside_all_unknown ? "true" : "false");
    bool first = true;
    for (const auto& [m, s] : e.per_material) {
      std::printf("%s\"%s\": {\"precision\": %.4f, \"recall\": %.4f, \"truth\": %zu, \"answered\": %zu}",
                  first ? "" : ", ", m.c_str(), s.precision, s.recall, s.truth, s.answered);
      first = false;
    }
    std::printf("}}\n");
    return 0;
  }
  std::printf("%s: %zu points with a truth, %zu correct: accuracy %.1f%%\n", map.object().c_str(), e.points,
              e.correct, 100 * e.accuracy());
  std::printf("\n%-16s %9s %9s %8s %8s\n", "material", "precision", "recall", "truth", "answered");
  for (const auto& [m, s] : e.per_material) {
    if (m == "unknown") {
      std::printf("%-16s %9s %9s %8s %8zu\n", "(unknown)", "", "", "", s.answered);
      continue;
    }
    std::printf("%-16s %9.3f %9.3f %8zu %8zu%s\n", m.c_str(), s.precision, s.recall, s.truth, s.answered,
                e.outside_training.count(m) ? "   (not in the training set)" : "");
  }
  std::printf("\nconfusion (rows: truth; columns: answer, points):\n");
  for (const auto& [t, row] : e.confusion) {
    std::printf("  %-16s", t.c_str());
    for (const auto& [a, c] : row) std::printf(" %s %zu;", a.c_str(), c);
    std::printf("\n");
  }
  std::printf("\nover-merged regions (a second true material above 5%%): %zu\n", e.over_merged.size());
  for (const auto& o : e.over_merged) {
    std::printf("  region %u (%zu points): %s with %.1f%% %s\n", o.region, o.points, o.first.c_str(), 100 * o.second_share,
                o.second.c_str());
  }
  std::printf("materials outside the training set all answered unknown: %s\n", e.outside_all_unknown ? "yes" : "no");
  return 0;
}

}  // namespace matscan::cli
