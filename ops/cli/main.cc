// matscan: the operator CLI. One subcommand per job; each lives in its own
// cli_*.cc file and is listed in Commands(). The job system's commands run in
// this binary, which links no vision library, so they start in milliseconds;
// the image and reflectance commands (run == nullptr) are in matscan-vision
// beside it (vision_main.cc), which this one executes with the same words:
// loading OpenCV, PCL, VTK and Ceres alone takes ~0.3 s.

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <exception>
#include <string>
#include <vector>

#include "ops/cli/cli.h"

namespace matscan::cli {

const std::vector<Command>& Commands() {
  static const std::vector<Command> commands = {
      {"fit", "fit one region's observations to the reflectance model", nullptr},
      {"classify", "name the material of a signature or of a region's observations", nullptr},
      {"train", "list, add, remove, import and export the training set", nullptr},
      {"demo", "the main job: train on the default swatches, classify held-out ones", nullptr},
      {"dataset", "turn a capture directory into the capture Dataset (3D points, observations)", nullptr},
      {"export-cloud", "write a Dataset's point cloud as PLY", nullptr},
      {"observations", "write the observations of a Dataset's points (input of fit)", nullptr},
      {"segment", "segment an image stack into likely-same-material regions", nullptr},
      {"cluster", "merge a segmentation's regions by HAC of their intensity strips", nullptr},
      {"render", "render one frame of a simulated-rig scene (no server)", nullptr},
      {"analyze", "the material map of one scanned object (segment, fit, classify)", nullptr},
      {"evaluate", "judge a material map against a simulated scene's truth", nullptr},
      {"submit", "upload capture directories to a coordinator (a batch, one object each)", RunSubmit},
      {"status", "the dashboard: batches, tasks, workers, progress, failures; an object's tasks", RunStatus},
      {"watch", "the dashboard live, redrawn in place, until the batch ends", RunWatch},
      {"cancel", "cancel an object, or a batch's active objects, on a coordinator", RunCancel},
      {"retry", "run a DEAD task, an object's DEAD and cancelled tasks, or every DEAD task again", RunRetry},
      {"batch", "submit a batch of captures; list the batches with their objects by state", RunBatch},
      {"objects", "the objects, by batch, state and material, from the database", RunObjects},
      {"show", "an object's stored material map: regions, shares, stage times, files", RunShow},
      {"export", "write an object's stored map, PLY, pictures or JSON as files", RunExport},
      {"query", "run one read-only SQL statement against the database", RunQuery},
      {"workers", "the workers a coordinator has seen, from its database", RunWorkers},
      {"keys", "CURVE keys: generate, allow, revoke and list clients of a coordinator", RunKeys},
  };
  return commands;
}

}  // namespace matscan::cli

namespace {

void PrintUsage(FILE* out) {
  std::fprintf(out,
               "matscan: material segmentation and classification (J. L. Wong, MIT 2013)\n\n"
               "usage: matscan <command> [flags]    (matscan <command> --help for its flags)\n\n"
               "commands:\n");
  for (const auto& c : matscan::cli::Commands()) std::fprintf(out, "  %-13s %s\n", c.name, c.summary);
  std::fprintf(out,
               "\nexamples:\n"
               "  matscan train import --default\n"
               "  matscan fit --observations region.pb --json\n"
               "  matscan classify --observations region.pb\n"
               "  matscan demo --db /tmp/demo.db\n"
               "  matscan keys generate --data /var/lib/matscan\n"
               "  matscan objects --data /var/lib/matscan --material leather --min-share 0.2\n\n"
               "exit status: 0 success, 2 bad usage, 1 failure\n");
}

// Replaces this process with matscan-vision beside it (same argv after the
// program name); returns only when that fails.
int RunVision(char** argv) {
  std::error_code error;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", error);
  const std::string vision = (error ? std::filesystem::path(argv[0]) : self).parent_path() / "matscan-vision";
  argv[0] = const_cast<char*>(vision.c_str());
  ::execv(vision.c_str(), argv);
  std::fprintf(stderr, "matscan %s: cannot run %s (the image and reflectance commands): %s\n", argv[1],
               vision.c_str(), std::strerror(errno));
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    PrintUsage(stderr);
    return 2;
  }
  const std::string name = argv[1];
  if (name == "help" || name == "--help" || name == "-h") {
    PrintUsage(stdout);
    return 0;
  }
  if (name == "version" || name == "--version") {
    std::printf("matscan 0.1.0\n");
    return 0;
  }
  for (const auto& command : matscan::cli::Commands()) {
    if (name != command.name) continue;
    if (command.run == nullptr) return RunVision(argv);
    return matscan::cli::RunProgram(std::string("matscan ") + command.name, command.run,
                                    std::vector<std::string>(argv + 2, argv + argc));
  }
  std::fprintf(stderr, "matscan: unknown command '%s' (see matscan help)\n", name.c_str());
  return 2;
}
