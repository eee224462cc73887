// SPDX-License-Identifier: Apache-2.0
// The .npy parser against well-formed, corrupt, truncated and hostile files.
#include <gtest/gtest.h>

#include <cstring>
#include <string>

#include "hmdtrack/error.hpp"
#include "infer/npy.hpp"

using hmdtrack::Error;
using hmdtrack::detail::parse_npy;

namespace {

// Builds a version-1.0 .npy as numpy.save does: header padded with spaces to a multiple of 64.
std::string npy(const std::string& dict, const std::vector<float>& data, int major = 1) {
  std::string header = dict;
  const std::size_t prefix = major == 1 ? 10 : 12;
  while ((prefix + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::string out = "\x93NUMPY";
  out += static_cast<char>(major);
  out += '\0';
  const std::size_t n = header.size();
  out += static_cast<char>(n & 0xff);
  out += static_cast<char>((n >> 8) & 0xff);
  if (major != 1) {
    out += '\0';
    out += '\0';
  }
  out += header;
  out.append(reinterpret_cast<const char*>(data.data()), data.size() * sizeof(float));
  return out;
}

std::string error_of(const std::string& bytes) {
  try {
    parse_npy(bytes, "x.npy");
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

}  // namespace

TEST(Npy, ReadsWhatNumpyWrites) {
  auto a = parse_npy(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", {1, 2, 3, 4, 5, 6}), "x.npy");
  EXPECT_EQ(a.shape, (std::vector<std::int64_t>{2, 3}));
  EXPECT_EQ(a.data, (std::vector<float>{1, 2, 3, 4, 5, 6}));
}

TEST(Npy, OneDimensionalAndVersion2) {
  auto a = parse_npy(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (3,), }", {7, 8, 9}, 2), "x.npy");
  EXPECT_EQ(a.shape, (std::vector<std::int64_t>{3}));
  EXPECT_EQ(a.data[2], 9.0f);
}

TEST(Npy, Rejections) {
  const std::vector<float> six(6, 1.0f);
  EXPECT_NE(error_of("not numpy at all").find("no \\x93NUMPY magic"), std::string::npos);
  EXPECT_NE(error_of(npy("{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }", six)).find("dtype '<f8', expected float32"), std::string::npos);
  EXPECT_NE(error_of(npy("{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3), }", six)).find("Fortran order"), std::string::npos);
  EXPECT_NE(error_of(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 4), }", six)).find("data is 24 bytes, the header's shape needs 32"), std::string::npos);
  EXPECT_NE(error_of(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2), }", six)).find("data is 24 bytes"), std::string::npos);
  EXPECT_NE(error_of(npy("{'descr': '<f4', 'shape': (6,), }", six)).find("lacks one of"), std::string::npos);
  EXPECT_NE(error_of(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (6,), 'evil': 1}", six)).find("unexpected key 'evil'"), std::string::npos);
  EXPECT_NE(error_of(npy("{'descr': '<f4, 'fortran_order': False, 'shape': (6,)}", six)).find("not a valid .npy header"), std::string::npos);
}

TEST(Npy, HostileShapesDoNotAllocate) {
  // 2^62 elements would overflow a size computation; must be refused before any allocation.
  EXPECT_NE(error_of(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (4611686018427387904, 1), }", {})).find("more than 2^28"), std::string::npos);
  EXPECT_NE(error_of(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (65536, 65536), }", {})).find("more than 2^28"), std::string::npos);
  EXPECT_NE(error_of(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (-1,), }", {})).find("not a valid .npy header"), std::string::npos);
}

TEST(Npy, EveryTruncationIsAnError) {
  const std::string good = npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", {1, 2, 3, 4, 5, 6});
  for (std::size_t n = 0; n < good.size(); ++n) {
    EXPECT_THROW(parse_npy(good.substr(0, n), "x.npy"), Error) << "truncated to " << n << " bytes";
  }
}

TEST(Npy, HeaderLengthPastTheEnd) {
  std::string bad = npy("{'descr': '<f4', 'fortran_order': False, 'shape': (1,), }", {1});
  bad[8] = '\xff';
  bad[9] = '\xff';
  EXPECT_NE(error_of(bad).find("truncated .npy header"), std::string::npos);
}
