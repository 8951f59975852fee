# The operator CLI: a thin main over the libraries, one file per subcommand.
# Flags and exit-code conventions of every program.
add_library(matscan_args STATIC args.cc)
target_include_directories(matscan_args PUBLIC ${PROJECT_SOURCE_DIR})

# Output formatting of every command: JSON strings, tables as text, JSON, CSV.
add_library(matscan_cli_output STATIC json_string.cc table.cc)
target_include_directories(matscan_cli_output PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_cli_output PUBLIC matscan_args)

# The job system's commands (submit, status, objects, show, query, keys, ...):
# storage, protocol and output only, so that `matscan` starts in milliseconds
# (an operator's dashboard is run again and again; PCL, OpenCV and VTK cost
# 0.4 s of shared-library loading per start).
add_library(matscan_cli_jobs STATIC database_path.cc cli_submit.cc ask.cc dashboard_view.cc cli_jobs.cc cli_watch.cc
  cli_results.cc region_table.cc cli_query.cc cli_keys.cc cli_objects.cc)
target_include_directories(matscan_cli_jobs PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_cli_jobs PUBLIC matscan_args matscan_cli_output matscan_storage matscan_upload_client
  matscan_dashboard_proto)

# The analysis commands (fit, classify, train, dataset, segment, analyze, ...).
add_library(matscan_cli STATIC reflectance_flags.cc cli_fit.cc cli_classify.cc cli_train.cc cli_demo.cc
  cli_dataset.cc cli_segment.cc cli_cluster.cc segmentation_flags.cc cli_render.cc cli_analyze.cc cli_evaluate.cc)
target_include_directories(matscan_cli PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_cli PUBLIC matscan_cli_jobs matscan_worker matscan_render)

# `matscan` runs the job system's commands itself and hands the analysis
# commands to `matscan-tools` (every command; beside it) with the same words.
add_executable(matscan-tools main.cc)
target_link_libraries(matscan-tools PRIVATE matscan_cli)
add_executable(matscan main.cc)
target_compile_definitions(matscan PRIVATE MATSCAN_CLI_JOBS_ONLY=1)
target_link_libraries(matscan PRIVATE matscan_cli_jobs)
add_dependencies(matscan matscan-tools)
install(TARGETS matscan matscan-tools RUNTIME DESTINATION bin)
