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

# Signature consistency: each training material on four shapes and poses.
matscan_add_benchmark(matscan_consistency_benchmark SOURCES consistency_benchmark.cc
  LIBS matscan_proto matscan_geometry matscan_analysis matscan_render matscan_scene matscan_segmentation PkgConfig::MODBUS
  ${OpenCV_LIBS})
target_include_directories(matscan_consistency_benchmark SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(matscan_consistency_benchmark PRIVATE
  MATSCAN_RIG_SIM_PATH="$<TARGET_FILE:matscan-rig-sim>"
  MATSCAN_RIG_AGENT_PATH="$<TARGET_FILE:matscan-rig-agent>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>"
  MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(matscan_consistency_benchmark matscan-rig-sim matscan-rig-agent matscan)
