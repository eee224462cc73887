// SPDX-License-Identifier: Apache-2.0
/// @file
/// @brief The headset encoder E (paper §5.1) run by ONNX Runtime, and the regressor z = A mu_y + b.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "hmdtrack/model_package.hpp"

namespace hmdtrack {

/// @brief How the encoder runs.
struct EncoderOptions {
  int intra_op_threads = 0;  ///< 0: ONNX Runtime's default (one per physical core)
  bool int8 = false;         ///< use the package's statically quantized encoder
  /// Execution provider by name: cpu, cuda, tensorrt, openvino or xnnpack. One the installed ONNX
  /// Runtime lacks (or that fails to start) falls back to cpu; provider() and fallback_reason() say so.
  std::string provider = "cpu";
  /// ONNX Runtime's intra-op threads spin between runs (fastest back-to-back runs) or sleep (they
  /// leave the cores to capture and everything else between camera frames: the live default).
  bool spin = true;
  /// Sets of input and output tensors: with two, one can be written and read while the encoder runs
  /// on the other (the live tracker's preprocessing and delivery overlap inference so).
  int slots = 1;
  /// A session-normalized encoder's statistics (docs/model-package.md): 0 weighs every frame since the
  /// session began alike; N > 0 forgets exponentially, each new frame weighing 1 / (N + 1) once N frames
  /// are in — for long sessions in which the headset may be put on anew.
  int session_horizon = 0;
};

/// @brief One ONNX Runtime session over preallocated input and output tensors: the caller writes
/// the inputs of a slot in place (input()), run() fills that slot's mu() and log_sigma(). Nothing is
/// allocated per run.
///
/// A session-normalized encoder (the package's manifest has `session`) standardizes each frame with
/// the statistics of the session's frames so far, which the Encoder keeps: run() feeds them to the graph
/// and adds the frame to them. Runs must then come in the frames' order (any slots); reset_session()
/// starts a new session.
///
/// A package with a session reference (`session.reference` in its manifest) centres some cameras on the
/// wearer's face at rest instead of the session's mean: the frames run while set_neutral_hold(true) —
/// the integrator's calibration prompt, "relax your face and look straight ahead", for about a second —
/// are averaged into the session's reference, and every later frame is centred on it. Until a hold has
/// given one, frames are centred on the session's mean, as without a reference; a new hold replaces the
/// reference, reset_session() forgets it.
class Encoder {
 public:
  Encoder(const ModelPackage& package, const EncoderOptions& options = {});
  ~Encoder();
  Encoder(const Encoder&) = delete;
  Encoder& operator=(const Encoder&) = delete;

  /// The [1, 1, H, W] input tensor of `role` in slot `slot`, to be written before run(slot).
  float* input(CameraRole role, int slot = 0);
  std::size_t input_size(CameraRole role) const;
  /// Runs on the inputs of `slot` into its outputs; one run at a time.
  void run(int slot = 0);
  int slots() const;
  /// mu_y and log sigma_y [y_dim] of the last run on `slot`.
  const float* mu(int slot = 0) const;
  const float* log_sigma(int slot = 0) const;
  int y_dim() const;
  /// Whether the encoder standardizes frames with their session's statistics.
  bool session_normalized() const;
  /// Forgets the session's statistics: the next run starts a new session (a new wearer, the headset put
  /// on again). Not during a run.
  void reset_session();
  /// Frames run since the session began (0 for an encoder without session normalization); with a
  /// session horizon the statistics weigh at most that many of them.
  std::int64_t session_frames() const;
  /// Whether the package centres some cameras on a session reference taken during a neutral hold.
  bool session_referenced() const;
  /// Marks the frames run from now on as a neutral hold (true) or not (false); for a package without a
  /// session reference it changes nothing. Not during a run.
  void set_neutral_hold(bool holding);
  bool neutral_hold() const;
  /// Frames in the session's reference (0: none yet, the referenced cameras are centred on the mean).
  std::int64_t reference_frames() const;
  /// The execution provider the session runs on (cpu after a fallback).
  const std::string& provider() const;
  /// Why the requested provider is not the one used; empty when it is.
  const std::string& fallback_reason() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// @brief z = A y + b, the linear map A_{y→z} of eq. 9 with its bias.
class Regressor {
 public:
  /// @param A row-major [z_dim, y_dim]
  Regressor(std::vector<float> A, std::vector<float> b, int y_dim);
  explicit Regressor(const ModelPackage& package);

  void apply(const float* y, float* z) const;
  int y_dim() const { return y_dim_; }
  int z_dim() const { return static_cast<int>(b_.size()); }

 private:
  std::vector<float> A_;
  std::vector<float> b_;
  int y_dim_;
};

/// @brief How sure the encoder is of a code: exp(−mean_i σ_i²) over y's n dimensions, σ = exp(log σ_y) — 1
/// when its posterior is a point, e⁻¹ ≈ 0.37 when it is as wide as the prior N(0, I) (docs/tracker.md).
float posterior_confidence(const float* log_sigma, int n);

/// @brief Version string of the ONNX Runtime library in use (not of the headers built against).
std::string onnxruntime_version();

}  // namespace hmdtrack
