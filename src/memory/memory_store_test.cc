// The store, one typed suite run against both backends (a SQLite file and a
// throw-away PostgreSQL server): round trips, skipping, identity and version
// checks, migration from schema 1, provenance, the change log and followers,
// concurrent readers and writers, a real SIGKILL of a writer. Then what only
// one backend has: damaged SQLite files, a checked-in schema-1 file; server
// restarts, dropped connections and passwords for PostgreSQL.
#include "memory/memory_store.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <fstream>
#include <functional>
#include <iostream>
#include <memory>
#include <mutex>
#include <set>
#include <thread>

#include "memory/alerts.h"
#include "memory/backup.h"
#include "memory/forget.h"
#include "memory/memory.h"
#include "memory/memory_copy.h"
#include "memory/store_backend.h"
#include "memory/testing/pg_server.h"
#include "testing/temp_dir.h"
#include "util/error.h"

#ifndef EPISODIC_TESTDATA
#error "EPISODIC_TESTDATA must name src/memory/testdata"
#endif

namespace episodic {
namespace {

using testing::TempDir;

MemoryHeader header(int64_t dim, const std::string& fp = "00000000000000aa") {
  MemoryHeader h;
  h.latent_dim = dim;
  h.model_fingerprint = fp;
  h.model_checkpoint = "/models/tiny.pt";
  h.model_name = "tiny";
  return h;
}

NewEpisode episode(int i, int64_t dim, const std::string& label = "") {
  NewEpisode e;
  e.source = "/clips/clip" + std::to_string(i) + ".webm";
  e.clip_id = "clip" + std::to_string(i);
  e.label = label;
  e.latent.resize(static_cast<size_t>(dim));
  for (int64_t j = 0; j < dim; ++j) e.latent[j] = static_cast<float>(i * 100 + j);
  e.key_frames.push_back({0, "png", "PNGBYTES" + std::to_string(i)});
  return e;
}

std::vector<NewEpisode> batch_of(int first, int n, int64_t dim) {
  std::vector<NewEpisode> b;
  for (int i = first; i < first + n; ++i) b.push_back(episode(i, dim));
  return b;
}

void exec_sqlite(const std::filesystem::path& db, const std::string& sql) {
  sqlite3* h = nullptr;
  ASSERT_EQ(sqlite3_open(db.c_str(), &h), SQLITE_OK);
  char* err = nullptr;
  const int rc = sqlite3_exec(h, sql.c_str(), nullptr, nullptr, &err);
  const std::string msg = err ? err : "";
  sqlite3_free(err);
  sqlite3_close(h);
  ASSERT_EQ(rc, SQLITE_OK) << msg;
}

// The error every bad memory must give: an episodic::Error, one line, naming it.
template <typename F>
void expect_one_line_error(F&& f, const std::string& memory, const std::string& part) {
  try {
    f();
    ADD_FAILURE() << "no error for " << memory;
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
    EXPECT_NE(msg.find(memory), std::string::npos) << msg;
    EXPECT_NE(msg.find(part), std::string::npos) << msg;
    std::cout << "  error: " << msg << "\n";
  }
}

std::string read_bytes(const std::filesystem::path& f) {
  std::ifstream in(f, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

Alert alert(const std::string& name, std::vector<float> latent, double min_score,
            const std::string& fp = "00000000000000aa") {
  Alert a;
  a.name = name;
  a.latent = std::move(latent);
  a.model_fingerprint = fp;
  a.min_score = min_score;
  a.query = name + ".webm";
  return a;
}

// ---- the two backends ---------------------------------------------------------

// One server per test process, started on first use; only this process stops it.
testing::PgServer& pg() {
  static std::unique_ptr<testing::PgServer> server = std::make_unique<testing::PgServer>();
  return *server;
}

struct SqliteBackend {
  static constexpr const char* kName = "Sqlite";
  TempDir dir;
  int n = 0;
  /// A locator where no memory exists yet.
  std::string fresh() { return (dir / ("m" + std::to_string(++n) + ".db")).string(); }
  void exec(const std::string& loc, const std::string& sql) { exec_sqlite(loc, sql); }
  std::string bytes_literal(const std::string& hex) { return "x'" + hex + "'"; }
  void set_version(const std::string& loc, int v) { exec(loc, "PRAGMA user_version = " + std::to_string(v)); }
  void create_at(const std::string& loc, const MemoryHeader& h, int version) {
    create_sqlite(parse_memory_locator(loc), h, version);
  }
  void ids_inserted(const std::string&) {}  // AUTOINCREMENT follows explicit ids
};

struct PostgresBackend {
  static constexpr const char* kName = "Postgres";
  std::string fresh() {
    static int n = 0;  // databases are per server, i.e. per process
    return pg().create_database("m" + std::to_string(getpid()) + "_" + std::to_string(++n));
  }
  static std::string db_of(const std::string& loc) {
    const size_t a = loc.find(":///") + 4;
    return loc.substr(a, loc.find('?') - a);
  }
  void exec(const std::string& loc, const std::string& sql) { pg().sql(db_of(loc), sql); }
  std::string bytes_literal(const std::string& hex) { return "'\\x" + hex + "'::bytea"; }
  void set_version(const std::string& loc, int v) {
    exec(loc, "UPDATE meta SET value = '" + std::to_string(v) + "' WHERE key = 'schema_version'");
  }
  void create_at(const std::string& loc, const MemoryHeader& h, int version) {
    create_postgres(parse_memory_locator(loc), h, version, MemoryStore::Options{});
  }
  /// After rows with explicit ids: the sequence past them, as the store keeps it.
  void ids_inserted(const std::string& loc) {
    exec(loc, "SELECT setval(pg_get_serial_sequence('episodes', 'id'), (SELECT MAX(id) FROM episodes))");
  }
};

template <typename B>
class StoreTest : public ::testing::Test {
 protected:
  B backend;
};

struct BackendNames {
  template <typename B>
  static std::string GetName(int) {
    return B::kName;
  }
};
using Backends = ::testing::Types<SqliteBackend, PostgresBackend>;
TYPED_TEST_SUITE(StoreTest, Backends, BackendNames);

TYPED_TEST(StoreTest, RoundTripSkipAndRemove) {
  const std::string db = this->backend.fresh();
  {
    MemoryStore s = MemoryStore::create_or_open(db, header(8));
    EXPECT_EQ(s.size(), 0);
    EXPECT_EQ(s.schema_version(), kMemorySchemaVersion);
    NewEpisode seg = episode(2, 8, "push");
    seg.start_s = 1.5;
    seg.end_s = 3.0;
    seg.start_frame = 18;
    seg.end_frame = 36;
    auto ids = s.insert_batch({episode(1, 8, "wave"), seg});
    ASSERT_EQ(ids.size(), 2u);
    EXPECT_EQ(s.get(ids[1], false)->start_frame, std::optional<int64_t>(18));  // schema 3: the frame range
    EXPECT_EQ(s.get(ids[1], false)->end_frame, std::optional<int64_t>(36));
    EXPECT_FALSE(s.get(ids[0], false)->start_frame);
    EXPECT_EQ(s.size(), 2);
    EXPECT_TRUE(s.contains(source_key("/clips/clip1.webm", {}, {})));
    EXPECT_TRUE(s.contains(source_key("/clips/clip2.webm", 1.5, 3.0)));
    EXPECT_FALSE(s.contains(source_key("/clips/clip2.webm", {}, {})));
    // Re-inserting a stored source is skipped (-1), a new one is stored.
    auto again = s.insert_batch({episode(1, 8), episode(3, 8)});
    EXPECT_EQ(again[0], -1);
    EXPECT_GT(again[1], ids[1]);
    EXPECT_EQ(s.size(), 3);
  }
  MemoryStore s = MemoryStore::open(db);
  EXPECT_EQ(s.header().latent_dim, 8);
  EXPECT_EQ(s.header().model_fingerprint, "00000000000000aa");
  EXPECT_EQ(s.header().model_name, "tiny");
  EXPECT_EQ(s.header().model_checkpoint, "/models/tiny.pt");
  EXPECT_FALSE(s.header().created_at.empty());
  auto e = s.get(2, true);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->label, "push");
  EXPECT_EQ(e->clip_id, "clip2");
  ASSERT_TRUE(e->start_s && e->end_s);
  EXPECT_DOUBLE_EQ(*e->start_s, 1.5);
  EXPECT_EQ(e->latent, episode(2, 8).latent);
  ASSERT_EQ(e->key_frames.size(), 1u);
  EXPECT_EQ(e->key_frames[0].bytes, "PNGBYTES2");
  EXPECT_FALSE(s.get(99, false));
  LatentTable t = s.latents();
  ASSERT_EQ(t.size(), 3);
  EXPECT_EQ(t.labels[0], "wave");
  EXPECT_EQ(t.data[8], 200.0f);
  const std::string stamp = s.content_stamp();
  EXPECT_TRUE(s.remove(1));
  EXPECT_FALSE(s.remove(1));
  EXPECT_NE(s.content_stamp(), stamp);
  EXPECT_EQ(s.size(), 2);
  EXPECT_EQ(s.list().front().id, 2);
  EXPECT_EQ(s.integrity_check(), "ok");
}

// Latents are stored as their float32 bytes: any bit pattern comes back the same.
TYPED_TEST(StoreTest, LatentsAndSegmentsAreByteExact) {
  const std::string db = this->backend.fresh();
  MemoryStore s = MemoryStore::create_or_open(db, header(6));
  NewEpisode e = episode(1, 6);
  e.latent = {0.1f, -0.0f, 1e-38f, 3.4028235e38f, 1.17549435e-38f / 4, -123.456789f};
  e.start_s = 0.1 + 0.2;  // not a short decimal
  e.end_s = 1.0 / 3.0;
  e.key_frames = {{0, "jpg", std::string("\0\xff\x01binary\0", 10)}, {4, "png", "x"}};
  const int64_t id = s.insert_batch({e})[0];
  auto back = MemoryStore::open(db).get(id, true);
  ASSERT_TRUE(back);
  ASSERT_EQ(back->latent.size(), 6u);
  EXPECT_EQ(std::memcmp(back->latent.data(), e.latent.data(), 6 * sizeof(float)), 0);
  EXPECT_EQ(*back->start_s, *e.start_s);
  EXPECT_EQ(*back->end_s, *e.end_s);
  ASSERT_EQ(back->key_frames.size(), 2u);
  EXPECT_EQ(back->key_frames[0].bytes, e.key_frames[0].bytes);
  EXPECT_EQ(back->key_frames[1].index, 4);
  EXPECT_TRUE(s.contains(source_key(e.source, e.start_s, e.end_s)));
}

TYPED_TEST(StoreTest, WrongLatentSizeIsRefusedAndNothingStored) {
  const std::string db = this->backend.fresh();
  MemoryStore s = MemoryStore::create_or_open(db, header(8));
  expect_one_line_error(
      [&] {
        s.insert_batch({episode(1, 8), episode(2, 7)});
      },
      s.path().string(), "has a latent of 7 floats, the memory holds 8-d latents");
  EXPECT_EQ(s.size(), 0);
}

TYPED_TEST(StoreTest, StoredLatentOfWrongSizeGivesOneLineError) {
  const std::string db = this->backend.fresh();
  MemoryStore::create_or_open(db, header(8)).insert_batch({episode(1, 8)});
  this->backend.exec(
      db, "UPDATE episodes SET latent = " + this->backend.bytes_literal("00000000") + " WHERE id = 1");
  MemoryStore s = MemoryStore::open(db);
  expect_one_line_error([&] { s.latents(); }, s.path().string(), "episode 1 has a latent of 4 bytes");
  expect_one_line_error([&] { s.get(1, false); }, s.path().string(), "expected 8 floats");
  EXPECT_NE(s.integrity_check().find("episode 1 has a latent of 4 bytes"), std::string::npos)
      << s.integrity_check();
}

TYPED_TEST(StoreTest, OtherModelIsRefusedNamingTheMemorysModel) {
  const std::string db = this->backend.fresh();
  MemoryStore::create_or_open(db, header(8, "1111111111111111"));
  expect_one_line_error([&] { MemoryStore::create_or_open(db, header(8, "2222222222222222")); },
                        redact_locator(db), "1111111111111111");
  expect_one_line_error([&] { MemoryStore::create_or_open(db, header(9, "1111111111111111")); },
                        redact_locator(db), "holds 8-d latents");
}

TYPED_TEST(StoreTest, NewerSchemaVersionIsRefused) {
  const std::string db = this->backend.fresh();
  MemoryStore::create_or_open(db, header(4));
  this->backend.set_version(db, 7);
  expect_one_line_error([&] { MemoryStore::open(db); }, redact_locator(db), "schema version 7");
  expect_one_line_error([&] { MemoryStore::open(db, MemoryStore::read_only()); }, redact_locator(db),
                        "this episodic reads versions 1 to " + std::to_string(kMemorySchemaVersion));
}

TYPED_TEST(StoreTest, BlobsCarryTheirStamp) {
  MemoryStore s = MemoryStore::create_or_open(this->backend.fresh(), header(4));
  EXPECT_FALSE(s.get_blob("pca/none"));
  s.put_blob("pca/class-mean:3", {s.content_stamp(), std::string("by\0tes", 6)});
  auto b = s.get_blob("pca/class-mean:3");
  ASSERT_TRUE(b);
  EXPECT_EQ(b->bytes, std::string("by\0tes", 6));
  EXPECT_EQ(b->stamp, s.content_stamp());
  s.insert_batch({episode(1, 4)});
  EXPECT_NE(s.get_blob("pca/class-mean:3")->stamp, s.content_stamp());
  s.put_blob("pca/class-mean:3", {s.content_stamp(), "new"});
  EXPECT_EQ(s.get_blob("pca/class-mean:3")->bytes, "new");
}

TYPED_TEST(StoreTest, ProvenanceIsStoredShownAndFilteredInRecall) {
  const std::string db = this->backend.fresh();
  {
    MemoryStore s = MemoryStore::create_or_open(db, header(4));
    std::vector<NewEpisode> b;
    for (int i = 0; i < 6; ++i) {
      NewEpisode e = episode(i, 4, i % 2 ? "push" : "pull");
      e.robot = i < 4 ? "arm-a" : "arm-b";
      b.push_back(e);
    }
    s.insert_batch(b);
  }
  MemoryStore s = MemoryStore::open(db, MemoryStore::read_only());
  EXPECT_EQ(s.get(1, false)->robot, "arm-a");
  EXPECT_EQ(s.list().back().robot, "arm-b");
  EXPECT_EQ(s.latents().robots,
            (std::vector<std::string>{"arm-a", "arm-a", "arm-a", "arm-a", "arm-b", "arm-b"}));
  Memory m = Memory::open(db);
  RecallOptions opt;
  opt.top = 10;
  const std::vector<float> q = episode(5, 4).latent;  // arm-b's
  EXPECT_EQ(m.recall(q, opt).size(), 6u);
  opt.filter.robot = "arm-a";
  auto a = m.recall(q, opt);
  ASSERT_EQ(a.size(), 4u);
  for (const Match& x : a) EXPECT_EQ(x.robot, "arm-a");
  opt.filter.robot = "arm-b";
  auto b = m.recall(q, opt);
  ASSERT_EQ(b.size(), 2u);
  EXPECT_EQ(b[0].id, 6);
  EXPECT_EQ(b[0].robot, "arm-b");
  opt.filter.robot = "nobody";
  EXPECT_TRUE(m.recall(q, opt).empty());
}

// A memory of schema 1 (as every memory was before provenance): read as it is
// when opened read-only, migrated in one recorded transaction when opened for
// writing, and nothing it held changes.
TYPED_TEST(StoreTest, Version1IsReadAsItIsAndMigratedWhenWritten) {
  const std::string db = this->backend.fresh();
  this->backend.create_at(db, header(4), 1);
  const std::string lat = this->backend.bytes_literal("0000803f000000400000404000008040");  // 1 2 3 4
  this->backend.exec(db,
                     "INSERT INTO episodes(id, source_key, source, clip_id, label, split, latent, "
                     "model_fingerprint, created_at) VALUES (7, '/v1/a.webm', '/v1/a.webm', 'a', "
                     "'wave', 'train', " +
                         lat +
                         ", '00000000000000aa', '2026-01-02T03:04:05Z');"
                         "INSERT INTO key_frames VALUES (7, 0, 'png', " +
                         this->backend.bytes_literal("89504e47") +
                         ");"
                         "UPDATE meta SET value = '5' WHERE key = 'revision'");
  this->backend.ids_inserted(db);
  {
    MemoryStore r = MemoryStore::open(db, MemoryStore::read_only());
    EXPECT_EQ(r.schema_version(), 1);
    EXPECT_TRUE(r.migrations().empty());
    auto e = r.get(7, true);
    ASSERT_TRUE(e);
    EXPECT_EQ(e->robot, "");
    EXPECT_EQ(e->latent, (std::vector<float>{1, 2, 3, 4}));
    EXPECT_EQ(r.latents().robots, std::vector<std::string>{""});
    EXPECT_EQ(r.change_seq(), 5);
    EXPECT_TRUE(r.changes_since(4).reset);  // schema 1 has no change log
  }
  {  // still version 1: reading changed nothing
    MemoryStore r = MemoryStore::open(db, MemoryStore::read_only());
    EXPECT_EQ(r.schema_version(), 1);
  }
  MemoryStore w = MemoryStore::open(db);
  EXPECT_EQ(w.schema_version(), kMemorySchemaVersion);
  const auto mig = w.migrations();
  ASSERT_EQ(mig.size(), static_cast<size_t>(kMemorySchemaVersion - 1));
  EXPECT_NE(mig.at("2").find("from version 1"), std::string::npos) << mig.at("2");
  auto e = w.get(7, true);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->latent, (std::vector<float>{1, 2, 3, 4}));
  EXPECT_EQ(e->created_at, "2026-01-02T03:04:05Z");
  EXPECT_EQ(e->label, "wave");
  EXPECT_EQ(e->key_frames.at(0).bytes, "\x89PNG");
  EXPECT_EQ(w.change_seq(), 5);
  EXPECT_TRUE(w.changes_since(4).reset);   // before the log starts
  EXPECT_FALSE(w.changes_since(5).reset);  // from the migration on
  NewEpisode n = episode(1, 4);
  n.robot = "arm-a";
  const int64_t id = w.insert_batch({n})[0];
  EXPECT_GT(id, 7);
  MemoryChanges c = w.changes_since(5);
  ASSERT_EQ(c.changes.size(), 1u);
  EXPECT_EQ(c.changes[0].id, id);
  EXPECT_EQ(MemoryStore::open(db, MemoryStore::read_only()).get(id, false)->robot, "arm-a");
  EXPECT_EQ(w.integrity_check(), "ok");
}

// Saved queries: stored whole, unique by name, validated, counted by
// alerts_seq() (which leaves the episodes' change_seq() and stamp alone).
TYPED_TEST(StoreTest, AlertsRoundTripAreUniqueAndCountedApartFromEpisodes) {
  const std::string db = this->backend.fresh();
  MemoryStore w = MemoryStore::create_or_open(db, header(4));
  w.insert_batch(batch_of(0, 2, 4));
  const int64_t seq = w.change_seq();
  const std::string stamp = w.content_stamp();
  EXPECT_EQ(w.alerts_seq(), 0);
  EXPECT_TRUE(w.alerts().empty());
  Alert a = alert("door opens", {0.5f, -1.25f, 3.0f, 1e-7f}, 0.875);
  a.label = "door";
  a.robot = "arm-a";
  a.source_prefix = "/cams/";
  a.created_at = "2026-12-24T01:02:03Z";
  ASSERT_TRUE(w.add_alert(a));
  EXPECT_FALSE(w.add_alert(alert("door opens", {1, 1, 1, 1}, 0.1)));  // the name is taken: unchanged
  ASSERT_TRUE(w.add_alert(alert("arm", {1, 0, 0, 0}, -0.5)));
  EXPECT_EQ(w.alerts_seq(), 2);
  EXPECT_EQ(w.change_seq(), seq);
  EXPECT_EQ(w.content_stamp(), stamp);  // transforms and index files stay valid

  MemoryStore r = MemoryStore::open(db, MemoryStore::read_only());
  const auto got = r.alerts();
  ASSERT_EQ(got.size(), 2u);
  EXPECT_EQ(got[0].name, "arm");  // by name
  const Alert& d = got[1];
  EXPECT_EQ(d.name, "door opens");
  EXPECT_EQ(d.latent, a.latent);  // byte-exact
  EXPECT_EQ(d.min_score, 0.875);
  EXPECT_EQ(d.model_fingerprint, "00000000000000aa");
  EXPECT_EQ(d.label, "door");
  EXPECT_EQ(d.robot, "arm-a");
  EXPECT_EQ(d.source_prefix, "/cams/");
  EXPECT_EQ(d.query, "door opens.webm");
  EXPECT_EQ(d.created_at, "2026-12-24T01:02:03Z");
  EXPECT_FALSE(got[0].created_at.empty());  // set when not given
  EXPECT_EQ(r.alerts_seq(), 2);

  // Refused, naming the memory and what is wrong; nothing stored.
  expect_one_line_error([&] { w.add_alert(alert("short", {1, 2}, 0.5)); }, redact_locator(db), "2 floats");
  expect_one_line_error([&] { w.add_alert(alert("far", {1, 2, 3, 4}, 1.5)); }, redact_locator(db), "[-1, 1]");
  expect_one_line_error([&] { w.add_alert(alert("", {1, 2, 3, 4}, 0.5)); }, redact_locator(db), "1 to 128");
  expect_one_line_error(
      [&] {
        w.add_alert(alert("other", {1, 2, 3, 4}, 0.5, "00000000000000bb"));
      },
      redact_locator(db), "fingerprint 00000000000000bb");
  expect_one_line_error(
      [&] {
        w.add_alert(alert("nan", {1, NAN, 3, 4}, 0.5));
      },
      redact_locator(db), "non-finite");
  expect_one_line_error(
      [&] {
        r.add_alert(alert("ro", {1, 2, 3, 4}, 0.5));
      },
      redact_locator(db), "read-only");
  EXPECT_EQ(w.alerts().size(), 2u);
  EXPECT_EQ(w.alerts_seq(), 2);

  EXPECT_TRUE(w.remove_alert("arm"));
  EXPECT_FALSE(w.remove_alert("arm"));
  EXPECT_EQ(w.alerts_seq(), 3);
  ASSERT_EQ(r.alerts().size(), 1u);
  EXPECT_EQ(r.alerts()[0].name, "door opens");
  EXPECT_EQ(w.integrity_check(), "ok");
}

// A memory of the previous schema (3) keeps every episode, its segment and
// the change log's reach when it is migrated to saved alerts in place; read
// only, it is read as it is and has none.
TYPED_TEST(StoreTest, Version3MigratesToAlertsInPlaceLosingNothing) {
  const std::string db3 = this->backend.fresh();
  this->backend.create_at(db3, header(4), 3);
  const std::string lat = this->backend.bytes_literal("0000803f000000400000404000008040");  // 1 2 3 4
  this->backend.exec(db3,
                     "INSERT INTO episodes(id, source_key, source, start_s, end_s, clip_id, label, split, "
                     "latent, model_fingerprint, created_at, robot, start_frame, end_frame) VALUES (4, "
                     "'/s/a.webm#1.000000-2.000000', '/s/a.webm', 1, 2, 'a', 'wave', 'train', " +
                         lat +
                         ", '00000000000000aa', '2026-01-02T03:04:05Z', 'arm-a', 12, 24);"
                         "INSERT INTO changes(seq, episode_id, op) VALUES (1, 4, 'add');"
                         "UPDATE meta SET value = '1' WHERE key = 'revision'");
  this->backend.ids_inserted(db3);
  {
    MemoryStore r = MemoryStore::open(db3, MemoryStore::read_only());
    EXPECT_EQ(r.schema_version(), 3);
    EXPECT_TRUE(r.alerts().empty());
    EXPECT_EQ(r.alerts_seq(), 0);
  }
  EXPECT_EQ(MemoryStore::open(db3, MemoryStore::read_only()).schema_version(), 3);  // unchanged
  MemoryStore w = MemoryStore::open(db3);
  EXPECT_EQ(w.schema_version(), 4);
  ASSERT_EQ(w.migrations().count("4"), 1u);
  EXPECT_NE(w.migrations().at("4").find("from version 3"), std::string::npos);
  auto e = w.get(4, false);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->latent, (std::vector<float>{1, 2, 3, 4}));
  EXPECT_EQ(e->robot, "arm-a");
  EXPECT_EQ(e->start_frame, std::optional<int64_t>(12));
  EXPECT_EQ(e->created_at, "2026-01-02T03:04:05Z");
  EXPECT_EQ(w.change_seq(), 1);
  EXPECT_FALSE(w.changes_since(0).reset);  // the log still reaches back
  EXPECT_EQ(w.alerts_seq(), 0);
  EXPECT_TRUE(w.add_alert(alert("wave", {1, 2, 3, 4}, 0.99)));
  EXPECT_EQ(w.alerts_seq(), 1);
  EXPECT_EQ(MemoryStore::open(db3, MemoryStore::read_only()).alerts().at(0).name, "wave");
  EXPECT_EQ(w.integrity_check(), "ok");
}

TYPED_TEST(StoreTest, ChangeLogAndFollowers) {
  const std::string db = this->backend.fresh();
  MemoryStore w = MemoryStore::create_or_open(db, header(4));
  MemoryStore f = MemoryStore::open(db, MemoryStore::read_only());
  const int64_t seq0 = f.change_seq();
  EXPECT_EQ(seq0, 0);
  EXPECT_FALSE(f.wait_for_change(seq0, 50));
  auto ids = w.insert_batch(batch_of(0, 3, 4));
  w.remove(ids[1]);
  MemoryChanges c = f.changes_since(seq0);
  EXPECT_FALSE(c.reset);
  EXPECT_EQ(c.seq, 2);
  ASSERT_EQ(c.changes.size(), 4u);
  EXPECT_EQ(c.changes[0].id, ids[0]);
  EXPECT_FALSE(c.changes[0].removed);
  EXPECT_EQ(c.changes[3].id, ids[1]);
  EXPECT_TRUE(c.changes[3].removed);
  EXPECT_EQ(c.changes[3].seq, 2);
  EXPECT_TRUE(f.changes_since(c.seq).changes.empty());
  EXPECT_TRUE(f.changes_since(99).reset);  // ahead of the memory: reload

  // A follower waiting in another thread is woken by a writer's commit.
  std::atomic<bool> woke{false};
  std::thread follower([&] {
    MemoryStore r = MemoryStore::open(db, MemoryStore::read_only());
    woke = r.wait_for_change(c.seq, 10000);
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(150));
  const auto t0 = std::chrono::steady_clock::now();
  w.insert_batch(batch_of(10, 1, 4));
  follower.join();
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_TRUE(woke);
  std::cout << "  follower woke " << ms << " ms after the commit began\n";
  EXPECT_EQ(f.changes_since(c.seq).changes.size(), 1u);
}

// Copying keeps ids; the next new episode still gets a fresh id.
// memory forget's removal: one transaction, one change_seq() step, every id
// in the change log; the space given back by SQLite's VACUUM (PostgreSQL
// leaves it to autovacuum and says so by returning false).
TYPED_TEST(StoreTest, RemoveBatchIsOneLoggedTransactionAndVacuumReclaims) {
  const std::string db = this->backend.fresh();
  MemoryStore s = MemoryStore::create_or_open(db, header(256));
  for (int b = 0; b < 4; ++b) s.insert_batch(batch_of(1 + b * 100, 100, 256));
  ASSERT_EQ(s.size(), 400);
  const int64_t before_bytes = s.disk_bytes();
  EXPECT_GT(before_bytes, 400 * 256 * 4);
  const int64_t seq = s.change_seq();
  std::vector<int64_t> ids;
  for (int64_t id = 1; id <= 400; id += 2) ids.push_back(id);
  ids.push_back(9999);  // not stored: skipped
  ids.push_back(3);     // repeated: once
  EXPECT_EQ(s.remove_batch(ids), 200);
  EXPECT_EQ(s.size(), 200);
  EXPECT_EQ(s.change_seq(), seq + 1);
  const MemoryChanges c = s.changes_since(seq);
  ASSERT_EQ(c.changes.size(), 200u);
  std::set<int64_t> logged;
  for (const MemoryChange& ch : c.changes) {
    EXPECT_TRUE(ch.removed);
    EXPECT_EQ(ch.seq, seq + 1);
    logged.insert(ch.id);
  }
  EXPECT_EQ(logged, std::set<int64_t>(ids.begin(), ids.end() - 2));
  for (int64_t id : ids) EXPECT_FALSE(s.get(id, true)) << id;
  EXPECT_TRUE(s.get(2, true));
  EXPECT_EQ(s.remove_batch({1, 3}), 0);  // already gone: nothing logged
  EXPECT_EQ(s.change_seq(), seq + 1);
  const bool compacted = s.vacuum();
  EXPECT_EQ(compacted, s.locator().is_file());
  if (compacted) EXPECT_LT(s.disk_bytes(), before_bytes);
  EXPECT_EQ(s.size(), 200);
  EXPECT_EQ(s.integrity_check(), "ok");
  EXPECT_EQ(s.get(2, true)->latent, episode(2, 256).latent);
}

// memory backup / restore on both stores: a backup file with the source's
// count and checksum, restored to a new memory of either store, restore onto
// an existing memory refused without --force, a damaged backup refused.
TYPED_TEST(StoreTest, BackupAndRestoreAreCheckedAndRefuseToOverwrite) {
  TempDir dir;
  const std::string db = this->backend.fresh();
  {
    MemoryStore s = MemoryStore::create_or_open(db, header(16));
    s.insert_batch(batch_of(1, 30, 16));
    s.remove(7);  // ids keep their gaps
    ASSERT_TRUE(s.add_alert(alert("door", episode(3, 16).latent, 0.9)));
  }
  const LatentTable src = MemoryStore::open(db).latents();
  BackupOptions bo;
  bo.progress = false;
  const auto file = dir / "b.db";
  const BackupStats b = backup_memory(db, file, bo);
  EXPECT_EQ(b.episodes, 29);
  EXPECT_EQ(b.checksum, latent_checksum(src));
  EXPECT_EQ(b.schema_version, kMemorySchemaVersion);
  EXPECT_EQ(MemoryStore::open(file).get(12, true)->key_frames.size(), 1u);
  expect_one_line_error([&] { backup_memory(db, file, bo); }, file.string(), "--force");
  bo.force = true;
  EXPECT_EQ(backup_memory(db, file, bo).checksum, b.checksum);  // replaced
  bo.force = false;

  const std::string fresh = this->backend.fresh();
  const BackupStats r = restore_memory(file, fresh, bo);
  EXPECT_EQ(r.episodes, 29);
  EXPECT_EQ(r.checksum, b.checksum);
  {
    MemoryStore m = MemoryStore::open(fresh);
    EXPECT_EQ(m.get(12, false)->source, "/clips/clip12.webm");
    EXPECT_FALSE(m.get(7, false));
    EXPECT_FALSE(m.get_blob("backup"));  // a memory, not a backup
    const auto alerts = m.alerts();      // saved queries travel with the episodes
    ASSERT_EQ(alerts.size(), 1u);
    EXPECT_EQ(alerts[0].name, "door");
    EXPECT_EQ(alerts[0].latent, episode(3, 16).latent);
  }
  expect_one_line_error([&] { restore_memory(file, fresh, bo); }, redact_locator(fresh), "--force");
  // With --force the memory is replaced by the backup's content.
  MemoryStore(MemoryStore::open(fresh)).insert_batch(batch_of(100, 3, 16));
  bo.force = true;
  EXPECT_EQ(restore_memory(file, fresh, bo).episodes, 29);
  EXPECT_EQ(MemoryStore::open(fresh).size(), 29);
  bo.force = false;

  // A backup changed after it was written is refused, naming it.
  exec_sqlite(file, "DELETE FROM episodes WHERE id = 3");
  expect_one_line_error([&] { restore_memory(file, this->backend.fresh(), bo); }, file.string(),
                        "changed or damaged");
}

// kill -9 during memory forget: all of the plan or none of it is removed,
// and the change log says exactly what went.
TEST(Forget, SigkillRemovesAllOrNothing) {
  TempDir dir;
  const auto db = dir / "m.db";
  const int64_t dim = 64;
  {
    MemoryStore s = MemoryStore::create_or_open(db, header(dim));
    for (int b = 0; b < 40; ++b) s.insert_batch(batch_of(b * 500, 500, dim));
  }
  const int64_t seq = MemoryStore::open(db).change_seq();
  int killed = 0;
  for (int delay_ms : {5, 20, 60, 150}) {
    MemoryStore before = MemoryStore::open(db);
    const int64_t n = before.size();
    const pid_t child = fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      MemoryStore w = MemoryStore::open(db);
      ForgetOptions o;
      o.keep_last = n / 2;  // every episode is unlabelled: one group
      forget(w, o);
      _exit(0);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
    kill(child, SIGKILL);
    int status = 0;
    ASSERT_EQ(waitpid(child, &status, 0), child);
    killed += WIFSIGNALED(status);
    MemoryStore s = MemoryStore::open(db);
    const int64_t left = s.size();
    EXPECT_TRUE(left == n || left == n - (n - n / 2)) << "half a forget: " << left << " of " << n;
    int64_t logged = 0;
    for (const MemoryChange& c : s.changes_since(seq).changes) logged += c.removed;
    EXPECT_EQ(logged, 20000 - left);
    EXPECT_EQ(s.integrity_check(), "ok");
  }
  std::cout << "  " << killed << " of 4 forgets were killed before they finished\n";
}

// A backup keeps an old memory's schema version (pages copied); restoring it
// migrates the restored copy, never the backup. A backup of a newer version
// is refused, naming the version.
TEST(Backup, OtherSchemaVersionsAreMigratedOrRefusedNamingTheVersion) {
  TempDir dir;
  const auto old = dir / "v1.db";
  create_sqlite(parse_memory_locator(old.string()), header(4), 1);
  exec_sqlite(
      old,
      "INSERT INTO episodes(id, source_key, source, clip_id, label, split, latent, model_fingerprint, "
      "created_at) VALUES (7, '/v1/a.webm', '/v1/a.webm', 'a', 'wave', 'train', "
      "x'0000803f000000400000404000008040', '00000000000000aa', '2026-01-02T03:04:05Z')");
  BackupOptions bo;
  bo.progress = false;
  const BackupStats b = backup_memory(old.string(), dir / "b.db", bo);
  EXPECT_EQ(b.schema_version, 1);
  EXPECT_EQ(MemoryStore::open(old, MemoryStore::read_only()).schema_version(), 1);  // the source untouched
  const BackupStats r = restore_memory(dir / "b.db", (dir / "r.db").string(), bo);
  EXPECT_EQ(r.schema_version, kMemorySchemaVersion);
  EXPECT_EQ(r.checksum, b.checksum);
  EXPECT_EQ(MemoryStore::open(dir / "b.db", MemoryStore::read_only()).schema_version(),
            1);  // the backup untouched
  exec_sqlite(dir / "b.db", "PRAGMA user_version = 99");
  expect_one_line_error([&] { restore_memory(dir / "b.db", (dir / "r2.db").string(), bo); },
                        (dir / "b.db").string(), "99");
  EXPECT_FALSE(std::filesystem::exists(dir / "r2.db"));
}

// A backup taken while another process commits batches is one commit's
// memory: whole batches only, checked against itself in the same snapshot.
TEST(Backup, IsConsistentWhileAWriterCommits) {
  TempDir dir;
  const auto db = dir / "m.db";
  const int64_t dim = 512, per = 10;
  MemoryStore::create_or_open(db, header(dim)).insert_batch(batch_of(0, 200, dim));
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    MemoryStore w = MemoryStore::open(db);
    for (int b = 0; b < 400; ++b) w.insert_batch(batch_of(1000 + b * per, per, dim));
    _exit(0);
  }
  BackupOptions bo;
  bo.progress = false;
  bo.force = true;
  std::set<int64_t> seen;
  for (int i = 0; i < 5; ++i) {
    const BackupStats b = backup_memory(db.string(), dir / "b.db", bo);
    EXPECT_EQ((b.episodes - 200) % per, 0) << "half a batch in the backup";
    MemoryStore c = MemoryStore::open(dir / "b.db", MemoryStore::read_only());
    EXPECT_EQ(latent_checksum(c.latents()), b.checksum);
    EXPECT_EQ(c.integrity_check(), "ok");
    seen.insert(b.episodes);
  }
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  std::cout << "  backups saw " << seen.size() << " different sizes while the writer ran\n";
}

// kill -9 during a backup leaves the destination as it was: absent, or the
// previous backup whole; the next backup removes the killed one's temporary
// file.
TEST(Backup, SigkillLeavesNoHalfFileAtTheDestination) {
  TempDir dir;
  const auto db = dir / "m.db";
  const int64_t dim = 2000;
  {
    MemoryStore s = MemoryStore::create_or_open(db, header(dim));
    for (int b = 0; b < 20; ++b) s.insert_batch(batch_of(b * 100, 100, dim));
  }
  BackupOptions bo;
  bo.progress = false;
  const auto dest = dir / "b.db";
  for (const bool previous : {false, true}) {
    if (previous) backup_memory(db.string(), dest, bo);
    const std::string before = previous ? read_bytes(dest) : "";
    const pid_t child = fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      BackupOptions f = bo;
      f.force = true;
      try {
        backup_memory(db.string(), dest, f);
      } catch (...) {
        _exit(3);
      }
      _exit(0);
    }
    // Killed once its temporary file has appeared (mid-copy).
    bool started = false;
    for (int i = 0; i < 4000 && !started; ++i) {
      for (const auto& f : std::filesystem::directory_iterator(dir.path))
        started = started || f.path().filename().string().rfind("b.tmp.", 0) == 0;
      if (!started) std::this_thread::sleep_for(std::chrono::microseconds(500));
    }
    kill(child, SIGKILL);
    int status = 0;
    ASSERT_EQ(waitpid(child, &status, 0), child);
    if (previous) {
      EXPECT_EQ(read_bytes(dest), before) << "the previous backup was changed";
    } else if (WIFSIGNALED(status)) {
      EXPECT_FALSE(std::filesystem::exists(dest)) << "a half backup is at the destination";
    }
  }
  bo.force = true;
  const BackupStats b = backup_memory(db.string(), dest, bo);
  EXPECT_EQ(b.episodes, 2000);
  for (const auto& f : std::filesystem::directory_iterator(dir.path))
    EXPECT_NE(f.path().filename().string().rfind("b.tmp.", 0), 0u) << "left behind: " << f.path();
}

