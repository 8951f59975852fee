# The vision and reflectance library the workers run. No ZeroMQ, no SQLite.

# The default training set is a text proto in the repo, embedded in the
# library so every binary has it without a data path.
set(MATSCAN_DEFAULT_TRAINING_SET ${CMAKE_CURRENT_SOURCE_DIR}/data/default_training_set.txtpb)
file(READ ${MATSCAN_DEFAULT_TRAINING_SET} MATSCAN_DEFAULT_TRAINING_SET_TEXT)
configure_file(training/default_training_set_data.cc.in
  ${CMAKE_CURRENT_BINARY_DIR}/default_training_set_data.cc @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${MATSCAN_DEFAULT_TRAINING_SET})

add_library(matscan_reflectance
  reflectance/brdf.cc
  reflectance/fit.cc
  reflectance/lobe_kernel.cc
  reflectance/synthetic.cc
  reflectance/classify.cc
  reflectance/observation_match.cc
  training/training_set.cc
  ${CMAKE_CURRENT_BINARY_DIR}/default_training_set_data.cc)
target_include_directories(matscan_reflectance PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_reflectance
  PUBLIC matscan_proto
  PRIVATE Ceres::ceres Eigen3::Eigen)

# The transcendental loops: fast-math for glibc's vector exp/log (see lobe_kernel.h).
set_source_files_properties(reflectance/lobe_kernel.cc PROPERTIES COMPILE_OPTIONS "-O3;-ffast-math")

add_subdirectory(image)
add_subdirectory(geometry)
# Image-stack segmentation and HAC region merging (thesis ch. 2.1.2, 4, 5).
add_subdirectory(segmentation)
# The object analysis: from a Dataset to its material map (thesis ch. 8, 9).
add_subdirectory(analysis)

# The worker library: everything a worker process runs.
add_library(matscan_worker INTERFACE)
target_link_libraries(matscan_worker INTERFACE matscan_reflectance matscan_geometry matscan_segmentation matscan_analysis)

# The task kinds, and the worker process that runs them for a coordinator
# (service/: the one place under worker/ that speaks ZeroMQ; the algorithm
# libraries above never do).
add_subdirectory(tasks)
add_subdirectory(service)
