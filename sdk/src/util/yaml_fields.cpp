// SPDX-License-Identifier: Apache-2.0
#include "util/yaml_fields.hpp"

#include "hmdtrack/error.hpp"
#include "util/files.hpp"

namespace hmdtrack::detail {

YAML::Node parse_yaml(std::string text, const std::string& source) {
  if (text.rfind("%YAML:", 0) == 0) {
    // OpenCV FileStorage's "%YAML:1.0" is not a YAML 1.2 directive; blank the line so that line
    // numbers in messages stay right.
    std::size_t eol = text.find('\n');
    text.replace(0, eol == std::string::npos ? text.size() : eol, "");
  }
  try {
    YAML::Node root = YAML::Load(text);
    if (!root.IsMap()) throw Error(source + ": expected a map of fields at the top level");
    return root;
  } catch (const YAML::Exception& e) {
    throw_at(source, static_cast<std::size_t>(e.mark.line + 1), "not valid YAML/JSON: " + e.msg);
  }
}

Fields::Fields(YAML::Node node, std::string source, std::string path)
    : node_(std::move(node)), source_(std::move(source)), path_(std::move(path)) {}

std::string Fields::name(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }

void Fields::fail(const std::string& key, const std::string& message) const {
  throw_field(source_, name(key), message);
}

bool Fields::has(const std::string& key) const { return node_.IsMap() && node_[key].IsDefined() && !node_[key].IsNull(); }

YAML::Node Fields::required(const std::string& key) const {
  if (!has(key)) fail(key, "missing");
  return node_[key];
}

Fields Fields::map(const std::string& key) const {
  YAML::Node n = required(key);
  if (!n.IsMap()) fail(key, "expected a map");
  return Fields(n, source_, name(key));
}

std::vector<Fields> Fields::list_of_maps(const std::string& key) const {
  YAML::Node n = required(key);
  if (!n.IsSequence()) fail(key, "expected a list");
  std::vector<Fields> out;
  for (std::size_t i = 0; i < n.size(); ++i) {
    std::string item = name(key) + "[" + std::to_string(i) + "]";
    if (!n[i].IsMap()) throw_field(source_, item, "expected a map");
    out.emplace_back(n[i], source_, item);
  }
  return out;
}

std::string Fields::string(const std::string& key) const {
  YAML::Node n = required(key);
  if (!n.IsScalar()) fail(key, "expected a string");
  return n.Scalar();
}

std::optional<std::string> Fields::optional_string(const std::string& key) const {
  if (!has(key)) return std::nullopt;
  return string(key);
}

std::int64_t Fields::integer(const std::string& key) const {
  YAML::Node n = required(key);
  std::int64_t value = 0;
  if (!n.IsScalar() || !parse_int64(n.Scalar(), value)) fail(key, "expected an integer, got '" + (n.IsScalar() ? n.Scalar() : std::string("a non-scalar")) + "'");
  return value;
}

double Fields::number(const std::string& key) const {
  YAML::Node n = required(key);
  double value = 0;
  if (!n.IsScalar() || !parse_double(n.Scalar(), value)) fail(key, "expected a finite number, got '" + (n.IsScalar() ? n.Scalar() : std::string("a non-scalar")) + "'");
  return value;
}

bool Fields::boolean(const std::string& key) const {
  YAML::Node n = required(key);
  if (n.IsScalar()) {
    const std::string& s = n.Scalar();
    if (s == "true" || s == "True") return true;
    if (s == "false" || s == "False") return false;
  }
  fail(key, "expected true or false");
}

std::vector<double> Fields::numbers(const std::string& key, int expected_size) const {
  YAML::Node n = required(key);
  if (!n.IsSequence()) fail(key, "expected a list of numbers");
  if (expected_size >= 0 && n.size() != static_cast<std::size_t>(expected_size)) {
    fail(key, "expected " + std::to_string(expected_size) + " numbers, got " + std::to_string(n.size()));
  }
  std::vector<double> out;
  for (std::size_t i = 0; i < n.size(); ++i) {
    double value = 0;
    if (!n[i].IsScalar() || !parse_double(n[i].Scalar(), value)) {
      fail(key, "item " + std::to_string(i) + ": expected a finite number");
    }
    out.push_back(value);
  }
  return out;
}

std::vector<std::string> Fields::strings(const std::string& key) const {
  YAML::Node n = required(key);
  if (!n.IsSequence()) fail(key, "expected a list of strings");
  std::vector<std::string> out;
  for (std::size_t i = 0; i < n.size(); ++i) {
    if (!n[i].IsScalar()) fail(key, "item " + std::to_string(i) + ": expected a string");
    out.push_back(n[i].Scalar());
  }
  return out;
}

std::vector<std::pair<std::string, std::string>> Fields::scalar_map(const std::string& key) const {
  YAML::Node n = required(key);
  if (!n.IsMap()) fail(key, "expected a map");
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& kv : n) {
    if (!kv.first.IsScalar()) fail(key, "expected only scalar keys");
    if (!kv.second.IsScalar()) {
      fail(key + "." + kv.first.Scalar(), kv.second.IsNull() ? "has no value (a truncated file?)" : "expected a scalar value");
    }
    out.emplace_back(kv.first.Scalar(), kv.second.Scalar());
  }
  return out;
}

void Fields::only(std::initializer_list<const char*> keys) const {
  if (!node_.IsMap()) return;
  for (const auto& kv : node_) {
    const std::string key = kv.first.IsScalar() ? kv.first.Scalar() : std::string("(not a name)");
    bool known = false;
    for (const char* k : keys) known = known || key == k;
    if (known) continue;
    std::string expected;
    for (const char* k : keys) expected += (expected.empty() ? "" : ", ") + std::string(k);
    fail(key, "is not a field of this file (expected " + expected + "; a misspelling, or a truncated file?)");
  }
}

}  // namespace hmdtrack::detail
