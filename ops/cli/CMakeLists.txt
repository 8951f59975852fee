# The operator CLI: a thin main over the libraries, one file per subcommand.
# Flags and exit-code conventions of every program.
add_library(matscan_args STATIC args.cc)
target_include_directories(matscan_args PUBLIC ${PROJECT_SOURCE_DIR})

# Output formatting of every command: JSON strings, tables as text, JSON, CSV.
add_library(matscan_cli_output STATIC json_string.cc table.cc)
target_include_directories(matscan_cli_output PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_cli_output PUBLIC matscan_args)

# The job system's commands (submit, status, watch, show, query, keys, ...):
# no vision library, so `matscan` starts in milliseconds.
add_library(matscan_cli_jobs STATIC database_path.cc cli_submit.cc ask.cc dashboard_view.cc cli_jobs.cc cli_watch.cc
  cli_results.cc region_table.cc cli_query.cc cli_keys.cc cli_objects.cc)
target_include_directories(matscan_cli_jobs PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_cli_jobs PUBLIC matscan_args matscan_cli_output matscan_storage matscan_upload_client
  matscan_dashboard_proto)

# The image and reflectance commands (fit, classify, segment, analyze, ...).
add_library(matscan_cli STATIC reflectance_flags.cc cli_fit.cc cli_classify.cc cli_train.cc cli_demo.cc
  cli_dataset.cc cli_segment.cc cli_cluster.cc segmentation_flags.cc cli_render.cc cli_analyze.cc cli_evaluate.cc)
target_include_directories(matscan_cli PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_cli PUBLIC matscan_cli_jobs matscan_worker matscan_render)

# `matscan` runs the job system's commands itself and executes matscan-vision
# (beside it) for the others.
add_executable(matscan-vision vision_main.cc)
target_link_libraries(matscan-vision PRIVATE matscan_cli)
add_executable(matscan main.cc)
target_link_libraries(matscan PRIVATE matscan_cli_jobs)
add_dependencies(matscan matscan-vision)
install(TARGETS matscan matscan-vision RUNTIME DESTINATION bin)
