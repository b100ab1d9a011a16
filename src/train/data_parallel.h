// episodic/train/data_parallel.h — data-parallel training across processes
// with libtorch's c10d: Gloo on CPU, NCCL for CUDA when libtorch has it.
//
// Usage (every rank runs the same program):
//   episodic::DistributedOptions d;  d.world_size = 2;  d.rank = r;
//   episodic::DataParallel dp(d, torch::kCPU);   // rendezvous (TCPStore on rank 0)
//   dp.broadcast_parameters(*model);              // rank 0's initial weights everywhere
//   loss.backward();  dp.average_gradients(*model);  optimizer.step();
//   if (dp.rank() == 0) save ...;
//
//   TrainSummary s = dp.guard([&] { return ...the run...; });  // a failure reaches the peers
//   dp.finish();                                   // clean end (rank 0 keeps the store up)
//
// Contract: with world_size 1 nothing is opened and every call is a no-op (or
// the identity), so single-process training needs no special case. Otherwise
// the constructor blocks until all ranks joined (or timeout_s passes → Error
// naming the address and --dist-timeout). All collective calls must be made
// by every rank in the same order; each waits at most timeout_s. Rendezvous
// uses a c10d::TCPStore served by rank 0 at master_addr:master_port — or,
// when torchrun's static rendezvous says so (TORCHELASTIC_USE_AGENT_STORE=True),
// the store its agent serves there, under "/worker/attempt_<restart count>".
// A PeerWatch (peer_watch.h) runs beside: a rank that dies or fails ends the
// other ranks within seconds with an error line naming it, and a collective
// that fails (a peer's connection closed) throws Error naming the rank.
// Thread-safety: one thread per DataParallel.
#pragma once

#include <torch/torch.h>

#include <memory>
#include <string>

#include "train/train_options.h"

namespace episodic {

class DataParallel {
 public:
  /// device: where the model's tensors live; picks the backend for "auto".
  DataParallel(const DistributedOptions& opt, const torch::Device& device);
  ~DataParallel();
  DataParallel(const DataParallel&) = delete;
  DataParallel& operator=(const DataParallel&) = delete;

  int rank() const { return rank_; }
  int world_size() const { return world_size_; }
  bool is_main() const { return rank_ == 0; }
  /// "none" (world size 1), "gloo" or "nccl".
  const std::string& backend() const { return backend_; }

  /// Copies rank 0's parameters and buffers into every rank's module.
  void broadcast_parameters(torch::nn::Module& module);
  /// Replaces each parameter's gradient by the mean over the ranks (one
  /// flattened all-reduce; a parameter without gradient counts as zeros).
  void average_gradients(torch::nn::Module& module);
  /// In-place sum over the ranks of a tensor of the same shape on every rank.
  void all_reduce_sum(torch::Tensor& t);
  /// True on every rank when `flag` is true on any rank.
  bool any(bool flag);
  /// Waits for every rank.
  void barrier();
  /// Rank 0's bytes on every rank (any size; two broadcasts).
  void broadcast_bytes(std::string& bytes);

  /// Tells the other ranks that this one failed with `what` (they stop with
  /// it; PeerWatch::report_failure).
  void report_failure(const std::string& what);
  /// Runs fn(); when it throws, reports the error to the other ranks first.
  template <class F>
  auto guard(F&& fn) -> decltype(fn()) {
    try {
      return fn();
    } catch (const std::exception& e) {
      report_failure(e.what());
      throw;
    }
  }
  /// A barrier without timeout for work of unknown length on every rank
  /// (building a clip cache): dead ranks still end it (PeerWatch::wait_for_all).
  void wait_for_all(const std::string& tag, const std::string& doing);
  /// End of a successful run on every rank (PeerWatch::finish).
  void finish();

  /// True when this build can use NCCL (libtorch with CUDA and NCCL).
  static bool nccl_available();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  int rank_ = 0, world_size_ = 1;
  std::string backend_ = "none";
};

}  // namespace episodic
