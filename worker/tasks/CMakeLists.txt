# The task kinds a worker executes (no ZeroMQ: blobs through BlobAccess):
# the geometry and the analysis stages (worker/analysis) of one object.
add_library(matscan_tasks tasks.cc)
target_include_directories(matscan_tasks PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_tasks PUBLIC matscan_proto PRIVATE matscan_geometry matscan_analysis)
