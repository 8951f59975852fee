#pragma once
// The `matscan` operator CLI: its subcommands (flags: ops/cli/args.h).

#include <string>
#include <vector>

#include "ops/cli/args.h"

namespace matscan {
class TrainingSample;
namespace storage {
class Database;
}
}  // namespace matscan

namespace matscan::cli {

// The database path: --db, else $MATSCAN_DB, else ./matscan.db.
std::string DatabasePath(Args& args);

// The database a read-only command reads: --db FILE, or --data DIR (a
// coordinator's data directory: DIR/matscan.db), else as DatabasePath.
// Both flags: UsageError.
std::string ReadDatabasePath(Args& args);

// Adds `sample` (canonicalised) to the material `name` of `db` in one
// transaction, creating the material with `family` and `source` when it is
// new (an existing material keeps its own); returns the material's samples
// now. Throws Failure naming the database on a storage error.
long long AddTrainingSample(storage::Database& db, const std::string& db_path, const std::string& name,
                            const std::string& family, const std::string& source, const TrainingSample& sample);

// `s` as a JSON string literal: quoted, with quotes, backslashes and control
// characters escaped.
std::string JsonString(const std::string& s);

// A subcommand: runs with the words after its name; returns the exit code.
struct Command {
  const char* name;
  const char* summary;
  int (*run)(const std::vector<std::string>& args);
};

// The registered subcommands, in the order `matscan help` lists them.
const std::vector<Command>& Commands();

int RunFit(const std::vector<std::string>& args);
int RunClassify(const std::vector<std::string>& args);
int RunTrain(const std::vector<std::string>& args);
int RunDemo(const std::vector<std::string>& args);
int RunDataset(const std::vector<std::string>& args);
int RunExportCloud(const std::vector<std::string>& args);
int RunObservations(const std::vector<std::string>& args);
int RunSegment(const std::vector<std::string>& args);
int RunCluster(const std::vector<std::string>& args);
int RunRender(const std::vector<std::string>& args);
int RunAnalyze(const std::vector<std::string>& args);
int RunEvaluate(const std::vector<std::string>& args);
int RunSubmit(const std::vector<std::string>& args);
int RunStatus(const std::vector<std::string>& args);
int RunWatch(const std::vector<std::string>& args);
int RunCancel(const std::vector<std::string>& args);
int RunRetry(const std::vector<std::string>& args);
int RunShow(const std::vector<std::string>& args);
int RunExport(const std::vector<std::string>& args);
int RunQuery(const std::vector<std::string>& args);
int RunWorkers(const std::vector<std::string>& args);
int RunKeys(const std::vector<std::string>& args);
int RunObjects(const std::vector<std::string>& args);
int RunBatch(const std::vector<std::string>& args);
// `matscan batch submit` (cli_submit.cc: matscan submit with --batch required).
int RunBatchSubmit(const std::vector<std::string>& args);

}  // namespace matscan::cli
