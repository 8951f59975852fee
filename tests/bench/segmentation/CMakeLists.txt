# Segmentation and HAC against their peers, measured in the same run:
# OpenCV's GraphSegmentation (single image) and scipy's linkage (HAC).
matscan_add_benchmark(matscan_segmentation_benchmark
  SOURCES segmentation_benchmark.cc
  LIBS matscan_segmentation ${OpenCV_LIBS})
target_include_directories(matscan_segmentation_benchmark SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(matscan_segmentation_benchmark PRIVATE
  MATSCAN_SCIPY_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/scipy_hac.py")
