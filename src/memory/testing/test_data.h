// episodic/memory/testing/test_data.h — the small dataset and the random
// tiny models that the memory, serve and watch tests build on.
//
// Usage (in a gtest's SetUpTestSuite):
//   episodic::write_synth_dataset(episodic::testing::small_synth(root / "synth", 2, 1));
//   fs::path model = episodic::testing::save_random_model(root / "tiny.pt", /*seed=*/1);
//
// Test-only, header-only (the test links episodic_data, episodic_model and
// episodic_memory).
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <filesystem>
#include <string>
#include <system_error>

#include "data/synth.h"
#include "memory/memory_store.h"
#include "model/checkpoint.h"
#include "model/composite_model.h"
#include "model/model_options.h"

namespace episodic::testing {

/// The synthetic dataset options of the end-to-end tests: `per_class` and
/// `val_per_class` clips of each class, size × size, 12–14 frames, written by
/// one thread (so it is the same on every machine).
inline SynthDatasetOptions small_synth(const std::filesystem::path& out, int per_class, int val_per_class,
                                       int size = 32) {
  SynthDatasetOptions o;
  o.out = out;
  o.per_class = per_class;
  o.val_per_class = val_per_class;
  o.width = o.height = size;
  o.min_frames = 12;
  o.max_frames = 14;
  o.threads = 1;
  return o;
}

/// A model of `preset_name` with the random weights torch::manual_seed(seed)
/// gives, saved at `path`; returns `path`.
inline std::filesystem::path save_random_model(const std::filesystem::path& path, uint64_t seed,
                                               const std::string& preset_name = "tiny") {
  torch::manual_seed(seed);
  CompositeModel m(preset(preset_name));
  save_checkpoint(path, m);
  return path;
}

/// Episodes in the memory at `db` as a reader sees them now: 0 while the file
/// does not exist yet or is being created by another process.
inline int64_t stored(const std::filesystem::path& db) {
  std::error_code ec;
  if (!std::filesystem::exists(db, ec)) return 0;
  try {
    return MemoryStore::open(db, MemoryStore::read_only()).size();
  } catch (const Error&) {
    return 0;
  }
}

}  // namespace episodic::testing
