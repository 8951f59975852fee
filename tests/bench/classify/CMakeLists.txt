# Issue 15's goals: classification on rendered captures (perfect segmentation
# from the renderer's truth), the observations metric against the BRDF
# metric on the same regions, and the time per region.
matscan_add_benchmark(matscan_classify_benchmark SOURCES classify_benchmark.cc
  LIBS matscan_proto matscan_geometry matscan_reflectance matscan_render matscan_scene GTest::gtest)
target_compile_definitions(matscan_classify_benchmark PRIVATE
  MATSCAN_RIG_SIM_PATH="$<TARGET_FILE:matscan-rig-sim>"
  MATSCAN_RIG_AGENT_PATH="$<TARGET_FILE:matscan-rig-agent>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>"
  MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(matscan_classify_benchmark matscan-rig-sim matscan-rig-agent matscan)
