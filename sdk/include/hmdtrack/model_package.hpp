// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief Model packages (docs/model-package.md): the encoder ONNX, the regressor (A, b) kept as
/// separate files so an avatar's regressor can be replaced without touching the encoder, and
/// manifest.json that says how to feed and read them.
#pragma once

#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "hmdtrack/types.hpp"

namespace hmdtrack {

/// @brief Intensity normalization of one encoder input: x = (p / p_max − mean) / std, where p_max is
/// 255 for gray8 and 65535 for gray16, so a manifest does not depend on the camera's bit depth.
struct Normalization {
  double mean = 0.0;
  double std = 1.0;
};

/// @brief One encoder input: the image of one camera role, as an NCHW float tensor [1, 1, H, W].
struct ModelInput {
  CameraRole role = CameraRole::mouth;
  std::string name;  ///< the ONNX graph's input name
  int width = 0;
  int height = 0;
  Normalization normalization;
};

/// @brief A file of the package and the sha256 it must have.
struct PackageFile {
  std::string file;    ///< relative to the package folder, no '..'
  std::string sha256;  ///< lowercase hex
};

/// @brief The graph names through which a session-normalized encoder gets its session's statistics
/// (docs/model-package.md, "Session normalization"): the encoder standardizes each frame's transformed
/// image h with the running means of h and h² over the session's earlier frames, which the runtime feeds
/// and updates from h after every run. With a session reference, the referenced cameras are centred on
/// the mean h of the session's neutral hold instead of the running mean. Arrays are indexed by CameraRole.
struct SessionIO {
  std::string frames;                      ///< input [1]: n, the number of earlier frames
  std::array<std::string, 3> mean;         ///< input [1, 1, H, W]: running mean of h
  std::array<std::string, 3> square;       ///< input [1, 1, H, W]: running mean of h²
  std::array<std::string, 3> transformed;  ///< output [N, 1, H, W]: this frame's h
  std::array<std::string, 3> reference;    ///< input [1, 1, H, W]: the neutral hold's mean h; empty: not referenced
  std::string reference_weight;            ///< input [1]: 1 once the session has a reference, else 0; empty: none

  bool referenced() const { return !reference_weight.empty(); }
};

/// @brief What manifest.json says, after validation.
struct ModelManifest {
  static constexpr int kFormatVersion = 1;

  int format_version = kFormatVersion;
  std::string name;
  bool trained = false;
  std::string description;
  PackageFile encoder;
  std::optional<PackageFile> encoder_int8;
  std::string mu_output = "mu_y";
  std::string log_sigma_output = "log_sigma_y";
  std::vector<ModelInput> inputs;  ///< one per role, ordered mouth, eye_left, eye_right
  int y_dim = 0;
  int z_dim = 0;
  PackageFile regressor_A;  ///< .npy float32 [z_dim, y_dim]
  PackageFile regressor_b;  ///< .npy float32 [z_dim]
  std::optional<SessionIO> session;  ///< present when the encoder is session-normalized

  const ModelInput& input(CameraRole role) const { return inputs.at(static_cast<std::size_t>(role)); }
};

/// @brief A loaded, verified model package. Loading checks the manifest's fields, that every file
/// exists inside the package and matches its sha256, and that A and b have the manifest's shapes.
class ModelPackage {
 public:
  static ModelPackage load(const std::filesystem::path& root);

  const std::filesystem::path& root() const { return root_; }
  const ModelManifest& manifest() const { return manifest_; }
  std::filesystem::path encoder_path(bool int8 = false) const;
  /// Row-major [z_dim, y_dim].
  const std::vector<float>& A() const { return A_; }
  const std::vector<float>& b() const { return b_; }

 private:
  std::filesystem::path root_;
  ModelManifest manifest_;
  std::vector<float> A_;
  std::vector<float> b_;
};

/// @brief Parses and validates manifest.json text; `source` names the file in errors.
ModelManifest parse_manifest(const std::string& text, const std::string& source);

}  // namespace hmdtrack
