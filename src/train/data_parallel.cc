#include "train/data_parallel.h"

#include <torch/csrc/distributed/c10d/ProcessGroup.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#if defined(EPISODIC_HAVE_NCCL)
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <torch/version.h>

#include <chrono>

#include "util/error.h"

namespace episodic {

// libtorch 2.x made the concrete groups c10d::Backend subclasses; 1.x has
// them derive from c10d::ProcessGroup. Both offer the collectives used here.
#if TORCH_VERSION_MAJOR >= 2
using CollectiveBase = c10d::Backend;
#else
using CollectiveBase = c10d::ProcessGroup;
#endif

struct DataParallel::Impl {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<CollectiveBase> pg;
  torch::Device device{torch::kCPU};
  bool nccl = false;
  /// The tensor itself when the backend can reduce it where it lives, else a
  /// contiguous copy on the host (Gloo) or on the GPU (NCCL).
  torch::Tensor staged(const torch::Tensor& t) const {
    if (nccl && !t.is_cuda()) return t.to(device);
    if (!nccl && t.is_cuda()) return t.to(torch::kCPU);
    return t.is_contiguous() ? t : t.contiguous();
  }
};

bool DataParallel::nccl_available() {
#if defined(EPISODIC_HAVE_NCCL)
  return true;
#else
  return false;
#endif
}

DataParallel::DataParallel(const DistributedOptions& opt, const torch::Device& device)
    : rank_(opt.rank), world_size_(opt.world_size) {
  EPISODIC_CHECK(opt.world_size >= 1 && opt.rank >= 0 && opt.rank < opt.world_size,
                 "rank " << opt.rank << " of world size " << opt.world_size);
  if (world_size_ == 1) return;
  impl_ = std::make_unique<Impl>();
  impl_->device = device;
  std::string backend = opt.backend;
  if (backend == "auto") backend = device.is_cuda() && nccl_available() ? "nccl" : "gloo";
  if (backend == "nccl" && !nccl_available())
    throw Error("backend 'nccl' asked for, but this build of episodic has no NCCL "
                "(libtorch without CUDA/NCCL); use --backend gloo");
  if (backend == "nccl" && !device.is_cuda())
    throw Error("backend 'nccl' needs --device cuda");
  backend_ = backend;
  impl_->nccl = backend == "nccl";

  const auto timeout = std::chrono::milliseconds(static_cast<int64_t>(opt.timeout_s * 1000));
  const std::string where = opt.master_addr + ":" + std::to_string(opt.master_port);
  try {
    c10d::TCPStoreOptions so;
    so.port = static_cast<uint16_t>(opt.master_port);
    so.isServer = rank_ == 0;
    so.numWorkers = static_cast<size_t>(world_size_);
    so.waitWorkers = true;
    so.timeout = timeout;
    impl_->store = c10::make_intrusive<c10d::TCPStore>(opt.master_addr, so);
    if (backend == "gloo") {
      auto go = c10d::ProcessGroupGloo::Options::create(timeout);
      // Each rank connects to the others over the interface that reaches the
      // master address (loopback for 127.0.0.1).
      go->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname(
          opt.master_addr == "localhost" ? std::string("127.0.0.1") : opt.master_addr));
      impl_->pg = c10::make_intrusive<c10d::ProcessGroupGloo>(impl_->store, rank_,
                                                              world_size_, go);
    }
#if defined(EPISODIC_HAVE_NCCL)
    if (backend == "nccl") {
      auto no = c10d::ProcessGroupNCCL::Options::create();
      no->timeout = timeout;
      impl_->pg = c10::make_intrusive<c10d::ProcessGroupNCCL>(impl_->store, rank_,
                                                              world_size_, no);
    }
#endif
  } catch (const c10::Error& e) {
    throw Error("rendezvous of rank " + std::to_string(rank_) + " of " +
                std::to_string(world_size_) + " at " + where + " failed: " +
                e.what_without_backtrace());
  } catch (const std::exception& e) {
    throw Error("rendezvous of rank " + std::to_string(rank_) + " of " +
                std::to_string(world_size_) + " at " + where + " failed: " + e.what());
  }
  EPISODIC_CHECK(impl_->pg, "no process group for backend " << backend);
  barrier();
}

DataParallel::~DataParallel() = default;

void DataParallel::broadcast_parameters(torch::nn::Module& module) {
  if (!impl_) return;
  torch::NoGradGuard no_grad;
  auto send = [&](torch::Tensor t) {
    torch::Tensor buf = impl_->staged(t);
    std::vector<at::Tensor> v{buf};
    impl_->pg->broadcast(v)->wait();
    if (!buf.is_same(t)) t.copy_(buf);
  };
  for (auto& p : module.parameters()) send(p.data());
  for (auto& b : module.buffers()) send(b);
}

void DataParallel::average_gradients(torch::nn::Module& module) {
  if (!impl_) return;
  torch::NoGradGuard no_grad;
  auto params = module.parameters();
  std::vector<torch::Tensor> flat;
  flat.reserve(params.size());
  for (auto& p : params)
    flat.push_back(p.grad().defined() ? p.grad().reshape(-1) : torch::zeros({p.numel()}, p.options()));
  torch::Tensor all = torch::cat(flat);
  all_reduce_sum(all);
  all.div_(static_cast<double>(world_size_));
  int64_t offset = 0;
  for (auto& p : params) {
    const int64_t n = p.numel();
    torch::Tensor part = all.narrow(0, offset, n).view(p.sizes());
    if (p.grad().defined())
      p.mutable_grad().copy_(part);
    else
      p.mutable_grad() = part.clone();
    offset += n;
  }
}

void DataParallel::all_reduce_sum(torch::Tensor& t) {
  if (!impl_) return;
  torch::Tensor buf = impl_->staged(t);
  std::vector<at::Tensor> v{buf};
  impl_->pg->allreduce(v)->wait();
  if (!buf.is_same(t)) t.copy_(buf);
}

bool DataParallel::any(bool flag) {
  if (!impl_) return flag;
  torch::Tensor t = torch::full({1}, flag ? 1.0f : 0.0f);
  all_reduce_sum(t);
  return t.item<float>() > 0.5f;
}

void DataParallel::barrier() {
  if (!impl_) return;
  impl_->pg->barrier()->wait();
}

}  // namespace episodic
