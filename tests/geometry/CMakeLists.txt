matscan_add_test(matscan_geometry_test SOURCES geometry_test.cc LIBS matscan_geometry matscan_storage ${OpenCV_LIBS})
target_include_directories(matscan_geometry_test SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
# Normals on analytic clouds (no OpenCV: a small, fast translation unit).
matscan_add_test(matscan_surface_test SOURCES surface_test.cc LIBS matscan_geometry)
