// filter_bench — filtered recall through the one recall engine (Searcher):
// every index kind beside the exact filtered search it is scored against.
//
//   filter_bench [--sizes 100000] [--dim 384] [--queries 200] [--indexes exact,ivf,hnsw]
//
// Latents are clustered like index_bench's (1000 centres, a centre plus
// Gaussian noise each); queries come from the same distribution. Each
// episode gets a label c0..c99 two ways, and a filter keeps 50 %, 10 % or 1 %
// of the memory by label:
// * "row": the label is the row number mod 100, independent of the latent:
//   the allowed rows are spread through every cluster;
// * "cluster": the label is the latent's cluster mod 100: the allowed rows
//   sit in a few clusters, mostly away from the query (the case a graph
//   walk that drops rejected nodes at the end loses).
// Recall@1 is the share of queries whose best allowed match is exact
// filtered search's; latency is the mean of single-query searches (one
// query at a time, as a robot asks), the filter's per-search preparation
// included. Threads: OpenMP default (OMP_NUM_THREADS).
#include <omp.h>

#include <chrono>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "clustered_latents.h"
#include "memory/searcher.h"

using namespace episodic;

namespace {

std::vector<std::string> labels_below(int keep_percent, const std::string& prefix) {
  std::vector<std::string> l;
  for (int i = 0; i < keep_percent; ++i) l.push_back(prefix + std::to_string(i));
  return l;
}

struct Case {
  std::string name;
  RecallFilter filter;
};

}  // namespace

int main(int argc, char** argv) {
  std::vector<int64_t> sizes = {100000};
  int64_t dim = 384, queries = 200;
  std::string indexes = ",exact,ivf,hnsw,";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--dim" && i + 1 < argc) dim = std::stoll(argv[++i]);
    else if (a == "--queries" && i + 1 < argc) queries = std::stoll(argv[++i]);
    else if (a == "--indexes" && i + 1 < argc) indexes = std::string(",") + argv[++i] + ",";
    else if (a == "--sizes" && i + 1 < argc) {
      sizes.clear();
      std::string s = argv[++i];
      for (size_t p = 0; p < s.size();) {
        const size_t q = s.find(',', p);
        sizes.push_back(std::stoll(s.substr(p, q - p)));
        p = q == std::string::npos ? s.size() : q + 1;
      }
    } else {
      std::fprintf(
          stderr, "usage: filter_bench [--sizes N,...] [--dim D] [--queries Q] [--indexes exact,ivf,hnsw]\n");
      return 2;
    }
  }
  std::printf("filter_bench: %lld-d clustered latents, %lld single queries, %d threads\n", (long long)dim,
              (long long)queries, omp_get_max_threads());
  const std::vector<float> centres = bench::cluster_centres(dim);
  std::printf(
      "\n| episodes | filter | keeps | index | recall@1 vs exact filtered | ms / query | build s |\n");
  std::printf("|---|---|---|---|---|---|---|\n");
  for (int64_t n : sizes) {
    auto s = std::make_shared<MemorySnapshot>();
    s->table.dim = dim;
    s->table.data.resize(static_cast<size_t>(n * dim));
    s->episodes.resize(static_cast<size_t>(n));
    for (int64_t i = 0; i < n; ++i) {
      const int64_t c = bench::clustered_row(centres, dim, i, 1, s->table.data.data() + i * dim);
      Episode& e = s->episodes[static_cast<size_t>(i)];
      e.id = i + 1;
      e.label = "r" + std::to_string(i % 100);
      e.robot = "c" + std::to_string(c % 100);  // the cluster's label (s_cluster's label below)
      s->table.ids.push_back(e.id);
      s->table.labels.push_back(e.label);
      s->table.robots.push_back(e.robot);
    }
    s->index_rows();
    std::vector<float> q(static_cast<size_t>(queries * dim));
    for (int64_t i = 0; i < queries; ++i) bench::clustered_row(centres, dim, i, 2, q.data() + i * dim);

    std::vector<Case> cases;
    cases.push_back({"none", {}});
    for (int keep : {50, 10, 1}) {
      Case by_row{"row", {}};
      by_row.filter.labels = labels_below(keep, "r");
      cases.push_back(by_row);
    }
    for (int keep : {50, 10, 1}) {
      Case by_cluster{"cluster", {}};
      by_cluster.filter.labels = labels_below(keep, "c");
      cases.push_back(by_cluster);
    }
    // The same rows and latents labelled by cluster, for the "cluster"
    // filters; an approximate index is built once and moved between the
    // two views.
    auto s_cluster = std::make_shared<MemorySnapshot>(*s);
    for (auto& e : s_cluster->episodes) e.label = e.robot;
    s_cluster->table.labels = s_cluster->table.robots;

    auto exact = Searcher::build(s, {}, std::nullopt);
    auto exact_c = Searcher::build(s_cluster, {}, std::nullopt);
    for (const std::string kind : {"exact", "ivf", "hnsw"}) {
      if (indexes.find("," + kind + ",") == std::string::npos) continue;
      SearcherOptions o;
      o.index = kind;
      const double t0 = bench::now_s();
      std::unique_ptr<Searcher> sr = kind == "exact" ? nullptr : Searcher::build(s, o, std::nullopt);
      const double build_s = bench::now_s() - t0;
      for (const Case& c : cases) {
        const bool clustered = c.name == "cluster";
        const Searcher& truth = clustered ? *exact_c : *exact;
        const Searcher* run = nullptr;
        std::unique_ptr<Searcher> view;
        if (kind == "exact") {
          run = &truth;
        } else if (!clustered) {
          run = sr.get();
        } else {
          view = std::make_unique<Searcher>(s_cluster, o, std::nullopt, std::move(*sr).take_index());
          run = view.get();
        }
        const auto want = truth.search(q.data(), queries, 1, c.filter);
        int64_t same = 0;
        const double s0 = bench::now_s();
        for (int64_t i = 0; i < queries; ++i) {
          const auto got = run->search(q.data() + i * dim, 1, 1, c.filter);
          same += !got[0].empty() && !want[static_cast<size_t>(i)].empty() &&
                  got[0][0].id == want[static_cast<size_t>(i)][0].id;
        }
        const double ms = (bench::now_s() - s0) * 1e3 / static_cast<double>(queries);
        if (view) sr = std::make_unique<Searcher>(s, o, std::nullopt, std::move(*view).take_index());
        const int64_t kept = static_cast<int64_t>(c.filter.labels.size());
        std::printf("| %lld | %s | %s | %s | %.3f | %.2f | %s |\n", (long long)n, c.name.c_str(),
                    c.filter.labels.empty() ? "100 %" : (std::to_string(kept) + " %").c_str(), kind.c_str(),
                    static_cast<double>(same) / static_cast<double>(queries), ms,
                    kind == "exact" ? "-" : std::to_string(build_s).substr(0, 5).c_str());
        std::fflush(stdout);
      }
    }
  }
  return 0;
}
