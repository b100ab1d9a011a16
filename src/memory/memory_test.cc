// Recall by latent (exact / IVF, with and without PCA), key frames, pictures
// and the .npy export (loaded back with NumPy).
#include "memory/memory.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <random>
#include <regex>
#include <sstream>

#include "memory/key_frames.h"
#include "memory/testing/pg_server.h"
#include "util/npy.h"
#include "testing/python.h"
#include "testing/temp_dir.h"
#include "util/error.h"
#include "util/file_util.h"

namespace episodic {
namespace {

using testing::TempDir;

constexpr int64_t kDim = 24;

// 4 classes of 10 episodes each, clustered around a class centre.
std::filesystem::path labelled_memory(const TempDir& dir, std::vector<std::vector<float>>* out) {
  const auto db = dir / "m.db";
  MemoryHeader h;
  h.latent_dim = kDim;
  h.model_fingerprint = "abcdefabcdefabcd";
  MemoryStore s = MemoryStore::create_or_open(db, h);
  std::mt19937 rng(5);
  std::normal_distribution<float> g;
  std::vector<std::vector<float>> centres(4, std::vector<float>(kDim));
  for (auto& c : centres)
    for (auto& v : c) v = g(rng);
  std::vector<NewEpisode> batch;
  for (int i = 0; i < 40; ++i) {
    NewEpisode e;
    e.source = "/clips/" + std::to_string(i) + ".webm";
    e.clip_id = std::to_string(i);
    e.label = "class" + std::to_string(i % 4);
    for (int64_t j = 0; j < kDim; ++j) e.latent.push_back(centres[i % 4][j] + 0.2f * g(rng));
    if (out) out->push_back(e.latent);
    batch.push_back(std::move(e));
    if (batch.size() == 8) {
      s.insert_batch(batch);
      batch.clear();
    }
  }
  return db;
}

TEST(Memory, RecallFindsTheEpisodeItselfAndItsClass) {
  TempDir dir;
  std::vector<std::vector<float>> latents;
  Memory mem = Memory::open(labelled_memory(dir, &latents));
  for (const std::string pca : {"none", "5", "class-mean:10"}) {
    for (const std::string index : {"exact", "ivf", "hnsw"}) {
      RecallOptions opt;
      opt.top = 3;
      opt.pca = pca;
      opt.index = index;
      opt.nprobe = 1000;  // all cells: exact results to compare
      auto m = mem.recall(latents[6], opt);
      ASSERT_EQ(m.size(), 3u) << pca << " " << index;
      EXPECT_EQ(m[0].id, 7) << pca << " " << index;  // episode 6 has id 7
      EXPECT_NEAR(m[0].score, 1.0, 1e-4);
      EXPECT_EQ(m[0].rank, 1);
      EXPECT_EQ(m[2].rank, 3);
      for (const auto& x : m) EXPECT_EQ(x.label, "class2") << pca << " " << index;
      EXPECT_GE(m[0].score, m[1].score);
      EXPECT_GE(m[1].score, m[2].score);
      EXPECT_EQ(m[0].source, "/clips/6.webm");
    }
  }
  // Euclidean: the episode itself at distance 0.
  RecallOptions e;
  e.metric = Metric::kEuclidean;
  auto m = mem.recall(latents[0], e);
  EXPECT_EQ(m[0].id, 1);
  EXPECT_NEAR(m[0].score, 0.0, 1e-3);
  EXPECT_LE(m[0].score, m[1].score);
}

TEST(Memory, ClassMeanPcaIsStoredCappedAndRefittedWhenTheMemoryChanges) {
  TempDir dir;
  const auto db = labelled_memory(dir, nullptr);
  Memory mem = Memory::open(db);
  auto pca = mem.transform(parse_pca_spec("class-mean:200"));
  ASSERT_TRUE(pca);
  EXPECT_EQ(pca->components(), 3);  // 4 classes → at most 3 components
  EXPECT_EQ(pca->fitted_on(), 4);
  auto blob = mem.store().get_blob("pca/class-mean:200");
  ASSERT_TRUE(blob);
  EXPECT_EQ(blob->stamp, mem.store().content_stamp());
  // A memory opened later reads the stored transform.
  Memory again = Memory::open(db);
  auto loaded = again.transform(parse_pca_spec("class-mean:200"));
  EXPECT_EQ(loaded->axes().data, pca->axes().data);
  // A fifth class changes the fit.
  NewEpisode e;
  e.source = "/clips/new.webm";
  e.label = "class4";
  e.latent.assign(kDim, 3.0f);
  again.store().insert_batch({e});
  auto refit = again.transform(parse_pca_spec("class-mean:200"));
  EXPECT_EQ(refit->components(), 4);
}

TEST(Memory, ClassMeanPcaNeedsLabels) {
  TempDir dir;
  MemoryHeader h;
  h.latent_dim = 4;
  h.model_fingerprint = "f";
  MemoryStore s = MemoryStore::create_or_open(dir / "u.db", h);
  NewEpisode a, b;
  a.source = "a";
  a.latent = {1, 2, 3, 4};
  b.source = "b";
  b.latent = {4, 3, 2, 1};
  s.insert_batch({a, b});
  Memory mem = Memory::open(dir / "u.db");
  RecallOptions opt;
  opt.pca = "class-mean:2";
  EXPECT_THROW(mem.recall({1, 2, 3, 4}, opt), Error);
  opt.pca = "1";
  EXPECT_EQ(mem.recall({1, 2, 3, 4}, opt).size(), 2u);
}

TEST(Memory, IvfIndexIsSavedBesideTheDatabaseAndReused) {
  TempDir dir;
  std::vector<std::vector<float>> latents;
  const auto db = labelled_memory(dir, &latents);
  Memory mem = Memory::open(db);
  RecallOptions opt;
  opt.index = "ivf";
  mem.recall(latents[0], opt);
  std::vector<std::filesystem::path> files;
  for (const auto& f : std::filesystem::directory_iterator(index_folder(db))) files.push_back(f);
  ASSERT_EQ(files.size(), 1u);
  EXPECT_EQ(files[0].extension(), ".faiss");
  Memory again = Memory::open(db);
  EXPECT_EQ(again.recall(latents[0], opt)[0].id, 1);
}

TEST(Memory, ASavedGraphIsSearchedWithTheCurrentEfSearch) {
  // ef_search is how a query searches, not part of the graph: a graph saved
  // with another one (an older version's default; here 1, in its
  // description) is searched with today's. With ef_search 1 a greedy walk of
  // this graph misses many first matches.
  TempDir dir;
  const auto db = dir / "m.db";
  MemoryHeader h;
  h.latent_dim = kDim;
  h.model_fingerprint = "abcdefabcdefabcd";
  std::mt19937 rng(11);
  std::normal_distribution<float> g;
  {
    MemoryStore s = MemoryStore::create_or_open(db, h);
    std::vector<NewEpisode> batch;
    for (int i = 0; i < 3000; ++i) {
      NewEpisode e;
      e.source = "/clips/" + std::to_string(i) + ".webm";
      e.clip_id = std::to_string(i);
      e.label = "class0";
      for (int64_t j = 0; j < kDim; ++j) e.latent.push_back(g(rng));
      batch.push_back(std::move(e));
      if (batch.size() == 500) {
        s.insert_batch(batch);
        batch.clear();
      }
    }
  }
  std::vector<std::vector<float>> queries(200, std::vector<float>(kDim));
  for (auto& q : queries)
    for (float& v : q) v = g(rng);
  RecallOptions hnsw;
  hnsw.index = "hnsw";
  hnsw.top = 1;
  RecallOptions exact = hnsw;
  exact.index = "exact";
  Memory::open(db).recall(queries[0], hnsw);  // builds and saves the graph
  std::filesystem::path meta;
  for (const auto& f : std::filesystem::directory_iterator(index_folder(db))) {
    const std::string name = f.path().filename().string();
    if (name.size() > 10 && name.compare(name.size() - 10, 10, ".hnsw.json") == 0) meta = f.path();
  }
  ASSERT_FALSE(meta.empty());
  const std::string text = read_file(meta);
  const std::string edited = std::regex_replace(text, std::regex("\"ef_search\":\\s*[0-9]+"),
                                                "\"ef_search\": 1");
  ASSERT_NE(edited, text);
  write_file_atomic(meta, edited);
  Memory mem = Memory::open(db);
  int same = 0;
  for (const auto& q : queries) same += mem.recall(q, hnsw)[0].id == mem.recall(q, exact)[0].id;
  EXPECT_EQ(same, 200);
}

TEST(Memory, HnswIndexIsSavedAndUpdatedAsEpisodesComeAndGo) {
  TempDir dir;
  std::vector<std::vector<float>> latents;
  const auto db = labelled_memory(dir, &latents);
  RecallOptions opt;
  opt.index = "hnsw";
  opt.top = 1;
  auto saved = [&] {
    std::vector<std::string> names;
    for (const auto& f : std::filesystem::directory_iterator(index_folder(db)))
      names.push_back(f.path().filename().string());
    std::sort(names.begin(), names.end());
    return names;
  };
  {
    Memory mem = Memory::open(db);
    EXPECT_EQ(mem.recall(latents[3], opt)[0].id, 4);
    const std::string rev = mem.store().content_stamp();
    EXPECT_EQ(saved(), (std::vector<std::string>{"hnsw-cosine-none-" + rev + ".hnsw",
                                                 "hnsw-cosine-none-" + rev + ".hnsw.json"}));
    // Changes while the memory is open: the graph in memory is updated.
    EXPECT_TRUE(mem.store().remove(4));
    NewEpisode e;
    e.source = "/clips/new.webm";
    e.label = "class9";
    e.latent.assign(kDim, 0.0f);
    e.latent[0] = 50.0f;
    const int64_t added = mem.store().insert_batch({e})[0];
    EXPECT_NE(mem.recall(latents[3], opt)[0].id, 4);
    EXPECT_EQ(mem.recall(e.latent, opt)[0].id, added);
    EXPECT_EQ(saved().size(), 2u);  // the older graph replaced
    EXPECT_EQ(saved()[0], "hnsw-cosine-none-" + mem.store().content_stamp() + ".hnsw");
  }
  // Changes by another process while no one recalls: the saved graph is
  // loaded and brought up to date from the change log.
  {
    MemoryStore other = MemoryStore::open(db);
    EXPECT_TRUE(other.remove(9));
  }
  Memory again = Memory::open(db);
  EXPECT_NE(again.recall(latents[8], opt)[0].id, 9);
  EXPECT_EQ(again.recall(latents[10], opt)[0].id, 11);
  EXPECT_EQ(saved()[0], "hnsw-cosine-none-" + again.store().content_stamp() + ".hnsw");
  // A damaged graph is rebuilt, never searched.
  const auto graph = index_folder(db) / saved()[0];
  std::filesystem::resize_file(graph, 100);
  Memory third = Memory::open(db);
  EXPECT_EQ(third.recall(latents[10], opt)[0].id, 11);
  EXPECT_GT(std::filesystem::file_size(graph), 100u);
}

TEST(Memory, HnswIndexOfAPostgresqlMemoryIsKeptInTheUserCache) {
  TempDir dir;
  testing::PgServer pg;
  const std::string url = pg.create_database("h");
  MemoryHeader h;
  h.latent_dim = 8;
  h.model_fingerprint = "f";
  std::vector<NewEpisode> batch;
  for (int i = 0; i < 30; ++i) {
    NewEpisode e;
    e.source = "/clips/" + std::to_string(i);
    for (int j = 0; j < 8; ++j) e.latent.push_back(static_cast<float>(std::sin(i * 1.3 + j * 0.7)));
    batch.push_back(e);
  }
  MemoryStore::create_or_open(url, h).insert_batch(batch);
  const char* old = std::getenv("XDG_CACHE_HOME");
  const std::string saved_env = old ? old : "";
  ::setenv("XDG_CACHE_HOME", (dir / "cache").c_str(), 1);
  RecallOptions opt;
  opt.index = "hnsw";
  opt.top = 1;
  {
    Memory mem = Memory::open(url);
    EXPECT_EQ(mem.recall(batch[7].latent, opt)[0].id, 8);
    const auto folder = index_cache_folder(mem.store());
    EXPECT_EQ(folder.parent_path(), dir / "cache" / "episodic" / "index");
    int graphs = 0;
    for (const auto& f : std::filesystem::directory_iterator(folder))
      graphs += f.path().extension() == ".hnsw";
    EXPECT_EQ(graphs, 1);
    EXPECT_TRUE(mem.store().remove(8));
  }
  Memory again = Memory::open(url);  // the saved graph, updated from the log
  EXPECT_NE(again.recall(batch[7].latent, opt)[0].id, 8);
  EXPECT_EQ(again.recall(batch[20].latent, opt)[0].id, 21);
  if (old) ::setenv("XDG_CACHE_HOME", saved_env.c_str(), 1);
  else ::unsetenv("XDG_CACHE_HOME");
}

TEST(Memory, AutoIndexChoosesBySize) {
  EXPECT_EQ(resolve_index_kind("auto", 1000, 2000), "exact");
  EXPECT_EQ(resolve_index_kind("auto", 40000, 2000), "hnsw");
  EXPECT_EQ(resolve_index_kind("auto", 40000, 384), "exact");
  EXPECT_EQ(resolve_index_kind("auto", 200000, 384), "hnsw");
  EXPECT_EQ(resolve_index_kind("ivf", 1, 1), "ivf");
  EXPECT_THROW(resolve_index_kind("annoy", 1, 1), Error);
  TempDir dir;
  std::vector<std::vector<float>> latents;
  Memory mem = Memory::open(labelled_memory(dir, &latents));
  RecallOptions opt;
  opt.index = "auto";
  EXPECT_EQ(mem.recall(latents[5], opt)[0].id, 6);
  EXPECT_FALSE(std::filesystem::exists(index_folder(dir / "m.db")));  // exact: nothing saved
}

TEST(Memory, QueryOfTheWrongSizeAndBadOptions) {
  TempDir dir;
  Memory mem = Memory::open(labelled_memory(dir, nullptr));
  EXPECT_THROW(mem.recall(std::vector<float>(kDim - 1), {}), Error);
  RecallOptions opt;
  opt.top = 0;
  EXPECT_THROW(mem.recall(std::vector<float>(kDim), opt), Error);
  EXPECT_THROW(parse_pca_spec("class-mean:x"), Error);
  EXPECT_THROW(parse_pca_spec("-3"), Error);
  EXPECT_EQ(parse_pca_spec("7").name(), "pca:7");
  EXPECT_EQ(parse_pca_spec("class-mean:50").name(), "class-mean:50");
}

Clip gradient_clip(int frames, int h, int w) {
  Clip c;
  c.frames = frames;
  c.height = h;
  c.width = w;
  c.rgb.resize(static_cast<size_t>(frames) * h * w * 3);
  for (int t = 0; t < frames; ++t)
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        uint8_t* p = c.frame(t) + (y * w + x) * 3;
        p[0] = static_cast<uint8_t>(t * 40);
        p[1] = static_cast<uint8_t>(y * 255 / h);
        p[2] = static_cast<uint8_t>(x * 255 / w);
      }
  return c;
}

TEST(KeyFrames, EncodeDecodeAndSheet) {
  TempDir dir;
  Clip c = gradient_clip(5, 64, 128);
  KeyFrameOptions o;
  o.max_side = 32;
  o.format = "png";
  auto kf = make_key_frames(c, o);
  ASSERT_EQ(kf.size(), 3u);
  EXPECT_EQ(kf[0].index, 0);
  EXPECT_EQ(kf[1].index, 2);
  EXPECT_EQ(kf[2].index, 4);
  Clip d = decode_key_frame(kf[2], "episode 1");
  EXPECT_EQ(d.width, 32);
  EXPECT_EQ(d.height, 16);
  EXPECT_NEAR(d.frame(0)[0], 160, 2);  // red channel = t * 40 for t = 4
  EXPECT_THROW(decode_key_frame({0, "jpg", "nope"}, "episode 2"), Error);
  Clip row;
  append_frames(row, d);
  append_frames(row, decode_key_frame(kf[0], "episode 1"));
  EXPECT_EQ(row.frames, 2);
  write_sheet(dir / "sheet.png", {{"query", c}, {"#1 class2\n0.93", row}}, 48);
  cv::Mat img = cv::imread((dir / "sheet.png").string());
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.rows, 2 * (48 + 4) + 4);
}

