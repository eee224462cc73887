// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief The one exception type of the C++ API.
#pragma once

#include <cstddef>
#include <stdexcept>
#include <string>

namespace hmdtrack {

/// @brief Bad input or a failed operation. The message names the file, the line or field, and what
/// was expected, so that it can be shown to a user as it is.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

/// @brief "FILE:LINE: message" (the form compilers use, so editors can jump to it).
[[noreturn]] void throw_at(const std::string& file, std::size_t line, const std::string& message);

/// @brief "FILE: field 'FIELD': message".
[[noreturn]] void throw_field(const std::string& file, const std::string& field, const std::string& message);

}  // namespace hmdtrack
