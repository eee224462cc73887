# SPDX-License-Identifier: Apache-2.0
# OpenCV's core, imgproc and imgcodecs modules as the imported target hmdtrack::opencv.
# Uses OpenCVConfig.cmake when present (a full libopencv-dev or an integrator's build); otherwise finds
# Debian's per-module packages (libopencv-{core,imgproc,imgcodecs}-dev), which ship headers and
# libraries but no CMake config, so the build does not need the whole of libopencv-dev (VTK, Qt, ...).

set(_hmd_cv_modules core imgproc imgcodecs)
find_package(OpenCV QUIET COMPONENTS ${_hmd_cv_modules} CONFIG)
if(OpenCV_FOUND)
  add_library(hmdtrack_opencv INTERFACE)
  target_link_libraries(hmdtrack_opencv INTERFACE ${OpenCV_LIBS})
  target_include_directories(hmdtrack_opencv SYSTEM INTERFACE ${OpenCV_INCLUDE_DIRS})
  set(OpenCVCore_FOUND TRUE)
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
  if(OpenCVCore_FOUND)
    add_library(hmdtrack_opencv INTERFACE)
    target_include_directories(hmdtrack_opencv SYSTEM INTERFACE "${OpenCVCore_INCLUDE_DIR}")
    foreach(m IN LISTS _hmd_cv_modules)
      target_link_libraries(hmdtrack_opencv INTERFACE "${OpenCVCore_${m}_LIBRARY}")
    endforeach()
  endif()
endif()
if(OpenCVCore_FOUND AND NOT TARGET hmdtrack::opencv)
  add_library(hmdtrack::opencv ALIAS hmdtrack_opencv)
endif()
