// SPDX-License-Identifier: Apache-2.0
#include <algorithm>
#include <array>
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

}  // namespace

struct Encoder::Impl {
  std::string path;
  Ort::Session session{nullptr};
  Ort::MemoryInfo memory{nullptr};
  std::vector<std::array<std::vector<float>, 3>> inputs;  // per slot, per role
  std::vector<std::array<std::vector<float>, 2>> outputs;  // per slot: mu_y, log sigma_y
  std::vector<std::string> input_names;  // in role order
  std::vector<const char*> input_name_ptrs;
  std::array<std::string, 2> output_names;
  std::array<const char*, 2> output_name_ptrs{};
  std::vector<std::vector<Ort::Value>> input_values;  // per slot, in input-name order
  std::vector<std::vector<Ort::Value>> output_values;  // per slot: mu_y, log sigma_y
  int y_dim = 0;
  std::string provider = "cpu";
  std::string fallback_reason;

  [[noreturn]] void fail(const std::string& message) const { throw Error(path + ": " + message); }
};

Encoder::Encoder(const ModelPackage& package, const EncoderOptions& options) : impl_(std::make_unique<Impl>()) {
  Impl& d = *impl_;
  const ModelManifest& m = package.manifest();
  d.path = package.encoder_path(options.int8).string();
  d.y_dim = m.y_dim;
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

    // The graph must take exactly the manifest's inputs, each [N, 1, H, W] with N = 1 or dynamic.
    const std::size_t n_inputs = d.session.GetInputCount();
    if (n_inputs != m.inputs.size()) {
      d.fail("the encoder has " + std::to_string(n_inputs) + " inputs, manifest.json lists " + std::to_string(m.inputs.size()));
    }
    Ort::AllocatorWithDefaultOptions allocator;
    for (std::size_t i = 0; i < n_inputs; ++i) {
      const std::string name = d.session.GetInputNameAllocated(i, allocator).get();
      auto it = std::find_if(m.inputs.begin(), m.inputs.end(), [&](const ModelInput& in) { return in.name == name; });
      if (it == m.inputs.end()) d.fail("graph input '" + name + "' is not in manifest.json's 'inputs'");
      const std::vector<int64_t> shape = d.session.GetInputTypeInfo(i).GetTensorTypeAndShapeInfo().GetShape();
      const bool ok = shape.size() == 4 && (shape[0] == 1 || shape[0] < 0) && shape[1] == 1 && shape[2] == it->height && shape[3] == it->width;
      if (!ok) {
        d.fail("graph input '" + name + "' has shape " + shape_string(shape) + ", manifest.json says [1, 1, " + std::to_string(it->height) +
               ", " + std::to_string(it->width) + "]");
      }
    }
    std::vector<std::string> outputs;
    for (std::size_t i = 0; i < d.session.GetOutputCount(); ++i) outputs.emplace_back(d.session.GetOutputNameAllocated(i, allocator).get());
    d.output_names = {m.mu_output, m.log_sigma_output};
    for (const std::string& want : d.output_names) {
      if (std::find(outputs.begin(), outputs.end(), want) == outputs.end()) d.fail("the encoder has no output '" + want + "' (manifest.json encoder.outputs)");
    }

    const std::array<int64_t, 2> out_shape{1, m.y_dim};
    if (options.slots < 1) throw Error("EncoderOptions: slots must be at least 1");
    d.inputs.resize(static_cast<std::size_t>(options.slots));
    d.input_values.resize(d.inputs.size());
    d.outputs.resize(d.inputs.size());
    d.output_values.resize(d.inputs.size());
    for (const ModelInput& in : m.inputs) d.input_names.push_back(in.name);
    for (std::size_t slot = 0; slot < d.inputs.size(); ++slot) {
      for (const ModelInput& in : m.inputs) {
        std::vector<float>& buffer = d.inputs[slot][static_cast<std::size_t>(in.role)];
        buffer.assign(static_cast<std::size_t>(in.width) * static_cast<std::size_t>(in.height), 0.0f);
        const std::array<int64_t, 4> shape{1, 1, in.height, in.width};
        d.input_values[slot].push_back(Ort::Value::CreateTensor<float>(d.memory, buffer.data(), buffer.size(), shape.data(), shape.size()));
      }
      for (std::vector<float>& buffer : d.outputs[slot]) {
        buffer.assign(static_cast<std::size_t>(m.y_dim), 0.0f);
        d.output_values[slot].push_back(Ort::Value::CreateTensor<float>(d.memory, buffer.data(), buffer.size(), out_shape.data(), out_shape.size()));
      }
    }
    for (const std::string& n : d.input_names) d.input_name_ptrs.push_back(n.c_str());
    d.output_name_ptrs = {d.output_names[0].c_str(), d.output_names[1].c_str()};
  } catch (const Ort::Exception& e) {
    d.fail(std::string("ONNX Runtime: ") + e.what());
  }
}

Encoder::~Encoder() = default;

float* Encoder::input(CameraRole role, int slot) {
  return impl_->inputs.at(static_cast<std::size_t>(slot))[static_cast<std::size_t>(role)].data();
}
std::size_t Encoder::input_size(CameraRole role) const { return impl_->inputs[0][static_cast<std::size_t>(role)].size(); }
int Encoder::slots() const { return static_cast<int>(impl_->inputs.size()); }

void Encoder::run(int slot) {
  Impl& d = *impl_;
  const std::vector<Ort::Value>& inputs = d.input_values.at(static_cast<std::size_t>(slot));
  std::vector<Ort::Value>& outputs = d.output_values[static_cast<std::size_t>(slot)];
  try {
    // Outputs are bound to the slot's buffers; ONNX Runtime writes mu_y and log sigma_y in place.
    d.session.Run(Ort::RunOptions{nullptr}, d.input_name_ptrs.data(), inputs.data(), inputs.size(),
                  d.output_name_ptrs.data(), outputs.data(), outputs.size());
  } catch (const Ort::Exception& e) {
    d.fail(std::string("ONNX Runtime run failed: ") + e.what());
  }
}

const float* Encoder::mu(int slot) const { return impl_->outputs.at(static_cast<std::size_t>(slot))[0].data(); }
const float* Encoder::log_sigma(int slot) const { return impl_->outputs.at(static_cast<std::size_t>(slot))[1].data(); }
int Encoder::y_dim() const { return impl_->y_dim; }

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

const std::string& Encoder::provider() const { return impl_->provider; }
const std::string& Encoder::fallback_reason() const { return impl_->fallback_reason; }

}  // namespace hmdtrack
