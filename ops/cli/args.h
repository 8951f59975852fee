#pragma once
// Command-line flags shared by every matscan program (the `matscan` CLI,
// matscan-rig-agent, matscan-rig-sim, ...).
//
// Conventions (ARCHITECTURE.md "Programs"): exit 0 on success, 2 on bad usage
// (UsageError), 1 on failure (any other exception); the error is one line
// naming what was wrong.

#include <optional>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace matscan::cli {

// Bad usage: unknown flag, missing value, unparsable number. Exit code 2.
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A failure that is not the user's usage: bad file contents, a failed fit,
// a database error. Exit code 1. (Other exceptions are treated the same.)
class Failure : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Flags of one subcommand: `--name value`, `--name=value`, repeated values
// (`--images a.png b.png`), boolean `--json`. Every flag a command reads is
// consumed; Finish() rejects whatever is left.
class Args {
 public:
  explicit Args(std::vector<std::string> argv);

  bool Has(const std::string& flag) const;
  // A boolean flag (no value).
  bool Flag(const std::string& flag);
  std::optional<std::string> Value(const std::string& flag);
  std::string Value(const std::string& flag, const std::string& fallback);
  std::string Require(const std::string& flag);
  // The flag's value, "" when the flag is absent; given but empty (an unset
  // shell variable: `--batch "$B"`) is a UsageError, not "any".
  std::string Optional(const std::string& flag);
  // Every value after the flag up to the next flag.
  std::vector<std::string> Values(const std::string& flag);
  double Double(const std::string& flag, double fallback);
  long long Int(const std::string& flag, long long fallback);
  // The positional words (not flags) in order, consumed.
  std::vector<std::string> Positionals();
  // Throws UsageError naming the first argument nobody consumed.
  void Finish();

 private:
  struct Item {
    std::string text;
    bool used = false;
  };
  int Find(const std::string& flag) const;
  std::vector<Item> items_;
};

// "HOST:PORT" of `flag`; a port in 1..65535, or 0 too with `allow_zero`
// (an ephemeral port to bind). Throws UsageError naming the flag.
struct HostPort {
  std::string host;
  int port = 0;
};
HostPort ParseHostPort(const std::string& flag, const std::string& text, bool allow_zero);

// "WIDTHxHEIGHT" of `flag`, each 1..16384. Throws UsageError naming the flag.
void ParseSize(const std::string& flag, const std::string& text, uint32_t* width, uint32_t* height);

// Prints `text` when --help/-h is among `args`; returns true if it did.
bool PrintHelpIfAsked(const std::vector<std::string>& args, const char* text);

// Runs a program's body with the exit-code conventions: UsageError -> 2 with
// "<program>: <what> (see <program> --help)", any other exception -> 1 with
// "<program>: <what>".
// The first overload takes the words after the program (a subcommand's).
int RunProgram(const std::string& program, int (*body)(const std::vector<std::string>&),
               const std::vector<std::string>& args);
int RunProgram(const char* program, int (*body)(const std::vector<std::string>&), int argc, char** argv);

}  // namespace matscan::cli
