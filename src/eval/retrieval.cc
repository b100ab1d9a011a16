#include "eval/retrieval.h"

#include <opencv2/core.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <numeric>

#include "eval/projection.h"
#include "util/error.h"
#include "util/progress.h"

namespace episodic::eval {

MeanStd mean_std(const std::vector<double>& v) {
  MeanStd r;
  if (v.empty()) return r;
  r.mean = std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  if (v.size() > 1) {
    double s = 0;
    for (double x : v) s += (x - r.mean) * (x - r.mean);
    r.std = std::sqrt(s / static_cast<double>(v.size() - 1));
  }
  return r;
}

namespace {

cv::Mat as_float(const cv::Mat& m, const char* what) {
  EPISODIC_CHECK(m.channels() == 1 && m.dims == 2, what << ": expected a 2-D one-channel matrix");
  if (m.type() == CV_32F && m.isContinuous()) return m;
  cv::Mat f;
  m.convertTo(f, CV_32F);
  return f.isContinuous() ? f : f.clone();
}

cv::Mat rows_of(const cv::Mat& all, const std::vector<int64_t>& idx) {
  cv::Mat out(static_cast<int>(idx.size()), all.cols, CV_32F);
  for (size_t i = 0; i < idx.size(); ++i)
    all.row(static_cast<int>(idx[i])).copyTo(out.row(static_cast<int>(i)));
  return out;
}

cv::Mat normalised_rows(const cv::Mat& m) {
  cv::Mat out = m.clone();
  for (int r = 0; r < out.rows; ++r) {
    const double n = cv::norm(out.row(r));
    if (n > 0) out.row(r) /= n;
  }
  return out;
}

std::vector<double> squared_norms(const cv::Mat& m) {
  std::vector<double> out(static_cast<size_t>(m.rows));
  for (int r = 0; r < m.rows; ++r) out[r] = cv::norm(m.row(r), cv::NORM_L2SQR);
  return out;
}

}  // namespace

std::vector<std::vector<int64_t>> top_matches(const cv::Mat& memory_in, const cv::Mat& queries_in,
                                              Similarity sim, int n, int query_block) {
  const cv::Mat memory = as_float(memory_in, "memory"), queries = as_float(queries_in, "queries");
  EPISODIC_CHECK(memory.cols == queries.cols,
                 "memory has " << memory.cols << " columns, queries " << queries.cols);
  EPISODIC_CHECK(n >= 1, "n=" << n);
  const int M = memory.rows;
  const int keep = std::min(n, M);
  std::vector<std::vector<int64_t>> out(static_cast<size_t>(queries.rows));
  if (M == 0) return out;
  cv::Mat mem = sim == Similarity::kCosine ? normalised_rows(memory) : memory;
  std::vector<double> mem_sq = sim == Similarity::kEuclidean ? squared_norms(memory) : std::vector<double>{};
  const int block = std::max(1, query_block);
  std::vector<int> order(static_cast<size_t>(M));
  for (int q0 = 0; q0 < queries.rows; q0 += block) {
    const int q1 = std::min(queries.rows, q0 + block);
    cv::Mat qb = queries.rowRange(q0, q1);
    if (sim == Similarity::kCosine) qb = normalised_rows(qb);
    cv::Mat dots;  // [block, M]
    cv::gemm(qb, mem, 1.0, cv::noArray(), 0.0, dots, cv::GEMM_2_T);
    for (int q = q0; q < q1; ++q) {
      const float* d = dots.ptr<float>(q - q0);
      // Score to maximise: cosine, or −(|m|² − 2 q·m) (|q|² is constant per query).
      std::vector<double> score(static_cast<size_t>(M));
      for (int j = 0; j < M; ++j) score[j] = sim == Similarity::kCosine ? d[j] : -(mem_sq[j] - 2.0 * d[j]);
      std::iota(order.begin(), order.end(), 0);
      std::partial_sort(order.begin(), order.begin() + keep, order.end(),
                        [&](int a, int b) { return score[a] > score[b] || (score[a] == score[b] && a < b); });
      out[static_cast<size_t>(q)].assign(order.begin(), order.begin() + keep);
    }
  }
  return out;
}

FoldScores score_fold(const cv::Mat& memory, const std::vector<int>& memory_labels, const cv::Mat& queries,
                      const std::vector<int>& query_labels, Similarity sim, const RetrievalOptions& opt) {
  EPISODIC_CHECK(static_cast<int>(memory_labels.size()) == memory.rows,
                 memory_labels.size() << " labels for " << memory.rows << " memory rows");
  EPISODIC_CHECK(static_cast<int>(query_labels.size()) == queries.rows,
                 query_labels.size() << " labels for " << queries.rows << " queries");
  if (opt.compat_map && opt.top != 3)
    throw Error("--compat-map scores the original AP@3 formula; it needs --top 3, got " +
                std::to_string(opt.top));
  const auto top = top_matches(memory, queries, sim, opt.top, opt.query_block);
  FoldScores s;
  s.queries = queries.rows;
  if (queries.rows == 0) return s;
  double p1 = 0, ap = 0;
  for (int q = 0; q < queries.rows; ++q) {
    std::vector<int> m;
    for (int64_t j : top[static_cast<size_t>(q)]) m.push_back(memory_labels[j] == query_labels[q] ? 1 : 0);
    p1 += precision_first(m);
    ap += opt.compat_map ? compat_average_precision_at3(m) : average_precision_at(m, opt.top);
  }
  s.precision_first = p1 / queries.rows;
  s.map = ap / queries.rows;
  return s;
}

cv::Mat project(Variant variant, const cv::Mat& all_in, const std::vector<int64_t>& memory,
                const std::vector<int>& labels, int k, int64_t* components) {
  const cv::Mat all = as_float(all_in, "descriptors");
  if (variant == Variant::kRaw) {
    if (components) *components = all.cols;
    return all;
  }
  const cv::Mat mem = rows_of(all, memory);
  std::vector<int> mem_labels;
  for (int64_t i : memory) mem_labels.push_back(labels[static_cast<size_t>(i)]);
  const LinearProjection p = variant == Variant::kClassMeanPca
                                 ? LinearProjection::fit_class_mean_pca(mem, mem_labels, k)
                                 : LinearProjection::fit_pca(mem, k);
  if (components) *components = p.components();
  return p.apply(all);
}

namespace {
std::string variant_label(Variant v, int64_t k) {
  switch (v) {
    case Variant::kRaw: return "raw";
    case Variant::kClassMeanPca: return "class-mean PCA (K=" + std::to_string(k) + ")";
    case Variant::kPca: return "PCA (K=" + std::to_string(k) + ")";
  }
  return "?";
}
}  // namespace

std::vector<RetrievalRow> evaluate_method(const Method& method, const std::vector<int>& labels,
                                          const std::vector<Fold>& folds, const RetrievalOptions& opt) {
  EPISODIC_CHECK(method.describe, "method '" << method.name << "' has no descriptor function");
  EPISODIC_CHECK(!method.variants.empty(), "method '" << method.name << "' has no variant");
  using clock = std::chrono::steady_clock;
  std::vector<RetrievalRow> rows(method.variants.size());
  std::vector<double> variant_seconds(method.variants.size(), 0.0);
  double describe_seconds = 0;
  if (method.prepare) {
    auto t0 = clock::now();
    method.prepare(folds);
    describe_seconds += std::chrono::duration<double>(clock::now() - t0).count();
  }
  Progress bar("retrieval " + method.name, static_cast<int64_t>(folds.size()), "folds");
  for (size_t f = 0; f < folds.size(); ++f) {
    const Fold& fold = folds[f];
    auto t0 = clock::now();
    const cv::Mat desc = as_float(method.describe(fold, static_cast<int>(f)), "descriptors");
    describe_seconds += std::chrono::duration<double>(clock::now() - t0).count();
    if (desc.rows != static_cast<int>(labels.size()))
      throw Error("retrieval '" + method.name + "': descriptor matrix has " + std::to_string(desc.rows) +
                  " rows, expected one per clip (" + std::to_string(labels.size()) + ")");
    std::vector<int> mem_labels, q_labels;
    for (int64_t i : fold.memory) mem_labels.push_back(labels[static_cast<size_t>(i)]);
    for (int64_t i : fold.query) q_labels.push_back(labels[static_cast<size_t>(i)]);
    for (size_t v = 0; v < method.variants.size(); ++v) {
      auto t1 = clock::now();
      int64_t k = 0;
      const cv::Mat z = project(method.variants[v], desc, fold.memory, labels, opt.pca_components, &k);
      const cv::Mat mem = rows_of(z, fold.memory), qry = rows_of(z, fold.query);
      RetrievalRow& row = rows[v];
      row.dim = k;
      row.variant = variant_label(method.variants[v], k);
      for (int s = 0; s < 2; ++s)
        row.folds[s].push_back(score_fold(mem, mem_labels, qry, q_labels,
                                          s == 0 ? Similarity::kCosine : Similarity::kEuclidean, opt));
      variant_seconds[v] += std::chrono::duration<double>(clock::now() - t1).count();
    }
    bar.advance(1);
  }
  bar.finish();
  for (size_t v = 0; v < rows.size(); ++v) {
    RetrievalRow& row = rows[v];
    row.method = method.name;
    row.note = method.note;
    row.seconds = method.setup_seconds + describe_seconds + variant_seconds[v];
    row.clips = static_cast<int64_t>(labels.size());
    for (int s = 0; s < 2; ++s) {
      std::vector<double> p1, ap;
      for (const auto& fs : row.folds[s]) p1.push_back(fs.precision_first), ap.push_back(fs.map);
      row.precision_first[s] = mean_std(p1);
      row.map[s] = mean_std(ap);
    }
  }
  return rows;
}

ChanceLevel chance_level(const std::vector<int>& labels, const std::vector<Fold>& folds,
                         const RetrievalOptions& opt) {
  std::vector<double> p1s, maps;
  for (const Fold& fold : folds) {
    std::map<int, int64_t> count;
    for (int64_t i : fold.memory) ++count[labels[static_cast<size_t>(i)]];
    double p1 = 0, ap = 0;
    for (int64_t i : fold.query) {
      const auto it = count.find(labels[static_cast<size_t>(i)]);
      const ChanceScores c = chance_scores(it == count.end() ? 0 : it->second,
                                           static_cast<int64_t>(fold.memory.size()), opt.top, opt.compat_map);
      p1 += c.precision_first;
      ap += c.map;
    }
    const double nq = std::max<size_t>(1, fold.query.size());
    p1s.push_back(p1 / nq);
    maps.push_back(ap / nq);
  }
  return {mean_std(p1s), mean_std(maps)};
}

std::string format_percent(const MeanStd& v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.2f ± %.2f", 100.0 * v.mean, 100.0 * v.std);
  return buf;
}

viz::Table retrieval_table(const std::vector<RetrievalRow>& rows, const ChanceLevel& chance,
                           const RetrievalOptions& opt) {
  viz::Table t;
  const std::string ap = opt.compat_map ? "mAP@3 compat" : "mAP@" + std::to_string(opt.top);
  t.header = {"method",     "variant",      "dim",      "P@1 cos (%)", ap + " cos (%)",
              "P@1 L2 (%)", ap + " L2 (%)", "time (s)", "clips/s",     "note"};
  for (const auto& r : rows) {
    char secs[32], rate[32] = "";
    std::snprintf(secs, sizeof secs, "%.1f", r.seconds);
    if (r.clips > 0 && r.seconds > 0) std::snprintf(rate, sizeof rate, "%.1f", r.clips / r.seconds);
    t.rows.push_back({r.method, r.variant, std::to_string(r.dim), format_percent(r.precision_first[0]),
                      format_percent(r.map[0]), format_percent(r.precision_first[1]),
                      format_percent(r.map[1]), secs, rate, r.note});
  }
  t.rows.push_back({"chance (class prior)", "", "", format_percent(chance.precision_first),
                    format_percent(chance.map), format_percent(chance.precision_first),
                    format_percent(chance.map), "", "", "random ranking"});
  t.align_right = {false, false, true, true, true, true, true, true, true, false};
  return t;
}

}  // namespace episodic::eval
