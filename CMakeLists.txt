cmake_minimum_required(VERSION 3.22)
# C is enabled on purpose: PCL's VTK dependency needs MPI::MPI_C (see PITFALLS.md).
project(matscan VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(MATSCAN_BUILD_TESTS "Build the unit, integration and end-to-end tests" ON)
option(MATSCAN_BUILD_BENCHMARKS "Build the Google Benchmark targets" ON)
set(MATSCAN_SANITIZE "" CACHE STRING "Sanitizers to build with, e.g. address,undefined")
# The libFuzzer build (clang only, its own build folder: ops/build makes
# build/fuzz): every library instrumented, only tests/fuzz's targets built.
option(MATSCAN_FUZZ "Build the libFuzzer targets of tests/fuzz (clang)" OFF)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_C_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

if(MATSCAN_SANITIZE)
  add_compile_options(-fsanitize=${MATSCAN_SANITIZE} -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${MATSCAN_SANITIZE})
endif()
if(MATSCAN_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "MATSCAN_FUZZ needs clang (libFuzzer): -DCMAKE_CXX_COMPILER=clang++")
  endif()
  set(MATSCAN_FUZZ_SANITIZERS address,undefined)
  add_compile_options(-fsanitize=fuzzer-no-link,${MATSCAN_FUZZ_SANITIZERS}
                      -fno-sanitize-recover=all -fno-omit-frame-pointer)
  add_link_options(-fsanitize=${MATSCAN_FUZZ_SANITIZERS})
endif()
add_compile_options(-Wall -Wextra -Wno-unused-parameter)

find_package(Threads REQUIRED)
find_package(Protobuf REQUIRED)   # FindProtobuf: Debian ships no config package
find_package(SQLite3 REQUIRED)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(Ceres REQUIRED)
find_package(OpenSSL REQUIRED)   # SHA-256 of stored frames
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs ximgproc structured_light)
# PCL pulls VTK, whose MPI target needs the C language (enabled in project()).
find_package(PCL REQUIRED COMPONENTS common kdtree search features surface io)
find_package(PNG REQUIRED)  # the fast RGB PNG encoder (worker/image/png.cc)
# The rig: the controller (libmodbus), the camera endpoint (ZeroMQ; cppzmq is
# the header-only zmq.hpp).
find_package(PkgConfig REQUIRED)
pkg_check_modules(MODBUS REQUIRED IMPORTED_TARGET libmodbus)
pkg_check_modules(ZMQ REQUIRED IMPORTED_TARGET libzmq)

# A test or benchmark that starts the rig's programs and the CLI: their paths
# and the source tree compiled in, and built before it.
function(matscan_uses_rig_programs target)
  target_compile_definitions(${target} PRIVATE
    MATSCAN_RIG_SIM_PATH="$<TARGET_FILE:matscan-rig-sim>"
    MATSCAN_RIG_AGENT_PATH="$<TARGET_FILE:matscan-rig-agent>"
    MATSCAN_CLI_PATH="$<TARGET_FILE:matscan>"
    MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(${target} matscan-rig-sim matscan-rig-agent matscan)
endfunction()

add_subdirectory(proto)
add_subdirectory(storage)
add_subdirectory(worker)
add_subdirectory(rig_agent)
add_subdirectory(coordinator)
add_subdirectory(ops)

if(MATSCAN_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
if(MATSCAN_FUZZ AND NOT MATSCAN_BUILD_TESTS)  # else tests/ adds it
  add_subdirectory(tests/fuzz)
endif()
if(MATSCAN_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_subdirectory(tests/bench)
endif()
