# matscan_segmentation: Felzenszwalb-Huttenlocher on any graph and on image
# stacks, HAC region merging, the thesis's pictures, label/image PNG I/O.
# OpenCV stays inside the .cc files; the headers use plain types.
add_library(matscan_segmentation
  graph_segmentation.cc
  image_segmentation.cc
  synthetic.cc
  hac.cc
  region_stats.cc
  image_io.cc
  visualize.cc)
target_include_directories(matscan_segmentation PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_segmentation PRIVATE ${OpenCV_LIBS})
target_include_directories(matscan_segmentation SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

# The hot loops: -O3 to vectorise the row loops, no math errno so sqrt
# vectorises, and no FMA contraction so that the float results round like
# the original program's (the reference tests compare partitions exactly).
set_source_files_properties(graph_segmentation.cc image_segmentation.cc
  PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno;-ffp-contract=off")
# HAC distance kernels: -O3 to vectorise (results do not depend on it).
set_source_files_properties(hac.cc PROPERTIES COMPILE_OPTIONS "-O3;-ffp-contract=off")
