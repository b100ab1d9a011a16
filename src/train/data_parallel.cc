#include "train/data_parallel.h"

#include <torch/csrc/distributed/c10d/ProcessGroup.hpp>
#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#if defined(EPISODIC_HAVE_NCCL)
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <torch/version.h>

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <cstring>

#include "train/peer_watch.h"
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
  std::unique_ptr<PeerWatch> watch;
  /// Waits for a collective; a failure (a peer died) becomes an Error that
  /// names the rank, or the watch ends the process with a better one.
  void wait(const c10::intrusive_ptr<c10d::Work>& work, const char* op) {
    try {
      work->wait();
    } catch (const c10::Error& e) {
      throw Error(watch->explain_failure(op, e.what_without_backtrace()));
    } catch (const std::exception& e) {
      throw Error(watch->explain_failure(op, e.what()));
    }
  }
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

namespace {
// This machine's address on the route to host:port (a UDP connect sends
// nothing; the kernel only picks the source address).
std::string local_address_towards(const std::string& host, int port) {
  const std::string h = host == "localhost" ? std::string("127.0.0.1") : host;
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_DGRAM;
  addrinfo* res = nullptr;
  if (::getaddrinfo(h.c_str(), std::to_string(port).c_str(), &hints, &res) != 0 || res == nullptr)
    throw Error("cannot resolve the master address '" + host + "'");
  std::string local;
  for (addrinfo* r = res; r != nullptr && local.empty(); r = r->ai_next) {
    const int fd = ::socket(r->ai_family, SOCK_DGRAM, 0);
    if (fd < 0) continue;
    sockaddr_storage me{};
    socklen_t len = sizeof me;
    char buf[INET6_ADDRSTRLEN] = {};
    if (::connect(fd, r->ai_addr, r->ai_addrlen) == 0 &&
        ::getsockname(fd, reinterpret_cast<sockaddr*>(&me), &len) == 0) {
      const void* a = me.ss_family == AF_INET
                          ? static_cast<const void*>(&reinterpret_cast<sockaddr_in*>(&me)->sin_addr)
                          : static_cast<const void*>(&reinterpret_cast<sockaddr_in6*>(&me)->sin6_addr);
      if (::inet_ntop(me.ss_family, a, buf, sizeof buf) != nullptr) local = buf;
    }
    ::close(fd);
  }
  ::freeaddrinfo(res);
  if (local.empty()) throw Error("no route from this machine to the master address '" + host + "'");
  return local;
}
}  // namespace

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
    throw Error(
        "backend 'nccl' asked for, but this build of episodic has no NCCL "
        "(libtorch without CUDA/NCCL); use --backend gloo");
  if (backend == "nccl" && !device.is_cuda()) throw Error("backend 'nccl' needs --device cuda");
  backend_ = backend;
  impl_->nccl = backend == "nccl";

  const auto timeout = std::chrono::milliseconds(static_cast<int64_t>(opt.timeout_s * 1000));
  const std::string where = opt.master_addr + ":" + std::to_string(opt.master_port);
  // Under torchrun's static rendezvous its agent already serves the store at
  // MASTER_ADDR:MASTER_PORT and every rank is a client of it, with the keys
  // of this attempt under a prefix (what PyTorch's env:// init does).
  const char* agent = std::getenv("TORCHELASTIC_USE_AGENT_STORE");
  const bool agent_store = agent != nullptr && std::strcmp(agent, "True") == 0;
  const char* attempt = std::getenv("TORCHELASTIC_RESTART_COUNT");
  const std::string prefix = "/worker/attempt_" + std::string(attempt != nullptr && *attempt ? attempt : "0");
  auto connect = [&](bool server, bool wait_workers) -> c10::intrusive_ptr<c10d::Store> {
    c10d::TCPStoreOptions so;
    so.port = static_cast<uint16_t>(opt.master_port);
    so.isServer = server && !agent_store;
    so.numWorkers = static_cast<size_t>(world_size_);
    so.waitWorkers = wait_workers && !agent_store;
    so.timeout = timeout;
    auto tcp = c10::make_intrusive<c10d::TCPStore>(opt.master_addr, so);
    if (!agent_store) return tcp;
    return c10::make_intrusive<c10d::PrefixStore>(prefix, tcp);
  };
  try {
    impl_->store = connect(rank_ == 0, true);
    if (backend == "gloo") {
      auto go = c10d::ProcessGroupGloo::Options::create(timeout);
      // GLOO_SOCKET_IFNAME names the interface (as in PyTorch); otherwise each
      // rank uses its own address on the route to the master (loopback for
      // 127.0.0.1, the LAN address on another machine).
      const char* ifname = std::getenv("GLOO_SOCKET_IFNAME");
      go->devices.push_back(ifname != nullptr && *ifname
                                ? c10d::ProcessGroupGloo::createDeviceForInterface(ifname)
                                : c10d::ProcessGroupGloo::createDeviceForHostname(
                                      local_address_towards(opt.master_addr, opt.master_port)));
      impl_->pg = c10::make_intrusive<c10d::ProcessGroupGloo>(impl_->store, rank_, world_size_, go);
    }
#if defined(EPISODIC_HAVE_NCCL)
    if (backend == "nccl") {
      auto no = c10d::ProcessGroupNCCL::Options::create();
      no->timeout = timeout;
      impl_->pg = c10::make_intrusive<c10d::ProcessGroupNCCL>(impl_->store, rank_, world_size_, no);
    }
#endif
    EPISODIC_CHECK(impl_->pg, "no process group for backend " << backend);
    // The watch's own connection: Gloo's blocking waits on the first one
    // must not hold up the heartbeat.
    impl_->watch = std::make_unique<PeerWatch>(connect(false, false), rank_, world_size_);
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    const std::string what = dynamic_cast<const c10::Error*>(&e)
                                 ? static_cast<const c10::Error&>(e).what_without_backtrace()
                                 : e.what();
    char limit[32];
    std::snprintf(limit, sizeof limit, "%g", opt.timeout_s);
    throw Error("rendezvous of rank " + std::to_string(rank_) + " of " + std::to_string(world_size_) +
                " at " + where + " failed: " + what + " (every rank must start within --dist-timeout " +
                limit + " s of the others)");
  }
  barrier();
}

