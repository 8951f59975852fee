# The simulated rig: scenes, the renderer, the Modbus controller and the camera.
# Layers: matscan_scene (protos, meshes) <- matscan_render (no ZeroMQ, no Modbus)
# <- matscan_rig_sim (controller model, Modbus server, camera endpoint) <- matscan-rig-sim.

add_library(matscan_scene scene.cc mesh.cc)
target_include_directories(matscan_scene PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(matscan_scene PUBLIC matscan_proto PRIVATE matscan_reflectance)

add_library(matscan_render geometry.cc render.cc gray_code.cc image_io.cc dataset_truth.cc)
target_link_libraries(matscan_render
  PUBLIC matscan_scene matscan_image
  PRIVATE matscan_reflectance Threads::Threads opencv_core opencv_imgcodecs opencv_structured_light)
target_include_directories(matscan_render PRIVATE ${OpenCV_INCLUDE_DIRS})

add_library(matscan_rig_sim rig_model.cc modbus_server.cc camera_server.cc rig_sim.cc)
target_link_libraries(matscan_rig_sim
  PUBLIC matscan_render
  PRIVATE matscan_args PkgConfig::MODBUS PkgConfig::ZMQ Threads::Threads)

add_executable(matscan-rig-sim rig_sim_main.cc)
target_link_libraries(matscan-rig-sim PRIVATE matscan_rig_sim matscan_args)