TYPED_TEST(StoreTest, GivenIdsAreKeptAndNeverReused) {
  MemoryStore s = MemoryStore::create_or_open(this->backend.fresh(), header(4));
  NewEpisode e = episode(1, 4);
  e.id = 40;
  e.created_at = "2025-05-05T05:05:05Z";
  EXPECT_EQ(s.insert_batch({e})[0], 40);
  EXPECT_EQ(s.get(40, false)->created_at, "2025-05-05T05:05:05Z");
  EXPECT_EQ(s.insert_batch({episode(2, 4)})[0], 41);
  NewEpisode clash = episode(3, 4);
  clash.id = 40;
  EXPECT_THROW(s.insert_batch({clash}), Error);
  EXPECT_EQ(s.size(), 2);
  EXPECT_EQ(s.integrity_check(), "ok");
}

TYPED_TEST(StoreTest, ReadersWorkWhileAnotherProcessWrites) {
  const std::string db = this->backend.fresh();
  MemoryStore::create_or_open(db, header(64));
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    int code = 0;
    try {
      MemoryStore w = MemoryStore::open(db);
      for (int b = 0; b < 30; ++b) {
        w.insert_batch(batch_of(b * 4, 4, 64));
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
      }
    } catch (...) {
      code = 3;
    }
    _exit(code);
  }
  int64_t last = 0, reads = 0;
  for (int status = 0;;) {
    MemoryStore r = MemoryStore::open(db, MemoryStore::read_only());
    LatentTable t = r.latents();
    EXPECT_EQ(t.size() % 4, 0) << "a reader saw half a batch";
    EXPECT_GE(t.size(), last);
    last = t.size();
    ++reads;
    if (waitpid(child, &status, WNOHANG) == child) {
      ASSERT_TRUE(WIFEXITED(status));
      EXPECT_EQ(WEXITSTATUS(status), 0);
      break;
    }
  }
  EXPECT_GT(reads, 1);
  EXPECT_EQ(MemoryStore::open(db).size(), 120);
}

