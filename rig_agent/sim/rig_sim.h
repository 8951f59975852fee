#pragma once
// matscan-rig-sim: the whole simulated rig in one process - the Modbus
// controller and the camera over one scene. The program's main is a thin
// wrapper around RunRigSim.

#include <string>
#include <vector>

namespace matscan {

// Runs the program with argv[1..]: parses the flags, serves until SIGINT,
// SIGTERM or "quit" on stdin, returns the exit code (0, 1 failure, 2 usage).
int RunRigSim(const std::vector<std::string>& args);

}  // namespace matscan
