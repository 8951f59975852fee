// matscan-rig-sim: the simulated rig (rig_agent/sim/rig_sim.h).
#include <string>
#include <vector>

#include "rig_agent/sim/rig_sim.h"

int main(int argc, char** argv) { return matscan::RunRigSim(std::vector<std::string>(argv + 1, argv + argc)); }