// Four processes memorise the same 40 sources (batches of 5, each in its own
// order) into one memory: every source is stored once, by exactly one of
// them, and a reader never sees half a batch.
TYPED_TEST(StoreTest, FourWritersAtOnceLoseNothingAndStoreNothingTwice) {
  const std::string db = this->backend.fresh();
  constexpr int kWriters = 4, kBatches = 8, kPer = 5;
  MemoryStore::create_or_open(db, header(32));
  int pipefd[2];
  ASSERT_EQ(pipe(pipefd), 0);
  std::vector<pid_t> kids;
  for (int w = 0; w < kWriters; ++w) {
    const pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      close(pipefd[0]);
      int stored = 0;
      try {
        MemoryStore s = MemoryStore::open(db);
        for (int k = 0; k < kBatches; ++k) {
          const int b = (k * (2 * w + 1) + w) % kBatches;  // a different order per writer
          std::vector<NewEpisode> batch = batch_of(b * kPer, kPer, 32);
          for (auto& e : batch) e.robot = "robot-" + std::to_string(w);
          for (int64_t id : s.insert_batch(batch)) stored += id >= 0;
        }
      } catch (const std::exception& e) {
        std::fprintf(stderr, "writer %d: %s\n", w, e.what());
        _exit(3);
      }
      if (write(pipefd[1], &stored, sizeof(stored)) != sizeof(stored)) _exit(4);
      _exit(0);
    }
    kids.push_back(pid);
  }
  close(pipefd[1]);
  // Read while they write.
  {
    MemoryStore r = MemoryStore::open(db, MemoryStore::read_only());
    for (int i = 0; i < 200 && r.size() < kBatches * kPer; ++i) {
      EXPECT_EQ(r.latents().size() % kPer, 0) << "a reader saw half a batch";
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  }
  int total = 0;
  for (int w = 0; w < kWriters; ++w) {
    int n = 0;
    ASSERT_EQ(read(pipefd[0], &n, sizeof(n)), static_cast<ssize_t>(sizeof(n)));
    total += n;
  }
  close(pipefd[0]);
  for (pid_t k : kids) {
    int status = 0;
    ASSERT_EQ(waitpid(k, &status, 0), k);
    ASSERT_TRUE(WIFEXITED(status));
    EXPECT_EQ(WEXITSTATUS(status), 0);
  }
  EXPECT_EQ(total, kBatches * kPer) << "the writers' stored counts must add up to the sources";
  MemoryStore s = MemoryStore::open(db);
  EXPECT_EQ(s.size(), kBatches * kPer);
  std::set<std::string> sources;
  for (const Episode& e : s.list()) sources.insert(e.source);
  EXPECT_EQ(sources.size(), static_cast<size_t>(kBatches * kPer));
  // Each batch was stored whole by one writer.
  for (int b = 0; b < kBatches; ++b) {
    std::set<std::string> robots;
    for (const Episode& e : s.list())
      if (std::stoi(e.clip_id.substr(4)) / kPer == b) robots.insert(e.robot);
    EXPECT_EQ(robots.size(), 1u) << "batch " << b;
  }
  LatentTable t = s.latents();
  for (int64_t i = 0; i < t.size(); ++i) {
    const int src = std::stoi(s.get(t.ids[i], false)->clip_id.substr(4));
    EXPECT_EQ(t.data[i * 32 + 1], static_cast<float>(src * 100 + 1));
  }
  EXPECT_EQ(s.integrity_check(), "ok");
}

