// SPDX-License-Identifier: Apache-2.0
#include "infer/npy.hpp"

#include <cctype>
#include <cstring>
#include <limits>

#include "hmdtrack/error.hpp"
#include "util/files.hpp"

namespace hmdtrack::detail {
namespace {

constexpr std::int64_t kMaxElements = std::int64_t{1} << 28;

// The header is a Python dict literal; we read exactly the three keys numpy writes.
class HeaderParser {
 public:
  HeaderParser(std::string_view text, const std::string& source) : text_(text), source_(source) {}

  void parse(std::string& descr, bool& fortran, std::vector<std::int64_t>& shape) {
    bool have_descr = false, have_fortran = false, have_shape = false;
    expect('{');
    while (true) {
      skip_space();
      if (peek() == '}') break;
      const std::string key = string_literal();
      expect(':');
      if (key == "descr") {
        descr = string_literal();
        have_descr = true;
      } else if (key == "fortran_order") {
        fortran = boolean();
        have_fortran = true;
      } else if (key == "shape") {
        shape = tuple();
        have_shape = true;
      } else {
        fail("unexpected key '" + key + "'");
      }
      skip_space();
      if (peek() == ',') ++pos_;
    }
    expect('}');
    if (!have_descr || !have_fortran || !have_shape) fail("header lacks one of 'descr', 'fortran_order', 'shape'");
  }

 private:
  [[noreturn]] void fail(const std::string& message) const { throw Error(source_ + ": not a valid .npy header: " + message); }
  char peek() const { return pos_ < text_.size() ? text_[pos_] : '\0'; }
  void skip_space() {
    while (pos_ < text_.size() && std::isspace(static_cast<unsigned char>(text_[pos_]))) ++pos_;
  }
  void expect(char c) {
    skip_space();
    if (peek() != c) fail(std::string("expected '") + c + "'");
    ++pos_;
  }
  std::string string_literal() {
    skip_space();
    const char quote = peek();
    if (quote != '\'' && quote != '"') fail("expected a quoted string");
    const std::size_t end = text_.find(quote, pos_ + 1);
    if (end == std::string_view::npos) fail("unterminated string");
    std::string s(text_.substr(pos_ + 1, end - pos_ - 1));
    pos_ = end + 1;
    return s;
  }
  bool boolean() {
    skip_space();
    if (text_.substr(pos_, 4) == "True") { pos_ += 4; return true; }
    if (text_.substr(pos_, 5) == "False") { pos_ += 5; return false; }
    fail("expected True or False");
  }
  std::vector<std::int64_t> tuple() {
    expect('(');
    std::vector<std::int64_t> dims;
    while (true) {
      skip_space();
      if (peek() == ')') break;
      std::size_t start = pos_;
      while (pos_ < text_.size() && std::isdigit(static_cast<unsigned char>(text_[pos_]))) ++pos_;
      std::int64_t d = 0;
      if (start == pos_ || !parse_int64(text_.substr(start, pos_ - start), d)) fail("expected a dimension");
      dims.push_back(d);
      if (dims.size() > 8) fail("more than 8 dimensions");
      skip_space();
      if (peek() == ',') ++pos_;
      else if (peek() != ')') fail("expected ',' or ')' in shape");
    }
    ++pos_;
    return dims;
  }

  std::string_view text_;
  const std::string& source_;
  std::size_t pos_ = 0;
};

std::uint32_t little_endian(const std::string& b, std::size_t at, int bytes) {
  std::uint32_t v = 0;
  for (int i = bytes - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b[at + static_cast<std::size_t>(i)]);
  return v;
}

}  // namespace

NpyArray parse_npy(const std::string& bytes, const std::string& source) {
  static constexpr char kMagic[] = "\x93NUMPY";
  if (bytes.size() < 10 || std::memcmp(bytes.data(), kMagic, 6) != 0) {
    throw Error(source + ": not a .npy file (no \\x93NUMPY magic)");
  }
  const int major = static_cast<unsigned char>(bytes[6]);
  if (major < 1 || major > 3) throw Error(source + ": .npy format version " + std::to_string(major) + " is not supported (1-3)");
  const int len_bytes = major == 1 ? 2 : 4;
  const std::size_t header_start = 8 + static_cast<std::size_t>(len_bytes);
  if (bytes.size() < header_start) throw Error(source + ": truncated .npy header");
  const std::size_t header_len = little_endian(bytes, 8, len_bytes);
  if (header_len > bytes.size() - header_start) throw Error(source + ": truncated .npy header");

  std::string descr;
  bool fortran = false;
  NpyArray array;
  HeaderParser(std::string_view(bytes).substr(header_start, header_len), source).parse(descr, fortran, array.shape);
  if (descr != "<f4") throw Error(source + ": dtype '" + descr + "', expected float32 ('<f4')");
  if (fortran) throw Error(source + ": Fortran order, expected C order");

  std::int64_t count = 1;
  for (std::int64_t d : array.shape) {
    if (d != 0 && count > kMaxElements / d) throw Error(source + ": shape has more than 2^28 elements");
    count *= d;
  }
  const std::size_t data_start = header_start + header_len;
  const std::size_t expected = static_cast<std::size_t>(count) * sizeof(float);
  if (bytes.size() - data_start != expected) {
    throw Error(source + ": data is " + std::to_string(bytes.size() - data_start) + " bytes, the header's shape needs " +
                std::to_string(expected));
  }
  array.data.resize(static_cast<std::size_t>(count));
  static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "npy reader assumes a little-endian host");
  std::memcpy(array.data.data(), bytes.data() + data_start, expected);
  return array;
}

NpyArray read_npy(const std::filesystem::path& path) { return parse_npy(read_file(path), path.string()); }

}  // namespace hmdtrack::detail
