# Issue 10's goals over the catalogue of scenes (the real programs, the
# renderer's truth; PCL's RegionGrowingRGB as the peer).
matscan_add_benchmark(matscan_analysis_benchmark SOURCES analysis_benchmark.cc
  LIBS matscan_proto matscan_geometry matscan_analysis matscan_render matscan_scene PkgConfig::MODBUS ${PCL_LIBRARIES})
target_include_directories(matscan_analysis_benchmark SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(matscan_analysis_benchmark PRIVATE ${PCL_DEFINITIONS}
  MATSCAN_RIG_SIM_PATH="$<TARGET_FILE:matscan-rig-sim>"
  MATSCAN_RIG_AGENT_PATH="$<TARGET_FILE:matscan-rig-agent>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>"
  MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(matscan_analysis_benchmark matscan-rig-sim matscan-rig-agent matscan)
