// SPDX-License-Identifier: Apache-2.0
#include "hmdtrack/error.hpp"

namespace hmdtrack {

void throw_at(const std::string& file, std::size_t line, const std::string& message) {
  throw Error(file + ":" + std::to_string(line) + ": " + message);
}

void throw_field(const std::string& file, const std::string& field, const std::string& message) {
  throw Error(file + ": field '" + field + "': " + message);
}

}  // namespace hmdtrack
