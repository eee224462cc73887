// SPDX-License-Identifier: Apache-2.0
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <mutex>

#include "hmdtrack/encoder.hpp"
#include "hmdtrack/error.hpp"
#include "infer/ort.hpp"

namespace hmdtrack {
namespace detail {

Ort::Env& ort_env() {
  static std::once_flag once;
  static Ort::Env* env = nullptr;
  std::call_once(once, [] {
    const OrtApi* api = OrtGetApiBase()->GetApi(ORT_API_VERSION);
    if (api == nullptr) {
      throw Error(std::string("ONNX Runtime ") + OrtGetApiBase()->GetVersionString() + " does not provide C API version " +
                  std::to_string(ORT_API_VERSION) + " that hmdtrack was built with; use a newer onnxruntime library");
    }
    Ort::InitApi(api);
    env = new Ort::Env(ORT_LOGGING_LEVEL_WARNING, "hmdtrack");  // lives as long as the process
  });
  if (env == nullptr) throw Error("ONNX Runtime could not be initialized");
  return *env;
}

}  // namespace detail

std::string onnxruntime_version() { return OrtGetApiBase()->GetVersionString(); }

namespace {

/// ONNX Runtime's name of each provider we know how to ask for.
const char* ort_provider_name(const std::string& name) {
  if (name == "cpu") return "CPUExecutionProvider";
  if (name == "cuda") return "CUDAExecutionProvider";
  if (name == "tensorrt") return "TensorrtExecutionProvider";
  if (name == "openvino") return "OpenVINOExecutionProvider";
  if (name == "xnnpack") return "XnnpackExecutionProvider";
  return nullptr;
}

/// Adds the provider to the session options; the reason it cannot, or empty.
std::string append_provider(Ort::SessionOptions& so, const std::string& name) {
  const char* ort_name = ort_provider_name(name);
  const std::vector<std::string> available = Ort::GetAvailableProviders();
  if (std::find(available.begin(), available.end(), ort_name) == available.end()) {
    std::string list;
    for (const auto& p : available) list += (list.empty() ? "" : ", ") + p;
    return std::string(ort_name) + " is not in this ONNX Runtime build (it has " + list + ")";
  }
  try {
    if (name == "cuda") {
      OrtCUDAProviderOptionsV2* cuda = nullptr;
      Ort::ThrowOnError(Ort::GetApi().CreateCUDAProviderOptions(&cuda));
      so.AppendExecutionProvider_CUDA_V2(*cuda);
      Ort::GetApi().ReleaseCUDAProviderOptions(cuda);
    } else if (name == "tensorrt") {
      OrtTensorRTProviderOptionsV2* trt = nullptr;
      Ort::ThrowOnError(Ort::GetApi().CreateTensorRTProviderOptions(&trt));
      so.AppendExecutionProvider_TensorRT_V2(*trt);
      Ort::GetApi().ReleaseTensorRTProviderOptions(trt);
    } else if (name == "openvino") {
      so.AppendExecutionProvider("OpenVINO", {});
    } else if (name == "xnnpack") {
      so.AppendExecutionProvider("XNNPACK", {});
    }
  } catch (const Ort::Exception& e) {
    return std::string(ort_name) + " failed to start: " + e.what();
  }
  return {};
}

std::string shape_string(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (std::size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

/// An ONNX tensor element type by its numpy name, or by its TensorProto.DataType number.
std::string element_type_name(ONNXTensorElementDataType type) {
  switch (type) {
    case ONNX_TENSOR_ELEMENT_DATA_TYPE_FLOAT: return "float32";
    case ONNX_TENSOR_ELEMENT_DATA_TYPE_UINT8: return "uint8";
    case ONNX_TENSOR_ELEMENT_DATA_TYPE_INT8: return "int8";
    case ONNX_TENSOR_ELEMENT_DATA_TYPE_UINT16: return "uint16";
    case ONNX_TENSOR_ELEMENT_DATA_TYPE_INT16: return "int16";
    case ONNX_TENSOR_ELEMENT_DATA_TYPE_INT32: return "int32";
    case ONNX_TENSOR_ELEMENT_DATA_TYPE_INT64: return "int64";
    case ONNX_TENSOR_ELEMENT_DATA_TYPE_FLOAT16: return "float16";
    case ONNX_TENSOR_ELEMENT_DATA_TYPE_DOUBLE: return "float64";
    case ONNX_TENSOR_ELEMENT_DATA_TYPE_BFLOAT16: return "bfloat16";
    default: return "number " + std::to_string(static_cast<int>(type));
  }
}

}  // namespace

/// Sets up ONNX Runtime's API before any Ort:: member exists: even an empty Ort::Session or MemoryInfo calls
/// into the API when destroyed, so an Encoder whose constructor throws before ort_env() (a bad option)
/// crashed the process if it was the first.
struct OrtApiReady {
  OrtApiReady() { detail::ort_env(); }
};

struct Encoder::Impl {
  OrtApiReady api;  // first: constructed before, destroyed after the Ort:: members
  std::string path;
  Ort::Session session{nullptr};
  Ort::MemoryInfo memory{nullptr};
  // Per slot, the tensors' buffers in the order the graph is called with. Inputs: the three images (by
  // role), then with session normalization each role's running mean and square of its transformed image
  // (kMean + 2 role, kSquare + 2 role) and the number of earlier frames (kFrames), then with a session
  // reference each referenced role's reference (reference_input[role]) and its weight (kFrames + 1 +
  // referenced roles). Outputs: mu_y, log sigma_y, then with session normalization each role's transformed
  // image (kTransformed + role).
  std::vector<std::vector<std::vector<float>>> inputs;
  std::vector<std::vector<std::vector<float>>> outputs;
  std::vector<std::string> input_names;
  std::vector<const char*> input_name_ptrs;
  std::vector<std::string> output_names;
  std::vector<const char*> output_name_ptrs;
  std::vector<std::vector<Ort::Value>> input_values;  // per slot
  std::vector<std::vector<Ort::Value>> output_values;  // per slot
  int y_dim = 0;
  std::string provider = "cpu";
  std::string fallback_reason;
  // The session's statistics: running means of each role's transformed image and of its square over
  // `frames` frames, in double (a float mean of h² drifts over hours of frames).
  bool session_normalized = false;
  int horizon = 0;
  std::int64_t frames = 0;
  std::array<std::vector<double>, 3> mean, square;
  // The session reference: per referenced role the mean transformed image of the current neutral hold's
  // `held` frames; `hold` what set_neutral_hold() last said, `holding` whether the last run was in a hold.
  std::array<std::size_t, 3> reference_input{};  // 0: the role is not referenced
  std::size_t reference_weight_input = 0;        // 0: no session reference
  std::array<std::vector<double>, 3> reference;
  std::int64_t held = 0;
  bool hold = false, holding = false;
  // The reference changes only during a hold: each slot's inputs are rewritten only when it has changed
  // since that slot was last fed (`reference_version` counts the changes; per slot, the one it holds).
  std::uint64_t reference_version = 0;
  std::vector<std::uint64_t> reference_fed;

  static constexpr std::size_t kMean = 3, kSquare = 4, kFrames = 9, kTransformed = 2;

  [[noreturn]] void fail(const std::string& message) const { throw Error(path + ": " + message); }

  /// Writes the session's statistics into a slot's inputs, as the graph takes them.
  void feed_session(std::size_t slot) {
    std::vector<std::vector<float>>& in = inputs[slot];
    for (std::size_t r = 0; r < kHeadsetRoles.size(); ++r) {
      std::copy(mean[r].begin(), mean[r].end(), in[kMean + 2 * r].begin());
      std::copy(square[r].begin(), square[r].end(), in[kSquare + 2 * r].begin());
    }
    in[kFrames][0] = static_cast<float>(weight_of_past());
    if (reference_weight_input == 0) return;
    if (reference_fed[slot] != reference_version) {
      for (std::size_t r = 0; r < kHeadsetRoles.size(); ++r) {
        if (reference_input[r] != 0) std::copy(reference[r].begin(), reference[r].end(), in[reference_input[r]].begin());
      }
      reference_fed[slot] = reference_version;
    }
    in[reference_weight_input][0] = held > 0 ? 1.0f : 0.0f;
  }

  /// n of the graph's m = (n·mean + h) / (n + 1): the earlier frames, or the horizon once it is reached.
  std::int64_t weight_of_past() const { return horizon > 0 ? std::min<std::int64_t>(frames, horizon) : frames; }

  /// Adds the frame just run on `slot` (its transformed images) to the statistics, with the weight the
  /// graph gave it, so that they stay what the graph standardized the frame with.
  void add_to_session(std::size_t slot) {
    const auto n = static_cast<double>(weight_of_past());
    for (std::size_t r = 0; r < kHeadsetRoles.size(); ++r) {
      const std::vector<float>& h = outputs[slot][kTransformed + r];
      for (std::size_t p = 0; p < h.size(); ++p) {
        const double v = h[p];
        mean[r][p] = (n * mean[r][p] + v) / (n + 1.0);
        square[r][p] = (n * square[r][p] + v * v) / (n + 1.0);
      }
    }
    ++frames;
    if (reference_weight_input != 0 && hold) {
      if (!holding) held = 0;  // a hold that starts anew replaces the reference
      const auto k = static_cast<double>(held);
      for (std::size_t r = 0; r < kHeadsetRoles.size(); ++r) {
        if (reference_input[r] == 0) continue;
        const std::vector<float>& h = outputs[slot][kTransformed + r];
        for (std::size_t p = 0; p < h.size(); ++p) reference[r][p] = (k * reference[r][p] + h[p]) / (k + 1.0);
      }
      ++held;
      ++reference_version;
    }
    holding = hold;
  }
};

Encoder::Encoder(const ModelPackage& package, const EncoderOptions& options) : impl_(std::make_unique<Impl>()) {
  Impl& d = *impl_;
  const ModelManifest& m = package.manifest();
  d.path = package.encoder_path(options.int8).string();
  d.y_dim = m.y_dim;
  d.session_normalized = m.session.has_value();
  if (options.session_horizon < 0) throw Error("EncoderOptions: session_horizon must be 0 (all frames) or positive");
  d.horizon = options.session_horizon;
  try {
    Ort::Env& env = detail::ort_env();
    d.memory = Ort::MemoryInfo::CreateCpu(OrtArenaAllocator, OrtMemTypeDefault);
    Ort::SessionOptions so;
    auto configure = [&options](Ort::SessionOptions& o) {
      if (options.intra_op_threads > 0) o.SetIntraOpNumThreads(options.intra_op_threads);
      o.SetInterOpNumThreads(1);
      o.SetGraphOptimizationLevel(GraphOptimizationLevel::ORT_ENABLE_ALL);
      if (!options.spin) o.AddConfigEntry("session.intra_op.allow_spinning", "0");
    };
    configure(so);
    if (ort_provider_name(options.provider) == nullptr) {
      throw Error("unknown execution provider '" + options.provider + "' (expected cpu, cuda, tensorrt, openvino or xnnpack)");
    }
    if (options.provider != "cpu") {
      d.fallback_reason = append_provider(so, options.provider);
      if (d.fallback_reason.empty()) {
        d.provider = options.provider;
      } else {
        std::fprintf(stderr, "hmdtrack: execution provider %s unavailable, using cpu: %s\n", options.provider.c_str(),
                     d.fallback_reason.c_str());
        so = Ort::SessionOptions();
        configure(so);
      }
    }
    d.session = Ort::Session(env, d.path.c_str(), so);

    // What the graph must take, in call order, with each tensor's shape (a batch axis of -1 may also be 1).
    struct Tensor {
      std::string name;
      std::vector<int64_t> shape;
    };
    std::vector<Tensor> want_in, want_out;
    for (const ModelInput& in : m.inputs) want_in.push_back({in.name, {-1, 1, in.height, in.width}});
    want_out.push_back({m.mu_output, {-1, m.y_dim}});
    want_out.push_back({m.log_sigma_output, {-1, m.y_dim}});
    if (m.session) {
      for (const ModelInput& in : m.inputs) {
        const auto r = static_cast<std::size_t>(in.role);
        want_in.push_back({m.session->mean[r], {1, 1, in.height, in.width}});
        want_in.push_back({m.session->square[r], {1, 1, in.height, in.width}});
      }
      want_in.push_back({m.session->frames, {1}});
      if (m.session->referenced()) {
        for (const ModelInput& in : m.inputs) {
          const auto r = static_cast<std::size_t>(in.role);
          if (m.session->reference[r].empty()) continue;
          d.reference_input[r] = want_in.size();
          want_in.push_back({m.session->reference[r], {1, 1, in.height, in.width}});
        }
        d.reference_weight_input = want_in.size();
        want_in.push_back({m.session->reference_weight, {1}});
      }
      for (const ModelInput& in : m.inputs) {
        want_out.push_back({m.session->transformed[static_cast<std::size_t>(in.role)], {-1, 1, in.height, in.width}});
      }
    }
    const char* listed = m.session ? "manifest.json's 'inputs' and 'session'" : "manifest.json's 'inputs'";

    // The graph must take exactly those inputs and give those outputs, float32, each of its shape: a
    // batch axis of -1 may also be 1, and an output's graph may leave any axis unknown (-1).
    auto check = [&d](const char* what, const std::string& name, const Ort::TypeInfo& info, std::vector<int64_t> want,
                      bool unknown_ok) {
      if (info.GetONNXType() != ONNX_TYPE_TENSOR) d.fail(std::string(what) + " '" + name + "' is not a tensor");
      const auto tensor = info.GetTensorTypeAndShapeInfo();
      if (tensor.GetElementType() != ONNX_TENSOR_ELEMENT_DATA_TYPE_FLOAT) {
        d.fail(std::string(what) + " '" + name + "' has element type " + element_type_name(tensor.GetElementType()) +
               ", expected float32");
      }
      const std::vector<int64_t> shape = tensor.GetShape();
      bool ok = shape.size() == want.size();
      for (std::size_t k = 0; ok && k < shape.size(); ++k) {
        ok = shape[k] == want[k] || (shape[k] < 0 && (unknown_ok || k == 0)) ||
             (k == 0 && shape[0] == 1 && want[0] <= 1);
      }
      if (!ok) {
        if (!want.empty() && want[0] < 0) want[0] = 1;
        d.fail(std::string(what) + " '" + name + "' has shape " + shape_string(shape) + ", manifest.json says " +
               shape_string(want));
      }
    };
    Ort::AllocatorWithDefaultOptions allocator;
    std::vector<std::string> graph_inputs;
    for (std::size_t i = 0; i < d.session.GetInputCount(); ++i) graph_inputs.emplace_back(d.session.GetInputNameAllocated(i, allocator).get());
    auto wanted = [&want_in](const std::string& name) {
      return std::find_if(want_in.begin(), want_in.end(), [&](const Tensor& t) { return t.name == name; });
    };
    if (graph_inputs.size() != want_in.size()) {
      std::string unlisted, missing;  // the graph's inputs the manifest does not name; those it names the graph lacks
      for (const std::string& g : graph_inputs) {
        if (wanted(g) == want_in.end()) unlisted += (unlisted.empty() ? "" : ", ") + g;
      }
      for (const Tensor& t : want_in) {
        if (std::find(graph_inputs.begin(), graph_inputs.end(), t.name) == graph_inputs.end()) missing += (missing.empty() ? "" : ", ") + t.name;
      }
      d.fail("the encoder has " + std::to_string(graph_inputs.size()) + " inputs, " + listed + " list " + std::to_string(want_in.size()) +
             (unlisted.empty() ? "" : "; not in the manifest: " + unlisted) + (missing.empty() ? "" : "; not in the graph: " + missing));
    }
    for (std::size_t i = 0; i < graph_inputs.size(); ++i) {
      const auto it = wanted(graph_inputs[i]);
      if (it == want_in.end()) d.fail("graph input '" + graph_inputs[i] + "' is not in " + listed);
      check("graph input", graph_inputs[i], d.session.GetInputTypeInfo(i), it->shape, false);
    }
    std::vector<std::string> outputs;
    for (std::size_t i = 0; i < d.session.GetOutputCount(); ++i) outputs.emplace_back(d.session.GetOutputNameAllocated(i, allocator).get());
    for (const Tensor& want : want_out) {
      auto it = std::find(outputs.begin(), outputs.end(), want.name);
      if (it == outputs.end()) {
        d.fail("the encoder has no output '" + want.name + "' (" + (m.session ? "manifest.json encoder.outputs or session" : "manifest.json encoder.outputs") + ")");
      }
      check("graph output", want.name, d.session.GetOutputTypeInfo(static_cast<std::size_t>(it - outputs.begin())),
            want.shape, true);
    }

    if (options.slots < 1) throw Error("EncoderOptions: slots must be at least 1");
    const auto slots = static_cast<std::size_t>(options.slots);
    d.inputs.resize(slots);
    d.reference_fed.assign(slots, 0);  // version 0: the zero reference the buffers start with
    d.input_values.resize(slots);
    d.outputs.resize(slots);
    d.output_values.resize(slots);
    for (const Tensor& t : want_in) d.input_names.push_back(t.name);
    for (const Tensor& t : want_out) d.output_names.push_back(t.name);
    auto bind = [&d](std::vector<std::vector<float>>& buffers, std::vector<Ort::Value>& values, std::vector<int64_t> shape) {
      if (shape[0] < 0) shape[0] = 1;
      std::size_t size = 1;
      for (int64_t k : shape) size *= static_cast<std::size_t>(k);
      buffers.emplace_back(size, 0.0f);
      values.push_back(Ort::Value::CreateTensor<float>(d.memory, buffers.back().data(), size, shape.data(), shape.size()));
    };
    for (std::size_t slot = 0; slot < slots; ++slot) {
      // Reserved first: the tensors point into the buffers, which must not move.
      d.inputs[slot].reserve(want_in.size());
      d.outputs[slot].reserve(want_out.size());
      for (const Tensor& t : want_in) bind(d.inputs[slot], d.input_values[slot], t.shape);
      for (const Tensor& t : want_out) bind(d.outputs[slot], d.output_values[slot], t.shape);
    }
    if (m.session) {
      for (const ModelInput& in : m.inputs) {
        const auto r = static_cast<std::size_t>(in.role);
        d.mean[r].assign(static_cast<std::size_t>(in.width) * static_cast<std::size_t>(in.height), 0.0);
        d.square[r] = d.mean[r];
        if (d.reference_input[r] != 0) d.reference[r] = d.mean[r];
      }
    }
    for (const std::string& n : d.input_names) d.input_name_ptrs.push_back(n.c_str());
    for (const std::string& n : d.output_names) d.output_name_ptrs.push_back(n.c_str());
  } catch (const Ort::Exception& e) {
    d.fail(std::string("ONNX Runtime: ") + e.what());
  }
}

Encoder::~Encoder() = default;

namespace {

/// The index of a headset role's image among the encoder's inputs (the rig camera is none of them).
std::size_t image_index(CameraRole role) {
  const auto i = static_cast<std::size_t>(role);
  if (i >= kHeadsetRoles.size()) throw Error("Encoder: the encoder takes no '" + std::string(to_string(role)) + "' image");
  return i;
}

}  // namespace

float* Encoder::input(CameraRole role, int slot) { return impl_->inputs.at(static_cast<std::size_t>(slot))[image_index(role)].data(); }
std::size_t Encoder::input_size(CameraRole role) const { return impl_->inputs[0][image_index(role)].size(); }
int Encoder::slots() const { return static_cast<int>(impl_->inputs.size()); }

void Encoder::run(int slot) {
  Impl& d = *impl_;
  const auto s = static_cast<std::size_t>(slot);
  const std::vector<Ort::Value>& inputs = d.input_values.at(s);
  std::vector<Ort::Value>& outputs = d.output_values[s];
  if (d.session_normalized) d.feed_session(s);
  try {
    // Outputs are bound to the slot's buffers; ONNX Runtime writes them in place.
    d.session.Run(Ort::RunOptions{nullptr}, d.input_name_ptrs.data(), inputs.data(), inputs.size(),
                  d.output_name_ptrs.data(), outputs.data(), outputs.size());
  } catch (const Ort::Exception& e) {
    d.fail(std::string("ONNX Runtime run failed: ") + e.what());
  }
  if (d.session_normalized) d.add_to_session(s);
}

const float* Encoder::mu(int slot) const { return impl_->outputs.at(static_cast<std::size_t>(slot))[0].data(); }
const float* Encoder::log_sigma(int slot) const { return impl_->outputs.at(static_cast<std::size_t>(slot))[1].data(); }
int Encoder::y_dim() const { return impl_->y_dim; }
bool Encoder::session_normalized() const { return impl_->session_normalized; }
std::int64_t Encoder::session_frames() const { return impl_->frames; }

void Encoder::reset_session() {
  Impl& d = *impl_;
  d.frames = 0;
  for (std::size_t r = 0; r < kHeadsetRoles.size(); ++r) {
    std::fill(d.mean[r].begin(), d.mean[r].end(), 0.0);
    std::fill(d.square[r].begin(), d.square[r].end(), 0.0);
    std::fill(d.reference[r].begin(), d.reference[r].end(), 0.0);
  }
  d.held = 0;
  d.holding = false;
  ++d.reference_version;
}

bool Encoder::session_referenced() const { return impl_->reference_weight_input != 0; }
void Encoder::set_neutral_hold(bool holding) { impl_->hold = holding; }
bool Encoder::neutral_hold() const { return impl_->hold; }
std::int64_t Encoder::reference_frames() const { return impl_->held; }

Regressor::Regressor(std::vector<float> A, std::vector<float> b, int y_dim) : A_(std::move(A)), b_(std::move(b)), y_dim_(y_dim) {
  if (y_dim < 1 || A_.size() != b_.size() * static_cast<std::size_t>(y_dim)) {
    throw Error("Regressor: A must be [z, y] = [" + std::to_string(b_.size()) + ", " + std::to_string(y_dim) + "], got " +
                std::to_string(A_.size()) + " values");
  }
}

Regressor::Regressor(const ModelPackage& package) : Regressor(package.A(), package.b(), package.manifest().y_dim) {}

namespace {

// z = A y + b for a row-major A [rows, cols]. Sixteen float partial sums per row: independent
// additions the compiler turns into vector FMAs (two AVX2 registers, four SSE ones), where one double
// chain took 26 µs for 256 × 256 in the live pipeline (18 % of the default encoder's run). Each partial
// sum adds cols/16 terms, so the rounding error stays ~1e-7 relative: far below the float encoder's.
// On x86-64 an AVX2+FMA clone is chosen at load time by the CPU the library runs on (not under the
// sanitizers: the clone's resolver runs before their runtime is up and crashes the process).
#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__) && !defined(__SANITIZE_THREAD__) && \
    !defined(__SANITIZE_ADDRESS__)
__attribute__((target_clones("arch=x86-64-v3", "default")))
#endif
void affine(const float* A, const float* y, const float* b, float* z, std::size_t rows, std::size_t cols) {
  constexpr std::size_t kLanes = 16;
  const std::size_t body = cols - cols % kLanes;
  for (std::size_t i = 0; i < rows; ++i) {
    const float* row = A + i * cols;
    float acc[kLanes] = {};
    for (std::size_t j = 0; j < body; j += kLanes) {
      for (std::size_t k = 0; k < kLanes; ++k) acc[k] += row[j + k] * y[j + k];
    }
    for (std::size_t j = body; j < cols; ++j) acc[j - body] += row[j] * y[j];
    for (std::size_t width = kLanes / 2; width > 0; width /= 2) {  // pairwise: the lanes fold in halves
      for (std::size_t k = 0; k < width; ++k) acc[k] += acc[k + width];
    }
    z[i] = b[i] + acc[0];
  }
}

}  // namespace

void Regressor::apply(const float* y, float* z) const {
  affine(A_.data(), y, b_.data(), z, b_.size(), static_cast<std::size_t>(y_dim_));  // eq. 9's A_{y→z}
}

float posterior_confidence(const float* log_sigma, int n) {
  float var = 0;  // Σ σ², σ² = exp(2 log σ), in float: a mean of 256 needs no more
  for (int i = 0; i < n; ++i) var += std::exp(2.0f * log_sigma[i]);
  return std::exp(-var / static_cast<float>(std::max(n, 1)));
}

const std::string& Encoder::provider() const { return impl_->provider; }
const std::string& Encoder::fallback_reason() const { return impl_->fallback_reason; }

}  // namespace hmdtrack
