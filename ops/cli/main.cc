// matscan: the operator CLI, one subcommand per job; each lives in its own
// cli_*.cc file and is listed in Commands(). Built twice: `matscan-tools` has
// every command; `matscan` (MATSCAN_CLI_JOBS_ONLY) has the job system's and
// execs `matscan-tools` beside it for the analysis commands, so the commands
// an operator runs again and again start without loading PCL, OpenCV and VTK.

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <string>
#include <vector>

#include "ops/cli/cli.h"

#ifdef MATSCAN_CLI_JOBS_ONLY
#define ANALYSIS(run) nullptr  // run by matscan-tools
#else
#define ANALYSIS(run) run
#endif

namespace matscan::cli {

const std::vector<Command>& Commands() {
  static const std::vector<Command> commands = {
      {"fit", "fit one region's observations to the reflectance model", ANALYSIS(RunFit)},
      {"classify", "name the material of a signature or of a region's observations", ANALYSIS(RunClassify)},
      {"train", "list, add, remove, import and export the training set", ANALYSIS(RunTrain)},
      {"demo", "the main job: train on the default swatches, classify held-out ones", ANALYSIS(RunDemo)},
      {"dataset", "turn a capture directory into the capture Dataset (3D points, observations)", ANALYSIS(RunDataset)},
      {"export-cloud", "write a Dataset's point cloud as PLY", ANALYSIS(RunExportCloud)},
      {"observations", "write the observations of a Dataset's points (input of fit)", ANALYSIS(RunObservations)},
      {"segment", "segment an image stack into likely-same-material regions", ANALYSIS(RunSegment)},
      {"cluster", "merge a segmentation's regions by HAC of their intensity strips", ANALYSIS(RunCluster)},
      {"render", "render one frame of a simulated-rig scene (no server)", ANALYSIS(RunRender)},
      {"analyze", "the material map of one scanned object (segment, fit, classify)", ANALYSIS(RunAnalyze)},
      {"evaluate", "judge a material map against a simulated scene's truth", ANALYSIS(RunEvaluate)},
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

// Runs the command in matscan-tools, in this program's directory, with the
// same words; returns only if it cannot. The directory is /proc/self/exe's,
// else argv[0]'s when it names one, else matscan-tools is looked up on PATH
// (never the working directory's).
int RunInTools(const std::string& name, char** argv) {
  std::error_code error;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", error);
  const std::string program = argv[0];
  std::string tools;
  if (!error) {
    tools = (self.parent_path() / "matscan-tools").string();
  } else if (program.find('/') != std::string::npos) {
    tools = (std::filesystem::path(program).parent_path() / "matscan-tools").string();
  }
  if (tools.empty()) {
    argv[0] = const_cast<char*>("matscan-tools");
    ::execvp("matscan-tools", argv);
    tools = "matscan-tools (on PATH)";
  } else {
    argv[0] = const_cast<char*>(tools.c_str());
    ::execv(tools.c_str(), argv);
  }
  std::fprintf(stderr, "matscan %s: %s: cannot run it (%s); the analysis commands live there, beside matscan\n",
               name.c_str(), tools.c_str(), std::strerror(errno));
  return 1;
}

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
    if (command.run == nullptr) return RunInTools(name, argv);
    return matscan::cli::RunProgram(std::string("matscan ") + command.name, command.run,
                                    std::vector<std::string>(argv + 2, argv + argc));
  }
  std::fprintf(stderr, "matscan: unknown command '%s' (see matscan help)\n", name.c_str());
  return 2;
}
