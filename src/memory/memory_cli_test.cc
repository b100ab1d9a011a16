// The `episodic memory info|export|remove` commands, run as a user runs them.
#include <gtest/gtest.h>

#include <fstream>

#include "memory/memory_store.h"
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
  EXPECT_NE(rm_again.out.find("episodic memory remove: error: memory '" + db.string() +
                              "' has no episode 2"),
            std::string::npos)
      << rm_again.out;

  CliRun ex = run_cli("memory export " + db.string() + " --out " + (dir / "l.npy").string() + " --meta " +
               (dir / "meta.json").string());
  ASSERT_EQ(ex.code, 0) << ex.out;
  auto py = testing::find_python({"numpy"});
  ASSERT_TRUE(py) << "no Python with NumPy (tried /usr/bin/python3, python3); scripts/setup.sh installs python3-numpy";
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

}  // namespace
}  // namespace episodic
