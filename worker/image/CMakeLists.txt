# PNG images of the rig's camera (OpenCV's imgcodecs and libpng inside png.cc only).
add_library(matscan_image png.cc)
target_include_directories(matscan_image PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_image PUBLIC matscan_proto PRIVATE ${OpenCV_LIBS} PNG::PNG)
target_include_directories(matscan_image SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
