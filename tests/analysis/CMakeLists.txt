# The object analysis on synthetic Datasets (unit) and `matscan analyze` end
# to end on a capture of the simulated rig (integration).
matscan_add_test(matscan_analysis_test SOURCES analysis_test.cc LIBS matscan_analysis ${PCL_LIBRARIES})
target_include_directories(matscan_analysis_test SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(matscan_analysis_test PRIVATE ${PCL_DEFINITIONS})

matscan_add_test(matscan_analyze_cli_test SOURCES analyze_cli_test.cc
  LIBS matscan_proto matscan_geometry matscan_image matscan_analysis matscan_render matscan_scene PkgConfig::MODBUS
  LABELS integration)
matscan_uses_rig_programs(matscan_analyze_cli_test)
