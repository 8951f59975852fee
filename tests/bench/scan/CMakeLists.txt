# Issue 5's goals, measured with the real programs: geometry time and quality
# of one 8-view 1280x960 object, capture overhead at time-scale 1.
matscan_add_benchmark(matscan_scan_benchmark SOURCES scan_benchmark.cc
  LIBS matscan_proto matscan_geometry matscan_render matscan_scene PkgConfig::MODBUS GTest::gtest)
target_compile_definitions(matscan_scan_benchmark PRIVATE
  MATSCAN_RIG_SIM_PATH="$<TARGET_FILE:matscan-rig-sim>"
  MATSCAN_RIG_AGENT_PATH="$<TARGET_FILE:matscan-rig-agent>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>"
  MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(matscan_scan_benchmark matscan-rig-sim matscan-rig-agent matscan)
