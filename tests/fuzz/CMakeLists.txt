# libFuzzer targets (README, "Fuzzing"). Two builds meet here:
# - the clang build (MATSCAN_FUZZ=ON, build/fuzz) compiles the targets;
# - the main build registers one ctest test per target (label fuzz) that runs
#   the clang build's binary for a bounded time on a copy of its seed corpus
#   and over its regression inputs, and is skipped when there is none.
set(MATSCAN_FUZZ_TARGETS wire upload png scene plan modbus)

if(MATSCAN_FUZZ)
  function(matscan_add_fuzzer name)
    add_executable(fuzz_${name} fuzz_${name}.cc)
    target_include_directories(fuzz_${name} PRIVATE ${PROJECT_SOURCE_DIR})
    target_link_libraries(fuzz_${name} PRIVATE ${ARGN})
    target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
    target_compile_definitions(fuzz_${name} PRIVATE MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
    add_dependencies(matscan_fuzzers fuzz_${name})
  endfunction()
  add_custom_target(matscan_fuzzers)
  matscan_add_fuzzer(wire matscan_wire matscan_blob_requests)
  matscan_add_fuzzer(upload matscan_wire matscan_blob_requests matscan_storage)
  matscan_add_fuzzer(png matscan_image)
  matscan_add_fuzzer(scene matscan_scene)
  matscan_add_fuzzer(plan matscan_rig_agent)
  matscan_add_fuzzer(modbus matscan_rig_agent)
  # Writes the seed corpora from real messages, images, scenes and replies
  # (tests/fuzz/make_seeds.cc); run by hand, its output is committed.
  add_executable(fuzz_make_seeds make_seeds.cc)
  target_include_directories(fuzz_make_seeds PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(fuzz_make_seeds PRIVATE
    matscan_wire matscan_render matscan_rig_agent matscan_storage opencv_core opencv_imgcodecs)
  target_include_directories(fuzz_make_seeds SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_compile_definitions(fuzz_make_seeds PRIVATE MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
else()
  set(MATSCAN_FUZZ_SECONDS 15 CACHE STRING "Seconds each fuzz test fuzzes for (ctest -L fuzz)")
  foreach(name ${MATSCAN_FUZZ_TARGETS})
    add_test(NAME fuzz_${name}
             COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzzer
                     ${PROJECT_BINARY_DIR}/fuzz/tests/fuzz/fuzz_${name}
                     ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name}
                     ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${name}
                     ${MATSCAN_FUZZ_SECONDS})
    set_tests_properties(fuzz_${name} PROPERTIES LABELS fuzz SKIP_RETURN_CODE 77
                         TIMEOUT 300)
  endforeach()
endif()
