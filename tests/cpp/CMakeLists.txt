# SPDX-License-Identifier: Apache-2.0
find_package(GTest REQUIRED)
add_executable(hmdtrack_tests
  test_recording.cpp
  test_sync.cpp
  test_preprocess.cpp
  test_npy.cpp
  test_model_package.cpp
  test_tracker.cpp
  test_live.cpp
  test_headset_calibration.cpp
  test_v4l2.cpp
)
target_include_directories(hmdtrack_tests PRIVATE ${PROJECT_SOURCE_DIR}/sdk/src)
target_link_libraries(hmdtrack_tests PRIVATE hmdtrack hmdtrack::opencv yaml-cpp GTest::gtest_main)
target_compile_definitions(hmdtrack_tests PRIVATE HMDTRACK_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
set_target_properties(hmdtrack_tests PROPERTIES BUILD_RPATH "${HMDTRACK_RPATH}")
include(GoogleTest)
gtest_discover_tests(hmdtrack_tests DISCOVERY_TIMEOUT 60)
