matscan_add_test(matscan_rig_agent_test SOURCES plan_spool_test.cc LIBS matscan_rig_agent matscan_geometry matscan_storage)

# The agent against the real simulator (both real processes, loopback).
matscan_add_test(matscan_agent_sim_test SOURCES agent_sim_test.cc LIBS matscan_proto matscan_storage PkgConfig::MODBUS
  LABELS integration)
target_compile_definitions(matscan_agent_sim_test PRIVATE
  MATSCAN_RIG_SIM_PATH="$<TARGET_FILE:matscan-rig-sim>"
  MATSCAN_RIG_AGENT_PATH="$<TARGET_FILE:matscan-rig-agent>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>"
  MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(matscan_agent_sim_test matscan-rig-sim matscan-rig-agent matscan)

# Whole scans of the scene library against the renderer's ground truth.
matscan_add_test(matscan_scan_test SOURCES scan_test.cc
  LIBS matscan_proto matscan_geometry matscan_render matscan_scene PkgConfig::MODBUS
  LABELS slow)
target_compile_definitions(matscan_scan_test PRIVATE
  MATSCAN_RIG_SIM_PATH="$<TARGET_FILE:matscan-rig-sim>"
  MATSCAN_RIG_AGENT_PATH="$<TARGET_FILE:matscan-rig-agent>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>"
  MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(matscan_scan_test matscan-rig-sim matscan-rig-agent matscan)

# Classification on rendered captures, every material's points from the truth.
matscan_add_test(matscan_classify_rendered_test SOURCES classify_rendered_test.cc
  LIBS matscan_proto matscan_geometry matscan_reflectance matscan_render matscan_scene PkgConfig::MODBUS
  LABELS slow)
target_compile_definitions(matscan_classify_rendered_test PRIVATE
  MATSCAN_RIG_SIM_PATH="$<TARGET_FILE:matscan-rig-sim>"
  MATSCAN_RIG_AGENT_PATH="$<TARGET_FILE:matscan-rig-agent>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>"
  MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(matscan_classify_rendered_test matscan-rig-sim matscan-rig-agent matscan)
