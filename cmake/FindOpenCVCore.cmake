# SPDX-License-Identifier: Apache-2.0
# OpenCV's core, imgproc and imgcodecs modules as the imported target hmdtrack::opencv.
# Uses OpenCVConfig.cmake when present (a full libopencv-dev or an integrator's build); otherwise finds
# Debian's per-module packages (libopencv-{core,imgproc,imgcodecs}-dev), which ship headers and
# libraries but no CMake config, so the build does not need the whole of libopencv-dev (VTK, Qt, ...).
# An imported target, so that the installed SDK's package (hmdtrackConfig.cmake, which ships this module)
# can name it among the static library's link dependencies and define it again where it is found.

set(_hmd_cv_modules core imgproc imgcodecs)
find_package(OpenCV QUIET COMPONENTS ${_hmd_cv_modules} CONFIG)
if(OpenCV_FOUND)
  set(OpenCVCore_FOUND TRUE)
  set(_hmd_cv_includes ${OpenCV_INCLUDE_DIRS})
  set(_hmd_cv_link ${OpenCV_LIBS})
else()
  find_path(OpenCVCore_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4)
  set(_hmd_cv_libs)
  foreach(m IN LISTS _hmd_cv_modules)
    find_library(OpenCVCore_${m}_LIBRARY NAMES opencv_${m})
    list(APPEND _hmd_cv_libs OpenCVCore_${m}_LIBRARY)
  endforeach()
  include(FindPackageHandleStandardArgs)
  find_package_handle_standard_args(OpenCVCore REQUIRED_VARS OpenCVCore_INCLUDE_DIR ${_hmd_cv_libs}
    REASON_FAILURE_MESSAGE "install libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev (make setup does)")
  set(_hmd_cv_includes "${OpenCVCore_INCLUDE_DIR}")
  set(_hmd_cv_link)
  foreach(m IN LISTS _hmd_cv_modules)
    list(APPEND _hmd_cv_link "${OpenCVCore_${m}_LIBRARY}")
  endforeach()
  mark_as_advanced(OpenCVCore_INCLUDE_DIR ${_hmd_cv_libs})
endif()
if(OpenCVCore_FOUND AND NOT TARGET hmdtrack::opencv)
  add_library(hmdtrack::opencv INTERFACE IMPORTED)
  set_target_properties(hmdtrack::opencv PROPERTIES
    INTERFACE_INCLUDE_DIRECTORIES "${_hmd_cv_includes}"
    INTERFACE_SYSTEM_INCLUDE_DIRECTORIES "${_hmd_cv_includes}"
    INTERFACE_LINK_LIBRARIES "${_hmd_cv_link}")
endif()
