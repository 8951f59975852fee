#include <cstdlib>

#include "ops/cli/cli.h"

namespace matscan::cli {

std::string DatabasePath(Args& args) {
  if (std::optional<std::string> db = args.Value("--db")) return *db;
  if (const char* env = std::getenv("MATSCAN_DB"); env && *env) return env;
  return "matscan.db";
}

}  // namespace matscan::cli
