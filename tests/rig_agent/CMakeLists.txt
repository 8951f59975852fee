matscan_add_test(matscan_rig_agent_test SOURCES plan_spool_test.cc LIBS matscan_rig_agent matscan_geometry matscan_storage)

# The agent against the real simulator (both real processes, loopback).
matscan_add_test(matscan_agent_sim_test SOURCES agent_sim_test.cc LIBS matscan_proto matscan_storage PkgConfig::MODBUS
  LABELS integration)
matscan_uses_rig_programs(matscan_agent_sim_test)

# Whole scans of the scene library against the renderer's ground truth.
matscan_add_test(matscan_scan_test SOURCES scan_test.cc
  LIBS matscan_proto matscan_geometry matscan_render matscan_scene PkgConfig::MODBUS
  LABELS slow)
matscan_uses_rig_programs(matscan_scan_test)

# Classification on rendered captures, every material's points from the truth.
matscan_add_test(matscan_classify_rendered_test SOURCES classify_rendered_test.cc
  LIBS matscan_proto matscan_geometry matscan_reflectance matscan_render matscan_scene PkgConfig::MODBUS
  LABELS slow)
matscan_uses_rig_programs(matscan_classify_rendered_test)
