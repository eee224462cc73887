// SPDX-License-Identifier: Apache-2.0
// Small helpers for reading outside files with errors that name them.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace hmdtrack::detail {

/// Whole file as bytes; throws hmdtrack::Error naming the file when it cannot be read.
std::string read_file(const std::filesystem::path& path);

/// Lowercase hex sha256 of a file's content (OpenSSL EVP).
std::string sha256_file(const std::filesystem::path& path);

/// Strict decimal integer: optional '-', digits only, no overflow.
bool parse_int64(std::string_view text, std::int64_t& out);
/// Strict floating-point number (strtod over the whole field, finite).
bool parse_double(std::string_view text, double& out);

/// `text` split at `sep`, each piece with surrounding spaces and a trailing '\r' removed.
std::vector<std::string_view> split_fields(std::string_view text, char sep);

/// Calls `f(line_number, line)` for every non-empty line of `text` (numbered from 1, '\r' dropped).
template <typename F>
void for_each_line(std::string_view text, F&& f) {
  std::size_t line_no = 0;
  std::size_t pos = 0;
  while (pos < text.size()) {
    const std::size_t eol = text.find('\n', pos);
    std::string_view line = text.substr(pos, (eol == std::string_view::npos ? text.size() : eol) - pos);
    pos = eol == std::string_view::npos ? text.size() : eol + 1;
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (!line.empty()) f(line_no, line);
  }
}

/// A file name safe to join to a folder: no separators, not "." or "..", printable ASCII.
bool is_plain_filename(std::string_view name);

}  // namespace hmdtrack::detail
