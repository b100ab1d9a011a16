#include "model/device.h"

#include <torch/cuda.h>

#include <cctype>

#include "util/error.h"

namespace episodic {

void check_device_name(const std::string& name) {
  bool ok = name == "cpu" || name == "cuda";
  if (!ok && name.rfind("cuda:", 0) == 0 && name.size() > 5 && name.size() <= 8) {
    ok = true;
    for (size_t i = 5; i < name.size(); ++i) ok = ok && std::isdigit(static_cast<unsigned char>(name[i]));
  }
  if (!ok) throw Error("--device '" + name + "': expected cpu, cuda or cuda:N");
}

c10::Device parse_device(const std::string& name) {
  check_device_name(name);
  if (name == "cpu") return c10::Device(c10::kCPU);
  if (!torch::cuda::is_available())
    throw Error("--device " + name +
                ": this libtorch or machine has no usable CUDA device (use --device cpu)");
  c10::Device d(name);
  const auto count = static_cast<int64_t>(torch::cuda::device_count());
  if (d.has_index() && d.index() >= count)
    throw Error("--device " + name + ": this machine has " + std::to_string(count) +
                " CUDA device(s), cuda:0 to cuda:" + std::to_string(count - 1));
  return d;
}

}  // namespace episodic
