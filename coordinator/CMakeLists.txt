# The job system: the wire framing every side shares (matscan_wire), the
# coordinator service (matscan_coordinator) and matscan-coordinator. No
# OpenCV/PCL/Ceres here: the coordinator does no image maths.
add_library(matscan_wire wire.cc curve.cc)
target_include_directories(matscan_wire PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_wire PUBLIC matscan_proto PkgConfig::ZMQ)

# The operator's dashboard (storage/dashboard.h) as the STATUS reply's
# message: the coordinator's reply and `matscan status --data` share it.
add_library(matscan_dashboard_proto dashboard_proto.cc)
target_include_directories(matscan_dashboard_proto PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_dashboard_proto PUBLIC matscan_proto matscan_storage)

# The checks of a blob request, pure (fuzzed: tests/fuzz/).
add_library(matscan_blob_requests blob_requests.cc)
target_include_directories(matscan_blob_requests PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_blob_requests PUBLIC matscan_proto PRIVATE matscan_storage)

add_library(matscan_coordinator coordinator.cc planner.cc zap_handler.cc)
target_include_directories(matscan_coordinator PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_coordinator PUBLIC matscan_wire PRIVATE matscan_blob_requests matscan_storage matscan_dashboard_proto)

add_executable(matscan-coordinator main.cc)
target_link_libraries(matscan-coordinator PRIVATE matscan_coordinator matscan_args)

# The client side: uploading and submitting capture directories (the rig
# agent, matscan submit).
add_library(matscan_upload_client upload_client.cc client_connection.cc)
target_include_directories(matscan_upload_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_upload_client PUBLIC matscan_wire PRIVATE matscan_storage)
install(TARGETS matscan-coordinator RUNTIME DESTINATION bin)
