#include <cstdlib>

#include "ops/cli/cli.h"

namespace matscan::cli {

std::string DatabasePath(Args& args) {
  if (std::optional<std::string> db = args.Value("--db")) return *db;
  if (const char* env = std::getenv("MATSCAN_DB"); env && *env) return env;
  return "matscan.db";
}

std::string ReadDatabasePath(Args& args) {
  if (args.Has("--db") && args.Has("--data")) throw UsageError("--db and --data are exclusive");
  if (std::optional<std::string> data = args.Value("--data")) return *data + "/matscan.db";
  return DatabasePath(args);
}

}  // namespace matscan::cli
