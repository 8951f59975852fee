// matscan fit: one region's observations -> signature and fit report.

#include <cstdio>

#include "ops/cli/reflectance_flags.h"
#include "proto/message_io.h"

namespace matscan::cli {
namespace {

const char kHelp[] =
    "usage: matscan fit --observations F [--model radiometric|blend] [--lobes 1..3]\n"
    "                   [--out signature.json|.pb] [--json] [fit flags]\n\n"
    "Fits the cosine-lobe reflectance model (thesis ch. 6-7) to every observation of\n"
    "one region (a matscan.RegionObservations file, .pb or .json) and prints the\n"
    "canonical signature and how the fit ended.\n\n"
    "  --observations F   the region's observations (required)\n"
    "  --model M          radiometric (default): I = E uz (fs c_spec + fd c_diff);\n"
    "                     blend: the thesis's eq. 6.6, I = (fs c_spec + fd c_diff) / (fs + fd)\n"
    "  --lobes N          specular lobes to fit, 1..3 (default 3)\n"
    "  --out F            also write the signature (.json or .pb)\n"
    "  --json             print {\"report\": FitReport, \"signature\": Signature} as JSON\n"
    "fit flags (defaults in brackets):\n"
    "  --dark X           exclude observations whose every channel is below X [0.004]\n"
    "  --saturation X     exclude observations with a channel at or above X [0.98]\n"
    "  --min-cos-light X  exclude light directions with local z <= X (shadowed) [0.1]\n"
    "  --min-cos-view X   exclude view directions with local z <= X (grazing) [0.1]\n"
    "  --fit-min-observations N  fewer usable observations: insufficient data [40]\n"
    "  --no-multistart    only the forward-lobe start (faster, less robust)\n\n"
    "examples:\n"
    "  matscan fit --observations region.pb\n"
    "  matscan fit --observations region.json --model blend --out sig.json --json\n\n"
    "exit status: 0 fitted, 1 bad file or no usable fit (insufficient data), 2 bad usage\n";

}  // namespace

int RunFit(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kHelp)) return 0;
  Args args(argv);
  const std::string path = args.Require("--observations");
  const ReflectanceModel model = ModelFlag(args);
  const FitOptions options = FitOptionsFlags(args, model);
  const std::optional<std::string> out = args.Value("--out");
  const bool json = args.Flag("--json");
  args.Finish();

  const RegionObservations observations = ReadObservations(path);
  const FitResult result = FitRegion(observations, options);
  if (json) {
    std::printf("{\"report\": %s,\n \"signature\": %s}\n", ToJson(result.report).c_str(),
                result.ok() ? ToJson(result.signature).c_str() : "null");
  } else {
    std::fputs(DescribeFitReport(result.report).c_str(), stdout);
    if (result.ok()) {
      std::printf("signature (%s form, canonical):\n%s", ModelName(model),
                  DescribeSignature(result.signature).c_str());
    }
  }
  if (!result.ok()) {
    throw Failure(path + ": " + result.report.status() + ": " + result.report.message());
  }
  if (out) WriteMessage(*out, result.signature);
  return 0;
}

}  // namespace matscan::cli
