add_executable(matscan main.cc)
target_link_libraries(matscan PRIVATE matscan_worker matscan_storage)
