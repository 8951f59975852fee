# Issue 5's goals, measured with the real programs: geometry time and quality
# of one 8-view 1280x960 object, capture overhead at time-scale 1.
matscan_add_benchmark(matscan_scan_benchmark SOURCES scan_benchmark.cc
  LIBS matscan_proto matscan_geometry matscan_render matscan_scene PkgConfig::MODBUS GTest::gtest)
# Where a scan's normal error is (by size, part, distance to creases and
# edges), for one scene captured once and rebuilt with other options.
matscan_add_benchmark(matscan_scan_diagnose SOURCES scan_diagnose.cc
  LIBS matscan_proto matscan_geometry matscan_render matscan_scene PkgConfig::MODBUS)
foreach(target matscan_scan_benchmark matscan_scan_diagnose)
  matscan_uses_rig_programs(${target})
endforeach()
