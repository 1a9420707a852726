cmake_minimum_required(VERSION 3.18)
project(lqtrack VERSION 0.1.0 LANGUAGES CXX)

option(LQTRACK_PYTHON "Build the pybind11 extension module lqtrack._runtime" OFF)
option(LQTRACK_TESTS "Build the C++ unit tests (cpp/tests)" OFF)
option(LQTRACK_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(LQTRACK_WERROR "Treat compiler warnings as errors" OFF)
option(LQTRACK_CORE_ONLY "Build only the core layer (cpp/core), as a board would" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# Eigen 3.4: the system's (e.g. Debian's libeigen3-dev) when CMake finds it; otherwise the
# cmeel-eigen wheel, whose prefix lies on the Python interpreter's sys.path (pip's isolated
# build environment, or a venv with the test extras).
find_package(Eigen3 3.4 QUIET NO_MODULE)
if(NOT Eigen3_FOUND)
  find_package(Python COMPONENTS Interpreter QUIET)
  if(Python_EXECUTABLE)
    execute_process(
      COMMAND "${Python_EXECUTABLE}" -c
              "import os, sys; print(';'.join(p for p in (os.path.join(s, 'cmeel.prefix') for s in sys.path) if os.path.isdir(p)))"
      OUTPUT_VARIABLE _lqtrack_cmeel OUTPUT_STRIP_TRAILING_WHITESPACE)
    list(APPEND CMAKE_PREFIX_PATH ${_lqtrack_cmeel})
  endif()
  find_package(Eigen3 3.4 REQUIRED NO_MODULE)
endif()
message(STATUS "lqtrack: Eigen ${Eigen3_VERSION} from ${Eigen3_DIR}")

set(LQTRACK_WARNINGS -Wall -Wextra -Wpedantic)
if(LQTRACK_WERROR)
  list(APPEND LQTRACK_WARNINGS -Werror)
endif()
if(LQTRACK_SANITIZE)
  # -g1: line tables for the sanitizers' stack traces, a quarter less compile time than -g
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
                      -O1 -g1)
  add_link_options(-fsanitize=address,undefined)
endif()

# The runtime in three layers (docs/architecture.md); includes point downward only:
#   core  what a board runs: types, status, I/O interface, table view, controller, arm model
#   emu   the emulated machine: plants, emulated I/O card, rng          -> core
#   host  config and TOML, table files, run log, HIL loop, main         -> emu, core
function(lqtrack_layer name dir)
  file(GLOB _src CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/${dir}/src/*.cpp)
  list(FILTER _src EXCLUDE REGEX ".*_main\\.cpp$")
  add_library(${name} STATIC ${_src})
  target_include_directories(${name} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/cpp/${dir}/include>)
  target_compile_features(${name} PUBLIC cxx_std_17)
  set_target_properties(${name} PROPERTIES CXX_EXTENSIONS OFF POSITION_INDEPENDENT_CODE ON)
  target_compile_options(${name} PRIVATE ${LQTRACK_WARNINGS})
endfunction()

lqtrack_layer(lqtrack_core core)
target_link_libraries(lqtrack_core PUBLIC Eigen3::Eigen)
if(LQTRACK_CORE_ONLY)
  # What a board builds: the core alone (a test builds it with -fno-exceptions -fno-rtti).
  return()
endif()
lqtrack_layer(lqtrack_emu emu)
target_link_libraries(lqtrack_emu PUBLIC lqtrack_core)
lqtrack_layer(lqtrack_host host)
target_link_libraries(lqtrack_host PUBLIC lqtrack_emu lqtrack_core)
find_package(Threads REQUIRED)
target_link_libraries(lqtrack_host PUBLIC Threads::Threads)
# Everything a PC-side program links (the executable, tests, bindings).
add_library(lqtrack_runtime INTERFACE)
target_link_libraries(lqtrack_runtime INTERFACE lqtrack_host)

add_executable(lqtrack-controller cpp/host/src/controller_main.cpp)
target_link_libraries(lqtrack-controller PRIVATE lqtrack_runtime)
set_target_properties(lqtrack-controller PROPERTIES CXX_EXTENSIONS OFF)
target_compile_options(lqtrack-controller PRIVATE ${LQTRACK_WARNINGS})
# The built-in emulated hardware as its own process, behind the I/O link (docs/io-protocol.md).
add_executable(lqtrack-plant cpp/host/src/plant_main.cpp)
target_link_libraries(lqtrack-plant PRIVATE lqtrack_runtime)
set_target_properties(lqtrack-plant PROPERTIES CXX_EXTENSIONS OFF)
target_compile_options(lqtrack-plant PRIVATE ${LQTRACK_WARNINGS})

if(LQTRACK_TESTS)
  enable_testing()
  file(GLOB LQTRACK_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/tests/*.cpp)
  foreach(src ${LQTRACK_TEST_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE lqtrack_runtime)
    set_target_properties(${name} PROPERTIES CXX_EXTENSIONS OFF)
    target_compile_options(${name} PRIVATE ${LQTRACK_WARNINGS})
    add_test(NAME ${name} COMMAND ${name})
  endforeach()
  # Table-reader fuzz target. The standalone driver mutates seed tables without libFuzzer, so
  # gcc builds it; with clang, cpp/fuzz/table_fuzz.cpp links against -fsanitize=fuzzer instead
  # (docs/table-format.md).
  add_executable(table_fuzz cpp/fuzz/table_fuzz.cpp cpp/fuzz/standalone_driver.cpp)
  target_link_libraries(table_fuzz PRIVATE lqtrack_runtime)
  set_target_properties(table_fuzz PROPERTIES CXX_EXTENSIONS OFF)
  target_compile_options(table_fuzz PRIVATE ${LQTRACK_WARNINGS})
  # PLANT.toml reader fuzz target, the same way (cpp/fuzz/toml_standalone_driver.cpp mutates text).
  add_executable(toml_fuzz cpp/fuzz/toml_fuzz.cpp cpp/fuzz/toml_standalone_driver.cpp)
  target_link_libraries(toml_fuzz PRIVATE lqtrack_runtime)
  set_target_properties(toml_fuzz PROPERTIES CXX_EXTENSIONS OFF)
  target_compile_options(toml_fuzz PRIVATE ${LQTRACK_WARNINGS})
endif()

if(LQTRACK_PYTHON)
  find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
  find_package(pybind11 CONFIG REQUIRED)
  file(GLOB LQTRACK_BINDING_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bindings/*.cpp)
  pybind11_add_module(_runtime ${LQTRACK_BINDING_SOURCES})
  target_link_libraries(_runtime PRIVATE lqtrack_runtime)
  target_compile_options(_runtime PRIVATE ${LQTRACK_WARNINGS})
  if(DEFINED SKBUILD_PROJECT_NAME)
    install(TARGETS _runtime DESTINATION lqtrack)
    install(TARGETS lqtrack-controller lqtrack-plant DESTINATION "${SKBUILD_SCRIPTS_DIR}")
    # the demo's jobs, kept once in examples/, read with importlib.resources (lqtrack/demo.py)
    install(FILES examples/tr400.toml examples/arm.toml examples/tr400_design.toml
                  examples/arm_design.toml examples/tr400_estimator.toml
                  examples/tr400_corners.toml examples/ur5.toml
            DESTINATION lqtrack/examples)
  endif()
endif()

if(NOT DEFINED SKBUILD_PROJECT_NAME)
  install(TARGETS lqtrack_core lqtrack_emu lqtrack_host lqtrack-controller lqtrack-plant)
  install(DIRECTORY cpp/core/include/lqtrack cpp/emu/include/lqtrack cpp/host/include/lqtrack
          DESTINATION include)
endif()
