// The recall engine: filters inside the search for every index kind, the
// ranking options, and the one JSON form of episodes and matches.
#include "memory/searcher.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <set>

#include "memory/episode_json.h"

namespace episodic {
namespace {

// 300 episodes of 16-d latents: labels a/b/c, robots r0/r1, two sources
// folders, created on three days.
std::shared_ptr<MemorySnapshot> snapshot(int n = 300, int dim = 16) {
  auto s = std::make_shared<MemorySnapshot>();
  std::mt19937 rng(7);
  std::normal_distribution<float> g;
  s->table.dim = dim;
  for (int i = 0; i < n; ++i) {
    Episode e;
    e.id = 10 + i;
    e.label = std::string(1, static_cast<char>('a' + i % 3));
    e.robot = i % 2 ? "r1" : "r0";
    e.source = (i % 5 ? "/cam0/" : "/cam1/") + std::to_string(i / 4) + ".webm";  // 4 episodes a source
    e.created_at = "2026-12-1" + std::to_string(4 + i % 3) + "T10:00:00Z";
    s->episodes.push_back(e);
    s->table.ids.push_back(e.id);
    s->table.labels.push_back(e.label);
    s->table.robots.push_back(e.robot);
    for (int j = 0; j < dim; ++j) s->table.data.push_back(g(rng));
  }
  s->index_rows();
  return s;
}

// The true ranking of the rows `f` keeps, by brute force.
std::vector<int64_t> brute(const MemorySnapshot& s, const std::vector<float>& q, const RecallFilter& f,
                           int64_t top) {
  std::vector<std::pair<float, int64_t>> all;
  const int64_t d = s.table.dim;
  for (int64_t i = 0; i < s.size(); ++i) {
    if (!f.passes(s.episodes[i])) continue;
    double dot = 0, nq = 0, nx = 0;
    for (int64_t j = 0; j < d; ++j) {
      const float x = s.table.data[i * d + j];
      dot += q[j] * x, nq += q[j] * q[j], nx += x * x;
    }
    all.push_back({static_cast<float>(dot / std::sqrt(nq * nx)), s.table.ids[i]});
  }
  std::sort(all.begin(), all.end(), [](auto& a, auto& b) { return a.first > b.first; });
  std::vector<int64_t> ids;
  for (size_t i = 0; i < all.size() && static_cast<int64_t>(i) < top; ++i) ids.push_back(all[i].second);
  return ids;
}

std::vector<int64_t> ids_of(const std::vector<Hit>& h) {
  std::vector<int64_t> v;
  for (const Hit& x : h) v.push_back(x.id);
  return v;
}

std::vector<RecallFilter> filters() {
  std::vector<RecallFilter> fs(6);
  fs[1].labels = {"a", "c"};
  fs[2].robot = "r1";
  fs[3].source_prefix = "/cam1/";
  fs[4].since = "2026-12-15";
  fs[4].until = "2026-12-15";  // the whole day
  fs[5].robot = "r0";
  fs[5].labels = {"b"};
  return fs;
}

TEST(Searcher, ExactFilterIsTheTrueRankingOfTheKeptEpisodes) {
  auto s = snapshot();
  SearcherOptions o;
  auto sr = Searcher::build(s, o, std::nullopt);
  EXPECT_EQ(sr->kind(), "exact");
  const std::vector<float> q(s->table.data.begin() + 16 * 7, s->table.data.begin() + 16 * 8);
  for (const RecallFilter& f : filters()) {
    const auto h = sr->search(q.data(), 1, 8, f)[0];
    EXPECT_EQ(ids_of(h), brute(*s, q, f, 8));
    for (const Hit& x : h) EXPECT_TRUE(f.passes(*x.episode));
  }
}

TEST(Searcher, IvfAndHnswFilterInsideTheSearch) {
  auto s = snapshot();
  const std::vector<float> q(s->table.data.begin() + 16 * 3, s->table.data.begin() + 16 * 4);
  for (const std::string kind : {"ivf", "hnsw"}) {
    SearcherOptions o;
    o.index = kind;
    o.nprobe = 1000;  // every cell: IVF is exact
    auto sr = Searcher::build(s, o, std::nullopt);
    EXPECT_EQ(sr->kind(), kind);
    for (const RecallFilter& f : filters()) {
      const auto h = sr->search(q.data(), 1, 5, f)[0];
      ASSERT_EQ(h.size(), 5u) << kind;  // never fewer while the memory holds enough
      for (const Hit& x : h) EXPECT_TRUE(f.passes(*x.episode)) << kind;
      EXPECT_EQ(ids_of(h), brute(*s, q, f, 5)) << kind;  // 300 points: HNSW finds the true ones
    }
  }
}

TEST(Searcher, ASelectiveFilterStillFillsTopFromAnApproximateIndex) {
  auto s = snapshot(3000);
  RecallFilter f;
  f.source_prefix = "/cam1/1";  // a few dozen of 3000
  const std::vector<float> q(s->table.data.begin(), s->table.data.begin() + 16);
  const auto want = brute(*s, q, f, 10);
  for (const std::string kind : {"exact", "ivf", "hnsw"}) {
    SearcherOptions o;
    o.index = kind;
    auto sr = Searcher::build(s, o, std::nullopt);
    const auto h = sr->search(q.data(), 1, 10, f)[0];
    EXPECT_EQ(h.size(), want.size()) << kind;
    for (const Hit& x : h) EXPECT_EQ(x.episode->source.rfind("/cam1/1", 0), 0u) << kind;
  }
}

// 1e5 clustered 16-d latents recorded by 100 robots: a robot filter keeps
// 1 % of the memory. Every index kind must rank the kept episodes as an
// exact scan of just them does (HNSW: its planner scans the allowed rows;
// IVF: nprobe / p cells), and a filter keeping half still fills top from
// HNSW's graph.
TEST(Searcher, AFilterKeepingOnePercentOf1e5LosesNoRecall) {
  const int n = 100000, dim = 16, clusters = 64;
  auto s = std::make_shared<MemorySnapshot>();
  std::mt19937 rng(11);
  std::normal_distribution<float> g;
  std::vector<float> centre(static_cast<size_t>(clusters * dim));
  for (auto& c : centre) c = g(rng);
  s->table.dim = dim;
  for (int i = 0; i < n; ++i) {
    Episode e;
    e.id = 1 + i;
    e.robot = "r" + std::to_string(i % 100);
    e.label = i % 2 ? "odd" : "even";
    s->episodes.push_back(e);
    s->table.ids.push_back(e.id);
    s->table.labels.push_back(e.label);
    s->table.robots.push_back(e.robot);
    const int c = static_cast<int>(rng() % clusters);
    for (int j = 0; j < dim; ++j) s->table.data.push_back(centre[c * dim + j] + 0.3f * g(rng));
  }
  s->index_rows();
  RecallFilter one;
  one.robot = "r7";
  RecallFilter half;
  half.labels = {"odd"};
  const int queries = 100;
  std::vector<float> q;
  for (int i = 0; i < queries * dim; ++i)
    q.push_back(s->table.data[static_cast<size_t>(i) * 997 % s->table.data.size()] + 0.1f * g(rng));
  auto exact = Searcher::build(s, {}, std::nullopt);
  const auto want = exact->search(q.data(), queries, 1, one);
  for (const std::string kind : {"hnsw", "ivf"}) {
    SearcherOptions o;
    o.index = kind;
    std::unique_ptr<Searcher> sr;
    if (kind == "hnsw") {
      // A quick graph (a few seconds on 2 cores): the planner's answer at
      // 1 % does not depend on the graph's quality.
      HnswOptions ho;
      ho.m = 8;
      ho.ef_construction = 32;
      auto index = std::make_unique<HnswIndex>(dim, Metric::kCosine, ho);
      index->add(s->table.data.data(), s->table.ids.data(), n);
      sr = std::make_unique<Searcher>(s, o, std::nullopt, std::move(index));
    } else {
      sr = Searcher::build(s, o, std::nullopt);
    }
    const auto got = sr->search(q.data(), queries, 1, one);
    int same = 0;
    for (int i = 0; i < queries; ++i) {
      ASSERT_EQ(got[i].size(), 1u) << kind;
      EXPECT_EQ(got[i][0].episode->robot, "r7") << kind;
      same += got[i][0].id == want[i][0].id;
    }
    EXPECT_EQ(same, queries) << kind << ": recall@1 against exact filtered search";
    if (kind != "hnsw") continue;
    const auto wide = sr->search(q.data(), queries, 5, half);
    for (const auto& h : wide) {
      ASSERT_EQ(h.size(), 5u);
      for (const Hit& x : h) EXPECT_EQ(x.episode->label, "odd");
    }
  }
}

// A filter that follows the clusters: it keeps half of them, and every
// query lies in a rejected one, so its best allowed rows lie away from it,
// in cells the order of the centroids ranks poorly. IVF's visit continues
// into every cell whose radius bound could still beat the k-th row found,
// so it ranks as an exact scan of the allowed rows does.
TEST(Searcher, IvfFollowsAFilterThatRejectsTheQuerysOwnCluster) {
  const int n = 20000, dim = 64, clusters = 600;
  auto s = std::make_shared<MemorySnapshot>();
  std::mt19937 rng(5);
  std::normal_distribution<float> g;
  std::vector<float> centre(static_cast<size_t>(clusters * dim));
  for (auto& c : centre) c = g(rng);
  s->table.dim = dim;
  std::vector<int> cluster_of;
  for (int i = 0; i < n; ++i) {
    const int c = static_cast<int>(rng() % clusters);
    Episode e;
    e.id = 1 + i;
    e.label = c % 2 ? "odd" : "even";
    s->episodes.push_back(e);
    s->table.ids.push_back(e.id);
    s->table.labels.push_back(e.label);
    s->table.robots.push_back("r");
    cluster_of.push_back(c);
    for (int j = 0; j < dim; ++j) s->table.data.push_back(centre[c * dim + j] + 0.6f * g(rng));
  }
  s->index_rows();
  RecallFilter odd;
  odd.labels = {"odd"};
  std::vector<float> q;
  for (int i = 0; q.size() < 100u * dim; ++i)
    if (cluster_of[i] % 2 == 0)
      for (int j = 0; j < dim; ++j)
        q.push_back(s->table.data[static_cast<size_t>(i) * dim + j] + 0.2f * g(rng));
  auto exact = Searcher::build(s, {}, std::nullopt);
  SearcherOptions o;
  o.index = "ivf";
  auto ivf = Searcher::build(s, o, std::nullopt);
  const auto want = exact->search(q.data(), 100, 3, odd);
  const auto got = ivf->search(q.data(), 100, 3, odd);
  for (int i = 0; i < 100; ++i) EXPECT_EQ(ids_of(got[i]), ids_of(want[i])) << "query " << i;
}

TEST(Searcher, MinScoreOffsetAndDistinctSources) {
  auto s = snapshot();
  auto sr = Searcher::build(s, {}, std::nullopt);
  const std::vector<float> q(s->table.data.begin() + 16 * 9, s->table.data.begin() + 16 * 10);
  RecallFilter none;
  const auto all = sr->search(q.data(), 1, 20, none)[0];
  ASSERT_EQ(all.size(), 20u);
  EXPECT_EQ(all[0].id, 19);  // itself
  const auto paged = sr->search(q.data(), 1, 5, none, 3)[0];
  ASSERT_EQ(paged.size(), 5u);
  EXPECT_EQ(paged[0].id, all[3].id);
  RecallFilter cut;
  cut.min_score = all[6].score;
  EXPECT_EQ(sr->search(q.data(), 1, 20, cut)[0].size(), 7u);
  RecallFilter one;
  one.distinct_sources = true;
  const auto d = sr->search(q.data(), 1, 10, one)[0];
  ASSERT_EQ(d.size(), 10u);
  std::set<std::string> sources;
  for (const Hit& x : d) EXPECT_TRUE(sources.insert(x.episode->source).second);
  EXPECT_EQ(d[0].id, 19);
}

TEST(Searcher, PcaIsFittedOnTheSnapshotAndAppliedToQueries) {
  auto s = snapshot();
  SearcherOptions o;
  o.pca = parse_pca_spec("class-mean:2");
  auto pca = fit_pca(s->table, o.pca, "test memory");
  ASSERT_TRUE(pca);
  auto sr = Searcher::build(s, o, std::move(pca));
  EXPECT_EQ(sr->index().dim(), 2);
  const std::vector<float> q(s->table.data.begin(), s->table.data.begin() + 16);
  EXPECT_EQ(sr->search(q.data(), 1, 3, {})[0].size(), 3u);
  LatentTable one = s->table;
  for (auto& l : one.labels) l = "a";
  EXPECT_THROW(fit_pca(one, o.pca, "test memory"), Error);
  EXPECT_FALSE(fit_pca(one, parse_pca_spec("none"), "test memory"));
}

// HNSW stores 8-bit codes; the searcher asks it for candidates(k) hits and
// scores them again from the snapshot's latents, so a recall reports the
// exact index's hits and scores (at this size), with and without PCA.
TEST(Searcher, HnswHitsCarryTheExactIndexsScores) {
  auto s = snapshot();
  for (const std::string pca_spec : {"none", "class-mean:4"}) {
    SearcherOptions o;
    o.pca = parse_pca_spec(pca_spec);
    SearcherOptions e = o;
    o.index = "hnsw";
    e.index = "exact";
    auto hnsw = Searcher::build(s, o, fit_pca(s->table, o.pca, "test memory"));
    auto exact = Searcher::build(s, e, fit_pca(s->table, e.pca, "test memory"));
    ASSERT_TRUE(hnsw->index().rounded_scores());
    for (int row : {0, 7, 123}) {
      const std::vector<float> q(s->table.data.begin() + 16 * row, s->table.data.begin() + 16 * (row + 1));
      const auto a = hnsw->search(q.data(), 1, 6, {})[0], b = exact->search(q.data(), 1, 6, {})[0];
      ASSERT_EQ(ids_of(a), ids_of(b)) << pca_spec << " row " << row;
      for (size_t j = 0; j < a.size(); ++j)
        EXPECT_NEAR(a[j].score, b[j].score, 1e-5) << pca_spec << " row " << row;
      EXPECT_NEAR(a[0].score, 1.0, 1e-5) << pca_spec;  // the episode itself, not 1 +- the codes' rounding
    }
  }
}

TEST(RecallFilter, TimesAreIsoPrefixesOrRefused) {
  for (const std::string ok : {"2026", "2026-", "2026-12", "2026-12-16", "2026-12-16T10", "2026-12-16T10:05",
                               "2026-12-16T10:05:00", "2026-12-16T10:05:00Z"})
    EXPECT_TRUE(is_iso_time_prefix(ok)) << ok;
  for (const std::string bad : {"", "26", "2026-1", "2026/12/16", "yesterday", "2026-12-16 10:00",
                                "2026-12-16T10:05:00+01:00", "2026-12-16T1"})
    EXPECT_FALSE(is_iso_time_prefix(bad)) << bad;
  RecallFilter f;
  f.until = "16.12.2026";
  try {
    f.check_times("--since", "--until");
    ADD_FAILURE() << "a time in another form was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--until '16.12.2026'"), std::string::npos) << e.what();
  }
  f.until = "2026-12-16";
  EXPECT_NO_THROW(f.check_times());
}

