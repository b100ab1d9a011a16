// Forgetting: what each rule selects on a synthetic memory, and a SQLite
// memory's saved HNSW graph and IVF files after a forget. (Both stores'
// removal, change log and vacuum: memory_store_test's Forget test.)
#include "memory/forget.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <functional>
#include <map>
#include <set>

#include "memory/memory.h"
#include "testing/temp_dir.h"

namespace episodic {
namespace {

// 40 episodes: labels a/b, robots r0/r1, one per hour from 2026-12-01T00,
// 4-d latents; sources s0..s9 (4 episodes each).
std::shared_ptr<MemorySnapshot> snapshot() {
  auto s = std::make_shared<MemorySnapshot>();
  s->table.dim = 4;
  for (int i = 0; i < 40; ++i) {
    Episode e;
    e.id = 1 + i;
    e.label = i % 2 ? "b" : "a";
    e.robot = i % 4 < 2 ? "r0" : "r1";
    e.source = "/v/s" + std::to_string(i % 10) + ".webm";
    char t[32];
    std::snprintf(t, sizeof t, "2026-12-%02dT%02d:00:00Z", 1 + i / 24, i % 24);
    e.created_at = t;
    s->episodes.push_back(e);
    s->table.ids.push_back(e.id);
    s->table.labels.push_back(e.label);
    s->table.robots.push_back(e.robot);
    for (int j = 0; j < 4; ++j) s->table.data.push_back(static_cast<float>((i * 7 + j * 3) % 11) - 5.0f);
  }
  s->index_rows();
  return s;
}

std::set<int64_t> ids_where(const MemorySnapshot& s, const std::function<bool(const Episode&)>& f) {
  std::set<int64_t> out;
  for (const Episode& e : s.episodes)
    if (f(e)) out.insert(e.id);
  return out;
}

std::set<int64_t> as_set(const std::vector<int64_t>& v) { return {v.begin(), v.end()}; }

TEST(Forget, OlderThanForgetsWhatCameBeforeTheCut) {
  auto s = snapshot();
  ForgetOptions o;
  o.older_than = "2026-12-02";
  ForgetPlan p = plan_forget(*s, o);
  EXPECT_EQ(as_set(p.ids), ids_where(*s, [](const Episode& e) { return e.created_at < "2026-12-02"; }));
  EXPECT_EQ(p.retention, static_cast<int64_t>(p.ids.size()));
  // A duration counts back from now.
  o.older_than = "10h";
  o.now = "2026-12-02T15:00:00Z";
  p = plan_forget(*s, o);
  EXPECT_EQ(p.cut, "2026-12-02T05:00:00Z");
  EXPECT_EQ(as_set(p.ids), ids_where(*s, [](const Episode& e) { return e.created_at < "2026-12-02T05"; }));
  // Within a scope only.
  o.scope.robot = "r1";
  p = plan_forget(*s, o);
  EXPECT_EQ(as_set(p.ids), ids_where(*s, [](const Episode& e) {
              return e.robot == "r1" && e.created_at < "2026-12-02T05";
            }));
  EXPECT_EQ(p.considered, 20);
}

TEST(Forget, KeepLastKeepsTheNewestOfEachGroupAndCombinesWithAge) {
  auto s = snapshot();
  ForgetOptions o;
  o.keep_last = 3;
  ForgetPlan p = plan_forget(*s, o);
  // Per label: the newest three of each label stay.
  std::set<int64_t> kept;
  for (const Episode& e : s->episodes)
    if (!as_set(p.ids).count(e.id)) kept.insert(e.id);
  std::map<std::string, std::vector<int64_t>> newest;
  for (auto it = s->episodes.rbegin(); it != s->episodes.rend(); ++it)
    if (newest[it->label].size() < 3) newest[it->label].push_back(it->id);
  std::set<int64_t> want;
  for (auto& [l, v] : newest) want.insert(v.begin(), v.end());
  EXPECT_EQ(kept, want);
  o.keep_last_per = ForgetOptions::kPerRobot;
  p = plan_forget(*s, o);
  EXPECT_EQ(static_cast<int64_t>(p.ids.size()), 40 - 2 * 3);
  // With an age: the newest 3 survive however old; recent ones all stay.
  o.keep_last_per = ForgetOptions::kPerLabel;
  o.older_than = "2026-12-01T12";
  p = plan_forget(*s, o);
  EXPECT_EQ(as_set(p.ids), ids_where(*s, [](const Episode& e) { return e.created_at < "2026-12-01T12"; }));
  o.older_than = "2026-12-03";  // after every episode: only the newest 3 of each label stay
  p = plan_forget(*s, o);
  EXPECT_EQ(static_cast<int64_t>(p.ids.size()), 40 - 6);
  o.keep_last = 0;
  EXPECT_EQ(plan_forget(*s, o).ids.size(), 40u);
}

TEST(Forget, MergeDuplicatesKeepsTheEarliestOfOneSource) {
  auto s = snapshot();
  // Source s3 holds ids 4, 14, 24, 34: make 24 and 34 near-copies of 14, and
  // 14's latent unlike 4's; another source gets a copy of 14 too (kept:
  // duplicates are of one source only).
  auto row = [&](int64_t id) { return s->table.data.data() + s->row.at(id) * 4; };
  const float base[4] = {1, 2, 3, 4}, other[4] = {-4, 1, -2, 0.5f};
  std::copy(other, other + 4, row(4));
  std::copy(base, base + 4, row(14));
  const float near[4] = {1.01f, 2, 3, 4};
  std::copy(near, near + 4, row(24));
  std::copy(base, base + 4, row(34));
  std::copy(base, base + 4, row(15));  // source s4
  ForgetOptions o;
  o.merge_duplicates = 0.999;
  ForgetPlan p = plan_forget(*s, o);
  EXPECT_EQ(p.ids, (std::vector<int64_t>{24, 34}));
  EXPECT_EQ(p.duplicates, 2);
  EXPECT_EQ(p.retention, 0);
  o.merge_duplicates = 1.0;  // exact copies only
  EXPECT_EQ(plan_forget(*s, o).ids, (std::vector<int64_t>{34}));
}

TEST(Forget, ScopeAloneForgetsItAndNothingIsRefused) {
  auto s = snapshot();
  ForgetOptions o;
  o.scope.labels = {"a"};
  o.scope.robot = "r0";
  EXPECT_EQ(as_set(plan_forget(*s, o).ids),
            ids_where(*s, [](const Episode& e) { return e.label == "a" && e.robot == "r0"; }));
  EXPECT_THROW(plan_forget(*s, ForgetOptions{}), Error);
  ForgetOptions bad;
  bad.older_than = "last tuesday";
  try {
    plan_forget(*s, bad);
    ADD_FAILURE() << "a bad --older-than was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--older-than 'last tuesday'"), std::string::npos) << e.what();
  }
  bad.older_than = "";
  bad.merge_duplicates = 1.5;
  EXPECT_THROW(plan_forget(*s, bad), Error);
  bad.merge_duplicates.reset();
  bad.keep_last = -2;
  EXPECT_THROW(plan_forget(*s, bad), Error);
}

