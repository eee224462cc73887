// SPDX-License-Identifier: Apache-2.0
// Manifest validation and package verification (the encoder itself is checked from Python against
// PyTorch, tests/python/test_encoder_parity.py).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <functional>
#include <vector>

#include "hmdtrack/encoder.hpp"
#include "hmdtrack/error.hpp"
#include "hmdtrack/model_package.hpp"
#include "temp_dir.hpp"
#include "util/files.hpp"

namespace fs = std::filesystem;
using namespace hmdtrack;
using hmdtrack::test::TempDir;
using hmdtrack::test::write_text;

namespace {

std::string manifest(const std::string& a_sha, const std::string& b_sha, const std::string& enc_sha,
                     const std::function<void(std::string&)>& edit = {}) {
  std::string m = R"({
  "format": "hmdtrack-model-package",
  "format_version": 1,
  "name": "test",
  "trained": false,
  "encoder": {"file": "encoder.onnx", "sha256": "ENC", "outputs": {"mu": "mu_y", "log_sigma": "log_sigma_y"}},
  "inputs": [
    {"role": "mouth", "name": "mouth", "width": 8, "height": 6, "normalization": {"mean": 0.5, "std": 0.5}},
    {"role": "eye_left", "name": "eye_left", "width": 4, "height": 4, "normalization": {"mean": 0.5, "std": 0.5}},
    {"role": "eye_right", "name": "eye_right", "width": 4, "height": 4, "normalization": {"mean": 0.5, "std": 0.5}}
  ],
  "latent": {"y": 2, "z": 3},
  "regressor": {"A": {"file": "A.npy", "sha256": "ASHA"}, "b": {"file": "b.npy", "sha256": "BSHA"}}
})";
  auto put = [&](const std::string& key, const std::string& value) { m.replace(m.find(key), key.size(), value); };
  put("ENC", enc_sha);
  put("ASHA", a_sha);
  put("BSHA", b_sha);
  if (edit) edit(m);
  return m;
}

const std::string kZeros(64, '0');

