// SPDX-License-Identifier: Apache-2.0
// Typed access to YAML/JSON fields with errors that name the file and the field.
#pragma once

#include <yaml-cpp/yaml.h>

#include <initializer_list>
#include <optional>
#include <string>
#include <vector>

namespace hmdtrack::detail {

/// Parses YAML (or JSON) text. A leading "%YAML:1.0" line, as OpenCV and EuRoC write it, is accepted.
YAML::Node parse_yaml(std::string text, const std::string& source);

/// A map's field; `path` is the field's dotted name for messages ("inputs[0].name").
class Fields {
 public:
  Fields(YAML::Node node, std::string source, std::string path = "");

  bool has(const std::string& key) const;
  Fields map(const std::string& key) const;
  std::vector<Fields> list_of_maps(const std::string& key) const;
  std::string string(const std::string& key) const;
  std::optional<std::string> optional_string(const std::string& key) const;
  std::int64_t integer(const std::string& key) const;
  double number(const std::string& key) const;
  bool boolean(const std::string& key) const;
  /// A sequence of numbers; `expected_size` < 0 accepts any length.
  std::vector<double> numbers(const std::string& key, int expected_size = -1) const;
  std::vector<std::string> strings(const std::string& key) const;
  /// Scalar fields of a map, as strings (nested maps and lists are refused).
  std::vector<std::pair<std::string, std::string>> scalar_map(const std::string& key) const;

  /// Refuses a field that is none of `keys`, naming it and the fields expected.
  void only(std::initializer_list<const char*> keys) const;
  [[noreturn]] void fail(const std::string& key, const std::string& message) const;
  const YAML::Node& node() const { return node_; }
  const std::string& source() const { return source_; }

 private:
  YAML::Node required(const std::string& key) const;
  std::string name(const std::string& key) const;

  YAML::Node node_;
  std::string source_;
  std::string path_;
};

}  // namespace hmdtrack::detail
