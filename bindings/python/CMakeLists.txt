# SPDX-License-Identifier: Apache-2.0
find_package(Python 3.9 COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_VARIABLE nanobind_ROOT OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
find_package(nanobind CONFIG REQUIRED)

nanobind_add_module(_core NB_STATIC src/module.cpp)
target_link_libraries(_core PRIVATE hmdtrack)
set_target_properties(_core PROPERTIES INSTALL_RPATH "${HMDTRACK_RPATH}" BUILD_RPATH "${HMDTRACK_RPATH}")
install(TARGETS _core LIBRARY DESTINATION hmdtrack)

# Type stubs generated from the module itself, so they cannot drift from the bindings.
nanobind_add_stub(_core_stub
  MODULE _core
  OUTPUT _core.pyi
  PATTERN_FILE ${CMAKE_CURRENT_SOURCE_DIR}/stub_patterns.txt
  PYTHON_PATH $<TARGET_FILE_DIR:_core>
  DEPENDS _core)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/_core.pyi DESTINATION hmdtrack)
