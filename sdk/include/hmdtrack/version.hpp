// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief Version of the library.
#pragma once

#include <string>

namespace hmdtrack {

/// @brief "MAJOR.MINOR.PATCH" of this build of hmdtrack.
std::string version();

}  // namespace hmdtrack
