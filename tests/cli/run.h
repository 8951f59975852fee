#pragma once
// Runs the real matscan binary and captures what it printed and its exit code.

#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "tests/child_process.h"

namespace matscan::testing {

struct Run {
  int code = -1;
  std::string out, err;
};

inline std::string Slurp(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// `args` is appended to the binary's path as shell words.
inline Run Matscan(const std::string& args) {
  const std::string base = "/tmp/matscan_cli_" + std::to_string(::getpid());
  const std::string cmd = std::string(MATSCAN_CLI) + " " + args + " >" + base + ".out 2>" + base + ".err";
  const int status = std::system(cmd.c_str());
  Run r;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = Slurp(base + ".out");
  r.err = Slurp(base + ".err");
  std::remove((base + ".out").c_str());
  std::remove((base + ".err").c_str());
  return r;
}

// Runs the program argv[0] with `argv` (no shell); stdout and stderr go
// through files under `dir`.
inline Run MatscanArgvOf(const std::vector<std::string>& argv, const std::string& dir) {
  ChildIo io;
  io.stdout_path = dir + "/matscan.out";
  io.stderr_path = dir + "/matscan.err";
  Run r;
  r.code = Child(argv, io).Wait();
  r.out = Slurp(io.stdout_path);
  r.err = Slurp(io.stderr_path);
  return r;
}

// Runs the binary with `args` as its argv (no shell: SQL and quotes pass as
// they are); stdout and stderr go through files under `dir`.
inline Run MatscanArgv(const std::vector<std::string>& args, const std::string& dir) {
  std::vector<std::string> argv = {MATSCAN_CLI};
  argv.insert(argv.end(), args.begin(), args.end());
  return MatscanArgvOf(argv, dir);
}

inline int Lines(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

}  // namespace matscan::testing
