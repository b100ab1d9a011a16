cmake_minimum_required(VERSION 3.18)
project(episodic VERSION 0.1.0 LANGUAGES C CXX)

# episodic: an episodic memory for robots that watch video.
# Components live in src/<name>/, each one library target; apps/ holds main()s.
# The dependency direction is stated in README.md (codemap).

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(EPISODIC_BUILD_TESTS "Build the GoogleTest suite" ON)
option(EPISODIC_BUILD_BENCH "Build the benchmarks in bench/" ON)

find_package(Threads REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio video features2d)
find_package(SQLite3 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
# Debian's libtorch-dev ships TorchConfig.cmake; a user build of libtorch
# (CUDA) is found with -DCMAKE_PREFIX_PATH=/path/to/libtorch.
find_package(Torch REQUIRED)
# oneDNN, the library libtorch's CPU convolutions run on (Debian's
# libdnnl-dev). Found by its header and library: the package's CMake config
# also demands the OpenCL headers of its GPU runtime, which nothing here uses.
find_path(DNNL_INCLUDE_DIR oneapi/dnnl/dnnl.hpp REQUIRED)
find_library(DNNL_LIBRARY dnnl REQUIRED)
add_library(DNNL::dnnl UNKNOWN IMPORTED)
set_target_properties(DNNL::dnnl PROPERTIES IMPORTED_LOCATION "${DNNL_LIBRARY}"
                                            INTERFACE_INCLUDE_DIRECTORIES "${DNNL_INCLUDE_DIR}")

if(EPISODIC_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()

# episodic_cost_labels(TARGET BASE_LABELS): the tests gtest_discover_tests
# found in TARGET get, beside BASE_LABELS, the cost labels of what they start
# (postgres, server, browser, kill), by name: cmake/test_cost_labels.cmake.
function(episodic_cost_labels target base_labels)
  set(script "${CMAKE_CURRENT_BINARY_DIR}/${target}_cost_labels.cmake")
  file(WRITE "${script}"
       "set(EPISODIC_BASE_LABELS \"${base_labels}\")\n"
       "set(EPISODIC_TESTS \${${target}_TESTS})\n"
       "include(\"${PROJECT_SOURCE_DIR}/cmake/test_cost_labels.cmake\")\n")
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES "${script}")
endfunction()

# episodic_add_test(NAME SOURCES... [LIBS ...] [LABELS ...] [RUNS_EPISODIC])
# Every test is labelled (fast, or slow: left out by `ctest -LE slow` for a
# quick run; the README's test command runs both), and by what it starts
# (postgres, server, kill: cmake/test_cost_labels.cmake). Every test
# links episodic_testing (src/testing); RUNS_EPISODIC: the test runs the
# `episodic` binary (testing/episodic_cli.h), so it is built first.
function(episodic_add_test name)
  if(NOT EPISODIC_BUILD_TESTS)
    return()
  endif()
  cmake_parse_arguments(T "RUNS_EPISODIC" "" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} episodic_testing GTest::gtest GTest::gtest_main)
  if(T_RUNS_EPISODIC)
    add_dependencies(${name} episodic)
  endif()
  if(NOT T_LABELS)
    set(T_LABELS fast)
  endif()
  gtest_discover_tests(${name}
    WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
    PROPERTIES LABELS "${T_LABELS}"
    DISCOVERY_TIMEOUT 120)
  episodic_cost_labels(${name} "${T_LABELS}")
endfunction()

add_subdirectory(src/util)
add_subdirectory(src/viz)
add_subdirectory(src/video)
if(EPISODIC_BUILD_TESTS)
  add_subdirectory(src/testing)
endif()
add_subdirectory(src/data)
add_subdirectory(src/model)
add_subdirectory(src/train)
add_subdirectory(src/memory)
add_subdirectory(src/eval)
add_subdirectory(src/robot)
add_subdirectory(src/service)
add_subdirectory(src/stream)
add_subdirectory(apps/episodic)
if(EPISODIC_BUILD_BENCH)
  add_subdirectory(bench)
endif()
