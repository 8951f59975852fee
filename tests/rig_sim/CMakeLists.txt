# The simulated rig: renderer and scenes (unit), the controller and camera
# served by the real matscan-rig-sim process (integration), fuzzing (slow).
matscan_add_test(rig_sim_render_test
  SOURCES render_test.cc
  LIBS matscan_render matscan_reflectance opencv_core opencv_structured_light
  LABELS unit)
target_include_directories(rig_sim_render_test PRIVATE ${OpenCV_INCLUDE_DIRS})

matscan_add_test(rig_sim_scene_test
  SOURCES scene_test.cc
  LIBS matscan_render matscan_reflectance
  LABELS unit)
target_compile_definitions(rig_sim_scene_test PRIVATE MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

matscan_add_test(rig_sim_model_test
  SOURCES rig_model_test.cc
  LIBS matscan_rig_sim
  LABELS unit)
