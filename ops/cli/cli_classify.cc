// matscan classify: a signature (or a region's observations) -> material.

#include <cstdio>

#include "ops/cli/reflectance_flags.h"
#include "proto/message_io.h"
#include "storage/database.h"
#include "worker/image/png.h"

namespace matscan::cli {
namespace {

const char kHelp[] =
    "usage: matscan classify (--observations F | --signature F) [--model M] [--db D]\n"
    "                        [--points N] [--viz F.png] [--json] [classify flags] [fit flags]\n\n"
    "Finds the nearest material of the training set (thesis ch. 9). The answer is\n"
    "known, ambiguous (two materials nearly equally close) or unknown (too little data,\n"
    "or nothing close enough), with a confidence in [0, 1].\n\n"
    "A region's observations are fitted (the signature describes the region) and\n"
    "then, by default, every training material predicts the colours the capture saw,\n"
    "at their own light and view directions: the distance is the mean relative error\n"
    "|observed - predicted| / (|observed| + |predicted|) over the observations the\n"
    "region's own fit explains (cast shadows, creases and saturated pixels left out).\n\n"
    "  --observations F   a matscan.RegionObservations (.pb or .json)\n"
    "  --signature F      a matscan.Signature in the --model form (compared in BRDF space)\n"
    "  --model M          radiometric (default) or blend; only entries of that form compete\n"
    "  --db D             the database with the training set [$MATSCAN_DB or ./matscan.db]\n"
    "  --points N         the region's surface points, when known (small regions: unknown)\n"
    "  --viz F.png        with --observations: a picture of the observed half-vector\n"
    "                     directions over the hemisphere (centre = the normal)\n"
    "  --json             print the matscan.Classification as JSON\n"
    "classify flags (defaults in brackets):\n"
    "  --metric M         observations (predict what was seen) [with --observations],\n"
    "                     brdf (fitted signatures over fixed direction pairs) [with\n"
    "                     --signature], or parameter (canonical parameters)\n"
    "  --unknown-excess R observations: nearest error above the region's own fit's\n"
    "                     by more than R times the own fit's error: unknown [0.3]\n"
    "  --unknown-excess-min X  ... or by more than X, whichever is larger [0.01]\n"
    "  --unknown-error X  observations: nearest error above X: unknown [0.25]\n"
    "  --ambiguity-error-margin X  observations: runner-up within X: ambiguous [0.005]\n"
    "  --unknown-distance X  brdf/parameter: nearest farther than X: unknown [0.35]\n"
    "  --ambiguity-margin X  brdf/parameter: runner-up within X: ambiguous [0.02]\n"
    "  --min-observations N  fewer usable observations: unknown [200]\n"
    "  --min-points N     fewer points (with --points): unknown [20]\n\n"
    "examples:\n"
    "  matscan train import --default && matscan classify --observations region.pb\n"
    "  matscan classify --observations region.pb --viz coverage.png --json\n"
    "  matscan classify --signature sig.json --db scans.db\n";

}  // namespace

int RunClassify(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kHelp)) return 0;
  Args args(argv);
  const SignatureSource source = SignatureSourceFlags(args);
  const auto& [signature_path, observations_path, model, fit_options] = source;
  const ClassifyOptions options = ClassifyOptionsFlags(args, observations_path.has_value());
  const std::string db_path = DatabasePath(args);
  const long long points = args.Int("--points", -1);
  const std::optional<std::string> viz = args.Value("--viz");
  const bool json = args.Flag("--json");
  args.Finish();
  if (viz && !observations_path) throw UsageError("--viz needs --observations");

  // The input is read (and refused) before the database is opened.
  std::optional<Signature> signature;
  RegionObservations observations;
  if (signature_path) {
    signature = ReadSignature(*signature_path);
  } else {
    observations = ReadObservations(*observations_path);
  }
  const auto db = storage::OpenDatabase(db_path);
  const TrainingSet set = db->LoadTrainingSet();
  if (set.materials_size() == 0) {
    throw Failure(db_path + ": the training set is empty (try: matscan train import --default --db " +
                  db_path + ")");
  }
  const TrainingIndex index(set);
  Classification c;
  if (signature) {
    RegionEvidence evidence;
    evidence.points = points;
    c = index.Classify(*signature, model, evidence, options);
  } else {
    c = ClassifyRegion(index, observations, fit_options, options, points).classification;
    if (viz) {
      const CoveragePicture pic = DrawCoverage(observations, options.match);
      try {
        image::WritePng(*viz, image::Image{pic.size, pic.size, 8, 3, pic.rgb});
      } catch (const std::exception& e) {
        throw Failure(*viz + ": " + e.what());
      }
    }
  }
  if (json) {
    std::printf("%s\n", ToJson(c).c_str());
  } else {
    std::fputs(DescribeClassification(c).c_str(), stdout);
  }
  return 0;
}

}  // namespace matscan::cli
