matscan_add_test(matscan_cli_test SOURCES cli_test.cc LIBS matscan_reflectance LABELS integration)
target_compile_definitions(matscan_cli_test PRIVATE MATSCAN_CLI="$<TARGET_FILE:matscan>")
add_dependencies(matscan_cli_test matscan)
matscan_add_test(matscan_demo_test SOURCES demo_test.cc LIBS matscan_reflectance LABELS e2e)
target_compile_definitions(matscan_demo_test PRIVATE MATSCAN_CLI="$<TARGET_FILE:matscan>")
add_dependencies(matscan_demo_test matscan)
matscan_add_test(matscan_table_test SOURCES table_test.cc LIBS matscan_cli_output)
matscan_add_test(matscan_query_test SOURCES query_test.cc LIBS matscan_storage LABELS integration)
target_compile_definitions(matscan_query_test PRIVATE MATSCAN_CLI="$<TARGET_FILE:matscan>")
add_dependencies(matscan_query_test matscan)
# matscan status and watch on a database of known content, directly and
# through a live coordinator on it.
matscan_add_test(matscan_status_test SOURCES status_test.cc
  LIBS matscan_storage matscan_wire matscan_upload_client SQLite::SQLite3 LABELS integration)
target_compile_definitions(matscan_status_test PRIVATE MATSCAN_CLI="$<TARGET_FILE:matscan>"
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>")
add_dependencies(matscan_status_test matscan matscan-coordinator)
# matscan watch against a live batch (coordinator, worker), in tmux and into a file.
matscan_add_test(matscan_watch_test SOURCES watch_test.cc LIBS matscan_wire matscan_upload_client LABELS slow)
target_compile_definitions(matscan_watch_test PRIVATE MATSCAN_CLI="$<TARGET_FILE:matscan>"
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>" MATSCAN_WORKER_PATH="$<TARGET_FILE:matscan-worker>")
add_dependencies(matscan_watch_test matscan matscan-coordinator matscan-worker)
matscan_add_test(matscan_objects_test SOURCES objects_test.cc LIBS matscan_storage SQLite::SQLite3 LABELS integration)
target_compile_definitions(matscan_objects_test PRIVATE MATSCAN_CLI="$<TARGET_FILE:matscan>"
  MATSCAN_COMPLETION="${PROJECT_SOURCE_DIR}/ops/completion/matscan.bash")
add_dependencies(matscan_objects_test matscan)
