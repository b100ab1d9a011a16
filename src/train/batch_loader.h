// episodic/train/batch_loader.h — training batches read ahead by background
// threads, in an order that depends only on (seed, step).
//
// Usage:
//   episodic::ClipCacheSource src(cache);                 // or any ClipSource
//   episodic::LoaderOptions lo;  lo.batch = 8;  lo.seed = 1;  lo.start_step = 0;
//   episodic::BatchLoader loader(src, train_indices, lo);
//   for (;;) { episodic::Batch b = loader.next(); ... b.rgb ... }
//
// Order contract (what makes `--resume` and data-parallel runs exact):
// * The training indices are shuffled once per epoch e with a portable
//   Fisher–Yates shuffle driven by splitmix64(seed, e) — the same on every
//   platform and standard library.
// * A step consumes one *global* batch of G = batch · world_size clips: step s
//   of an epoch takes the permuted positions [s·G, (s+1)·G); rank r reads the
//   slice [r·batch, (r+1)·batch) of it. An epoch has floor(N / G) steps (the
//   remainder of the permutation is dropped) and global step s lies in epoch
//   s / steps_per_epoch.
// * Hence the clips of step s are a function of (indices, seed, G, s, rank)
//   alone: a loader started at `start_step` yields exactly what a loader
//   started at 0 yields from that step on, and the union of the rank slices of
//   a step equals the batch a single process with batch G reads.
// Thread-safety: next() is called from one thread; the source is read from the
// loader's own threads concurrently (ClipSource::read_into must allow that).
// A read error in a loader thread is rethrown by next().
#pragma once

#include <condition_variable>
#include <cstdint>
#include <exception>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "util/random.h"

namespace episodic {

class ClipCache;

/// Random access to equally sized uint8 RGB clips [frames, height, width, 3].
class ClipSource {
 public:
  virtual ~ClipSource() = default;
  virtual size_t size() const = 0;
  virtual int frames() const = 0;
  virtual int height() const = 0;
  virtual int width() const = 0;
  /// Copies clip i (frames·height·width·3 bytes) to dst. Thread-safe.
  virtual void read_into(size_t i, uint8_t* dst) const = 0;
  size_t clip_bytes() const { return static_cast<size_t>(frames()) * height() * width() * 3; }
};

/// A ClipCache seen as a ClipSource (does not own the cache).
class ClipCacheSource : public ClipSource {
 public:
  explicit ClipCacheSource(const ClipCache& cache) : cache_(cache) {}
  size_t size() const override;
  int frames() const override;
  int height() const override;
  int width() const override;
  void read_into(size_t i, uint8_t* dst) const override;

 private:
  const ClipCache& cache_;
};

/// Clips held in memory (tests, small synthetic sets).
class MemoryClipSource : public ClipSource {
 public:
  MemoryClipSource(int frames, int height, int width) : t_(frames), h_(height), w_(width) {}
  /// Appends one clip of clip_bytes() bytes; returns its index.
  size_t add(std::vector<uint8_t> rgb);
  size_t size() const override { return clips_.size(); }
  int frames() const override { return t_; }
  int height() const override { return h_; }
  int width() const override { return w_; }
  void read_into(size_t i, uint8_t* dst) const override;

 private:
  int t_, h_, w_;
  std::vector<std::vector<uint8_t>> clips_;
};

struct LoaderOptions {
  int64_t batch = 16;      ///< clips per step on this rank
  int world_size = 1;      ///< ranks sharing one global batch
  int rank = 0;            ///< which slice of the global batch this loader reads
  uint64_t seed = 1;       ///< shuffling seed
  int64_t start_step = 0;  ///< first step next() returns
  int threads = 2;         ///< background reader threads (≥ 1)
  int prefetch = 4;        ///< batches read ahead of the consumer (≥ 1)
};

/// One rank's part of one step's global batch.
struct Batch {
  int64_t step = 0;
  int64_t epoch = 0;
  int64_t size = 0;             ///< clips (= LoaderOptions::batch)
  std::vector<size_t> indices;  ///< source indices of the clips, in batch order
  std::vector<uint8_t> rgb;     ///< [size, frames, height, width, 3] RGB
};

/// The source positions of the clips rank `rank` reads at global step `step`
/// (the order contract above, without reading anything).
std::vector<size_t> batch_indices(const std::vector<size_t>& indices, uint64_t seed, int64_t batch,
                                  int world_size, int rank, int64_t step);

/// Steps per epoch: floor(indices / (batch · world_size)).
int64_t steps_per_epoch(size_t num_indices, int64_t batch, int world_size);

/// The epoch permutation of `indices` (the order contract's shuffle).
std::vector<size_t> epoch_permutation(const std::vector<size_t>& indices, uint64_t seed, int64_t epoch);

// mix_seed(a, b), used for the per-step RNGs and the epoch shuffle, is
// util/random.h's.

class BatchLoader {
 public:
  /// `indices`: the source positions that make up the training set. Throws
  /// Error when they do not fill one global batch.
  BatchLoader(const ClipSource& source, std::vector<size_t> indices, const LoaderOptions& opt);
  ~BatchLoader();
  BatchLoader(const BatchLoader&) = delete;
  BatchLoader& operator=(const BatchLoader&) = delete;

  /// The batch of the next step (blocks until it is read).
  Batch next();
  int64_t steps_per_epoch() const { return steps_per_epoch_; }

 private:
  void worker();
  const std::vector<size_t>& permutation(int64_t epoch);

  const ClipSource& source_;
  std::vector<size_t> indices_;
  LoaderOptions opt_;
  int64_t steps_per_epoch_;

  std::mutex mu_;
  std::condition_variable cv_;
  int64_t next_to_read_;  ///< next step a worker claims
  int64_t next_to_give_;  ///< next step next() returns
  std::map<int64_t, Batch> ready_;
  std::map<int64_t, std::vector<size_t>> perms_;  ///< cached epoch permutations
  std::exception_ptr error_;
  bool stop_ = false;
  std::vector<std::thread> threads_;
};

}  // namespace episodic
