# SPDX-License-Identifier: Apache-2.0
find_package(GTest REQUIRED)
add_executable(hmdtrack_tests
  test_recording.cpp
  test_recorder.cpp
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

if(HMDTRACK_BUILD_C_API)
  # The C ABI against the C++ API (both linked: the shared library's copy of the C++ code is hidden).
  add_executable(hmdtrack_c_tests test_c_api.cpp)
  target_link_libraries(hmdtrack_c_tests PRIVATE hmdtrack_c hmdtrack GTest::gtest_main)
  target_compile_definitions(hmdtrack_c_tests PRIVATE HMDTRACK_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  set_target_properties(hmdtrack_c_tests PROPERTIES BUILD_RPATH "${HMDTRACK_RPATH}")
  gtest_discover_tests(hmdtrack_c_tests DISCOVERY_TIMEOUT 60)

  # A C program, linked against libhmdtrack_c alone.
  add_executable(hmdtrack_c_replay c_api_replay.c)
  set_target_properties(hmdtrack_c_replay PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF
    LINKER_LANGUAGE C)
  target_compile_options(hmdtrack_c_replay PRIVATE -Wall -Wextra -Wpedantic -Werror)
  target_link_libraries(hmdtrack_c_replay PRIVATE hmdtrack_c m)
  add_test(NAME CApi.AProgramInCReplaysTheBundledRecording
    COMMAND hmdtrack_c_replay "${PROJECT_SOURCE_DIR}/tests/fixtures/sim-real" "${PROJECT_SOURCE_DIR}/models/default")

  # The library exports the versioned hmdtrack_* symbols and nothing else (no C++ symbol to depend on).
  add_test(NAME CApi.ExportsOnlyVersionedHmdtrackSymbols
    COMMAND sh -c "nm -D --defined-only \"$0\" | awk '{print $3}' | grep -v '^HMDTRACK_1$' > \"$1\" && test -s \"$1\" && ! grep -v '^hmdtrack_[a-z0-9_]*@@HMDTRACK_1$' \"$1\""
      $<TARGET_FILE:hmdtrack_c> "${CMAKE_CURRENT_BINARY_DIR}/hmdtrack_c.exports")
endif()
