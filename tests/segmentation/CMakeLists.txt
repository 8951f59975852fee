# Segmentation and HAC: unit tests against plain reference implementations,
# and CLI tests that run the real matscan binary.
add_library(matscan_segmentation_reference STATIC reference_felzenszwalb.cc)
target_include_directories(matscan_segmentation_reference PUBLIC ${PROJECT_SOURCE_DIR})
# The reference must round like the original program too (no FMA contraction).
target_compile_options(matscan_segmentation_reference PRIVATE -ffp-contract=off)

matscan_add_test(matscan_segmentation_test
  SOURCES graph_segmentation_test.cc stack_segmentation_test.cc
  LIBS matscan_segmentation matscan_segmentation_reference
  LABELS unit)

add_library(matscan_hac_reference STATIC reference_hac.cc)
target_include_directories(matscan_hac_reference PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_hac_reference PUBLIC matscan_segmentation)

matscan_add_test(matscan_hac_test
  SOURCES hac_test.cc
  LIBS matscan_segmentation matscan_hac_reference
  LABELS unit)

# The real binary, on images the tests write.
matscan_add_test(matscan_segmentation_cli_test
  SOURCES cli_test.cc
  LIBS matscan_segmentation ${OpenCV_LIBS}
  LABELS integration)
target_include_directories(matscan_segmentation_cli_test SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(matscan_segmentation_cli_test PRIVATE MATSCAN_BINARY="$<TARGET_FILE:matscan>")
add_dependencies(matscan_segmentation_cli_test matscan)

# The defaults on a stack the simulated rig renders, against its ground truth.
matscan_add_test(matscan_segmentation_rendered_test
  SOURCES rendered_stack_test.cc
  LIBS matscan_segmentation matscan_render
  LABELS integration)
target_compile_definitions(matscan_segmentation_rendered_test PRIVATE MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
