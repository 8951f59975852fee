// matscan-vision: the `matscan` commands that need the vision and reflectance
// libraries (OpenCV, PCL, Ceres). `matscan fit ...` runs it with the same
// words (ops/cli/main.cc), so its commands behave as `matscan`'s; it is not
// meant to be run by hand.

#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "ops/cli/cli.h"

int main(int argc, char** argv) {
  using namespace matscan::cli;
  struct Vision {
    const char* name;
    int (*run)(const std::vector<std::string>&);
  };
  static const Vision kCommands[] = {
      {"fit", RunFit},           {"classify", RunClassify},       {"train", RunTrain},
      {"demo", RunDemo},         {"dataset", RunDataset},         {"export-cloud", RunExportCloud},
      {"observations", RunObservations}, {"segment", RunSegment}, {"cluster", RunCluster},
      {"render", RunRender},     {"analyze", RunAnalyze},         {"evaluate", RunEvaluate},
  };
  if (argc >= 2) {
    for (const Vision& c : kCommands) {
      if (std::strcmp(argv[1], c.name) == 0) {
        return RunProgram(std::string("matscan ") + c.name, c.run, std::vector<std::string>(argv + 2, argv + argc));
      }
    }
  }
  std::fprintf(stderr, "matscan-vision: run it as `matscan COMMAND` (see matscan help)\n");
  return 2;
}
