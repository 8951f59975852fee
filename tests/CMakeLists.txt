# Tests: one gtest executable per module, registered with ctest.
include(GoogleTest)

# matscan_add_test(<name> SOURCES <files...> LIBS <targets...> [LABELS <labels...>])
# Labels: unit (fast), integration (real processes on loopback), e2e, slow.
function(matscan_add_test name)
  cmake_parse_arguments(T "" "" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main Threads::Threads)
  if(NOT T_LABELS)
    set(T_LABELS unit)
  endif()
  gtest_discover_tests(${name} PROPERTIES LABELS "${T_LABELS}" DISCOVERY_TIMEOUT 60)
endfunction()

# Every test folder with a CMakeLists.txt of its own.
file(GLOB matscan_test_dirs LIST_DIRECTORIES true ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(dir ${matscan_test_dirs})
  if(IS_DIRECTORY ${dir} AND EXISTS ${dir}/CMakeLists.txt AND NOT dir MATCHES "/bench$")
    add_subdirectory(${dir})
  endif()
endforeach()