TEST(Npy, LoadsWithNumpy) {
  auto py = testing::find_python({"numpy"});
  ASSERT_TRUE(py)
      << "no Python with NumPy (tried /usr/bin/python3, python3); scripts/setup.sh installs python3-numpy";
  TempDir dir;
  const int64_t rows = 7, cols = 33;
  std::vector<float> v(rows * cols);
  for (size_t i = 0; i < v.size(); ++i) v[i] = 0.25f * static_cast<float>(i) - 3.0f;
  write_npy(dir / "a.npy", v.data(), rows, cols);
  const std::string out = testing::run_python(
      *py,
      "import numpy as np\n"
      "a = np.load('a.npy')\n"
      "print(a.dtype, a.shape[0], a.shape[1], repr(float(a[3, 5])), repr(float(a.sum())))\n",
      dir.path);
  std::istringstream in(out);
  std::string dtype;
  int64_t r = 0, c = 0;
  double a35 = 0, sum = 0;
  in >> dtype >> r >> c >> a35 >> sum;
  EXPECT_EQ(dtype, "float32");
  EXPECT_EQ(r, rows);
  EXPECT_EQ(c, cols);
  EXPECT_DOUBLE_EQ(a35, v[3 * cols + 5]);
  double want = 0;
  for (float x : v) want += x;
  EXPECT_NEAR(sum, want, 1e-3);
}

}  // namespace
}  // namespace episodic