TYPED_TEST(StoreTest, SigkillLosesNoCommittedBatchAndRerunCompletes) {
  const std::string db = this->backend.fresh();
  const int64_t dim = 2000, per_batch = 8, batches = 200;
  MemoryStore::create_or_open(db, header(dim));
  int pipefd[2];
  ASSERT_EQ(pipe(pipefd), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {  // the writer: reports each batch after its commit returns
    close(pipefd[0]);
    MemoryStore w = MemoryStore::open(db);
    for (int b = 0; b < batches; ++b) {
      w.insert_batch(batch_of(b * per_batch, per_batch, dim));
      const char c = 1;
      if (write(pipefd[1], &c, 1) != 1) _exit(4);
    }
    _exit(0);
  }
  close(pipefd[1]);
  int reported = 0;
  char c;
  while (reported < 5 && read(pipefd[0], &c, 1) == 1) ++reported;
  ASSERT_EQ(kill(child, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status)) << "the writer finished before it was killed";
  while (read(pipefd[0], &c, 1) == 1) ++reported;  // commits reported before the kill
  close(pipefd[0]);

  MemoryStore s = MemoryStore::open(db);
  EXPECT_EQ(s.integrity_check(), "ok");
  const int64_t n = s.size();
  EXPECT_GE(n, reported * per_batch) << "a committed batch was lost";
  EXPECT_EQ(n % per_batch, 0) << "half a batch was stored";
  EXPECT_LT(n, batches * per_batch);
  LatentTable t = s.latents();
  for (int64_t i = 0; i < t.size(); ++i)  // every stored latent is intact
    EXPECT_EQ(t.data[i * dim + 1], static_cast<float>(i * 100 + 1));

  // Re-running over all sources skips the stored ones and completes the rest.
  for (int b = 0; b < batches; ++b) {
    std::vector<NewEpisode> batch;
    for (NewEpisode& e : batch_of(b * per_batch, per_batch, dim))
      if (!s.contains(source_key(e.source, e.start_s, e.end_s))) batch.push_back(std::move(e));
    if (!batch.empty()) s.insert_batch(batch);
  }
  EXPECT_EQ(s.size(), batches * per_batch);
  t = s.latents();
  for (int64_t i = 0; i < t.size(); ++i)
    EXPECT_EQ(t.data[i * dim + 1], static_cast<float>(i * 100 + 1)) << "episode " << t.ids[i];
}

// ---- locators -------------------------------------------------------------------

// The check: cosine of the episode's latent and each query's, announced at
// or above min_score, within the alert's scope; another model's alert never.
TEST(AlertSet, ScoresAreCosinesWithinScopeAndOtherModelsAreSkipped) {
  const MemoryHeader h = header(3);
  Alert near = alert("near", {2, 0, 0}, 0.7);
  Alert scoped = alert("scoped", {0, 1, 0}, 0.0);
  scoped.label = "door";
  scoped.source_prefix = "/cams/";
  Alert stale = alert("stale", {1, 0, 0}, -1.0, "00000000000000bb");
  const AlertSet set({near, scoped, stale}, h);
  EXPECT_EQ(set.size(), 2u);
  EXPECT_EQ(set.skipped(), std::vector<std::string>{"stale"});

  const std::vector<float> e = {3, 4, 0};  // cos with x = 0.6, with y = 0.8
  auto hits = set.check(e.data(), "door", "", "/cams/front.webm");
  ASSERT_EQ(hits.size(), 1u);  // 0.6 < 0.7: near is not announced
  EXPECT_EQ(hits[0].name, "scoped");
  EXPECT_NEAR(hits[0].score, 0.8f, 1e-6);
  EXPECT_TRUE(set.check(e.data(), "wave", "", "/cams/front.webm").empty());   // other label
  EXPECT_TRUE(set.check(e.data(), "door", "", "/other/front.webm").empty());  // other source
  const std::vector<float> x = {5, 1, 0};
  hits = set.check(x.data(), "", "", "/x.webm");
  ASSERT_EQ(hits.size(), 1u);
  EXPECT_EQ(hits[0].name, "near");
  EXPECT_NEAR(hits[0].score, 5 / std::sqrt(26.0), 1e-6);
  EXPECT_EQ(hits[0].min_score, 0.7);
  const std::vector<float> zero = {0, 0, 0};
  EXPECT_TRUE(set.check(zero.data(), "door", "", "/cams/a").empty());
  EXPECT_FALSE(alert_json(stale, h)["active"].get<bool>());
  EXPECT_EQ(alert_json(scoped, h)["scope"]["label"], "door");
}

TEST(MemoryLocator, SchemesAndPasswords) {
  EXPECT_TRUE(parse_memory_locator("robot.db").is_file());
  EXPECT_TRUE(parse_memory_locator("/data/a:b.db").is_file());
  EXPECT_TRUE(parse_memory_locator("run:3/robot.db").is_file());  // a colon, no scheme://
  EXPECT_FALSE(parse_memory_locator("postgresql:///memory?host=/run/postgresql").is_file());
  EXPECT_FALSE(parse_memory_locator("postgres://robot@db.lab:5432/memory").is_file());
  EXPECT_FALSE(parse_memory_locator("PostgreSQL://db/memory").is_file());
  for (const std::string bad : {"xyz://host/db", "sqlite:///a.db", "file://a.db"})
    expect_one_line_error([&] { parse_memory_locator(bad); }, bad, "unknown scheme");
  for (const std::string bad : {"postgresql:/postgres?host=/run/postgresql", "postgres:memory"})
    expect_one_line_error([&] { parse_memory_locator(bad); }, bad, "is not a PostgreSQL connection string");
  EXPECT_EQ(redact_locator("postgresql://robot:s3cr%40t@db:5432/m?sslmode=require"),
            "postgresql://robot:***@db:5432/m?sslmode=require");
  EXPECT_EQ(redact_locator("postgresql:///m?user=r&password=hunter2&host=/tmp"),
            "postgresql:///m?user=r&password=***&host=/tmp");
  EXPECT_EQ(redact_locator("postgresql://robot@db/m"), "postgresql://robot@db/m");
  EXPECT_EQ(parse_memory_locator("postgresql://u:pw@h/m").display, "postgresql://u:***@h/m");
  expect_one_line_error([&] { MemoryStore::open("xyz://a/b"); }, "xyz://a/b", "unknown scheme");
  expect_one_line_error([&] { MemoryStore::create_or_open("xyz://a/b", header(4)); }, "xyz://a/b",
                        "unknown scheme");
  EXPECT_FALSE(std::filesystem::exists("xyz:"));
}

// ---- SQLite files only -------------------------------------------------------------

TEST(SqliteStore, MissingForeignAndNotSqliteFiles) {
  TempDir dir;
  expect_one_line_error([&] { MemoryStore::open(dir / "none.db"); }, (dir / "none.db").string(),
                        "does not exist");
  std::ofstream(dir / "text.db") << "hello, this is not a database at all";
  expect_one_line_error([&] { MemoryStore::open(dir / "text.db"); }, (dir / "text.db").string(),
                        "not a SQLite database");
  std::ofstream(dir / "empty.db").close();
  expect_one_line_error([&] { MemoryStore::open(dir / "empty.db"); }, (dir / "empty.db").string(),
                        "not a SQLite database");
  exec_sqlite(dir / "other.db", "CREATE TABLE t(x); INSERT INTO t VALUES(1);");
  expect_one_line_error([&] { MemoryStore::open(dir / "other.db"); }, (dir / "other.db").string(),
                        "not an episodic memory");
}

// A memory file written by the schema-1 code (src/memory/testdata/memory_v1.db:
// 4 episodes stored, episode 2 removed, a PCA blob).
TEST(SqliteStore, CheckedInVersion1FileIsReadUnchangedAndMigrated) {
  TempDir dir;
  const auto db = dir / "v1.db";
  std::filesystem::copy_file(std::filesystem::path(EPISODIC_TESTDATA) / "memory_v1.db", db);
  const std::string before = read_bytes(db);
  {
    MemoryStore r = MemoryStore::open(db, MemoryStore::read_only());
    EXPECT_EQ(r.schema_version(), 1);
    EXPECT_EQ(r.size(), 3);
    EXPECT_EQ(r.content_stamp(), "rev2");
    EXPECT_EQ(r.get(4, false)->start_s.value(), 0.5);
    EXPECT_EQ(r.get(3, true)->key_frames.at(0).bytes, "\x89PNG-v1-2");
    EXPECT_EQ(r.integrity_check(), "ok");
  }
  EXPECT_EQ(read_bytes(db), before) << "a read-only open changed the file";
  MemoryStore w = MemoryStore::open(db);
  EXPECT_EQ(w.schema_version(), kMemorySchemaVersion);
  ASSERT_EQ(w.migrations().count("2"), 1u);
  std::vector<int64_t> ids;
  for (const Episode& e : w.list()) ids.push_back(e.id);
  EXPECT_EQ(ids, (std::vector<int64_t>{1, 3, 4}));
  LatentTable t = w.latents();
  for (int64_t r = 0; r < t.size(); ++r) {
    const int i = static_cast<int>(t.ids[r]) - 1;  // v1_<i> has id i + 1
    for (int j = 0; j < 6; ++j) EXPECT_EQ(t.data[r * 6 + j], 0.1f * float(i * 6 + j) - 0.3f);
  }
  EXPECT_EQ(w.header().created_at, "2026-12-01T10:00:00Z");
  EXPECT_EQ(w.get_blob("pca/pca:2")->bytes, "BLOBv1");
  EXPECT_EQ(w.content_stamp(), "rev2");              // the migration is not a content change
  EXPECT_EQ(w.insert_batch({episode(9, 6)})[0], 5);  // ids are never reused
  EXPECT_EQ(w.integrity_check(), "ok");
}

// A memory file written by the schema-2 code (src/memory/testdata/memory_v2.db:
// two clips memorised by `episodic memorize`): read as it is when opened
// read-only, migrated to schema 3 (frame ranges) when opened for writing,
// every episode unchanged; a frame range then round-trips.
TEST(SqliteStore, CheckedInVersion2FileIsReadUnchangedAndMigratedToFrameRanges) {
  TempDir dir;
  const auto db = dir / "v2.db";
  std::filesystem::copy_file(std::filesystem::path(EPISODIC_TESTDATA) / "memory_v2.db", db);
  const std::string before = read_bytes(db);
  std::vector<Episode> old;
  std::vector<std::vector<float>> old_latents;
  {
    MemoryStore r = MemoryStore::open(db, MemoryStore::read_only());
    EXPECT_EQ(r.schema_version(), 2);
    old = r.list();
    ASSERT_EQ(old.size(), 2u);
    for (const Episode& e : old) {
      EXPECT_FALSE(e.start_frame);
      EXPECT_FALSE(e.end_frame);
      old_latents.push_back(r.get(e.id, false)->latent);
    }
  }
  EXPECT_EQ(read_bytes(db), before) << "a read-only open changed the file";
  MemoryStore w = MemoryStore::open(db);
  EXPECT_EQ(w.schema_version(), kMemorySchemaVersion);
  ASSERT_EQ(w.migrations().count("3"), 1u);
  EXPECT_NE(w.migrations().at("3").find("from version 2"), std::string::npos);
  const auto now = w.list();
  ASSERT_EQ(now.size(), old.size());
  for (size_t i = 0; i < now.size(); ++i) {
    EXPECT_EQ(now[i].id, old[i].id);
    EXPECT_EQ(now[i].source, old[i].source);
    EXPECT_EQ(now[i].label, old[i].label);
    EXPECT_EQ(now[i].created_at, old[i].created_at);
    EXPECT_FALSE(now[i].start_frame);
    EXPECT_EQ(w.get(now[i].id, false)->latent, old_latents[i]);
  }
  NewEpisode n;
  n.source = "/streams/long.webm";
  n.start_s = 3.0;
  n.end_s = 6.0;
  n.start_frame = 36;
  n.end_frame = 72;
  n.clip_id = "long.webm@3.00-6.00";
  n.latent = old_latents[0];
  const int64_t id = w.insert_batch({n})[0];
  const auto e = w.get(id, false);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->start_frame, std::optional<int64_t>(36));
  EXPECT_EQ(e->end_frame, std::optional<int64_t>(72));
  EXPECT_EQ(w.integrity_check(), "ok");
}

