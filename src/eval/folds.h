// episodic/eval/folds.h — seeded random memory/query splits of a labelled set.
//
// Usage:
//   auto folds = episodic::eval::make_folds(n, {.folds = 5, .memory_fraction = 0.8, .seed = 1});
//   for (const auto& f : folds) ... f.memory, f.query   // indices into the set, sorted
//
// Each fold is an independent random permutation of 0..n-1 cut into
// round(memory_fraction·n) memory entries and the rest queries (at least one
// of each). The permutation uses the project's own Fisher–Yates shuffle on
// std::mt19937_64, so folds are identical on every platform and standard
// library for the same (n, options). Every method of one evaluation uses the
// same folds.
#pragma once

#include <cstdint>
#include <vector>

namespace episodic::eval {

struct FoldOptions {
  int folds = 5;                 ///< number of independent splits
  double memory_fraction = 0.8;  ///< share of the set stored as memory
  uint64_t seed = 1;             ///< the same seed gives the same folds
};

struct Fold {
  std::vector<int64_t> memory;  ///< sorted indices of the memory entries
  std::vector<int64_t> query;   ///< sorted indices of the queries
};

/// Throws episodic::Error for n < 2, folds < 1 or a fraction outside (0, 1).
std::vector<Fold> make_folds(int64_t n, const FoldOptions& opt);

}  // namespace episodic::eval
