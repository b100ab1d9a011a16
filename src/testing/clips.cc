#include "testing/clips.h"

#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace episodic::testing {

void write_frame_folder(const std::filesystem::path& dir, const Clip& clip) {
  std::filesystem::create_directories(dir);
  for (int t = 0; t < clip.frames; ++t) {
    cv::Mat rgb(clip.height, clip.width, CV_8UC3, const_cast<uint8_t*>(clip.frame(t))), bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    char name[32];
    std::snprintf(name, sizeof name, "%05d.jpg", t + 1);
    cv::imwrite((dir / name).string(), bgr);
  }
}

}  // namespace episodic::testing
