// The `episodic memory info|export|remove` commands, run as a user runs them.
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <set>

#include "memory/memory_copy.h"
#include "memory/memory_store.h"
#include "memory/testing/pg_server.h"
#include "testing/episodic_cli.h"
#include "testing/python.h"
#include "testing/temp_dir.h"

namespace episodic {
namespace {

using testing::TempDir;

using testing::CliRun;
CliRun run_cli(const std::string& args) { return testing::run_episodic(args); }

std::filesystem::path make_memory(const TempDir& dir) {
  MemoryHeader h;
  h.latent_dim = 6;
  h.model_fingerprint = "0123456789abcdef";
  h.model_name = "tiny";
  MemoryStore s = MemoryStore::create_or_open(dir / "m.db", h);
  std::vector<NewEpisode> batch;
  for (int i = 0; i < 5; ++i) {
    NewEpisode e;
    e.source = "/clips/" + std::to_string(i) + ".webm";
    e.clip_id = std::to_string(i);
    e.label = i % 2 ? "push" : "pull";
    for (int j = 0; j < 6; ++j) e.latent.push_back(static_cast<float>(i * 10 + j) + 0.5f);
    batch.push_back(e);
  }
  s.insert_batch(batch);
  return dir / "m.db";
}

TEST(MemoryCli, InfoExportRemove) {
  TempDir dir;
  const auto db = make_memory(dir);
  CliRun info = run_cli("memory info " + db.string() + " --check");
  ASSERT_EQ(info.code, 0) << info.out;
  EXPECT_NE(info.out.find("episodes     5"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("0123456789abcdef"), std::string::npos);
  EXPECT_NE(info.out.find("push"), std::string::npos);
  EXPECT_NE(info.out.find("integrity    ok"), std::string::npos);

  CliRun rm = run_cli("memory remove " + db.string() + " --id 2");
  ASSERT_EQ(rm.code, 0) << rm.out;
  CliRun rm_again = run_cli("memory remove " + db.string() + " --id 2");
  EXPECT_EQ(rm_again.code, 1);
  EXPECT_NE(rm_again.out.find("episodic memory remove: error: memory '" + db.string() + "' has no episode 2"),
            std::string::npos)
      << rm_again.out;

  CliRun ex = run_cli("memory export " + db.string() + " --out " + (dir / "l.npy").string() + " --meta " +
                      (dir / "meta.json").string());
  ASSERT_EQ(ex.code, 0) << ex.out;
  auto py = testing::find_python({"numpy"});
  ASSERT_TRUE(py)
      << "no Python with NumPy (tried /usr/bin/python3, python3); scripts/setup.sh installs python3-numpy";
  const std::string out = testing::run_python(
      *py,
      "import json, numpy as np\n"
      "a = np.load('l.npy'); m = json.load(open('meta.json'))\n"
      "ids = [e['id'] for e in m['episodes']]\n"
      "ok = a.dtype == np.float32 and a.shape == (4, 6) and ids == [1, 3, 4, 5]\n"
      "ok = ok and all(float(a[r, j]) == (ids[r] - 1) * 10 + j + 0.5 for r in range(4) for j in range(6))\n"
      "ok = ok and m['episodes'][1]['label'] == 'pull' and m['latent_dim'] == 6\n"
      "print('ok' if ok else 'bad %r %r' % (a, m))\n",
      dir.path);
  EXPECT_EQ(out, "ok\n");
}

TEST(MemoryCli, ForgetDryRunRetentionVacuumAndBadInput) {
  TempDir dir;
  MemoryHeader h;
  h.latent_dim = 64;
  h.model_fingerprint = "0123456789abcdef";
  h.model_name = "tiny";
  const auto db = dir / "f.db";
  {
    MemoryStore s = MemoryStore::create_or_open(db, h);
    std::vector<NewEpisode> batch;
    for (int i = 0; i < 10; ++i) {
      NewEpisode e;
      e.source = "/clips/" + std::to_string(i) + ".webm";
      e.label = i % 2 ? "push" : "pull";
      e.created_at = "2026-12-" + std::string(i < 9 ? "0" : "") + std::to_string(i + 1) + "T08:00:00Z";
      for (int j = 0; j < 64; ++j) e.latent.push_back(static_cast<float>(i * 64 + j));
      batch.push_back(e);
    }
    s.insert_batch(batch);
  }
  CliRun dry = run_cli("memory forget " + db.string() + " --older-than 2026-12-05 --dry-run");
  ASSERT_EQ(dry.code, 0) << dry.out;
  EXPECT_NE(dry.out.find("would forget 4 of 10 episodes"), std::string::npos) << dry.out;
  EXPECT_NE(dry.out.find("/clips/3.webm"), std::string::npos) << dry.out;  // listed
  EXPECT_EQ(dry.out.find("/clips/4.webm"), std::string::npos) << dry.out;
  EXPECT_EQ(MemoryStore::open(db).size(), 10);

  // Everything before the 9th, but the newest two of each label stay.
  CliRun f = run_cli("memory forget " + db.string() + " --older-than 2026-12-09 --keep-last 2 --vacuum");
  ASSERT_EQ(f.code, 0) << f.out;
  EXPECT_NE(f.out.find("forgot 6 of 10 episodes"), std::string::npos) << f.out;
  EXPECT_NE(f.out.find("vacuum "), std::string::npos) << f.out;
  {
    MemoryStore s = MemoryStore::open(db);
    std::set<std::string> left;
    for (const Episode& e : s.list()) left.insert(e.source);
    EXPECT_EQ(left,
              (std::set<std::string>{"/clips/6.webm", "/clips/7.webm", "/clips/8.webm", "/clips/9.webm"}));
    EXPECT_EQ(s.integrity_check(), "ok");
  }
  CliRun scope = run_cli("memory forget " + db.string() + " --label push");
  ASSERT_EQ(scope.code, 0) << scope.out;
  EXPECT_EQ(MemoryStore::open(db).size(), 2);

  CliRun bad = run_cli("memory forget " + db.string() + " --older-than soon");
  EXPECT_EQ(bad.code, 1);
  EXPECT_EQ(bad.out.rfind("episodic memory forget: error: --older-than 'soon'", 0), 0u) << bad.out;
  CliRun nothing = run_cli("memory forget " + db.string());
  EXPECT_EQ(nothing.code, 1);
  EXPECT_NE(nothing.out.find("nothing selects what to forget"), std::string::npos) << nothing.out;
  CliRun missing = run_cli("memory forget " + (dir / "none.db").string() + " --keep-last 3");
  EXPECT_EQ(missing.code, 1);
  EXPECT_NE(missing.out.find((dir / "none.db").string()), std::string::npos) << missing.out;
  EXPECT_EQ(MemoryStore::open(db).size(), 2);
}

TEST(MemoryCli, BackupAndRestore) {
  TempDir dir;
  const auto db = make_memory(dir);
  CliRun b = run_cli("memory backup " + db.string() + " " + (dir / "b.db").string());
  ASSERT_EQ(b.code, 0) << b.out;
  EXPECT_NE(b.out.find("backed up 5 episodes"), std::string::npos) << b.out;
  const std::string sum = latent_checksum(MemoryStore::open(db).latents());
  EXPECT_NE(b.out.find(sum), std::string::npos) << b.out;
  CliRun again = run_cli("memory backup " + db.string() + " " + (dir / "b.db").string());
  EXPECT_EQ(again.code, 1);
  EXPECT_NE(again.out.find("give --force"), std::string::npos) << again.out;
  CliRun r = run_cli("memory restore " + (dir / "b.db").string() + " " + (dir / "r.db").string());
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find(sum), std::string::npos) << r.out;
  CliRun over = run_cli("memory restore " + (dir / "b.db").string() + " " + db.string());
  EXPECT_EQ(over.code, 1);
  EXPECT_EQ(over.out.rfind(
                "episodic memory restore: error: memory restore: '" + db.string() + "' already holds", 0),
            0u)
      << over.out;
  CliRun forced = run_cli("memory restore " + (dir / "b.db").string() + " " + db.string() + " --force");
  EXPECT_EQ(forced.code, 0) << forced.out;
  std::ofstream(dir / "junk.db") << "not a memory";
  CliRun junk = run_cli("memory restore " + (dir / "junk.db").string() + " " + (dir / "r2.db").string());
  EXPECT_EQ(junk.code, 1);
  EXPECT_NE(junk.out.find((dir / "junk.db").string()), std::string::npos) << junk.out;
  EXPECT_FALSE(std::filesystem::exists(dir / "r2.db"));
}

TEST(MemoryCli, BadFilesGiveOneLineErrors) {
  TempDir dir;
  std::ofstream(dir / "junk.db") << "certainly not sqlite";
  for (const std::string& f : {(dir / "junk.db").string(), (dir / "absent.db").string()}) {
    CliRun r = run_cli("memory info " + f);
    EXPECT_EQ(r.code, 1);
    EXPECT_EQ(r.out.rfind("episodic memory info: error: ", 0), 0u) << r.out;
    EXPECT_EQ(r.out.find('\n'), r.out.size() - 1) << "not one line: " << r.out;
    EXPECT_NE(r.out.find(f), std::string::npos) << r.out;
  }
}

// A memory argument with a scheme the build does not know is a one-line
// error, and no file or folder is made for it.
TEST(MemoryCli, UnknownSchemeIsAnErrorNotAFolder) {
  TempDir dir;
  testing::CliOptions in_dir;
  in_dir.cwd = dir.path;
  struct Case {
    std::string args, cmd, part;
  };
  const std::vector<Case> cases = {
      {"memory info 'xyz://host/db'", "episodic memory info", "unknown scheme 'xyz://'"},
      {"memorize --model absent.pt --memory 'postgresql:/postgres?host=/run/postgresql' clip.webm",
       "episodic memorize", "is not a PostgreSQL connection string"},
      {"recall --memory 'redis://cache:6379/0' q.png", "episodic recall", "unknown scheme 'redis://'"},
      {"reconstruct --model absent.pt --memory 'postgres:robots' --id 1 --out o", "episodic reconstruct",
       "is not a PostgreSQL connection string"},
  };
  for (const Case& c : cases) {
    const CliRun r = testing::run_episodic(c.args, in_dir);
    const std::string& out = r.out;
    const int code = r.code;
    EXPECT_EQ(code, 1) << c.args << ": " << out;
    EXPECT_EQ(out.rfind(c.cmd + ": error: ", 0), 0u) << out;
    EXPECT_NE(out.find(c.part), std::string::npos) << out;
    EXPECT_EQ(out.find('\n'), out.size() - 1) << "not one line: " << out;
  }
  // Nothing was created in the working directory.
  EXPECT_TRUE(std::filesystem::is_empty(dir.path));
}

// `memory copy` from a file to PostgreSQL and back: same ids, latents, key
// frames and provenance; counts and checksums printed and equal; every
// memory command takes the connection string.
TEST(MemoryCli, CopyFileToPostgresAndBackAndUseTheConnectionString) {
  TempDir dir;
  const auto db = make_memory(dir);
  {
    MemoryStore s = MemoryStore::open(db);
    NewEpisode e;
    e.source = "/clips/robot.webm";
    e.clip_id = "robot";
    e.robot = "arm-b";
    e.start_s = 0.25;
    e.end_s = 1.75;
    e.latent = {1, 2, 3, 4, 5, 6};
    e.key_frames = {{0, "png", "KF0"}, {2, "png", "KF2"}};
    s.insert_batch({e});
    s.remove(3);
  }
  testing::PgServer pg;
  const std::string url = pg.create_database("fleet");
  CliRun to = run_cli("memory copy " + db.string() + " '" + url + "'");
  ASSERT_EQ(to.code, 0) << to.out;
  EXPECT_NE(to.out.find("copied 5 episodes (0 already there)"), std::string::npos) << to.out;
  EXPECT_NE(to.out.find("episodes     5 in the source, 5 in the destination"), std::string::npos) << to.out;
  const std::string sum = latent_checksum(MemoryStore::open(db).latents());
  EXPECT_NE(to.out.find("checksum     " + sum + " source, " + sum + " destination"), std::string::npos)
      << to.out;

  // Run again: nothing to do. Into a memory that is not a copy: refused.
  CliRun again = run_cli("memory copy " + db.string() + " '" + url + "'");
  ASSERT_EQ(again.code, 0) << again.out;
  EXPECT_NE(again.out.find("copied 0 episodes (5 already there)"), std::string::npos) << again.out;

  const auto back = dir / "back.db";
  CliRun from = run_cli("memory copy '" + url + "' " + back.string());
  ASSERT_EQ(from.code, 0) << from.out;
  MemoryStore a = MemoryStore::open(db), b = MemoryStore::open(back);
  EXPECT_EQ(latent_checksum(b.latents()), sum);
  EXPECT_EQ(b.header().model_fingerprint, a.header().model_fingerprint);
  EXPECT_EQ(b.header().created_at, a.header().created_at);
  const auto la = a.list(), lb = b.list();
  ASSERT_EQ(la.size(), lb.size());
  for (size_t i = 0; i < la.size(); ++i) {
    EXPECT_EQ(la[i].id, lb[i].id);
    EXPECT_EQ(la[i].source, lb[i].source);
    EXPECT_EQ(la[i].created_at, lb[i].created_at);
    EXPECT_EQ(la[i].robot, lb[i].robot);
    EXPECT_EQ(la[i].start_s, lb[i].start_s);
  }
  EXPECT_EQ(b.get(6, true)->key_frames.at(1).bytes, "KF2");
  EXPECT_EQ(b.insert_batch({[] {
    NewEpisode n;
    n.source = "/clips/new.webm";
    n.clip_id = "new";
    n.latent.assign(6, 0.5f);
    return n;
  }()})[0],
            7);  // ids go on after the copied ones

  // back.db now holds an episode the original lacks: not a copy of it.
  CliRun other = run_cli("memory copy " + db.string() + " " + back.string());
  EXPECT_EQ(other.code, 1) << other.out;
  EXPECT_NE(other.out.find("not a copy of"), std::string::npos) << other.out;
  EXPECT_EQ(other.out.find('\n'), other.out.size() - 1) << other.out;

  CliRun info = run_cli("memory info '" + url + "' --check");
  ASSERT_EQ(info.code, 0) << info.out;
  EXPECT_NE(info.out.find("store        PostgreSQL"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("episodes     5"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("arm-b"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("integrity    ok"), std::string::npos) << info.out;
  CliRun rm = run_cli("memory remove '" + url + "' --id 6");
  ASSERT_EQ(rm.code, 0) << rm.out;
  EXPECT_EQ(MemoryStore::open(url).size(), 4);
}

// A password in a connection string never appears in a message.
TEST(MemoryCli, PasswordIsNeverPrinted) {
  const std::string url = "postgresql://robot:pa55-w0rd@127.0.0.1:1/memory?connect_timeout=2";
  CliRun r = run_cli("memory info '" + url + "'");
  EXPECT_EQ(r.code, 1) << r.out;
  EXPECT_EQ(r.out.find("pa55-w0rd"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("postgresql://robot:***@127.0.0.1:1/memory"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find('\n'), r.out.size() - 1) << "not one line: " << r.out;
}

}  // namespace
}  // namespace episodic