// Writes a memory with enough episodes to span many pages, checkpointed into
// the main file so that damaging the file damages the data.
std::filesystem::path big_memory(const TempDir& dir) {
  const auto db = dir / "big.db";
  {
    MemoryStore s = MemoryStore::create_or_open(db, header(256));
    for (int b = 0; b < 4; ++b) {
      std::vector<NewEpisode> batch;
      for (int i = 0; i < 25; ++i) batch.push_back(episode(b * 25 + i, 256, "c"));
      s.insert_batch(batch);
    }
  }
  exec_sqlite(db, "PRAGMA wal_checkpoint(TRUNCATE); PRAGMA journal_mode = DELETE;");
  return db;
}

TEST(SqliteStore, TruncatedFileGivesOneLineError) {
  TempDir dir;
  const auto db = big_memory(dir);
  std::filesystem::resize_file(db, std::filesystem::file_size(db) / 3);
  expect_one_line_error([&] { MemoryStore::open(db).latents(); }, db.string(), "");
}

TEST(SqliteStore, OverwrittenPagesGiveOneLineError) {
  TempDir dir;
  const auto db = big_memory(dir);
  const auto size = std::filesystem::file_size(db);
  {
    std::fstream f(db, std::ios::in | std::ios::out | std::ios::binary);
    // Garbage over every page after the first few (b-tree pages of episodes).
    for (std::streamoff off = 4096 * 3; off + 64 < static_cast<std::streamoff>(size); off += 4096) {
      f.seekp(off);
      const std::string junk(64, '\xA7');
      f.write(junk.data(), static_cast<std::streamsize>(junk.size()));
    }
  }
  expect_one_line_error(
      [&] {
        MemoryStore s = MemoryStore::open(db);
        s.latents();
        for (const auto& e : s.list()) s.get(e.id, true);
      },
      db.string(), "corrupt");
}

