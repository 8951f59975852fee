// matscan-rig-sim: the simulated rig (rig_agent/sim/rig_sim.h).
#include "ops/cli/args.h"
#include "rig_agent/sim/rig_sim.h"

int main(int argc, char** argv) { return matscan::cli::RunProgram("matscan-rig-sim", matscan::RunRigSim, argc, argv); }
