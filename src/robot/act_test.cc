// `episodic act` run as a user runs it: a fixture memory of three synthetic
// episodes (pushing right, lifting, pushing left) built with an untrained tiny
// model; a still of one episode's scene must recall that episode and give a
// motion in its direction.
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>
#include <torch/torch.h>

#include "memory/testing/test_data.h"
#include "model/checkpoint.h"
#include "model/composite_model.h"
#include "robot/act.h"
#include "robot/test_scene.h"
#include "testing/episodic_cli.h"
#include "testing/temp_dir.h"
#include "util/error.h"

namespace episodic::robot {
namespace {
namespace fs = std::filesystem;

using episodic::testing::CliRun;

CliRun run_cli(const std::string& args, const fs::path& stdout_file = {}) {
  episodic::testing::CliOptions o;
  o.stdout_file = stdout_file;
  return episodic::testing::run_episodic(args, o);
}

class ActCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    tmp_ = new episodic::testing::TempDir;
    dir_ = new fs::path(tmp_->path);
    episodic::testing::save_random_model(*dir_ / "tiny.pt", 0);

    struct Ep {
      const char* name;
      const char* label;
      testing::Action action;
      cv::Point2d from, to;
      cv::Scalar tint;
      unsigned seed;
    };
    const Ep eps[] = {
        {"push_right", "pushing right", testing::Action::kTranslate, {30, 70}, {96, 56}, {0, 60, 0}, 11},
        {"lift", "lifting", testing::Action::kLift, {}, {}, {60, 0, 0}, 12},
        {"push_left", "pushing left", testing::Action::kTranslate, {96, 60}, {30, 74}, {0, 0, 70}, 13},
    };
    for (const Ep& e : eps) {
      testing::SceneSpec spec;
      spec.action = e.action;
      spec.from = e.from;
      spec.to = e.to;
      spec.tint = e.tint;
      spec.seed = e.seed;
      // One object per scene, so that the salient blob is the object (the
      // distractor cases are in object_trajectory_test.cc).
      spec.rest_frames = 4;
      const testing::Scene s = testing::make_scene(spec);
      const fs::path video = *dir_ / (std::string(e.name) + ".avi");
      cv::VideoWriter w(video.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 24.0, {128, 128});
      ASSERT_TRUE(w.isOpened());
      for (const auto& f : s.frames) w.write(f);
      w.release();
      ASSERT_TRUE(cv::imwrite((*dir_ / (std::string(e.name) + "_scene.png")).string(), s.frames[0]));
      const CliRun m = run_cli("memorize --model " + (*dir_ / "tiny.pt").string() + " --memory " +
                               (*dir_ / "m.db").string() + " --label '" + e.label + "' " + video.string());
      ASSERT_EQ(m.code, 0) << m.out;
    }
  }
  static void TearDownTestSuite() {
    delete dir_;
    delete tmp_;
  }

  nlohmann::json act(const std::string& scene, const std::string& out) {
    const CliRun r = run_cli("act --model " + (*dir_ / "tiny.pt").string() + " --memory " +
                                 (*dir_ / "m.db").string() + " --scene " + (*dir_ / scene).string() +
                                 " --out " + (*dir_ / out).string() + " --json",
                             *dir_ / (out + ".stdout"));
    EXPECT_EQ(r.code, 0) << r.out;
    return nlohmann::json::parse(r.out);
  }

  static episodic::testing::TempDir* tmp_;
  static fs::path* dir_;
};
episodic::testing::TempDir* ActCli::tmp_ = nullptr;
fs::path* ActCli::dir_ = nullptr;

