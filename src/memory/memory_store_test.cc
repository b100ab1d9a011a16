// The SQLite store: round trips, skipping, version/identity checks, corrupt
// files (leveldb-style), concurrent readers and a real SIGKILL of a writer.
#include "memory/memory_store.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <iostream>
#include <thread>

#include "testing/temp_dir.h"
#include "util/error.h"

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

void exec_sql(const std::filesystem::path& db, const std::string& sql) {
  sqlite3* h = nullptr;
  ASSERT_EQ(sqlite3_open(db.c_str(), &h), SQLITE_OK);
  char* err = nullptr;
  const int rc = sqlite3_exec(h, sql.c_str(), nullptr, nullptr, &err);
  const std::string msg = err ? err : "";
  sqlite3_free(err);
  sqlite3_close(h);
  ASSERT_EQ(rc, SQLITE_OK) << msg;
}

// The error every bad file must give: an episodic::Error, one line, naming the file.
template <typename F>
void expect_one_line_error(F&& f, const std::filesystem::path& file, const std::string& part) {
  try {
    f();
    ADD_FAILURE() << "no error for " << file;
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
    EXPECT_NE(msg.find(file.string()), std::string::npos) << msg;
    EXPECT_NE(msg.find(part), std::string::npos) << msg;
    std::cout << "  error: " << msg << "\n";
  }
}

TEST(MemoryStore, RoundTripSkipAndRemove) {
  TempDir dir;
  const auto db = dir / "m.db";
  {
    MemoryStore s = MemoryStore::create_or_open(db, header(8));
    EXPECT_EQ(s.size(), 0);
    NewEpisode seg = episode(2, 8, "push");
    seg.start_s = 1.5;
    seg.end_s = 3.0;
    auto ids = s.insert_batch({episode(1, 8, "wave"), seg});
    ASSERT_EQ(ids.size(), 2u);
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

TEST(MemoryStore, WrongLatentSizeIsRefusedAndNothingStored) {
  TempDir dir;
  MemoryStore s = MemoryStore::create_or_open(dir / "m.db", header(8));
  expect_one_line_error([&] { s.insert_batch({episode(1, 8), episode(2, 7)}); }, dir / "m.db",
                        "has a latent of 7 floats, the memory holds 8-d latents");
  EXPECT_EQ(s.size(), 0);
}

TEST(MemoryStore, StoredLatentOfWrongSizeGivesOneLineError) {
  TempDir dir;
  const auto db = dir / "m.db";
  MemoryStore::create_or_open(db, header(8)).insert_batch({episode(1, 8)});
  exec_sql(db, "UPDATE episodes SET latent = x'00000000' WHERE id = 1");
  MemoryStore s = MemoryStore::open(db);
  expect_one_line_error([&] { s.latents(); }, db, "episode 1 has a latent of 4 bytes");
  expect_one_line_error([&] { s.get(1, false); }, db, "expected 8 floats");
}

TEST(MemoryStore, OtherModelIsRefusedNamingTheMemorysModel) {
  TempDir dir;
  MemoryStore::create_or_open(dir / "m.db", header(8, "1111111111111111"));
  expect_one_line_error(
      [&] { MemoryStore::create_or_open(dir / "m.db", header(8, "2222222222222222")); },
      dir / "m.db", "1111111111111111");
}

TEST(MemoryStore, MissingForeignAndNotSqliteFiles) {
  TempDir dir;
  expect_one_line_error([&] { MemoryStore::open(dir / "none.db"); }, dir / "none.db",
                        "does not exist");
  std::ofstream(dir / "text.db") << "hello, this is not a database at all";
  expect_one_line_error([&] { MemoryStore::open(dir / "text.db"); }, dir / "text.db",
                        "not a SQLite database");
  std::ofstream(dir / "empty.db").close();
  expect_one_line_error([&] { MemoryStore::open(dir / "empty.db"); }, dir / "empty.db",
                        "not a SQLite database");
  exec_sql(dir / "other.db", "CREATE TABLE t(x); INSERT INTO t VALUES(1);");
  expect_one_line_error([&] { MemoryStore::open(dir / "other.db"); }, dir / "other.db",
                        "not an episodic memory");
}

TEST(MemoryStore, WrongSchemaVersion) {
  TempDir dir;
  MemoryStore::create_or_open(dir / "m.db", header(4));
  exec_sql(dir / "m.db", "PRAGMA user_version = 7");
  expect_one_line_error([&] { MemoryStore::open(dir / "m.db"); }, dir / "m.db",
                        "schema version 7");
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
  exec_sql(db, "PRAGMA wal_checkpoint(TRUNCATE); PRAGMA journal_mode = DELETE;");
  return db;
}

TEST(MemoryStore, TruncatedFileGivesOneLineError) {
  TempDir dir;
  const auto db = big_memory(dir);
  std::filesystem::resize_file(db, std::filesystem::file_size(db) / 3);
  expect_one_line_error([&] { MemoryStore::open(db).latents(); }, db, "");
}

TEST(MemoryStore, OverwrittenPagesGiveOneLineError) {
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
      db, "corrupt");
}

TEST(MemoryStore, ReadersWorkWhileAnotherProcessWrites) {
  TempDir dir;
  const auto db = dir / "m.db";
  MemoryStore::create_or_open(db, header(64));
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    int code = 0;
    try {
      MemoryStore w = MemoryStore::open(db);
      for (int b = 0; b < 30; ++b) {
        std::vector<NewEpisode> batch;
        for (int i = 0; i < 4; ++i) batch.push_back(episode(b * 4 + i, 64));
        w.insert_batch(batch);
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
      }
    } catch (...) {
      code = 3;
    }
    _exit(code);
  }
  int64_t last = 0, reads = 0;
  for (int status = 0;;) {
    MemoryStore r = MemoryStore::open(db, {true, 30000});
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

TEST(MemoryStore, SigkillLosesNoCommittedBatchAndRerunCompletes) {
  TempDir dir;
  const auto db = dir / "m.db";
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
      std::vector<NewEpisode> batch;
      for (int i = 0; i < per_batch; ++i) batch.push_back(episode(b * per_batch + i, dim));
      w.insert_batch(batch);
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
    for (int i = 0; i < per_batch; ++i) {
      NewEpisode e = episode(b * per_batch + i, dim);
      if (!s.contains(source_key(e.source, e.start_s, e.end_s))) batch.push_back(std::move(e));
    }
    if (!batch.empty()) s.insert_batch(batch);
  }
  EXPECT_EQ(s.size(), batches * per_batch);
  t = s.latents();
  for (int64_t i = 0; i < t.size(); ++i)
    EXPECT_EQ(t.data[i * dim + 1], static_cast<float>(i * 100 + 1)) << "episode " << t.ids[i];
}

TEST(MemoryStore, BlobsCarryTheirStamp) {
  TempDir dir;
  MemoryStore s = MemoryStore::create_or_open(dir / "m.db", header(4));
  EXPECT_FALSE(s.get_blob("pca/none"));
  s.put_blob("pca/class-mean:3", {s.content_stamp(), "bytes"});
  auto b = s.get_blob("pca/class-mean:3");
  ASSERT_TRUE(b);
  EXPECT_EQ(b->bytes, "bytes");
  EXPECT_EQ(b->stamp, s.content_stamp());
  s.insert_batch({episode(1, 4)});
  EXPECT_NE(s.get_blob("pca/class-mean:3")->stamp, s.content_stamp());
}

}  // namespace
}  // namespace episodic
