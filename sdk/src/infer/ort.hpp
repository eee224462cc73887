// SPDX-License-Identifier: Apache-2.0
// ONNX Runtime's C++ wrappers with the API table checked before first use (ORT_API_MANUAL_INIT):
// a library older than the headers then gives a clear error instead of a null table.
#pragma once

#define ORT_API_MANUAL_INIT
#include <onnxruntime_cxx_api.h>
#undef ORT_API_MANUAL_INIT

namespace hmdtrack::detail {

/// The process-wide ONNX Runtime environment; initializes the API table on first call.
Ort::Env& ort_env();

}  // namespace hmdtrack::detail
