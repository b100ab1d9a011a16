#include "model/device.h"

#include <gtest/gtest.h>
#include <torch/cuda.h>

#include <string>

#include "testing/errors.h"
#include "util/error.h"

namespace episodic {
namespace {

std::string error_of(const std::string& name) {
  return testing::error_of([&] { parse_device(name); });
}

TEST(Device, CpuAndCudaNamesAreAccepted) {
  EXPECT_EQ(parse_device("cpu"), c10::Device(c10::kCPU));
  for (const char* name : {"cpu", "cuda", "cuda:0", "cuda:12"})
    EXPECT_NO_THROW(check_device_name(name)) << name;
}

TEST(Device, BadNameGivesAClearError) {
  for (const char* name : {"tpu", "gpu", "CUDA", "cuda:", "cuda:x", "cuda:-1", "cuda:1:2", "cpu:0", ""}) {
    EXPECT_THROW(check_device_name(name), Error) << name;
    const std::string what = error_of(name);
    EXPECT_NE(what.find(std::string("--device '") + name + "'"), std::string::npos) << what;
    EXPECT_NE(what.find("expected cpu, cuda or cuda:N"), std::string::npos) << what;
  }
}

TEST(Device, CudaNeedsADevice) {
  if (torch::cuda::is_available()) {
    EXPECT_TRUE(parse_device("cuda").is_cuda());
    EXPECT_EQ(parse_device("cuda:0").index(), 0);
    const std::string beyond = "cuda:" + std::to_string(torch::cuda::device_count());
    EXPECT_NE(error_of(beyond).find("CUDA device(s)"), std::string::npos) << error_of(beyond);
  } else {
    EXPECT_NE(error_of("cuda").find("no usable CUDA device"), std::string::npos) << error_of("cuda");
    EXPECT_NE(error_of("cuda:1").find("--device cuda:1"), std::string::npos) << error_of("cuda:1");
  }
}

}  // namespace
}  // namespace episodic
