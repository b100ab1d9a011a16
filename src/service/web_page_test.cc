// The web page of `episodic serve` in a real headless Chromium (Debian's
// chromium, driven by puppeteer-core from tests/web): browse, upload a clip
// and see the matches, play an episode's reconstruction and prediction, draw
// the recalled motion on a scene. Any console error fails the test.
// Leaves page-after-recall.png (and page-after-recall-act.png) in the test's folder.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <array>
#include <cstdio>

#include "data/synth.h"
#include "memory/memorize.h"
#include "memory/testing/test_data.h"
#include "model/checkpoint.h"
#include "testing/temp_dir.h"
#include "video/frame_sequence.h"
#include "service/testing/server_process.h"

#ifndef EPISODIC_SOURCE_DIR
#error "EPISODIC_SOURCE_DIR must name the source tree"
#endif

namespace episodic {
namespace {
namespace fs = std::filesystem;

std::string run(const std::string& cmd, int* code) {
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  std::string out;
  std::array<char, 4096> buf{};
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  *code = WEXITSTATUS(pclose(p));
  return out;
}

TEST(WebPage, RecallThroughThePageInHeadlessChromium) {
  const fs::path web = fs::path(EPISODIC_SOURCE_DIR) / "tests" / "web";
  int code = 0;
  const std::string node = run("node --version", &code);
  ASSERT_EQ(code, 0) << "node is missing (scripts/setup.sh installs nodejs): " << node;
  ASSERT_TRUE(fs::exists(web / "node_modules" / "puppeteer-core"))
      << "puppeteer-core is not installed in " << web << " (scripts/setup.sh runs npm ci there)";
  ASSERT_TRUE(fs::exists("/usr/bin/chromium") || std::getenv("EPISODIC_CHROMIUM"))
      << "chromium is missing (scripts/packages.txt)";

  const fs::path root = testing::temp_dir("web_page");
  const SynthDatasetOptions o = testing::small_synth(root / "synth", 1, 1, /*size=*/64);
  write_synth_dataset(o);
  testing::save_random_model(root / "tiny.pt", 1);
  EpisodeEncoder enc = EpisodeEncoder::load(root / "tiny.pt");
  MemorizeOptions mo;
  mo.progress = false;
  memorize({o.out}, enc, root / "memory.db", mo);
  std::vector<fs::path> videos;
  for (const auto& f : fs::directory_iterator(o.out / "20bn-something-something-v2"))
    videos.push_back(f.path());
  std::sort(videos.begin(), videos.end());
  // The scene: the first frame of a stored clip (its object stands out).
  const auto seq = read_all_frames(videos.at(0));
  const fs::path scene = root / "scene.png";
  ASSERT_TRUE(cv::imwrite(scene.string(), seq.frames.front()));

  testing::Server s(root / "memory.db", root / "serve.log");
  const fs::path shot = fs::absolute("page-after-recall.png");
  const std::string cmd = "cd " + web.string() +
                          " && node page_test.js http://127.0.0.1:" + std::to_string(s.port) + "/ " +
                          videos.at(0).string() + " " + shot.string() + " " + scene.string();
  const std::string out = run("timeout 120 sh -c '" + cmd + "'", &code);
  std::printf("%s", out.c_str());
  EXPECT_EQ(code, 0) << out << "\nserver log:\n" << read_file(s.log);
  EXPECT_NE(out.find("page test: ok"), std::string::npos);
  EXPECT_TRUE(fs::exists(shot));
  std::error_code ec;
  fs::remove_all(root, ec);
}

}  // namespace
}  // namespace episodic
