# The worker's blob cache: no ZeroMQ (the fetch is injected), unit-tested alone.
add_library(matscan_blob_cache blob_cache.cc)
target_include_directories(matscan_blob_cache PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_blob_cache PRIVATE matscan_storage Threads::Threads)

# matscan-worker: the worker process (ZeroMQ session, blob cache) over the
# task kinds of worker/tasks. The only ZeroMQ code under worker/.
add_library(matscan_worker_service worker_service.cc)
target_include_directories(matscan_worker_service PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_worker_service PUBLIC matscan_proto PRIVATE matscan_blob_cache matscan_tasks
  matscan_upload_client matscan_wire matscan_storage Threads::Threads)

add_executable(matscan-worker main.cc)
target_link_libraries(matscan-worker PRIVATE matscan_worker_service matscan_args)
install(TARGETS matscan-worker RUNTIME DESTINATION bin)
