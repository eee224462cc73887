# SPDX-License-Identifier: Apache-2.0
# Finds ONNX Runtime's C/C++ API and defines the imported target OnnxRuntime::OnnxRuntime.
#
# Looked for, in this order:
#   1. ONNXRUNTIME_ROOT (CMake variable or environment variable): an integrator's own ONNX Runtime,
#      a folder with include/ (onnxruntime_c_api.h, possibly under include/onnxruntime/) and lib/;
#      a relative one is relative to the directory cmake runs in.
#   2. A system install (e.g. Debian 13's libonnxruntime-dev: /usr/include/onnxruntime).
# The project's own recipe (scripts/fetch-onnxruntime.sh) assembles such a root in .deps/onnxruntime
# and the Makefile passes it as ONNXRUNTIME_ROOT.
#
# Result variables: OnnxRuntime_FOUND, OnnxRuntime_INCLUDE_DIR, OnnxRuntime_LIBRARY,
# OnnxRuntime_LIBRARY_DIR.

if(NOT ONNXRUNTIME_ROOT AND DEFINED ENV{ONNXRUNTIME_ROOT})
  set(ONNXRUNTIME_ROOT "$ENV{ONNXRUNTIME_ROOT}")
endif()
# A relative root is read from the directory cmake runs in, where the integrator typed it (as CMake reads a
# relative -D<var>:PATH), not from the source tree of the project that looks for ONNX Runtime.
if(ONNXRUNTIME_ROOT AND NOT IS_ABSOLUTE "${ONNXRUNTIME_ROOT}")
  execute_process(COMMAND pwd OUTPUT_VARIABLE _ort_cwd OUTPUT_STRIP_TRAILING_WHITESPACE)
  get_filename_component(ONNXRUNTIME_ROOT "${ONNXRUNTIME_ROOT}" ABSOLUTE BASE_DIR "${_ort_cwd}")
  unset(_ort_cwd)
endif()

# find_path/find_library keep what they found in the cache: a build folder configured again with another root (a
# CUDA or TensorRT build in place of the CPU one) must look again, not keep the first one's. Configured again
# with none (a root that came from the environment), it keeps what it found.
if(ONNXRUNTIME_ROOT AND NOT "${ONNXRUNTIME_ROOT}" STREQUAL "${_OnnxRuntime_SEARCHED_ROOT}")
  unset(OnnxRuntime_INCLUDE_DIR CACHE)
  unset(OnnxRuntime_LIBRARY CACHE)
  set(_OnnxRuntime_SEARCHED_ROOT "${ONNXRUNTIME_ROOT}" CACHE INTERNAL "the ONNXRUNTIME_ROOT the cached paths came from")
endif()

if(ONNXRUNTIME_ROOT)
  set(_ort_where "in ONNXRUNTIME_ROOT=${ONNXRUNTIME_ROOT} (include/ and lib/ were looked in)")
  find_path(OnnxRuntime_INCLUDE_DIR onnxruntime_c_api.h
            PATHS "${ONNXRUNTIME_ROOT}/include"
            PATH_SUFFIXES onnxruntime onnxruntime/core/session
            NO_DEFAULT_PATH)
  find_library(OnnxRuntime_LIBRARY NAMES onnxruntime
               PATHS "${ONNXRUNTIME_ROOT}/lib" "${ONNXRUNTIME_ROOT}/lib64"
               NO_DEFAULT_PATH)
else()
  set(_ort_where "installed system-wide (no ONNXRUNTIME_ROOT was given)")
  find_path(OnnxRuntime_INCLUDE_DIR onnxruntime_c_api.h
            PATH_SUFFIXES onnxruntime onnxruntime/core/session)
  find_library(OnnxRuntime_LIBRARY NAMES onnxruntime)
endif()

if(OnnxRuntime_INCLUDE_DIR AND EXISTS "${OnnxRuntime_INCLUDE_DIR}/onnxruntime_c_api.h")
  file(STRINGS "${OnnxRuntime_INCLUDE_DIR}/onnxruntime_c_api.h" _ort_api_line
       REGEX "^#define ORT_API_VERSION [0-9]+")
  string(REGEX REPLACE "^#define ORT_API_VERSION ([0-9]+).*" "\\1" OnnxRuntime_API_VERSION "${_ort_api_line}")
endif()

include(FindPackageHandleStandardArgs)
find_package_handle_standard_args(OnnxRuntime
  REQUIRED_VARS OnnxRuntime_LIBRARY OnnxRuntime_INCLUDE_DIR
  REASON_FAILURE_MESSAGE
    "no ONNX Runtime ${_ort_where}. Set ONNXRUNTIME_ROOT to a folder with include/ and lib/ of an ONNX Runtime build or install one system-wide (in the hmdtrack source tree, `make setup` assembles one in .deps/onnxruntime, see DEVELOPERS.md).")
unset(_ort_where)

if(OnnxRuntime_FOUND AND NOT TARGET OnnxRuntime::OnnxRuntime)
  get_filename_component(OnnxRuntime_LIBRARY_DIR "${OnnxRuntime_LIBRARY}" DIRECTORY)
  add_library(OnnxRuntime::OnnxRuntime SHARED IMPORTED)
  set_target_properties(OnnxRuntime::OnnxRuntime PROPERTIES
    IMPORTED_LOCATION "${OnnxRuntime_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${OnnxRuntime_INCLUDE_DIR}")
  message(STATUS "ONNX Runtime: ${OnnxRuntime_LIBRARY} (headers: ${OnnxRuntime_INCLUDE_DIR}, ORT_API_VERSION ${OnnxRuntime_API_VERSION})")
endif()
mark_as_advanced(OnnxRuntime_INCLUDE_DIR OnnxRuntime_LIBRARY)