// ---- PostgreSQL only ------------------------------------------------------------------

TEST(PostgresStore, DatabaseWithoutAMemoryOrOfAnotherApplication) {
  const std::string empty = pg().create_database("empty");
  expect_one_line_error([&] { MemoryStore::open(empty); }, redact_locator(empty), "holds no episodic memory");
  const std::string other = pg().create_database("other");
  pg().sql("other", "CREATE TABLE meta(key TEXT PRIMARY KEY, value TEXT NOT NULL)");
  expect_one_line_error([&] { MemoryStore::open(other); }, redact_locator(other),
                        "is a PostgreSQL database but not an episodic memory");
  expect_one_line_error([&] { MemoryStore::create_or_open(other, header(4)); }, redact_locator(other),
                        "not an episodic memory");
  const std::string absent = pg().url("no_such_db");
  expect_one_line_error([&] { MemoryStore::open(absent); }, redact_locator(absent), "does not exist");
}

// The password from the connection string, PGPASSWORD or a password file;
// never in a message, not even a wrong one.
TEST(PostgresStore, PasswordsComeFromTheUrlTheEnvironmentOrPgpassAndAreNeverPrinted) {
  testing::PgServer server({/*fsync=*/false, /*passwords=*/true});
  server.sql("postgres", "CREATE ROLE robot LOGIN PASSWORD 'Fleet-s3cret'");
  server.create_database("fleet", "robot");
  const std::string plain = server.url("fleet", "robot");
  const std::string with_pw = "postgresql://robot:Fleet-s3cret@/fleet?host=" + server.dir().string() +
                              "&port=5432";
  {
    MemoryStore s = MemoryStore::create_or_open(with_pw, header(4));
    s.insert_batch({episode(1, 4)});
    EXPECT_EQ(s.path().string().find("Fleet-s3cret"), std::string::npos) << s.path();
    EXPECT_NE(s.path().string().find("robot:***@"), std::string::npos) << s.path();
  }
  auto no_leak = [](const std::string& url, const std::string& secret) {
    try {
      MemoryStore::open(url);
      ADD_FAILURE() << "opened with a wrong password";
    } catch (const Error& e) {
      const std::string msg = e.what();
      EXPECT_EQ(msg.find(secret), std::string::npos) << msg;
      EXPECT_NE(msg.find("password authentication failed"), std::string::npos) << msg;
      EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
      std::cout << "  error: " << msg << "\n";
    }
  };
  no_leak("postgresql://robot:Wrong-guess-42@/fleet?host=" + server.dir().string() + "&port=5432",
          "Wrong-guess-42");
  no_leak(plain + "&password=Wrong-guess-43", "Wrong-guess-43");
  // PGPASSWORD
  setenv("PGPASSWORD", "Fleet-s3cret", 1);
  EXPECT_EQ(MemoryStore::open(plain).size(), 1);
  setenv("PGPASSWORD", "Wrong-guess-44", 1);
  no_leak(plain, "Wrong-guess-44");
  unsetenv("PGPASSWORD");
  // ~/.pgpass (here through PGPASSFILE, which libpq reads instead)
  TempDir dir;
  std::ofstream(dir / "pgpass") << "*:*:fleet:robot:Fleet-s3cret\n";
  std::filesystem::permissions(dir / "pgpass",
                               std::filesystem::perms::owner_read | std::filesystem::perms::owner_write);
  setenv("PGPASSFILE", (dir / "pgpass").c_str(), 1);
  EXPECT_EQ(MemoryStore::open(plain).size(), 1);
  unsetenv("PGPASSFILE");
}

