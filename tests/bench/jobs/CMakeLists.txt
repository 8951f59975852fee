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
