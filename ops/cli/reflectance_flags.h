#pragma once
// Flags and printing shared by the reflectance subcommands (fit, classify,
// train, demo).

#include <optional>
#include <string>

#include "ops/cli/cli.h"
#include "signature.pb.h"
#include "worker/reflectance/classify.h"
#include "worker/reflectance/fit.h"

namespace matscan::cli {

// --model radiometric|blend (default radiometric).
ReflectanceModel ModelFlag(Args& args);
const char* ModelName(ReflectanceModel model);

// --lobes, --dark, --saturation, --min-cos-light, --min-cos-view, --no-multistart.
FitOptions FitOptionsFlags(Args& args, ReflectanceModel model);
// --metric (default: observations when the region's observations are at
// hand, else brdf), --unknown-error, --unknown-excess,
// --ambiguity-error-margin, --unknown-distance, --ambiguity-margin,
// --min-observations, --min-points.
ClassifyOptions ClassifyOptionsFlags(Args& args, bool have_observations);

// Where a signature comes from: --signature F (a file) or --observations F
// (fitted first). Exactly one; with the model form and fit options.
struct SignatureSource {
  std::optional<std::string> signature_path, observations_path;
  ReflectanceModel model = RADIOMETRIC;
  FitOptions fit_options;
};
SignatureSource SignatureSourceFlags(Args& args);

// Reads a RegionObservations file; throws Failure naming the file.
RegionObservations ReadObservations(const std::string& path);
// Reads a Signature file and validates it; throws Failure naming the file and field.
Signature ReadSignature(const std::string& path);

// Fits and throws Failure (with the report's message) unless the fit is usable.
FitResult FitOrFail(const RegionObservations& observations, const FitOptions& options,
                    const std::string& what);

// Multi-line human-readable renderings.
std::string DescribeSignature(const Signature& signature);
std::string DescribeFitReport(const FitReport& report);
std::string DescribeClassification(const Classification& c);

}  // namespace matscan::cli