// The server restarts under a running writer: it reconnects and goes on, and
// every batch it was told was stored is there, once.
TEST(PostgresStore, WriterReconnectsAcrossAServerRestart) {
  const std::string db = pg().create_database("restart");
  constexpr int kBatches = 150, kPer = 4;
  MemoryStore::create_or_open(db, header(16));
  int pipefd[2];
  ASSERT_EQ(pipe(pipefd), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    close(pipefd[0]);
    try {
      MemoryStore w = MemoryStore::open(db);
      for (int b = 0; b < kBatches; ++b) {
        w.insert_batch(batch_of(b * kPer, kPer, 16));
        const char c = 1;
        if (write(pipefd[1], &c, 1) != 1) _exit(4);
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
    } catch (const std::exception& e) {
      std::fprintf(stderr, "writer: %s\n", e.what());
      _exit(3);
    }
    _exit(0);
  }
  close(pipefd[1]);
  MemoryStore follower = MemoryStore::open(db, MemoryStore::read_only());
  int acked = 0;
  char c;
  while (acked < 10 && read(pipefd[0], &c, 1) == 1) ++acked;
  const int64_t seq = follower.change_seq();
  pg().restart();  // fast shutdown: every connection is dropped
  int status = 0;
  EXPECT_EQ(waitpid(child, &status, WNOHANG), 0) << "the writer ended before the restart did";
  while (read(pipefd[0], &c, 1) == 1) ++acked;
  close(pipefd[0]);
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << "the writer did not survive the restart";
  EXPECT_EQ(acked, kBatches);
  // The follower's connection was dropped too; it reconnects and sees it all.
  EXPECT_TRUE(follower.wait_for_change(seq, 5000));
  EXPECT_EQ(follower.size(), kBatches * kPer);
  std::set<std::string> sources;
  for (const Episode& e : follower.list()) sources.insert(e.source);
  EXPECT_EQ(sources.size(), static_cast<size_t>(kBatches * kPer));
  EXPECT_EQ(follower.integrity_check(), "ok");
}

// The server drops a writer's connection in the middle of a batch (its
// backend is terminated while the batch's transaction is open): the batch is
// rolled back whole, the writer retries it, and nothing is half-stored.
TEST(PostgresStore, DroppedConnectionMidBatchLeavesNoPartialBatch) {
  const std::string db = pg().create_database("dropped");
  constexpr int kBatches = 40, kPer = 50;
  MemoryStore::create_or_open(db, header(512));
  const std::string writer_url = db + "&application_name=episodic-writer";
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    try {
      MemoryStore w = MemoryStore::open(writer_url);
      for (int b = 0; b < kBatches; ++b) w.insert_batch(batch_of(b * kPer, kPer, 512));
    } catch (const std::exception& e) {
      std::fprintf(stderr, "writer: %s\n", e.what());
      _exit(3);
    }
    _exit(0);
  }
  int kills = 0, status = 0;
  bool done = false;
  while (!done) {
    // A backend of the writer inside a transaction that has written (xid).
    const std::string killed = pg().sql(
        "dropped",
        "SELECT count(*) FROM (SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
        "WHERE application_name = 'episodic-writer' AND backend_xid IS NOT NULL) k");
    if (std::stoi(killed) > 0) {
      ++kills;
      EXPECT_EQ(std::stoll(pg().sql("dropped", "SELECT count(*) FROM episodes")) % kPer, 0)
          << "a partial batch is visible after the connection was dropped";
      std::this_thread::sleep_for(std::chrono::milliseconds(150));
    }
    done = waitpid(child, &status, WNOHANG) == child;
  }
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  EXPECT_GT(kills, 0) << "no connection was dropped mid-batch";
  std::cout << "  connections dropped mid-batch: " << kills << "\n";
  MemoryStore s = MemoryStore::open(db);
  EXPECT_EQ(s.size(), kBatches * kPer);
  EXPECT_EQ(std::stoll(pg().sql("dropped", "SELECT count(DISTINCT source_key) FROM episodes")),
            kBatches * kPer);
  EXPECT_EQ(std::stoll(pg().sql("dropped", "SELECT count(*) FROM key_frames")), kBatches * kPer);
  EXPECT_EQ(s.integrity_check(), "ok");
}

