// Real footage through the command-line tool, as a user runs it: OpenCV's
// sample videos (opencv-doc, fetched by scripts/setup.sh into the build
// tree) cut into 2-second episodes by a CSV manifest, memorised with an
// untrained tiny model, recalled from a still frame, turned into a motion by
// `act`; and `watch` over the 80-second vtest.avi. Skipped, with a message,
// where the videos are absent. Slow (`ctest -L slow`).
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "memory/testing/test_data.h"
#include "testing/episodic_cli.h"
#include "testing/temp_dir.h"

namespace episodic::robot {
namespace {
namespace fs = std::filesystem;

fs::path video_path(const std::string& name) { return fs::path(EPISODIC_OPENCV_DOC_DIR) / name; }

episodic::testing::CliRun run_cli(const std::string& args, const fs::path& stdout_file = {}) {
  episodic::testing::CliOptions o;
  o.stdout_file = stdout_file;
  return episodic::testing::run_episodic(args, o);
}

bool save_frame(const fs::path& video, int index, const fs::path& png) {
  cv::VideoCapture cap(video.string());
  cv::Mat f;
  for (int i = 0; i <= index; ++i)
    if (!cap.read(f)) return false;
  return cv::imwrite(png.string(), f);
}

class RealFootageCli : public ::testing::Test {
 protected:
  void SetUp() override {
    for (const char* v : {"box.mp4", "cup.mp4", "vtest.avi"})
      if (!fs::exists(video_path(v)))
        GTEST_SKIP() << video_path(v)
                     << " is missing: run scripts/setup.sh (it extracts OpenCV's sample videos "
                     << "from Debian's opencv-doc into the build tree)";
  }
};

TEST_F(RealFootageCli, MemoriseRecallAndAct) {
  episodic::testing::TempDir tmp;
  episodic::testing::save_random_model(tmp.path / "tiny.pt", 0);
  {
    std::ofstream csv(tmp.path / "episodes.csv");
    csv << "path,label,start_s,end_s\n";
    for (int k = 0; k < 3; ++k)
      csv << video_path("box.mp4").string() << ",box," << 2 * k + 2 << "," << 2 * k + 4 << "\n";
    for (int k = 0; k < 3; ++k)
      csv << video_path("cup.mp4").string() << ",cup," << 2 * k << "," << 2 * k + 2 << "\n";
  }
  const auto m = run_cli("memorize --model " + (tmp.path / "tiny.pt").string() + " --memory " +
                         (tmp.path / "m.db").string() + " " + (tmp.path / "episodes.csv").string());
  ASSERT_EQ(m.code, 0) << m.out;
  // A still of the box (frame 304, 10 s: after the memorised episodes).
  ASSERT_TRUE(save_frame(video_path("box.mp4"), 304, tmp.path / "box_scene.png"));
  const auto a = run_cli("act --memory " + (tmp.path / "m.db").string() + " --scene " +
                             (tmp.path / "box_scene.png").string() + " --out " + (tmp.path / "act").string() +
                             " --table-distance 0.6 --json",
                         tmp.path / "act.stdout");
  ASSERT_EQ(a.code, 0) << a.out;
  const nlohmann::json j = nlohmann::json::parse(a.out);
  EXPECT_EQ(j["episode"]["label"], "box") << j["episode"].dump();
  const std::string from = j["scene"]["object"]["from"];
  EXPECT_NE(from, "salient blob");
  EXPECT_EQ(j["demonstration"]["tracker"], "flow");
  EXPECT_TRUE(j["trajectory"][0].contains("Z_m"));
  EXPECT_DOUBLE_EQ(j["trajectory"][0]["Z_m"].get<double>(), 0.6);
  EXPECT_FALSE(cv::imread((tmp.path / "act" / "act.png").string()).empty());
}

TEST_F(RealFootageCli, WatchTheLongVideo) {
  episodic::testing::TempDir tmp;
  episodic::testing::save_random_model(tmp.path / "tiny.pt", 0);
  const auto w = run_cli("watch " + video_path("vtest.avi").string() + " --model " +
                         (tmp.path / "tiny.pt").string() + " --memory " + (tmp.path / "w.db").string());
  ASSERT_EQ(w.code, 0) << w.out;
  const auto info = run_cli("memory info " + (tmp.path / "w.db").string());
  ASSERT_EQ(info.code, 0) << info.out;
  // 79.5 s cut into episodes: several of them.
  const auto at = info.out.find("episodes");
  ASSERT_NE(at, std::string::npos) << info.out;
  EXPECT_GE(std::stoi(info.out.substr(at + 8)), 5) << info.out;
}

}  // namespace
}  // namespace episodic::robot
