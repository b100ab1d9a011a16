#include "train/batch_loader.h"

#include <algorithm>
#include <cstring>

#include "util/error.h"

namespace episodic {

std::vector<size_t> epoch_permutation(const std::vector<size_t>& indices, uint64_t seed, int64_t epoch) {
  std::vector<size_t> p = indices;
  uint64_t state = mix_seed(seed, static_cast<uint64_t>(epoch));
  for (size_t i = p.size(); i > 1; --i) {
    state = mix_seed(state, i);
    // Multiply-shift maps the 64-bit value onto [0, i) without modulo bias
    // worth mentioning for any realistic i.
    size_t j = static_cast<size_t>((static_cast<unsigned __int128>(state) * i) >> 64);
    std::swap(p[i - 1], p[j]);
  }
  return p;
}

int64_t steps_per_epoch(size_t n, int64_t batch, int world_size) {
  return static_cast<int64_t>(n) / (batch * world_size);
}

static std::vector<size_t> slice_of(const std::vector<size_t>& perm, int64_t batch, int world_size, int rank,
                                    int64_t step_in_epoch) {
  const int64_t g = batch * world_size;
  auto first = perm.begin() + step_in_epoch * g + static_cast<int64_t>(rank) * batch;
  return std::vector<size_t>(first, first + batch);
}

std::vector<size_t> batch_indices(const std::vector<size_t>& indices, uint64_t seed, int64_t batch,
                                  int world_size, int rank, int64_t step) {
  const int64_t spe = steps_per_epoch(indices.size(), batch, world_size);
  EPISODIC_CHECK(spe > 0, "need at least " << batch * world_size << " clips, have " << indices.size());
  auto perm = epoch_permutation(indices, seed, step / spe);
  return slice_of(perm, batch, world_size, rank, step % spe);
}

size_t MemoryClipSource::add(std::vector<uint8_t> rgb) {
  EPISODIC_CHECK(rgb.size() == clip_bytes(), "clip of " << rgb.size() << " bytes, expected " << clip_bytes());
  clips_.push_back(std::move(rgb));
  return clips_.size() - 1;
}

void MemoryClipSource::read_into(size_t i, uint8_t* dst) const {
  EPISODIC_CHECK(i < clips_.size(), "clip " << i << " of " << clips_.size());
  std::memcpy(dst, clips_[i].data(), clips_[i].size());
}

BatchLoader::BatchLoader(const ClipSource& source, std::vector<size_t> indices, const LoaderOptions& opt)
    : source_(source), indices_(std::move(indices)), opt_(opt) {
  EPISODIC_CHECK(opt.batch >= 1 && opt.world_size >= 1 && opt.rank >= 0 && opt.rank < opt.world_size &&
                     opt.threads >= 1 && opt.prefetch >= 1,
                 "bad loader options");
  for (size_t i : indices_)
    EPISODIC_CHECK(i < source_.size(), "clip index " << i << " of " << source_.size());
  steps_per_epoch_ = episodic::steps_per_epoch(indices_.size(), opt.batch, opt.world_size);
  if (steps_per_epoch_ < 1)
    throw Error("the training set has " + std::to_string(indices_.size()) +
                " clips, fewer than one global batch of " + std::to_string(opt.batch * opt.world_size) +
                " (batch × world size); use a smaller --batch or more data");
  next_to_read_ = next_to_give_ = opt.start_step;
  for (int t = 0; t < opt.threads; ++t) threads_.emplace_back([this] { worker(); });
}

BatchLoader::~BatchLoader() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  for (auto& t : threads_) t.join();
}

const std::vector<size_t>& BatchLoader::permutation(int64_t epoch) {
  // Called with mu_ held. Keeps the permutations of epochs still in flight.
  auto it = perms_.find(epoch);
  if (it == perms_.end()) {
    it = perms_.emplace(epoch, epoch_permutation(indices_, opt_.seed, epoch)).first;
    const int64_t oldest_needed = next_to_give_ / steps_per_epoch_;
    while (!perms_.empty() && perms_.begin()->first < oldest_needed) perms_.erase(perms_.begin());
  }
  return it->second;
}

void BatchLoader::worker() {
  const size_t clip_bytes = source_.clip_bytes();
  for (;;) {
    Batch b;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [&] { return stop_ || error_ || next_to_read_ < next_to_give_ + opt_.prefetch; });
      if (stop_ || error_) return;
      b.step = next_to_read_++;
      b.epoch = b.step / steps_per_epoch_;
      b.indices = slice_of(permutation(b.epoch), opt_.batch, opt_.world_size, opt_.rank,
                           b.step % steps_per_epoch_);
    }
    try {
      b.size = opt_.batch;
      b.rgb.resize(clip_bytes * static_cast<size_t>(b.size));
      for (int64_t k = 0; k < b.size; ++k) source_.read_into(b.indices[k], b.rgb.data() + clip_bytes * k);
    } catch (...) {
      std::lock_guard<std::mutex> lock(mu_);
      if (!error_) error_ = std::current_exception();
      cv_.notify_all();
      return;
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      ready_.emplace(b.step, std::move(b));
    }
    cv_.notify_all();
  }
}

Batch BatchLoader::next() {
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait(lock, [&] { return error_ || ready_.count(next_to_give_) > 0; });
  if (error_ && ready_.count(next_to_give_) == 0) std::rethrow_exception(error_);
  auto node = ready_.extract(next_to_give_);
  ++next_to_give_;
  lock.unlock();
  cv_.notify_all();
  return std::move(node.mapped());
}

}  // namespace episodic
