#include "eval/folds.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <string>

#include "util/error.h"

namespace episodic::eval {

uint64_t uniform_below(uint64_t bound, uint64_t (*next)(void*), void* state) {
  EPISODIC_CHECK(bound > 0, "bound=0");
  // Rejection sampling: draw until the value falls below the largest
  // multiple of bound.
  const uint64_t limit = UINT64_MAX - (UINT64_MAX % bound);
  for (;;) {
    const uint64_t v = next(state);
    if (v < limit) return v % bound;
  }
}

std::vector<Fold> make_folds(int64_t n, const FoldOptions& opt) {
  if (n < 2) throw Error("retrieval folds: need at least 2 labelled clips, got " + std::to_string(n));
  if (opt.folds < 1) throw Error("retrieval folds: --folds must be >= 1, got " + std::to_string(opt.folds));
  if (!(opt.memory_fraction > 0.0 && opt.memory_fraction < 1.0))
    throw Error("retrieval folds: memory fraction must be in (0, 1), got " +
                std::to_string(opt.memory_fraction));
  int64_t m = static_cast<int64_t>(std::llround(opt.memory_fraction * static_cast<double>(n)));
  m = std::clamp<int64_t>(m, 1, n - 1);
  std::mt19937_64 rng(opt.seed);
  auto next = [](void* s) -> uint64_t { return (*static_cast<std::mt19937_64*>(s))(); };
  std::vector<Fold> out;
  for (int f = 0; f < opt.folds; ++f) {
    std::vector<int64_t> perm(static_cast<size_t>(n));
    std::iota(perm.begin(), perm.end(), 0);
    for (int64_t i = n - 1; i > 0; --i) {
      const auto j = static_cast<int64_t>(uniform_below(static_cast<uint64_t>(i + 1), next, &rng));
      std::swap(perm[static_cast<size_t>(i)], perm[static_cast<size_t>(j)]);
    }
    Fold fold;
    fold.memory.assign(perm.begin(), perm.begin() + m);
    fold.query.assign(perm.begin() + m, perm.end());
    std::sort(fold.memory.begin(), fold.memory.end());
    std::sort(fold.query.begin(), fold.query.end());
    out.push_back(std::move(fold));
  }
  return out;
}

}  // namespace episodic::eval