std::string parse_error(const std::function<void(std::string&)>& edit) {
  try {
    parse_manifest(manifest(kZeros, kZeros, kZeros, edit), "manifest.json");
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

void replace(std::string& s, const std::string& from, const std::string& to) {
  const auto at = s.find(from);
  ASSERT_NE(at, std::string::npos) << from;
  s.replace(at, from.size(), to);
}

std::string npy_f32(const std::vector<std::int64_t>& shape, const std::vector<float>& data) {
  std::string dims;
  for (auto d : shape) dims += std::to_string(d) + ", ";
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (" + dims + "), }";
  while ((10 + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::string out = "\x93NUMPY\x01";
  out += '\0';
  out += static_cast<char>(header.size() & 0xff);
  out += static_cast<char>(header.size() >> 8);
  out += header;
  out.append(reinterpret_cast<const char*>(data.data()), data.size() * 4);
  return out;
}

}  // namespace

TEST(Sha256, KnownVector) {
  TempDir tmp;
  write_text(tmp.path() / "abc", "abc");
  // FIPS 180-2, appendix B.1.
  EXPECT_EQ(detail::sha256_file(tmp.path() / "abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

TEST(Manifest, ParsesAValidOne) {
  ModelManifest m = parse_manifest(manifest(kZeros, kZeros, kZeros), "manifest.json");
  EXPECT_EQ(m.name, "test");
  EXPECT_FALSE(m.trained);
  EXPECT_EQ(m.y_dim, 2);
  EXPECT_EQ(m.z_dim, 3);
  EXPECT_EQ(m.input(CameraRole::mouth).width, 8);
  EXPECT_EQ(m.input(CameraRole::eye_right).name, "eye_right");
  EXPECT_DOUBLE_EQ(m.input(CameraRole::eye_left).normalization.std, 0.5);
  EXPECT_FALSE(m.encoder_int8.has_value());
}

TEST(Manifest, InputsInAnyOrderAreSortedByRole) {
  ModelManifest m = parse_manifest(manifest(kZeros, kZeros, kZeros, [](std::string& s) {
    replace(s, R"("role": "mouth", "name": "mouth")", R"("role": "eye_right", "name": "right_tmp")");
    replace(s, R"("role": "eye_right", "name": "eye_right")", R"("role": "mouth", "name": "mouth")");
  }), "manifest.json");
  EXPECT_EQ(m.input(CameraRole::eye_right).name, "right_tmp");
  EXPECT_EQ(m.input(CameraRole::mouth).width, 4);
}

TEST(Manifest, Rejections) {
  EXPECT_NE(parse_error([](std::string& s) { replace(s, "hmdtrack-model-package", "something-else"); }).find("field 'format'"), std::string::npos);
  EXPECT_NE(parse_error([](std::string& s) { replace(s, R"("format_version": 1)", R"("format_version": 7)"); })
                .find("field 'format_version': this hmdtrack reads version 1, the package has 7"), std::string::npos);
  EXPECT_NE(parse_error([](std::string& s) { replace(s, R"("name": "test",)", ""); }).find("field 'name': missing"), std::string::npos);
  EXPECT_NE(parse_error([](std::string& s) { replace(s, R"("role": "mouth")", R"("role": "nose")"); }).find("field 'inputs[0].role'"), std::string::npos);
  EXPECT_NE(parse_error([](std::string& s) { replace(s, R"("role": "eye_left")", R"("role": "mouth")"); }).find("appears twice"), std::string::npos);
  EXPECT_NE(parse_error([](std::string& s) { replace(s, R"("width": 8)", R"("width": -8)"); }).find("field 'inputs[0].width': expected 1..4096"), std::string::npos);
  EXPECT_NE(parse_error([](std::string& s) { replace(s, R"("width": 8)", R"("width": "wide")"); }).find("expected an integer, got 'wide'"), std::string::npos);
  EXPECT_NE(parse_error([](std::string& s) { replace(s, R"("std": 0.5}},)", R"("std": 0}},)"); }).find("normalization.std"), std::string::npos);
  EXPECT_NE(parse_error([](std::string& s) { replace(s, R"("file": "A.npy")", R"("file": "../../A.npy")"); }).find("field 'regressor.A.file'"), std::string::npos);
  EXPECT_NE(parse_error([](std::string& s) { replace(s, R"("trained": false)", R"("trained": 3)"); }).find("expected true or false"), std::string::npos);
  EXPECT_NE(parse_error([](std::string& s) { replace(s, R"("y": 2)", R"("y": 0)"); }).find("field 'latent.y'"), std::string::npos);
  EXPECT_NE(parse_error([](std::string& s) { s = s.substr(0, s.size() / 2); }).find("manifest.json:"), std::string::npos);
  EXPECT_NE(parse_error([](std::string& s) { s = "[1, 2]"; }).find("expected a map"), std::string::npos);
}

// The block of a session-normalized encoder (docs/model-package.md), added after the regressor.
void add_session(std::string& s, const std::string& block) {
  const std::string b_entry = R"("sha256": ")" + kZeros + R"("}})";
  replace(s, b_entry, b_entry + R"(, "session": )" + block);
}

const char* kSession = R"({"frames": "n",
  "inputs": {"mouth": {"mean": "m_mean", "square": "m_sq", "transformed": "m_h"},
             "eye_left": {"mean": "l_mean", "square": "l_sq", "transformed": "l_h"},
             "eye_right": {"mean": "r_mean", "square": "r_sq", "transformed": "r_h"}}})";

TEST(Manifest, SessionBlock) {
  EXPECT_FALSE(parse_manifest(manifest(kZeros, kZeros, kZeros), "manifest.json").session.has_value());
  const ModelManifest m = parse_manifest(manifest(kZeros, kZeros, kZeros, [](std::string& s) { add_session(s, kSession); }),
                                         "manifest.json");
  ASSERT_TRUE(m.session.has_value());
  EXPECT_EQ(m.session->frames, "n");
  EXPECT_EQ(m.session->mean[static_cast<std::size_t>(CameraRole::eye_left)], "l_mean");
  EXPECT_EQ(m.session->square[static_cast<std::size_t>(CameraRole::mouth)], "m_sq");
  EXPECT_EQ(m.session->transformed[static_cast<std::size_t>(CameraRole::eye_right)], "r_h");
}

TEST(Manifest, SessionBlockRejections) {
  auto with = [](const std::string& from, const std::string& to) {
    return parse_error([&](std::string& s) {
      std::string block = kSession;
      if (!from.empty()) replace(block, from, to);
      add_session(s, block);
    });
  };
  EXPECT_EQ(with("", ""), "(no error)");
  EXPECT_NE(with(R"("square": "m_sq")", R"("square": "m_mean")").find("field 'session.inputs.mouth.square': 'm_mean': graph names must be"),
            std::string::npos);
  EXPECT_NE(with(R"("frames": "n")", R"("frames": "mu_y")").find("field 'session.frames'"), std::string::npos);
  EXPECT_NE(with(R"("transformed": "r_h")", R"("transformed": "eye_left")").find("field 'session.inputs.eye_right.transformed'"),
            std::string::npos);
  EXPECT_NE(with(R"("eye_right": {"mean": "r_mean", "square": "r_sq", "transformed": "r_h"})", R"("nose": {})")
                .find("session.inputs.eye_right"), std::string::npos);
  EXPECT_NE(with(R"("mean": "l_mean", )", "").find("field 'session.inputs.eye_left.mean': missing"), std::string::npos);
  EXPECT_NE(parse_error([](std::string& s) { add_session(s, "[1]"); }).find("session"), std::string::npos);
}

// A session reference for the eyes (docs/model-package.md, "Session reference"), appended to kSession.
std::string session_with_reference(const std::string& reference) {
  std::string block = kSession;
  block.pop_back();
  return block + R"(, "reference": )" + reference + "}";
}

TEST(Manifest, SessionReference) {
  const ModelManifest plain = parse_manifest(manifest(kZeros, kZeros, kZeros, [](std::string& s) { add_session(s, kSession); }),
                                             "manifest.json");
  EXPECT_FALSE(plain.session->referenced());
  const ModelManifest m = parse_manifest(manifest(kZeros, kZeros, kZeros, [](std::string& s) {
    add_session(s, session_with_reference(R"({"weight": "w", "inputs": {"eye_left": "l_ref", "eye_right": "r_ref"}})"));
  }), "manifest.json");
  ASSERT_TRUE(m.session->referenced());
  EXPECT_EQ(m.session->reference_weight, "w");
  EXPECT_EQ(m.session->reference[static_cast<std::size_t>(CameraRole::mouth)], "");
  EXPECT_EQ(m.session->reference[static_cast<std::size_t>(CameraRole::eye_left)], "l_ref");
  EXPECT_EQ(m.session->reference[static_cast<std::size_t>(CameraRole::eye_right)], "r_ref");
  auto error = [](const std::string& reference) {
    return parse_error([&](std::string& s) { add_session(s, session_with_reference(reference)); });
  };
  EXPECT_NE(error(R"({"weight": "w", "inputs": {"nose": "n_ref"}})").find("field 'session.reference.inputs.nose': not a headset camera"),
            std::string::npos);
  EXPECT_NE(error(R"({"weight": "w", "inputs": {"rig": "x"}})").find("not a headset camera"), std::string::npos);
  EXPECT_NE(error(R"({"weight": "w", "inputs": {}})").find("field 'session.reference.inputs': expected the graph input"),
            std::string::npos);
  EXPECT_NE(error(R"({"weight": "l_mean", "inputs": {"eye_left": "l_ref"}})").find("field 'session.reference.weight'"),
            std::string::npos);
  EXPECT_NE(error(R"({"weight": "w", "inputs": {"eye_left": "w"}})").find("field 'session.reference.inputs.eye_left'"),
            std::string::npos);
  EXPECT_NE(error(R"({"inputs": {"eye_left": "l_ref"}})").find("field 'session.reference.weight': missing"), std::string::npos);
  EXPECT_NE(error(R"({"weight": "w", "inputs": {"eye_left": {"x": 1}}})").find("session.reference.inputs"), std::string::npos);
}

TEST(Manifest, BadSha256Text) {
  try {
    parse_manifest(manifest("XYZ", kZeros, kZeros), "manifest.json");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("field 'regressor.A.sha256': expected 64 lowercase hex digits"), std::string::npos) << e.what();
  }
}

class PackageOnDisk : public ::testing::Test {
 protected:
  void SetUp() override {
    write_text(dir() / "encoder.onnx", "not checked here");
    write_text(dir() / "A.npy", npy_f32({3, 2}, {1, 2, 3, 4, 5, 6}));
    write_text(dir() / "b.npy", npy_f32({3}, {0.5f, -0.5f, 0.25f}));
    write_manifest();
  }
  void write_manifest() {
    write_text(dir() / "manifest.json", manifest(detail::sha256_file(dir() / "A.npy"), detail::sha256_file(dir() / "b.npy"),
                                                 detail::sha256_file(dir() / "encoder.onnx")));
  }
  std::string load_error() {
    try {
      ModelPackage::load(dir());
    } catch (const Error& e) {
      return e.what();
    }
    return "(no error)";
  }
  const fs::path& dir() const { return tmp.path(); }
  TempDir tmp;
};

TEST_F(PackageOnDisk, LoadsAndRegresses) {
  ModelPackage p = ModelPackage::load(dir());
  Regressor r(p);
  const float y[2] = {1.0f, -2.0f};
  float z[3];
  r.apply(y, z);
  EXPECT_FLOAT_EQ(z[0], 1 * 1 - 2 * 2 + 0.5f);
  EXPECT_FLOAT_EQ(z[1], 3 * 1 - 4 * 2 - 0.5f);
  EXPECT_FLOAT_EQ(z[2], 5 * 1 - 6 * 2 + 0.25f);
}

TEST(Regressor, MatchesADoublePrecisionProductAtEverySize) {
  // Sizes around the 16-lane blocks (and the package's 256 × 256), values of both signs.
  for (int ny : {1, 7, 16, 17, 100, 256}) {
    const int nz = ny + 3;
    std::vector<float> A(static_cast<std::size_t>(nz) * ny), b(nz), y(ny);
    std::uint32_t state = 12345u + static_cast<std::uint32_t>(ny);
    auto next = [&] { state = state * 1664525u + 1013904223u; return static_cast<float>(state >> 8) / 8388608.0f - 1.0f; };
    for (float& v : A) v = next();
    for (float& v : b) v = next();
    for (float& v : y) v = 3.0f * next();
    Regressor r(A, b, ny);
    std::vector<float> z(nz);
    r.apply(y.data(), z.data());
    for (int i = 0; i < nz; ++i) {
      double want = b[i];
      double magnitude = std::abs(b[i]);
      for (int j = 0; j < ny; ++j) {
        want += static_cast<double>(A[static_cast<std::size_t>(i) * ny + j]) * y[j];
        magnitude += std::abs(static_cast<double>(A[static_cast<std::size_t>(i) * ny + j]) * y[j]);
      }
      // float rounding of ~log2(ny) pairwise levels: a few ulps of the terms' magnitude.
      EXPECT_NEAR(z[i], want, 4e-7 * magnitude + 1e-7) << "ny " << ny << " row " << i;
    }
  }
}

TEST_F(PackageOnDisk, ChangedFileFailsItsChecksum) {
  write_text(dir() / "b.npy", npy_f32({3}, {9, 9, 9}));
  const std::string e = load_error();
  EXPECT_NE(e.find("b.npy: sha256 is"), std::string::npos) << e;
}

TEST_F(PackageOnDisk, MissingFile) {
  fs::remove(dir() / "encoder.onnx");
  EXPECT_NE(load_error().find("lists 'encoder.onnx' but"), std::string::npos);
}

TEST_F(PackageOnDisk, RegressorOfTheWrongShape) {
  write_text(dir() / "A.npy", npy_f32({2, 3}, {1, 2, 3, 4, 5, 6}));
  write_manifest();
  EXPECT_NE(load_error().find("A.npy: shape must be [z, y] = [3, 2]"), std::string::npos) << load_error();
}

TEST_F(PackageOnDisk, MissingManifest) {
  fs::remove(dir() / "manifest.json");
  EXPECT_NE(load_error().find("manifest.json: missing"), std::string::npos);
}

TEST_F(PackageOnDisk, EncoderThatIsNotOnnx) {
  ModelPackage p = ModelPackage::load(dir());
  try {
    Encoder e(p);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("encoder.onnx: ONNX Runtime:"), std::string::npos) << e.what();
  }
}
