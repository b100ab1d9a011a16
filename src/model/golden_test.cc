// Golden tests against the Python PyTorch reference (tests/reference/): the
// C++ test writes fixed weights and a fixed clip, the reference computes the
// forward pass, the loss and the gradients, the C++ side compares. Also checks
// that Python reads a checkpoint with torch.jit.load.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>

#include "model/checkpoint.h"
#include "model/composite_loss.h"
#include "model/composite_model.h"
#include "util/error.h"
#include "util/file_util.h"
#include "testing/python.h"
#include "testing/temp_dir.h"

namespace episodic {
namespace {

namespace fs = std::filesystem;
using TensorMap = std::map<std::string, torch::Tensor>;

fs::path reference_dir() { return fs::path(EPISODIC_SOURCE_DIR) / "tests" / "reference"; }

// EPT1 tensor files (format in tests/reference/reference_model.py).
void write_tensors(const fs::path& path, const TensorMap& tensors) {
  std::ofstream f(path, std::ios::binary);
  auto u32 = [&](uint32_t v) { f.write(reinterpret_cast<const char*>(&v), 4); };
  f.write("EPT1", 4);
  u32(static_cast<uint32_t>(tensors.size()));
  for (const auto& [name, t0] : tensors) {
    torch::Tensor t = t0.detach().to(torch::kCPU, torch::kFloat).contiguous();
    u32(static_cast<uint32_t>(name.size()));
    f.write(name.data(), static_cast<std::streamsize>(name.size()));
    u32(static_cast<uint32_t>(t.dim()));
    for (int64_t d : t.sizes()) f.write(reinterpret_cast<const char*>(&d), 8);
    f.write(reinterpret_cast<const char*>(t.data_ptr<float>()), static_cast<std::streamsize>(t.numel() * 4));
  }
  EPISODIC_CHECK(f.good(), "cannot write " << path);
}

TensorMap read_tensors(const fs::path& path) {
  const std::string data = read_file(path);
  size_t pos = 0;
  auto take = [&](void* dst, size_t n) {
    EPISODIC_CHECK(pos + n <= data.size(), path << " is truncated");
    std::memcpy(dst, data.data() + pos, n);
    pos += n;
  };
  char magic[4];
  take(magic, 4);
  EPISODIC_CHECK(std::string(magic, 4) == "EPT1", path << " is not an EPT1 file");
  uint32_t count;
  take(&count, 4);
  TensorMap out;
  for (uint32_t i = 0; i < count; ++i) {
    uint32_t n, ndim;
    take(&n, 4);
    std::string name(n, '\0');
    take(name.data(), n);
    take(&ndim, 4);
    std::vector<int64_t> dims(ndim);
    for (auto& d : dims) take(&d, 8);
    torch::Tensor t = torch::empty(dims, torch::kFloat);
    take(t.data_ptr<float>(), static_cast<size_t>(t.numel()) * 4);
    out[name] = t;
  }
  return out;
}

double max_rel(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).abs().max().item<double>() / std::max(1e-30, b.abs().max().item<double>());
}

class Golden : public ::testing::TestWithParam<std::string> {};

TEST_P(Golden, ForwardLossAndGradientsMatchPythonReference) {
  auto py = episodic::testing::find_python({"torch"});
  ASSERT_TRUE(py)
      << "no Python with torch (tried /usr/bin/python3, python3); scripts/setup.sh installs python3-torch";
  const std::string name = GetParam();
  const fs::path dir = episodic::testing::temp_dir("golden_" + name);
  ModelOptions o = preset(name);
  torch::manual_seed(11);
  CompositeModel m(o);
  {
    // Non-trivial layer-norm parameters and biases, so their paths are tested too.
    torch::NoGradGuard ng;
    for (auto& p : m->named_parameters()) {
      if (p.key().find("norm") != std::string::npos || p.key().find("bias") != std::string::npos)
        p.value().add_(torch::randn_like(p.value()) * 0.1);
    }
  }
  torch::Tensor clip = torch::rand(
      {2, o.frames_in() + o.frames_out(), o.channels(), o.image_size(), o.image_size()});
  TensorMap in;
  for (const auto& p : m->named_parameters()) in[p.key()] = p.value();
  in["clip"] = clip;
  write_tensors(dir / "in.ept", in);
  write_file_atomic(dir / "options.json", options_to_json(o));
  const std::string cmd = *py + " " + (reference_dir() / "golden.py").string() + " " +
                          (dir / "options.json").string() + " " + (dir / "in.ept").string() + " " +
                          (dir / "out.ept").string();
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  TensorMap ref = read_tensors(dir / "out.ept");

  torch::Tensor tin = clip.narrow(1, 0, o.frames_in());
  torch::Tensor tfut = clip.narrow(1, o.frames_in(), o.frames_out());
  for (bool fused : {true, false}) {
    SCOPED_TRACE(fused ? "fused kernels" : "plain ops");
    m->set_kernels(fused ? KernelOptions() : KernelOptions::plain());
    m->eval();
    m->zero_grad();
    ModelOutput out = m->forward(tin);
    LossParts loss = composite_loss(out, tin, tfut, {});
    loss.total.backward();
    EXPECT_LT(max_rel(out.latent, ref.at("latent")), 1e-4);
    EXPECT_LT(max_rel(out.recon, ref.at("recon")), 1e-4);
    EXPECT_LT(max_rel(out.pred, ref.at("pred")), 1e-4);
    EXPECT_LT(max_rel(loss.total.reshape({1}), ref.at("loss_total")), 1e-4);
    EXPECT_LT(max_rel(loss.recon.reshape({1}), ref.at("loss_recon")), 1e-4);
    EXPECT_LT(max_rel(loss.pred.reshape({1}), ref.at("loss_pred")), 1e-4);
    int compared = 0;
    for (const auto& p : m->named_parameters()) {
      auto it = ref.find("grad." + p.key());
      ASSERT_NE(it, ref.end()) << "reference has no gradient for " << p.key();
      EXPECT_LT(max_rel(p.value().grad(), it->second), 1e-3) << p.key();
      ++compared;
    }
    EXPECT_EQ(compared, static_cast<int>(m->parameters().size()));
  }
  fs::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(Presets, Golden, ::testing::Values("tiny", "small-32"));

TEST(CheckpointFromPython, TorchJitLoadReadsTheArchive) {
  auto py = episodic::testing::find_python({"torch"});
  ASSERT_TRUE(py)
      << "no Python with torch (tried /usr/bin/python3, python3); scripts/setup.sh installs python3-torch";
  const fs::path dir = episodic::testing::temp_dir("pyckpt");
  CompositeModel m(preset("tiny"));
  save_checkpoint(dir / "ckpt.pt", m, nullptr, 42, "{}");
  const std::string cmd = *py + " " + (reference_dir() / "read_checkpoint.py").string() + " " +
                          (dir / "ckpt.pt").string() + " " + (dir / "w.ept").string() + " > " +
                          (dir / "stdout.txt").string();
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  std::ifstream lines(dir / "stdout.txt");
  std::string format, version, step, options;
  std::getline(lines, format);
  std::getline(lines, version);
  std::getline(lines, step);
  std::getline(lines, options);
  EXPECT_EQ(format, "episodic-checkpoint");
  EXPECT_EQ(version, std::to_string(kCheckpointVersion));
  EXPECT_EQ(step, "42");
  EXPECT_EQ(options, options_to_json(m->options()));
  TensorMap w = read_tensors(dir / "w.ept");
  int n = 0;
  for (const auto& p : m->named_parameters()) {
    auto it = w.find(p.key());
    ASSERT_NE(it, w.end()) << p.key();
    EXPECT_TRUE(torch::equal(it->second, p.value().detach())) << p.key();
    ++n;
  }
  EXPECT_EQ(n, static_cast<int>(w.size()));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace episodic
