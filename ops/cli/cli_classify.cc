// matscan classify: a signature (or a region's observations) -> material.

#include <cstdio>

#include "ops/cli/reflectance_flags.h"
#include "proto/message_io.h"
#include "storage/database.h"

namespace matscan::cli {
namespace {

const char kHelp[] =
    "usage: matscan classify (--signature F | --observations F) [--model M] [--db D]\n"
    "                        [--points N] [--json] [classify flags] [fit flags]\n\n"
    "Finds the nearest material of the training set (thesis ch. 9). The answer is\n"
    "known, ambiguous (two materials nearly equally close) or unknown (too little data,\n"
    "or nothing close enough), with a confidence in [0, 1].\n\n"
    "  --signature F      a matscan.Signature (.json or .pb) in the --model form\n"
    "  --observations F   a matscan.RegionObservations: fitted first (see matscan fit)\n"
    "  --model M          radiometric (default) or blend; only entries of that form compete\n"
    "  --db D             the database with the training set [$MATSCAN_DB or ./matscan.db]\n"
    "  --points N         the region's surface points, when known (small regions: unknown)\n"
    "  --json             print the matscan.Classification as JSON\n"
    "classify flags (defaults in brackets):\n"
    "  --metric brdf|parameter  distance in BRDF space over fixed direction pairs (about\n"
    "                     the typical relative reflectance difference) or between\n"
    "                     canonical parameters [brdf]\n"
    "  --unknown-distance X  nearest material farther than X: unknown [0.35]\n"
    "  --ambiguity-margin X  second material within X of the first: ambiguous [0.02]\n"
    "  --min-observations N  fewer usable observations: unknown [200]\n"
    "  --min-points N     fewer points (with --points): unknown [20]\n\n"
    "examples:\n"
    "  matscan train import --default && matscan classify --observations region.pb\n"
    "  matscan classify --signature sig.json --db scans.db --json\n";

}  // namespace

int RunClassify(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kHelp)) return 0;
  Args args(argv);
  const SignatureSource source = SignatureSourceFlags(args);
  const auto& [signature_path, observations_path, model, fit_options] = source;
  const ClassifyOptions options = ClassifyOptionsFlags(args);
  const std::string db_path = DatabasePath(args);
  RegionEvidence evidence;
  evidence.points = args.Int("--points", -1);
  const bool json = args.Flag("--json");
  args.Finish();

  Signature signature;
  if (signature_path) {
    signature = ReadSignature(*signature_path);
  } else {
    const RegionObservations observations = ReadObservations(*observations_path);
    FitResult fit = FitRegion(observations, fit_options);
    evidence.observations = static_cast<long long>(fit.report.observations_used());
    if (fit.ok()) {
      signature = fit.signature;
    } else if (fit.status == FitStatus::kFailed) {
      throw Failure(*observations_path + ": fit failed: " + fit.report.message());
    }
    // Insufficient data: classified as unknown below (the evidence says why).
  }
  const auto db = storage::OpenDatabase(db_path);
  const TrainingSet set = db->LoadTrainingSet();
  if (set.materials_size() == 0) {
    throw Failure(db_path + ": the training set is empty (try: matscan train import --default --db " +
                  db_path + ")");
  }
  const TrainingIndex index(set);
  const Classification c = index.Classify(signature, model, evidence, options);
  if (json) {
    std::printf("%s\n", ToJson(c).c_str());
  } else {
    std::fputs(DescribeClassification(c).c_str(), stdout);
  }
  return 0;
}

}  // namespace matscan::cli