// The lines a store gives its on_reconnect callback, collected.
struct Notes {
  std::mutex mu;
  std::vector<std::string> lines;
  std::function<void(const std::string&)> sink() {
    return [this](const std::string& m) {
      std::lock_guard<std::mutex> lk(mu);
      lines.push_back(m);
    };
  }
  std::string all() {
    std::lock_guard<std::mutex> lk(mu);
    std::string out;
    for (const auto& l : lines) out += l + "\n";
    return out;
  }
};

int64_t count_of(const std::string& db, const std::string& table) {
  return std::stoll(pg().sql(db, "SELECT count(*) FROM " + table));
}

// A writer's backend is terminated while its batch's transaction is open and
// has inserted the batch's episodes (it waits, deterministically, on a lock of
// key_frames that another session holds): nothing of the batch is ever
// visible; the writer reconnects, saying so, and runs the batch again whole.
// With no reconnect window the batch fails with MemoryUnavailable instead,
// and still nothing of it is stored.
TEST(PostgresStore, BackendTerminatedInsideABatchLeavesNothingAndTheBatchRunsAgainWhole) {
  for (const bool retry : {true, false}) {
    SCOPED_TRACE(retry ? "reconnecting" : "no reconnect window");
    const std::string name = retry ? "midbatch" : "midbatch_noretry";
    const std::string db = pg().create_database(name);
    MemoryStore::create_or_open(db, header(16));
    pg().lock_table(name, "key_frames");
    Notes notes;
    MemoryStore::Options o;
    o.on_reconnect = notes.sink();
    o.reconnect_timeout_ms = retry ? 30000 : 0;
    std::vector<int64_t> ids;
    std::string error;
    bool unavailable = false;
    std::thread writer([&] {
      try {
        MemoryStore w = MemoryStore::open(db + "&application_name=midbatch-writer", o);
        ids = w.insert_batch(batch_of(0, 5, 16));
      } catch (const MemoryUnavailable& e) {
        unavailable = true;
        error = e.what();
      } catch (const std::exception& e) {
        error = e.what();
      }
    });
    const std::string first = pg().lock_waiter(name, "midbatch-writer");
    EXPECT_FALSE(first.empty()) << "the writer never reached its key frames";
    if (!first.empty()) {
      EXPECT_EQ(count_of(name, "episodes"), 0);
      pg().sql(name, "SELECT pg_terminate_backend(" + first + ")");
      if (retry) {
        // Running the batch again, on a new connection, behind the same lock.
        const std::string second = pg().lock_waiter(name, "midbatch-writer", 30, first);
        EXPECT_FALSE(second.empty()) << "the writer did not run its batch again";
      }
      EXPECT_EQ(count_of(name, "episodes"), 0) << "part of a batch is visible";
      EXPECT_EQ(count_of(name, "changes"), 0);
    }
    pg().release_locks();
    writer.join();
    MemoryStore s = MemoryStore::open(db);
    if (retry) {
      EXPECT_EQ(error, "");
      // Five new ids, in order (the interrupted attempt's are never reused).
      ASSERT_EQ(ids.size(), 5u);
      for (size_t i = 0; i < ids.size(); ++i) EXPECT_GT(ids[i], i ? ids[i - 1] : 0);
      EXPECT_EQ(s.size(), 5);
      EXPECT_EQ(count_of(name, "key_frames"), 5);
      EXPECT_EQ(s.change_seq(), 1);
      const std::string n = notes.all();
      EXPECT_NE(n.find("lost the connection to memory '" + redact_locator(db)), std::string::npos) << n;
      EXPECT_NE(n.find("reconnected to memory"), std::string::npos) << n;
      std::cout << "  " << n;
    } else {
      EXPECT_TRUE(unavailable) << error;
      EXPECT_NE(error.find("could not reconnect within 0 ms"), std::string::npos) << error;
      EXPECT_EQ(error.find('\n'), std::string::npos) << error;
      EXPECT_EQ(s.size(), 0);
      EXPECT_EQ(count_of(name, "key_frames"), 0);
      EXPECT_EQ(s.change_seq(), 0);
      std::cout << "  error: " << error << "\n";
    }
    EXPECT_EQ(s.integrity_check(), "ok");
  }
}

// The connection drops while a COMMIT is answered (the writer's backend
// waits for a synchronous standby that does not exist and is terminated
// there, after its commit is durable): the writer cannot know whether the
// batch went in. It reconnects, looks its transaction up, and returns the ids
// it stored — not -1s as if another process had stored its episodes.
TEST(PostgresStore, ACommitWhoseAnswerIsLostIsLookedUpNotRunAgain) {
  const std::string db = pg().create_database("indoubt");
  MemoryStore::create_or_open(db, header(16));
  auto no_standby = [] {
    pg().sql("postgres", "ALTER SYSTEM RESET synchronous_standby_names");
    pg().sql("postgres", "SELECT pg_reload_conf()");
  };
  struct Reset {
    std::function<void()> f;
    ~Reset() { f(); }
  } reset{no_standby};
  pg().sql("postgres", "ALTER SYSTEM SET synchronous_standby_names = 'absent_standby'");
  pg().sql("postgres", "SELECT pg_reload_conf()");
  ASSERT_FALSE(pg().wait_for_row("indoubt",
                                 "SELECT 1 WHERE current_setting('synchronous_standby_names') "
                                 "= 'absent_standby'",
                                 10)
                   .empty());
  Notes notes;
  MemoryStore::Options o;
  o.on_reconnect = notes.sink();
  std::vector<int64_t> ids;
  std::string error;
  std::thread writer([&] {
    try {
      // Only this session waits for the standby (the server's default is off).
      MemoryStore w = MemoryStore::open(
          db + "&application_name=indoubt-writer&options=-csynchronous_commit%3Don", o);
      ids = w.insert_batch(batch_of(0, 3, 16));
    } catch (const std::exception& e) {
      error = e.what();
    }
  });
  const std::string pid = pg().wait_for_row(
      "indoubt",
      "SELECT pid FROM pg_stat_activity WHERE application_name = 'indoubt-writer' "
      "AND wait_event = 'SyncRep'",
      30);
  EXPECT_FALSE(pid.empty()) << "the writer never waited in its COMMIT";
  if (!pid.empty()) pg().sql("indoubt", "SELECT pg_terminate_backend(" + pid + ")");
  no_standby();  // a batch run again would commit at once (and show as -1s)
  writer.join();
  EXPECT_EQ(error, "");
  EXPECT_EQ(ids, (std::vector<int64_t>{1, 2, 3}));
  MemoryStore s = MemoryStore::open(db);
  EXPECT_EQ(s.size(), 3);
  EXPECT_EQ(s.change_seq(), 1);
  EXPECT_EQ(s.integrity_check(), "ok");
  EXPECT_NE(notes.all().find("reconnected"), std::string::npos) << notes.all();
}

}  // namespace
}  // namespace episodic
