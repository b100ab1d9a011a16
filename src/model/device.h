// episodic/model/device.h — the one reading of a `--device` name.
//
// Usage:
//   torch::Device d = episodic::parse_device("cuda:1");   // or "cpu", "cuda"
//   model->to(d);
//   episodic::check_device_name(opt.device);              // syntax only, no CUDA needed
//
// Every command that takes --device (train, eval, and anything later) reads it
// here, so they accept the same names and fail with the same message.
// Thread-safe (pure functions; CUDA is only queried).
#pragma once

#include <c10/core/Device.h>

#include <string>

namespace episodic {

/// Throws episodic::Error "--device 'NAME': expected cpu, cuda or cuda:N"
/// unless `name` is exactly "cpu", "cuda" or "cuda:N" (N a decimal index).
/// Needs no GPU: option validation calls it before anything runs.
void check_device_name(const std::string& name);

/// "cpu", "cuda" (the current CUDA device) or "cuda:N" → the device
/// (c10::Device is torch::Device). Throws episodic::Error naming the flag and
/// the value for a name check_device_name rejects, when this libtorch or
/// machine has no usable CUDA device, and when N is not below the number of
/// CUDA devices.
c10::Device parse_device(const std::string& name);

}  // namespace episodic
