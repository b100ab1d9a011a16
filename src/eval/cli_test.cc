// `episodic eval retrieval` end to end on a tiny frame-folder dataset:
// exit status, the table on stdout, the result files and the report page.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include <filesystem>

#include "eval/test_clips.h"
#include "testing/episodic_cli.h"
#include "testing/temp_dir.h"
#include "util/file_util.h"
#include "viz/headless_browser.h"
#include "viz/image_grid.h"

namespace fs = std::filesystem;

namespace {
using episodic::testing::CliRun;
CliRun run(const std::string& args) { return episodic::testing::run_episodic(args); }

// root/<split>/<class>/<clip>/NN.png, the folder-per-class layout with splits.
void write_dataset(const fs::path& root) {
  for (const char* split : {"train", "validation"}) {
    const auto set = episodic::eval::test_clips::moving_squares(3, 5, 24, split[0] == 't' ? 1 : 2);
    for (size_t i = 0; i < set.size(); ++i) {
      const auto clip = set.read(i);
      const fs::path dir = root / split / ("class" + std::to_string(set.label(i))) / set.id(i);
      fs::create_directories(dir);
      for (int t = 0; t < clip.frames; ++t) {
        char name[16];
        std::snprintf(name, sizeof name, "%02d.png", t);
        cv::imwrite((dir / name).string(), episodic::viz::rgb_to_mat(clip.frame(t), clip.height, clip.width));
      }
    }
  }
}
}  // namespace

TEST(EvalCli, RetrievalWithBaselinesWritesTableFilesAndReport) {
  const episodic::testing::TempDir tmp;
  const fs::path dir = tmp.path;
  write_dataset(dir / "data");
  const fs::path rep = dir / "report";
  const CliRun r = run(
      "--threads 2 eval retrieval --data " + (dir / "data").string() +
      " --size 24 --baselines pixels,mean-frame,lstm --pixel-size 6 --lstm-hidden 8 --lstm-epochs 2"
      " --folds 2 --pca 4 --report " +
      rep.string());
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("| raw pixels"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("composite LSTM"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("chance level (class prior)"), std::string::npos) << r.out;
  for (const char* f : {"retrieval.md", "retrieval.csv", "retrieval.json", "index.html"})
    EXPECT_TRUE(fs::exists(rep / f)) << f;
  const std::string json = episodic::read_file(rep / "retrieval.json");
  EXPECT_NE(json.find("\"folds\": 2"), std::string::npos);

  const CliRun again = run("report " + rep.string() + " --title again");
  EXPECT_EQ(again.code, 0) << again.out;
  EXPECT_NE(episodic::read_file(rep / "index.html").find("<title>again</title>"), std::string::npos);

  const CliRun bad = run("eval retrieval --data " + (dir / "data").string() +
                         " --split nope --baselines pixels --out " + (dir / "x").string());
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.out.find("episodic eval retrieval: error:"), std::string::npos) << bad.out;
  EXPECT_NE(bad.out.find("nope"), std::string::npos) << bad.out;
  const CliRun nothing = run("eval retrieval --out " + (dir / "x").string());
  EXPECT_EQ(nothing.code, 1);
  EXPECT_NE(nothing.out.find("nothing to evaluate"), std::string::npos) << nothing.out;
}