DataParallel::~DataParallel() = default;

void DataParallel::report_failure(const std::string& what) {
  if (impl_) impl_->watch->report_failure(what);
}

void DataParallel::wait_for_all(const std::string& tag, const std::string& doing) {
  if (impl_) impl_->watch->wait_for_all(tag, doing);
}

void DataParallel::finish() {
  if (impl_) impl_->watch->finish();
}

void DataParallel::broadcast_bytes(std::string& bytes) {
  if (!impl_) return;
  torch::Tensor n = torch::tensor({static_cast<int64_t>(bytes.size())}, torch::kInt64);
  std::vector<at::Tensor> v{impl_->nccl ? n.to(impl_->device) : n};
  impl_->wait(impl_->pg->broadcast(v), "broadcast");
  const int64_t size = v[0].to(torch::kCPU).item<int64_t>();
  torch::Tensor buf = torch::empty({size}, torch::kUInt8);
  if (rank_ == 0) std::memcpy(buf.data_ptr(), bytes.data(), bytes.size());
  std::vector<at::Tensor> b{impl_->nccl ? buf.to(impl_->device) : buf};
  impl_->wait(impl_->pg->broadcast(b), "broadcast");
  if (rank_ != 0) {
    torch::Tensor host = b[0].to(torch::kCPU).contiguous();
    bytes.assign(static_cast<const char*>(host.data_ptr()), static_cast<size_t>(size));
  }
}

void DataParallel::broadcast_parameters(torch::nn::Module& module) {
  if (!impl_) return;
  torch::NoGradGuard no_grad;
  auto send = [&](torch::Tensor t) {
    torch::Tensor buf = impl_->staged(t);
    std::vector<at::Tensor> v{buf};
    impl_->wait(impl_->pg->broadcast(v), "broadcast");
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
    if (p.grad().defined()) p.mutable_grad().copy_(part);
    else p.mutable_grad() = part.clone();
    offset += n;
  }
}

void DataParallel::all_reduce_sum(torch::Tensor& t) {
  if (!impl_) return;
  torch::Tensor buf = impl_->staged(t);
  std::vector<at::Tensor> v{buf};
  impl_->wait(impl_->pg->allreduce(v), "all-reduce");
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
  impl_->wait(impl_->pg->barrier(), "barrier");
}

}  // namespace episodic
