# The operator CLI: a thin main over the libraries, one file per subcommand.
add_library(matscan_cli STATIC cli.cc reflectance_flags.cc cli_fit.cc cli_classify.cc cli_train.cc cli_demo.cc
  cli_segment.cc cli_cluster.cc segmentation_flags.cc)
target_include_directories(matscan_cli PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_cli PUBLIC matscan_worker matscan_storage)

add_executable(matscan main.cc)
target_link_libraries(matscan PRIVATE matscan_cli)
