# SPDX-License-Identifier: Apache-2.0
cmake_minimum_required(VERSION 3.20)
project(hmdtrack VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()

option(HMDTRACK_BUILD_TESTS "Build the C++ tests (GoogleTest)" ON)
option(HMDTRACK_BUILD_PYTHON "Build the Python extension (nanobind)" OFF)
option(HMDTRACK_BUILD_C_API "Build the stable C ABI, libhmdtrack_c.so (hmdtrack/hmdtrack.h)" ON)
option(HMDTRACK_INSTALL "Install the C++ SDK: library, headers, CMake package (find_package(hmdtrack))" ON)
set(HMDTRACK_SANITIZE "" CACHE STRING "Sanitizers for every target, e.g. address;undefined or thread")

if(HMDTRACK_SANITIZE)
  list(JOIN HMDTRACK_SANITIZE "," _san)
  add_compile_options(-fsanitize=${_san} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${_san})
endif()

# Typed PATH: a relative -DONNXRUNTIME_ROOT=... is resolved against the directory cmake was run from and kept
# absolute in the cache, so that a later re-run of cmake (from the build folder) finds the same one.
set(ONNXRUNTIME_ROOT "" CACHE PATH "an ONNX Runtime with include/ and lib/ (empty: the environment's ONNXRUNTIME_ROOT, else a system install)")
find_package(OnnxRuntime REQUIRED)
find_package(OpenCVCore REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
find_package(Threads REQUIRED)

add_subdirectory(sdk)

if(HMDTRACK_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests/cpp)
endif()

if(HMDTRACK_BUILD_PYTHON)
  add_subdirectory(bindings/python)
endif()