TEST(Forget, SavedHnswGraphIsUpdatedAndStaleIvfFilesGo) {
  testing::TempDir dir;
  const auto db = dir / "m.db";
  MemoryHeader h;
  h.latent_dim = 8;
  h.model_fingerprint = "00000000000000aa";
  h.model_name = "tiny";
  {
    MemoryStore st = MemoryStore::create_or_open(db, h);
    std::vector<NewEpisode> batch;
    for (int i = 0; i < 200; ++i) {
      NewEpisode e;
      e.source = "/v/" + std::to_string(i) + ".webm";
      e.label = i % 2 ? "b" : "a";
      for (int j = 0; j < 8; ++j) e.latent.push_back(static_cast<float>((i * 13 + j * 5) % 17) - 8.0f);
      batch.push_back(e);
    }
    st.insert_batch(batch);
  }
  std::vector<float> q(8, 1.0f);
  RecallOptions ro;
  ro.top = 200;
  ro.key_frames = false;
  {
    Memory m = Memory::open(db);
    ro.index = "hnsw";
    ASSERT_EQ(m.recall(q, ro).size(), 200u);  // saves the graph
    ro.index = "ivf";
    m.recall(q, ro);  // saves an IVF file for this content
  }
  auto files = [&](const std::string& prefix) {
    std::vector<std::string> f;
    for (const auto& e : std::filesystem::directory_iterator(index_folder(db)))
      if (e.path().filename().string().rfind(prefix, 0) == 0 && e.path().extension() != ".json")
        f.push_back(e.path().filename().string());
    return f;
  };
  const auto hnsw_before = files("hnsw-");
  ASSERT_EQ(hnsw_before.size(), 1u);
  ASSERT_EQ(files("ivf-").size(), 1u);

  MemoryStore st = MemoryStore::open(db);
  ForgetOptions o;
  o.scope.labels = {"b"};
  ForgetStats dry = forget(st, o, true);
  EXPECT_EQ(dry.plan.ids.size(), 100u);
  EXPECT_EQ(dry.removed, 0);
  EXPECT_EQ(st.size(), 200);
  const int64_t seq = st.change_seq();
  ForgetStats done = forget(st, o);
  EXPECT_EQ(done.removed, 100);
  EXPECT_EQ(done.episodes_after, 100);
  EXPECT_EQ(st.change_seq(), seq + 1);  // one transaction
  const MemoryChanges c = st.changes_since(seq);
  EXPECT_EQ(c.changes.size(), 100u);
  for (const MemoryChange& ch : c.changes) EXPECT_TRUE(ch.removed);
  EXPECT_EQ(as_set([&] {
              std::vector<int64_t> v;
              for (const MemoryChange& ch : c.changes) v.push_back(ch.id);
              return v;
            }()),
            as_set(done.plan.ids));
  // The graph was brought to the new revision (not left for the next recall)
  // and the IVF file of the old content is gone.
  const auto hnsw_after = files("hnsw-");
  ASSERT_EQ(hnsw_after.size(), 1u);
  EXPECT_NE(hnsw_after[0], hnsw_before[0]);
  EXPECT_NE(hnsw_after[0].find("rev" + std::to_string(st.change_seq())), std::string::npos) << hnsw_after[0];
  EXPECT_TRUE(files("ivf-").empty());
  Memory m = Memory::open(db);
  ro.index = "hnsw";
  const auto hits = m.recall(q, ro);
  EXPECT_EQ(hits.size(), 100u);
  for (const Match& x : hits) EXPECT_EQ(x.label, "a");
}

}  // namespace
}  // namespace episodic
