#include "eval/folds.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <string>

#include "util/error.h"
#include "util/random.h"

namespace episodic::eval {

std::vector<Fold> make_folds(int64_t n, const FoldOptions& opt) {
  if (n < 2) throw Error("retrieval folds: need at least 2 labelled clips, got " + std::to_string(n));
  if (opt.folds < 1) throw Error("retrieval folds: --folds must be >= 1, got " + std::to_string(opt.folds));
  if (!(opt.memory_fraction > 0.0 && opt.memory_fraction < 1.0))
    throw Error("retrieval folds: memory fraction must be in (0, 1), got " +
                std::to_string(opt.memory_fraction));
  int64_t m = static_cast<int64_t>(std::llround(opt.memory_fraction * static_cast<double>(n)));
  m = std::clamp<int64_t>(m, 1, n - 1);
  std::mt19937_64 rng(opt.seed);
  std::vector<Fold> out;
  for (int f = 0; f < opt.folds; ++f) {
    std::vector<int64_t> perm(static_cast<size_t>(n));
    std::iota(perm.begin(), perm.end(), 0);
    shuffle(perm, rng);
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
