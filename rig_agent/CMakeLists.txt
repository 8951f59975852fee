# The rig agent: Modbus driver of the controller contract, camera client,
# capture plans, spool; matscan-rig-agent. (sim/: the simulated rig.)
add_library(matscan_rig_agent
  rig_client.cc camera_client.cc capture_plan.cc spool.cc capture_session.cc)
target_include_directories(matscan_rig_agent PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_rig_agent
  PUBLIC matscan_proto
  PRIVATE matscan_storage PkgConfig::MODBUS PkgConfig::ZMQ)

add_executable(matscan-rig-agent main.cc)
target_link_libraries(matscan-rig-agent PRIVATE matscan_rig_agent matscan_args matscan_upload_client)

# The simulated rig the agent is tested against.
add_subdirectory(sim)
install(TARGETS matscan-rig-agent RUNTIME DESTINATION bin)
