# matscan_analysis: the object analysis (thesis ch. 8, 9, 10.2) - per-view
# stack segmentation, point-cloud segmentation (Method 1 and 2), HAC on the
# segments, per-region fit and classification, the material map and its
# pictures. Stages are functions over proto messages (the job system's
# tasks). OpenCV stays inside map_output.cc.
add_library(matscan_analysis view_segmentation.cc cloud_segmentation.cc region_analysis.cc map_output.cc evaluation.cc)
target_include_directories(matscan_analysis PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_analysis
  PUBLIC matscan_proto matscan_geometry matscan_segmentation matscan_reflectance matscan_image
  PRIVATE matscan_storage ${OpenCV_LIBS})
target_include_directories(matscan_analysis SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
