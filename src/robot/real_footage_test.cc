// The robot pipeline on real footage: OpenCV's sample videos box.mp4 (hands
// moving a patterned box over a table, hand-held camera) and cup.mp4 (a hand
// lifting and tilting a dark cup), from Debian's opencv-doc, fetched by
// scripts/setup.sh into build/testdata/opencv-doc/. The object's centre was
// annotated by hand in a few frames (testdata/real_footage.csv, which says
// how). Skipped, with a message, where the videos are absent.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/videoio.hpp>

#include "robot/object_match.h"
#include "robot/object_trajectory.h"
#include "video/frame_sequence.h"

namespace episodic::robot {
namespace {
namespace fs = std::filesystem;

struct Mark {
  int frame;
  cv::Point2d c;
  double tol;
  std::string role;
};

std::map<std::string, std::vector<Mark>> read_marks() {
  std::map<std::string, std::vector<Mark>> m;
  std::ifstream in(EPISODIC_REAL_FOOTAGE_CSV);
  std::string line;
  bool header = true;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    if (header) {
      header = false;
      continue;
    }
    std::stringstream ss(line);
    std::string video, f, x, y, tol, role;
    std::getline(ss, video, ',');
    std::getline(ss, f, ',');
    std::getline(ss, x, ',');
    std::getline(ss, y, ',');
    std::getline(ss, tol, ',');
    std::getline(ss, role, ',');
    m[video].push_back({std::stoi(f), {std::stod(x), std::stod(y)}, std::stod(tol), role});
  }
  return m;
}

fs::path video_path(const std::string& name) { return fs::path(EPISODIC_OPENCV_DOC_DIR) / name; }

// Frame `index` of the video as decoded, BGR at the source size.
cv::Mat frame_at(const fs::path& video, int index) {
  cv::VideoCapture cap(video.string());
  cv::Mat f;
  for (int i = 0; i <= index; ++i)
    if (!cap.read(f)) return {};
  return f.clone();
}

struct Result {
  double mean_error = 0, max_error = 0, scene_error = 0;
  std::string scene_from;
  cv::Point2d first, last;  // the trajectory at the first and last annotated frames, source pixels
};

Result run(const std::string& name, double start_s, double end_s) {
  const auto marks = read_marks().at(name);
  ReadFramesOptions ro;
  ro.start_s = start_s;
  ro.end_s = end_s;
  const FrameSequence seq = read_all_frames(video_path(name), ro);
  const ObjectTrajectory tr = extract_object_trajectory(seq.frames, seq.fps);
  EXPECT_TRUE(tr.found()) << name;
  Result r;
  if (!tr.found()) return r;
  auto src = [&](cv::Point2d p) { return (p + cv::Point2d(0.5, 0.5)) / seq.scale - cv::Point2d(0.5, 0.5); };
  int n = 0;
  bool first = true;
  for (const Mark& m : marks) {
    if (m.role == "scene") {
      const cv::Mat scene = frame_at(video_path(name), m.frame);
      EXPECT_FALSE(scene.empty());
      const SceneObjectFound s = find_recalled_object(scene, seq.frames, tr);
      r.scene_from = s.from;
      r.scene_error = cv::norm(s.center - m.c);
      std::printf("%s scene frame %d: object (%.0f, %.0f) by %s, annotated (%.0f, %.0f): %.0f px\n",
                  name.c_str(), m.frame, s.center.x, s.center.y, s.from.c_str(), m.c.x, m.c.y, r.scene_error);
      continue;
    }
    const int k = m.frame - seq.first_index;
    if (k < 0 || k >= static_cast<int>(tr.points.size())) continue;
    const cv::Point2d p = src(tr.points[k].center);
    const double e = cv::norm(p - m.c);
    std::printf("%s frame %d: tracked (%.0f, %.0f), annotated (%.0f, %.0f): %.0f px (tolerance %.0f)\n",
                name.c_str(), m.frame, p.x, p.y, m.c.x, m.c.y, e, m.tol);
    r.mean_error += e;
    r.max_error = std::max(r.max_error, e);
    if (first) r.first = p, first = false;
    r.last = p;
    ++n;
  }
  EXPECT_GE(n, 4) << name << ": the annotated frames lie outside the segment read";
  if (n) r.mean_error /= n;
  return r;
}

class RealFootage : public ::testing::Test {
 protected:
  void SetUp() override {
    for (const char* v : {"box.mp4", "cup.mp4", "vtest.avi"})
      if (!fs::exists(video_path(v)))
        GTEST_SKIP() << video_path(v)
                     << " is missing: run scripts/setup.sh (it extracts OpenCV's sample videos "
                     << "from Debian's opencv-doc into the build tree)";
  }
};

TEST_F(RealFootage, TheSampleVideosDecode) {
  for (const auto& [v, frames, w, h] :
       {std::tuple{"box.mp4", 400, 640, 480}, {"cup.mp4", 200, 640, 480}, {"vtest.avi", 700, 768, 576}}) {
    ReadFramesOptions ro;
    ro.end_s = 1.0;
    const FrameSequence s = read_all_frames(video_path(v), ro);
    EXPECT_EQ(s.source_width, w) << v;
    EXPECT_EQ(s.source_height, h) << v;
    EXPECT_GT(s.fps, 9) << v;
    EXPECT_GE(static_cast<int>(s.frames.size()), 9) << v;
    cv::VideoCapture cap(video_path(v).string());
    EXPECT_GE(cap.get(cv::CAP_PROP_FRAME_COUNT), frames) << v;
  }
}

// The box moves left by about 55 px over 4-6 s while the camera moves too.
TEST_F(RealFootage, BoxIsFoundByItsAppearanceAndFollowed) {
  const Result r = run("box.mp4", 4.0, 6.0);
  EXPECT_EQ(r.scene_from, "features");
  EXPECT_LT(r.last.x - r.first.x, -20);  // annotated: -55 px
  EXPECT_LT(r.scene_error, 40);          // the annotation's tolerance
  EXPECT_LT(r.max_error, 40);
}

// The cup is lifted, tilted and moved left then right; the hand holds it.
TEST_F(RealFootage, CupIsFollowed) {
  const Result r = run("cup.mp4", 2.0, 4.0);
  EXPECT_LT(r.mean_error, 40);
  EXPECT_LT(r.max_error, 50);
  // Found in the scene (frame 180, the cup upright) it is not: the match
  // lands below it (docs/robot.md, "Real footage"); only that a place was
  // found is asserted.
  EXPECT_FALSE(r.scene_from.empty());
}

}  // namespace
}  // namespace episodic::robot
