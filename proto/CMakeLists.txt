set(MATSCAN_PROTOS
  common.proto signature.proto observations.proto calibration.proto dataset.proto
  camera.proto classification.proto capture.proto scene.proto analysis.proto jobs.proto)

add_library(matscan_proto
  ${MATSCAN_PROTOS}
  message_io.cc)
protobuf_generate(TARGET matscan_proto LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
target_include_directories(matscan_proto PUBLIC
  ${CMAKE_CURRENT_BINARY_DIR} ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_proto PUBLIC protobuf::libprotobuf)
# Generated code trips -Wextra; it is not ours to fix.
set_source_files_properties(${CMAKE_CURRENT_BINARY_DIR}/*.pb.cc PROPERTIES COMPILE_OPTIONS -w)
