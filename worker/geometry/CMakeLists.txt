# Geometry of a turntable scan: gray-code decoding, triangulation, fusion,
# normals and mesh (PCL, in surface.cc only), visibility, the Dataset.
add_library(matscan_geometry
  camera_model.cc structured_light.cc fusion.cc surface.cc visibility.cc dataset_builder.cc ply.cc dataset_views.cc)
target_include_directories(matscan_geometry PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_geometry
  PUBLIC matscan_proto matscan_image matscan_reflectance Eigen3::Eigen
  PRIVATE matscan_storage ${OpenCV_LIBS} ${PCL_LIBRARIES})
target_include_directories(matscan_geometry SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS} ${PCL_INCLUDE_DIRS})
target_compile_definitions(matscan_geometry PRIVATE ${PCL_DEFINITIONS})
