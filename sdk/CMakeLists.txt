# SPDX-License-Identifier: Apache-2.0
add_library(hmdtrack STATIC
  src/util/error.cpp
  src/util/types.cpp
  src/util/files.cpp
  src/util/affinity.cpp
  src/util/thread_name.cpp
  src/util/yaml_fields.cpp
  src/record/reader.cpp
  src/record/writer.cpp
  src/sync/synchronizer.cpp
  src/calibration/headset_calibration.cpp
  src/capture/frame.cpp
  src/capture/replay_source.cpp
  src/capture/push_source.cpp
  src/capture/v4l2_source.cpp
  src/image/preprocess.cpp
  src/infer/npy.cpp
  src/infer/model_package.cpp
  src/infer/encoder.cpp
  src/pipeline/headset_frames.cpp
  src/pipeline/tracker.cpp
  src/pipeline/live_tracker.cpp
  src/pipeline/sinks.cpp
)
add_library(hmdtrack::hmdtrack ALIAS hmdtrack)
target_include_directories(hmdtrack
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_compile_definitions(hmdtrack PRIVATE HMDTRACK_VERSION="${PROJECT_VERSION}")
target_compile_options(hmdtrack PRIVATE -Wall -Wextra -Wpedantic -Wshadow)
target_link_libraries(hmdtrack
  PUBLIC OnnxRuntime::OnnxRuntime
  PRIVATE hmdtrack::opencv yaml-cpp OpenSSL::Crypto Threads::Threads)

# Executables and the Python extension find libonnxruntime where it was at build time (the wheel's
# capi/ through .deps/onnxruntime/lib, or an integrator's lib/), without LD_LIBRARY_PATH.
set(HMDTRACK_RPATH "${OnnxRuntime_LIBRARY_DIR}" CACHE INTERNAL "")

# Each public header must compile on its own (librealsense's api_check idea).
file(GLOB _public_headers CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/include/hmdtrack/*.hpp)
set(_header_checks)
foreach(h IN LISTS _public_headers)
  get_filename_component(_name "${h}" NAME_WE)
  set(_src "${CMAKE_CURRENT_BINARY_DIR}/header_check/${_name}.cpp")
  file(GENERATE OUTPUT "${_src}" CONTENT "#include \"hmdtrack/${_name}.hpp\"\n#include \"hmdtrack/${_name}.hpp\"\n")
  list(APPEND _header_checks "${_src}")
endforeach()
add_library(hmdtrack_header_check OBJECT ${_header_checks})
target_include_directories(hmdtrack_header_check PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_compile_options(hmdtrack_header_check PRIVATE -Wall -Wextra -Werror)
