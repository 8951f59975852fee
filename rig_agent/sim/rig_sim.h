#pragma once
// matscan-rig-sim: the whole simulated rig in one process - the Modbus
// controller and the camera over one scene. The program's main is a thin
// wrapper around RunRigSim.

#include <string>
#include <vector>

namespace matscan {

// Runs the program with argv[1..]: parses the flags, serves until SIGINT,
// SIGTERM or "quit" on stdin and returns 0. Throws cli::UsageError for bad
// usage (exit 2 under cli::RunProgram) and any other exception for a bad
// scene or an address it cannot bind (exit 1).
int RunRigSim(const std::vector<std::string>& args);

}  // namespace matscan
