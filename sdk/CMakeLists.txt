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
  src/record/recorder.cpp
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
# The C++ headers use std::filesystem and std::optional: a consumer compiles them as C++17 at least.
target_compile_features(hmdtrack PUBLIC cxx_std_17)
target_compile_options(hmdtrack PRIVATE -Wall -Wextra -Wpedantic -Wshadow)
target_link_libraries(hmdtrack
  PUBLIC OnnxRuntime::OnnxRuntime
  PRIVATE hmdtrack::opencv yaml-cpp OpenSSL::Crypto Threads::Threads)

# The stable C ABI (hmdtrack/hmdtrack.h, docs/c-api.md): a shared library over the static one, exporting only
# the versioned hmdtrack_* symbols. Its soname's number is the ABI's (HMDTRACK_ABI_VERSION), not the release's.
if(HMDTRACK_BUILD_C_API)
  add_library(hmdtrack_c SHARED src/c_api/c_api.cpp)
  add_library(hmdtrack::hmdtrack_c ALIAS hmdtrack_c)
  target_include_directories(hmdtrack_c
    PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
  target_compile_definitions(hmdtrack_c PRIVATE HMDTRACK_VERSION="${PROJECT_VERSION}" HMDTRACK_C_BUILDING)
  target_compile_options(hmdtrack_c PRIVATE -Wall -Wextra -Wpedantic -Wshadow)
  target_link_libraries(hmdtrack_c PRIVATE hmdtrack)
  set(_c_map "${CMAKE_CURRENT_SOURCE_DIR}/src/c_api/hmdtrack_c.map")
  target_link_options(hmdtrack_c PRIVATE "LINKER:--version-script=${_c_map}" "LINKER:--no-undefined")
  set_target_properties(hmdtrack_c PROPERTIES VERSION "1.${PROJECT_VERSION}" SOVERSION 1 LINK_DEPENDS "${_c_map}"
    CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON BUILD_RPATH "${OnnxRuntime_LIBRARY_DIR}")
endif()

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
# The C header as C (C99, pedantic): what a C runtime's compiler sees.
file(GENERATE OUTPUT "${CMAKE_CURRENT_BINARY_DIR}/header_check/hmdtrack_c.c"
  CONTENT "#include \"hmdtrack/hmdtrack.h\"\n#include \"hmdtrack/hmdtrack.h\"\n")
add_library(hmdtrack_c_header_check OBJECT "${CMAKE_CURRENT_BINARY_DIR}/header_check/hmdtrack_c.c")
target_include_directories(hmdtrack_c_header_check PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/include)
set_target_properties(hmdtrack_c_header_check PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_compile_options(hmdtrack_c_header_check PRIVATE -Wall -Wextra -Wpedantic -Werror)

# The installed SDK (`cmake --install BUILD --prefix PREFIX`): the static library, the public headers and a CMake
# package, so that an integrator's build says find_package(hmdtrack) and links hmdtrack::hmdtrack
# (samples/cpp). A static library's consumer links its dependencies too: the package finds them again with the
# find modules this build used, shipped beside it (docs: DEVELOPERS.md, "Linking the installed SDK").
if(HMDTRACK_INSTALL)
  include(CMakePackageConfigHelpers)
  set(_hmd_cmake_dir "${CMAKE_INSTALL_LIBDIR}/cmake/hmdtrack")
  install(TARGETS hmdtrack EXPORT hmdtrackTargets ARCHIVE DESTINATION "${CMAKE_INSTALL_LIBDIR}")
  if(HMDTRACK_BUILD_C_API)
    # libonnxruntime.so.1 is found at run time beside the library itself ($ORIGIN: an integrator shipping both puts
    # them in one folder), then where this build found it. (A program's own RUNPATH does not reach a library's
    # dependencies: only the library's does, or LD_LIBRARY_PATH.)
    set_target_properties(hmdtrack_c PROPERTIES INSTALL_RPATH "$ORIGIN;${HMDTRACK_RPATH}")
    install(TARGETS hmdtrack_c EXPORT hmdtrackTargets LIBRARY DESTINATION "${CMAKE_INSTALL_LIBDIR}")
  endif()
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
