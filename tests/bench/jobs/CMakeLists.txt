# The job system with the real programs (not Google Benchmark: whole processes).
add_executable(matscan_jobs_benchmark jobs_benchmark.cc)
target_include_directories(matscan_jobs_benchmark PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_jobs_benchmark PRIVATE matscan_wire matscan_upload_client matscan_storage Threads::Threads)
set_target_properties(matscan_jobs_benchmark PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
target_compile_definitions(matscan_jobs_benchmark PRIVATE
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>"
  MATSCAN_WORKER_PATH="$<TARGET_FILE:matscan-worker>"
  MATSCAN_PEERS_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/peers.py")
add_dependencies(matscan_jobs_benchmark matscan-coordinator matscan-worker)

# A catalogue batch with 1 and 2 workers (real rig, coordinator, workers).
add_executable(matscan_batch_benchmark batch_benchmark.cc)
target_include_directories(matscan_batch_benchmark PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_batch_benchmark PRIVATE matscan_wire matscan_upload_client matscan_proto matscan_geometry
  matscan_image matscan_render matscan_scene PkgConfig::MODBUS SQLite::SQLite3 Threads::Threads)
set_target_properties(matscan_batch_benchmark PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
matscan_uses_rig_programs(matscan_batch_benchmark)
target_compile_definitions(matscan_batch_benchmark PRIVATE
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>"
  MATSCAN_WORKER_PATH="$<TARGET_FILE:matscan-worker>")
add_dependencies(matscan_batch_benchmark matscan-coordinator matscan-worker)

# The operator's dashboard at catalogue scale: matscan status (and the SQL of
# objects --material) on 100,000 objects and 10^6 tasks while a real
# coordinator commits results; the query plans. Not in ctest.
add_executable(matscan_status_benchmark status_benchmark.cc)
target_include_directories(matscan_status_benchmark PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_status_benchmark PRIVATE matscan_wire matscan_upload_client matscan_storage SQLite::SQLite3
  Threads::Threads)
set_target_properties(matscan_status_benchmark PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
target_compile_definitions(matscan_status_benchmark PRIVATE
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>"
  MATSCAN_WORKER_PATH="$<TARGET_FILE:matscan-worker>"
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>")
add_dependencies(matscan_status_benchmark matscan-coordinator matscan-worker matscan)

# How the coordinator's cost grows with its database: 10^2..10^4 objects of
# 100 tasks (10^6 tasks), dispatch latency, throughput, memory; a PNG plot.
add_executable(matscan_scale_benchmark scale_benchmark.cc)
target_include_directories(matscan_scale_benchmark PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_scale_benchmark PRIVATE matscan_wire matscan_upload_client matscan_storage SQLite::SQLite3
  Threads::Threads)
set_target_properties(matscan_scale_benchmark PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
target_compile_definitions(matscan_scale_benchmark PRIVATE
  MATSCAN_COORDINATOR_PATH="$<TARGET_FILE:matscan-coordinator>"
  MATSCAN_SCALE_PLOT_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/scale_plot.py")
add_dependencies(matscan_scale_benchmark matscan-coordinator)
