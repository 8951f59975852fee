# The object analysis on synthetic Datasets (unit) and `matscan analyze` end
# to end on a capture of the simulated rig (integration).
matscan_add_test(matscan_analysis_test SOURCES analysis_test.cc LIBS matscan_analysis ${PCL_LIBRARIES})
target_include_directories(matscan_analysis_test SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(matscan_analysis_test PRIVATE ${PCL_DEFINITIONS})

matscan_add_test(matscan_analyze_cli_test SOURCES analyze_cli_test.cc
  LIBS matscan_proto matscan_geometry matscan_image matscan_render matscan_scene PkgConfig::MODBUS
  LABELS integration)
target_compile_definitions(matscan_analyze_cli_test PRIVATE
  MATSCAN_RIG_SIM_PATH="$<TARGET_FILE:matscan-rig-sim>"
  MATSCAN_RIG_AGENT_PATH="$<TARGET_FILE:matscan-rig-agent>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>"
  MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(matscan_analyze_cli_test matscan-rig-sim matscan-rig-agent matscan)
