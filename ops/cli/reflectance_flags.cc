#include "ops/cli/reflectance_flags.h"

#include <cstdio>
#include <sstream>

#include "proto/message_io.h"
#include "worker/reflectance/brdf.h"

namespace matscan::cli {
namespace {

std::string Format(const char* fmt, double a, double b, double c) {
  char buffer[128];
  std::snprintf(buffer, sizeof buffer, fmt, a, b, c);
  return buffer;
}

}  // namespace

ReflectanceModel ModelFlag(Args& args) {
  const std::string m = args.Value("--model", "radiometric");
  if (m == "radiometric") return RADIOMETRIC;
  if (m == "blend") return BLEND;
  throw UsageError("--model must be radiometric or blend, not '" + m + "'");
}

const char* ModelName(ReflectanceModel model) { return model == BLEND ? "blend" : "radiometric"; }

FitOptions FitOptionsFlags(Args& args, ReflectanceModel model) {
  FitOptions o;
  o.model = model;
  o.num_lobes = static_cast<int>(args.Int("--lobes", o.num_lobes));
  o.dark_threshold = args.Double("--dark", o.dark_threshold);
  o.saturation_threshold = args.Double("--saturation", o.saturation_threshold);
  o.min_cos_light = args.Double("--min-cos-light", o.min_cos_light);
  o.min_cos_view = args.Double("--min-cos-view", o.min_cos_view);
  o.min_observations = static_cast<int>(args.Int("--fit-min-observations", o.min_observations));
  if (args.Flag("--no-multistart")) o.multi_start = false;
  if (std::string e = o.Check(); !e.empty()) throw UsageError(e);
  return o;
}

ClassifyOptions ClassifyOptionsFlags(Args& args, bool have_observations) {
  ClassifyOptions o;
  const std::string metric = args.Value("--metric", have_observations ? "observations" : "brdf");
  if (metric == "observations") {
    if (!have_observations) throw UsageError("--metric observations needs --observations (a signature alone has none)");
    o.metric = ClassifyOptions::Metric::kObservations;
  } else if (metric == "brdf") {
    o.metric = ClassifyOptions::Metric::kBrdf;
  } else if (metric == "parameter") {
    o.metric = ClassifyOptions::Metric::kParameter;
  } else {
    throw UsageError("--metric must be observations, brdf or parameter, not '" + metric + "'");
  }
  o.unknown_distance = args.Double("--unknown-distance", o.unknown_distance);
  o.ambiguity_margin = args.Double("--ambiguity-margin", o.ambiguity_margin);
  o.unknown_error = args.Double("--unknown-error", o.unknown_error);
  o.unknown_excess_ratio = args.Double("--unknown-excess", o.unknown_excess_ratio);
  o.unknown_excess_min = args.Double("--unknown-excess-min", o.unknown_excess_min);
  o.ambiguity_error_margin = args.Double("--ambiguity-error-margin", o.ambiguity_error_margin);
  o.min_observations = static_cast<int>(args.Int("--min-observations", o.min_observations));
  o.min_points = static_cast<int>(args.Int("--min-points", o.min_points));
  if (std::string e = o.Check(); !e.empty()) throw UsageError(e);
  return o;
}

SignatureSource SignatureSourceFlags(Args& args) {
  SignatureSource source;
  source.signature_path = args.Value("--signature");
  source.observations_path = args.Value("--observations");
  if (source.signature_path.has_value() == source.observations_path.has_value()) {
    throw UsageError("give exactly one of --signature and --observations");
  }
  source.model = ModelFlag(args);
  source.fit_options = FitOptionsFlags(args, source.model);
  return source;
}

RegionObservations ReadObservations(const std::string& path) {
  RegionObservations observations;
  try {
    ReadMessage(path, &observations);
  } catch (const MessageIoError& e) {
    throw Failure(e.what());
  }
  return observations;
}

Signature ReadSignature(const std::string& path) {
  Signature signature;
  try {
    ReadMessage(path, &signature);
  } catch (const MessageIoError& e) {
    throw Failure(e.what());
  }
  if (std::string e = ValidateSignature(signature); !e.empty()) throw Failure(path + ": " + e);
  return signature;
}

FitResult FitOrFail(const RegionObservations& observations, const FitOptions& options,
                    const std::string& what) {
  FitResult result = FitRegion(observations, options);
  if (!result.ok()) {
    throw Failure(what + ": " + result.report.status() + ": " + result.report.message());
  }
  return result;
}

std::string DescribeSignature(const Signature& s) {
  std::ostringstream out;
  out << Format("  specular colour  %8.4f %8.4f %8.4f\n", s.specular_color().r(),
                s.specular_color().g(), s.specular_color().b());
  out << Format("  diffuse colour   %8.4f %8.4f %8.4f\n", s.diffuse_color().r(),
                s.diffuse_color().g(), s.diffuse_color().b());
  for (int i = 0; i < s.lobes_size(); ++i) {
    const Lobe& l = s.lobes(i);
    if (l.cxy() == 0 && l.cz() == 0) {
      out << "  lobe " << i + 1 << "           dead\n";
      continue;
    }
    out << "  lobe " << i + 1 << Format("  cxy %8.4f  cz %8.4f  n %9.2f\n", l.cxy(), l.cz(), l.n());
  }
  char line[128];
  std::snprintf(line, sizeof line, "  diffuse lobe     cd %8.4f  n  %8.4f\n", s.diffuse().cd(), s.diffuse().n());
  out << line;
  return out.str();
}

std::string DescribeFitReport(const FitReport& r) {
  std::ostringstream out;
  char line[256];
  std::snprintf(line, sizeof line, "fit: %s after %u iterations over %u starts, %.3f s (%s)\n",
                r.status().c_str(), r.iterations(), r.starts(), r.seconds(), r.message().c_str());
  out << line;
  std::snprintf(line, sizeof line,
                "observations: %llu used of %llu; excluded %llu invalid, %llu shadowed, %llu "
                "grazing, %llu saturated, %llu dark\n",
                (unsigned long long)r.observations_used(), (unsigned long long)r.observations_total(),
                (unsigned long long)r.excluded_invalid(), (unsigned long long)r.excluded_shadowed(),
                (unsigned long long)r.excluded_grazing(), (unsigned long long)r.excluded_saturated(),
                (unsigned long long)r.excluded_dark());
  out << line;
  if (r.observations_used() > 0 && r.status() != "insufficient_data") {
    std::snprintf(line, sizeof line, "residual: rmse %.5f per channel (%.2f%% of the signal), cost %.6g\n",
                  r.rmse(), 100 * r.relative_rmse(), r.cost());
    out << line;
  }
  return out.str();
}

std::string DescribeClassification(const Classification& c) {
  std::ostringstream out;
  char line[256];
  if (c.status() == "known") {
    std::snprintf(line, sizeof line, "%s (known): distance %.3f, confidence %.2f\n",
                  c.material().c_str(), c.distance(), c.confidence());
  } else {
    std::snprintf(line, sizeof line, "%s: %s (confidence %.2f)\n", c.status().c_str(),
                  c.reason().c_str(), c.confidence());
  }
  out << line;
  if (c.metric() == "observations" && c.observations_compared() + c.observations_outliers() > 0) {
    std::snprintf(line, sizeof line,
                  "observations: %llu compared, %llu outliers to the region's own fit (its error %.3f); "
                  "hemisphere covered %.0f%%, nearest to the mirror direction %.1f deg\n",
                  static_cast<unsigned long long>(c.observations_compared()),
                  static_cast<unsigned long long>(c.observations_outliers()), c.own_fit_error(),
                  100 * c.coverage(), c.min_half_angle_deg());
    out << line;
  }
  if (c.nearest_size() > 0) {
    out << "nearest:";
    for (const Candidate& n : c.nearest()) {
      std::snprintf(line, sizeof line, "  %s %.3f", n.material().c_str(), n.distance());
      out << line;
    }
    out << "\n";
  }
  return out.str();
}

}  // namespace matscan::cli
