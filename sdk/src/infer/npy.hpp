// SPDX-License-Identifier: Apache-2.0
// NumPy .npy files (format versions 1.0–3.0), float32 little-endian, C order: the format numpy.save
// writes, described in numpy's doc "numpy.lib.format".
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace hmdtrack::detail {

struct NpyArray {
  std::vector<std::int64_t> shape;
  std::vector<float> data;
};

/// Parses .npy bytes; `source` names the file in errors. Only '<f4', C order, is accepted.
NpyArray parse_npy(const std::string& bytes, const std::string& source);
NpyArray read_npy(const std::filesystem::path& path);

}  // namespace hmdtrack::detail
