# The operator CLI: a thin main over the libraries, one file per subcommand.
# Flags and exit-code conventions of every program.
add_library(matscan_args STATIC args.cc)
target_include_directories(matscan_args PUBLIC ${PROJECT_SOURCE_DIR})

# Output formatting of every command: JSON strings, tables as text, JSON, CSV.
add_library(matscan_cli_output STATIC json_string.cc table.cc)
target_include_directories(matscan_cli_output PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_cli_output PUBLIC matscan_args)

add_library(matscan_cli STATIC database_path.cc reflectance_flags.cc cli_fit.cc cli_classify.cc cli_train.cc cli_demo.cc
  cli_dataset.cc cli_segment.cc cli_cluster.cc segmentation_flags.cc cli_render.cc cli_analyze.cc cli_evaluate.cc
  cli_submit.cc ask.cc dashboard_view.cc cli_jobs.cc cli_watch.cc cli_results.cc region_table.cc cli_query.cc cli_keys.cc)
target_include_directories(matscan_cli PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_cli PUBLIC matscan_args matscan_cli_output matscan_worker matscan_storage matscan_render matscan_upload_client matscan_dashboard_proto)

add_executable(matscan main.cc)
target_link_libraries(matscan PRIVATE matscan_cli)
