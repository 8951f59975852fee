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

# Tests that start the real matscan-rig-sim (ephemeral loopback ports, --time-scale).
function(matscan_rig_sim_process_test name)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS;LABELS" ${ARGN})
  matscan_add_test(${name} SOURCES ${T_SOURCES} LIBS ${T_LIBS} LABELS ${T_LABELS})
  target_compile_definitions(${name} PRIVATE MATSCAN_RIG_SIM_PATH="$<TARGET_FILE:matscan-rig-sim>")
  target_link_libraries(${name} PRIVATE PkgConfig::MODBUS)
  add_dependencies(${name} matscan-rig-sim)
endfunction()

matscan_rig_sim_process_test(rig_sim_conformance_test
  SOURCES conformance_test.cc
  LIBS matscan_scene matscan_reflectance
  LABELS integration)

matscan_rig_sim_process_test(rig_sim_camera_test
  SOURCES camera_test.cc
  LIBS matscan_render matscan_reflectance PkgConfig::ZMQ
  LABELS integration)

matscan_rig_sim_process_test(rig_sim_faults_test
  SOURCES faults_test.cc
  LIBS matscan_scene matscan_reflectance
  LABELS slow)

matscan_add_test(rig_sim_cli_render_test
  SOURCES cli_render_test.cc
  LIBS matscan_render
  LABELS integration)
target_compile_definitions(rig_sim_cli_render_test PRIVATE
  MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>" MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(rig_sim_cli_render_test matscan)
