# Issue 15's goals: classification on rendered captures (perfect segmentation
# from the renderer's truth), the observations metric against the BRDF
# metric on the same regions, and the time per region.
matscan_add_benchmark(matscan_classify_benchmark SOURCES classify_benchmark.cc
  LIBS matscan_proto matscan_geometry matscan_reflectance matscan_render matscan_scene GTest::gtest)
matscan_uses_rig_programs(matscan_classify_benchmark)