TEST(EpisodeJson, EveryFrontEndWritesTheSameFields) {
  Episode e;
  e.id = 4;
  e.label = "wave";
  e.clip_id = "c4";
  e.source = "/v/4.webm";
  e.split = "train";
  e.start_s = 1.5;
  e.created_at = "2026-12-16T10:00:00Z";
  e.robot = "arm-2";
  const nlohmann::json j = episode_json(e);
  std::set<std::string> keys;
  for (const auto& [k, v] : j.items()) keys.insert(k);
  EXPECT_EQ(keys, (std::set<std::string>{"id", "label", "clip_id", "source", "split", "start_s", "end_s",
                                         "created_at", "robot"}));
  EXPECT_EQ(j["start_s"], 1.5);
  EXPECT_TRUE(j["end_s"].is_null());
  Match m;
  m.rank = 2;
  m.id = 4;
  m.score = 0.5f;
  m.label = e.label, m.clip_id = e.clip_id, m.source = e.source, m.split = e.split;
  m.start_s = e.start_s, m.created_at = e.created_at, m.robot = e.robot;
  nlohmann::json mj = match_json(m);
  EXPECT_EQ(mj["rank"], 2);
  EXPECT_EQ(mj["score"], 0.5f);
  EXPECT_EQ(mj["robot"], "arm-2");
  mj.erase("rank");
  mj.erase("score");
  EXPECT_EQ(mj, j);  // a match is its episode plus rank and score
  EXPECT_EQ(match_json(e, 2, 0.5f), match_json(m));
}

}  // namespace
}  // namespace episodic
