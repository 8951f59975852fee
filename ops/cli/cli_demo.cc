// matscan demo: the main job, end to end on synthetic swatches - fit every
// material of the default training set from a simulated capture, store the
// fitted training set in the database, then classify held-out captures of
// every material (other seed, other swatch tilt and curvature, other turntable
// angles, same noise) by the observations metric and print the table and the
// accuracy.

#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "ops/cli/reflectance_flags.h"
#include "storage/database.h"
#include "worker/reflectance/synthetic.h"
#include "worker/training/training_set.h"

namespace matscan::cli {
namespace {

const char kHelp[] =
    "usage: matscan demo [--db D] [--noise X] [--seed S] [--json]\n\n"
    "The main job (what ops/demo runs): for each of the 13 materials of the default\n"
    "training set, simulates a capture of a curved swatch on the turntable (8 views,\n"
    "6 lights, camera noise), fits it and stores the fitted signature in the\n"
    "database's training set (replacing materials of the same name); then simulates\n"
    "a held-out capture of each material at other angles and classifies it. Prints\n"
    "material, nearest match, distance and confidence, and the accuracy.\n\n"
    "  --db D      the database [$MATSCAN_DB or ./matscan.db]\n"
    "  --noise X   relative camera noise per channel [0.02]\n"
    "  --seed S    seed of the simulated captures [1]\n"
    "  --json      print the table as JSON\n\n"
    "example:\n"
    "  matscan demo --db /tmp/demo.db\n\n"
    "exit status: 0 when every held-out sample is classified correctly, 1 otherwise\n";

struct Row {
  std::string material, match, status;
  double distance = 0, confidence = 0, fit_ms = 0;
  std::string second;
  double second_distance = 0;
};

}  // namespace

int RunDemo(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kHelp)) return 0;
  Args args(argv);
  const std::string db_path = DatabasePath(args);
  const double noise = args.Double("--noise", 0.02);
  const long long seed = args.Int("--seed", 1);
  const bool json = args.Flag("--json");
  args.Finish();
  if (!(noise >= 0 && noise < 0.5)) throw UsageError("--noise must be in [0, 0.5)");

  const TrainingSet& library = DefaultTrainingSet();
  const FitOptions fit_options;
  const auto t0 = std::chrono::steady_clock::now();

  // 1. Training: fit one swatch capture per material.
  TrainingSet fitted;
  for (int i = 0; i < library.materials_size(); ++i) {
    const Material& truth = library.materials(i);
    SwatchCaptureOptions capture;
    capture.noise = noise;
    capture.seed = static_cast<uint64_t>(seed) * 1000 + i;
    const RegionObservations observations =
        SimulateSwatchCapture(truth.samples(0).signature(), RADIOMETRIC, capture);
    const FitResult fit = FitOrFail(observations, fit_options, "training swatch of " + truth.name());
    Material* m = fitted.add_materials();
    m->set_name(truth.name());
    m->set_family(truth.family());
    m->set_source(truth.source());
    TrainingSample* sample = m->add_samples();
    *sample->mutable_signature() = fit.signature;
    sample->set_model(RADIOMETRIC);
    sample->set_source("matscan demo: simulated swatch capture, seed " +
                       std::to_string(capture.seed) + ", noise " + std::to_string(noise));
    sample->set_observations(fit.report.observations_used());
    sample->set_rmse(fit.report.rmse());
    *sample->mutable_observed() = SummariseObservations(observations, fit.signature, RADIOMETRIC, {});
  }
  const auto db = storage::OpenDatabase(db_path);
  db->ImportTrainingSet(fitted, storage::ImportMode::kReplace);

  // 2. Held-out captures, classified against the training set as stored.
  const TrainingIndex index(db->LoadTrainingSet());
  const ClassifyOptions classify_options;
  std::vector<Row> rows;
  int correct = 0;
  for (int i = 0; i < library.materials_size(); ++i) {
    const Material& truth = library.materials(i);
    SwatchCaptureOptions capture;
    capture.noise = noise;
    capture.seed = static_cast<uint64_t>(seed) * 1000 + 500 + i;
    capture.tilt_deg = 45;
    capture.curvature_deg = 35;
    capture.angle_offset_deg = 22.5;
    const RegionObservations observations =
        SimulateSwatchCapture(truth.samples(0).signature(), RADIOMETRIC, capture);
    const RegionAnswer answer = ClassifyRegion(index, observations, fit_options, classify_options);
    Row row;
    row.fit_ms = answer.fit.report.seconds() * 1000;
    row.material = truth.name();
    const Classification& c = answer.classification;
    row.match = c.material();
    row.status = c.status();
    row.distance = c.distance();
    row.confidence = c.confidence();
    if (c.nearest_size() > 1) {
      row.second = c.nearest(1).material();
      row.second_distance = c.nearest(1).distance();
    }
    if (c.status() == "known" && c.material() == truth.name()) ++correct;
    rows.push_back(row);
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const int total = library.materials_size();

  if (json) {
    std::printf("{\"database\": %s, \"noise\": %g, \"correct\": %d, \"total\": %d, \"seconds\": %.3f,\n \"rows\": [\n",
                JsonString(db_path).c_str(), noise, correct, total, seconds);
    for (size_t i = 0; i < rows.size(); ++i) {
      const Row& r = rows[i];
      std::printf("  {\"material\": %s, \"match\": %s, \"status\": %s, \"distance\": %.4f, "
                  "\"confidence\": %.3f, \"second\": %s, \"second_distance\": %.4f}%s\n",
                  JsonString(r.material).c_str(), JsonString(r.match).c_str(),
                  JsonString(r.status).c_str(), r.distance, r.confidence,
                  JsonString(r.second).c_str(), r.second_distance, i + 1 < rows.size() ? "," : "");
    }
    std::printf(" ]}\n");
  } else {
    std::printf("training set: %d materials fitted from simulated swatch captures (noise %.1f%%), stored in %s\n\n",
                total, 100 * noise, db_path.c_str());
    std::printf("%-12s %-12s %-9s %8s %10s   %-20s %7s\n", "material", "nearest", "status",
                "distance", "confidence", "runner-up", "fit ms");
    for (const Row& r : rows) {
      char second[64];
      std::snprintf(second, sizeof second, "%s %.3f", r.second.c_str(), r.second_distance);
      std::printf("%-12s %-12s %-9s %8.3f %10.2f   %-20s %7.1f%s\n", r.material.c_str(),
                  r.match.c_str(), r.status.c_str(), r.distance, r.confidence, second, r.fit_ms,
                  r.status == "known" && r.match == r.material ? "" : "   <- wrong");
    }
    std::printf("\naccuracy: %d/%d held-out samples classified correctly (%.0f%%), %.2f s in all\n",
                correct, total, 100.0 * correct / total, seconds);
  }
  return correct == total ? 0 : 1;
}

}  // namespace matscan::cli
