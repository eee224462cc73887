# SPDX-License-Identifier: Apache-2.0
# An integrator's build of its own program against the installed SDK:
#   cmake --install build/cpp --prefix PREFIX                 (the SDK, once)
#   cmake -S samples/cpp -B build/sample -DCMAKE_PREFIX_PATH=PREFIX && cmake --build build/sample
cmake_minimum_required(VERSION 3.20)
project(hmdtrack_samples LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(hmdtrack 0.1 REQUIRED)
add_executable(track track.cpp)
target_link_libraries(track PRIVATE hmdtrack::hmdtrack)
