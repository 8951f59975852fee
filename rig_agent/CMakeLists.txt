# The rig agent (issue 5) and, in sim/, the simulated rig it is tested against.
add_subdirectory(sim)