TEST_F(ActCli, RecallsTheEpisodeOfTheSceneAndMovesItsWay) {
  for (const auto& [scene, label, dir_x] : {std::tuple{"push_left_scene.png", "pushing left", -1},
                                            {"push_right_scene.png", "pushing right", +1}}) {
    const std::string out = std::string(scene) + "_act";
    const nlohmann::json j = act(scene, out);
    EXPECT_EQ(j["episode"]["label"], label) << j["episode"].dump();
    const auto& tr = j["trajectory"];
    ASSERT_GE(tr.size(), 3u);
    const double dx = tr.back()["x"].get<double>() - tr.front()["x"].get<double>();
    const double dy = tr.back()["y"].get<double>() - tr.front()["y"].get<double>();
    // The demonstrated pushes move 66 px sideways and 14 px vertically.
    EXPECT_GT(dir_x * dx, 50) << dx;
    EXPECT_LT(std::abs(dy), 25) << dy;
    // It starts at the object in the scene, found by its appearance in the
    // recalled episode.
    const std::string from = j["scene"]["object"]["from"];
    EXPECT_TRUE(from == "features" || from == "template") << from;
    const double ox = dir_x > 0 ? 30 : 96;
    EXPECT_NEAR(tr.front()["x"].get<double>(), ox, 3.0);
    // The files.
    const cv::Mat png = cv::imread((*dir_ / out / "act.png").string());
    EXPECT_FALSE(png.empty());
    std::ifstream csv(*dir_ / out / "trajectory.csv");
    std::string header;
    std::getline(csv, header);
    EXPECT_EQ(header, "t,x,y,z_rel,angle_deg");
    const nlohmann::json file = nlohmann::json::parse(std::ifstream(*dir_ / out / "trajectory.json"));
    EXPECT_EQ(file["trajectory"].size(), tr.size());
  }
}

// The library call behind the command: the same episode and motion, and
// the picture as PNG bytes instead of a file.
TEST_F(ActCli, LibraryCallMatchesTheCommand) {
  const nlohmann::json cli = act("push_right_scene.png", "library_cli");
  ActRequest req;
  req.memory = *dir_ / "m.db";
  req.model = *dir_ / "tiny.pt";
  req.scene_path = *dir_ / "push_right_scene.png";
  const ActResult r = episodic::robot::act(req);
  EXPECT_EQ(r.episode.label, "pushing right");
  EXPECT_NE(r.object_from, "salient blob");
  ASSERT_EQ(static_cast<size_t>(r.plan.adapted.size()), cli["trajectory"].size());
  EXPECT_DOUBLE_EQ(r.plan.adapted.t.back(), cli["trajectory"].back()["t"].get<double>());
  nlohmann::json j = act_json(r, req);
  EXPECT_EQ(j["trajectory"], cli["trajectory"]);
  EXPECT_EQ(j["episode"], cli["episode"]);
  const std::vector<uint8_t> png = png_bytes(r.picture);
  const cv::Mat decoded = cv::imdecode(png, cv::IMREAD_COLOR);
  EXPECT_EQ(decoded.size(), r.picture.size());
  EXPECT_EQ(cv::norm(decoded, r.picture, cv::NORM_INF), 0.0);

  ActRequest neither = req;
  neither.memory.clear();
  EXPECT_THROW(episodic::robot::act(neither), Error);
}

TEST_F(ActCli, GivenObjectAndErrors) {
  // The object is given: the motion starts there, not where it is found.
  const CliRun r = run_cli("act --memory " + (*dir_ / "m.db").string() + " --scene " +
                           (*dir_ / "push_right_scene.png").string() + " --object 20,100 --out " +
                           (*dir_ / "given_act").string());
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("'pushing right'"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("(20.0, 100.0) px, given"), std::string::npos) << r.out;

  const CliRun bad = run_cli("act --memory " + (*dir_ / "m.db").string() + " --scene " +
                             (*dir_ / "lift_scene.png").string() + " --object 20,abc");
  EXPECT_EQ(bad.code, 1);
  EXPECT_EQ(bad.out.rfind("episodic act: error: --object '20,abc'", 0), 0u) << bad.out;
  const CliRun outside = run_cli("act --memory " + (*dir_ / "m.db").string() + " --scene " +
                                 (*dir_ / "lift_scene.png").string() + " --object 500,10");
  EXPECT_EQ(outside.code, 1);
  EXPECT_NE(outside.out.find("outside the scene"), std::string::npos) << outside.out;
  const CliRun neither = run_cli("act --scene " + (*dir_ / "lift_scene.png").string());
  EXPECT_EQ(neither.code, 1);
  EXPECT_NE(neither.out.find("--memory"), std::string::npos) << neither.out;
}

}  // namespace
}  // namespace episodic::robot
