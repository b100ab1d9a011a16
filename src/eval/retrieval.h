// episodic/eval/retrieval.h — the paper's retrieval protocol (Table I), for any descriptor.
//
// Usage:
//   std::vector<int> labels = ...;                        // class per clip, >= 0
//   auto folds = episodic::eval::make_folds(labels.size(), {});
//   episodic::eval::Method latent;
//   latent.name = "Deep Episodic Memory";
//   latent.describe = [&](const Fold&, int) { return latents; };   // [N, D] CV_32F
//   latent.variants = {Variant::kRaw, Variant::kClassMeanPca, Variant::kPca};
//   episodic::eval::RetrievalOptions opt;  opt.pca_components = 200;
//   auto rows = episodic::eval::evaluate_method(latent, labels, folds, opt);
//   std::cout << episodic::eval::retrieval_table(rows, chance).to_markdown();
//
// Protocol (docs/evaluation.md, "Retrieval"): for each fold the memory
// entries are ranked for each query by cosine similarity (and, reported
// beside it, Euclidean distance); the top n = opt.top are scored with
// precision of the first match and AP@n (retrieval_metrics.h); scores are
// averaged over queries, then mean ± std over folds. Projections (PCA on the
// class means of the memory split, plain PCA) are fitted on the memory split
// of each fold only, never on queries. Ties in the ranking go to the lower
// memory index, so results are deterministic.
//
// Descriptors are cv::Mat CV_32F, one row per clip of the labelled set.
// An all-zero descriptor has cosine similarity 0 with everything.
#pragma once

#include <opencv2/core.hpp>

#include <functional>
#include <string>
#include <vector>

#include "eval/folds.h"
#include "eval/retrieval_metrics.h"
#include "viz/table.h"

namespace episodic::eval {

enum class Similarity { kCosine, kEuclidean };

/// How descriptors are transformed before ranking.
enum class Variant {
  kRaw,           ///< as they are
  kClassMeanPca,  ///< PCA fitted on the class means of the memory split (K ≤ classes − 1)
  kPca,           ///< plain PCA fitted on all memory entries
};

struct RetrievalOptions {
  /// Matches scored per query (n of AP@n).
  int top = 3;
  /// Score AP with the original code's off-by-one formula (top must be 3).
  bool compat_map = false;
  /// K of the PCA variants; class-mean PCA is capped at classes − 1, plain
  /// PCA at memory entries − 1 and the descriptor size.
  int pca_components = 200;
  /// Queries scored per block (bounds the similarity matrix held in memory).
  int query_block = 1024;
};

/// Mean and sample standard deviation (n − 1; 0 for a single value).
struct MeanStd {
  double mean = 0, std = 0;
};
MeanStd mean_std(const std::vector<double>& v);

/// Scores of one fold for one similarity.
struct FoldScores {
  double precision_first = 0;  ///< mean over queries of m_1
  double map = 0;              ///< mean over queries of AP@n
  int64_t queries = 0;
};

/// Ranks `memory` rows for every `queries` row and scores the top n.
/// memory: [M, D], queries: [Q, D] CV_32F; labels one per row.
FoldScores score_fold(const cv::Mat& memory, const std::vector<int>& memory_labels, const cv::Mat& queries,
                      const std::vector<int>& query_labels, Similarity sim, const RetrievalOptions& opt);

/// The indices (into memory rows) of the best `n` matches of each query,
/// best first: [Q][min(n, M)].
std::vector<std::vector<int64_t>> top_matches(const cv::Mat& memory, const cv::Mat& queries, Similarity sim,
                                              int n, int query_block = 1024);

/// Fits the projection of `variant` on the rows `memory` of `all` (labels
/// per row of all) and applies it to every row. *components receives the K
/// used (the descriptor size for kRaw). Throws Error when a class-mean PCA
/// has fewer than 2 classes in the memory split.
cv::Mat project(Variant variant, const cv::Mat& all, const std::vector<int64_t>& memory,
                const std::vector<int>& labels, int k, int64_t* components);

/// A descriptor method evaluated under the protocol.
struct Method {
  std::string name;  ///< row label, e.g. "SIFT Fisher vectors"
  /// Descriptors of all N clips for fold `f` ([N, D] CV_32F). A method that
  /// learns (a vocabulary, a PCA) fits on fold.memory only. Fold-independent
  /// methods return the same matrix every time.
  std::function<cv::Mat(const Fold& fold, int f)> describe;
  /// Optional: called once with every fold before the first describe(), so
  /// that a method can fit what it learns per fold for all folds at once (in
  /// parallel); its time counts as describe time.
  std::function<void(const std::vector<Fold>& folds)> prepare;
  std::vector<Variant> variants = {Variant::kRaw};
  /// Seconds spent before the protocol (e.g. encoding all clips once), added
  /// to the row's time.
  double setup_seconds = 0;
  std::string note;  ///< shown in the table's note column
};

/// One row of the result table: a method under one variant.
struct RetrievalRow {
  std::string method;
  std::string variant;         ///< "raw", "class-mean PCA (K=11)", "PCA (K=50)"
  int64_t dim = 0;             ///< descriptor size after the variant (last fold)
  MeanStd precision_first[2];  ///< [cosine, euclidean], fractions in [0,1]
  MeanStd map[2];              ///< [cosine, euclidean]
  std::vector<FoldScores> folds[2];
  double seconds = 0;  ///< descriptor + projection + scoring time
  int64_t clips = 0;   ///< clips described (clips/s = clips / seconds)
  std::string note;
};

/// Runs `method` on every fold and every variant. Progress goes to a bar.
std::vector<RetrievalRow> evaluate_method(const Method& method, const std::vector<int>& labels,
                                          const std::vector<Fold>& folds, const RetrievalOptions& opt);

/// Chance level of the protocol: expected scores under a random ranking,
/// averaged over the queries of each fold (mean ± std over folds).
struct ChanceLevel {
  MeanStd precision_first, map;
};
ChanceLevel chance_level(const std::vector<int>& labels, const std::vector<Fold>& folds,
                         const RetrievalOptions& opt);

/// Table I layout: method, variant, dim, P@1 and mAP@n (%, mean ± std) for
/// cosine and Euclidean, time, clips/s (clips / time), note; the last row is
/// the chance level.
viz::Table retrieval_table(const std::vector<RetrievalRow>& rows, const ChanceLevel& chance,
                           const RetrievalOptions& opt);

/// "12.34 ± 0.56" (values in % with two decimals).
std::string format_percent(const MeanStd& v);

}  // namespace episodic::eval
