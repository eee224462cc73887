# SPDX-License-Identifier: Apache-2.0
include(GNUInstallDirs)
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
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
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

# The installed SDK (`cmake --install BUILD --prefix PREFIX`): the static library, the public headers and a CMake
# package, so that an integrator's build says find_package(hmdtrack) and links hmdtrack::hmdtrack
# (samples/cpp). A static library's consumer links its dependencies too: the package finds them again with the
# find modules this build used, shipped beside it (docs: DEVELOPERS.md, "Linking the installed SDK").
if(HMDTRACK_INSTALL)
  include(CMakePackageConfigHelpers)
  set(_hmd_cmake_dir "${CMAKE_INSTALL_LIBDIR}/cmake/hmdtrack")
  install(TARGETS hmdtrack EXPORT hmdtrackTargets ARCHIVE DESTINATION "${CMAKE_INSTALL_LIBDIR}")
  install(DIRECTORY include/hmdtrack DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}")
  install(EXPORT hmdtrackTargets NAMESPACE hmdtrack:: DESTINATION "${_hmd_cmake_dir}")
  # The ONNX Runtime this build linked, the package's default where the integrator names none.
  set(HMDTRACK_ONNXRUNTIME_ROOT "${ONNXRUNTIME_ROOT}")
  if(HMDTRACK_ONNXRUNTIME_ROOT)
    get_filename_component(HMDTRACK_ONNXRUNTIME_ROOT "${HMDTRACK_ONNXRUNTIME_ROOT}" ABSOLUTE BASE_DIR "${PROJECT_SOURCE_DIR}")
  endif()
  configure_package_config_file("${PROJECT_SOURCE_DIR}/cmake/hmdtrackConfig.cmake.in"
    "${CMAKE_CURRENT_BINARY_DIR}/hmdtrackConfig.cmake" INSTALL_DESTINATION "${_hmd_cmake_dir}")
  # 0.x: a new minor version may change the API.
  write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/hmdtrackConfigVersion.cmake"
    COMPATIBILITY SameMinorVersion)
  install(FILES "${CMAKE_CURRENT_BINARY_DIR}/hmdtrackConfig.cmake" "${CMAKE_CURRENT_BINARY_DIR}/hmdtrackConfigVersion.cmake"
    "${PROJECT_SOURCE_DIR}/cmake/FindOnnxRuntime.cmake" "${PROJECT_SOURCE_DIR}/cmake/FindOpenCVCore.cmake"
    DESTINATION "${_hmd_cmake_dir}")
endif()
