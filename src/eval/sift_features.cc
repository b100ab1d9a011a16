#include "eval/sift_features.h"

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>

#include "eval/clip_set.h"
#include "util/error.h"

namespace episodic::eval {

cv::Mat sift_descriptors(const Clip& clip, const SiftOptions& opt) {
  const int available = std::min(clip.frames, std::max(1, opt.frames_in));
  if (available < 1) throw Error("SIFT descriptors: clip has no frames");
  cv::Ptr<cv::SIFT> sift = cv::SIFT::create(opt.dense_step > 0 ? 0 : opt.max_keypoints, 3,
                                            opt.contrast_threshold);
  cv::Mat out(0, 128, CV_32F);
  for (int t : equidistant_frames(available, opt.frames)) {
    cv::Mat rgb(clip.height, clip.width, CV_8UC3, const_cast<uint8_t*>(clip.frame(t)));
    cv::Mat gray;
    cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);
    std::vector<cv::KeyPoint> kp;
    cv::Mat desc;
    if (opt.dense_step > 0) {
      const float size = static_cast<float>(opt.dense_step) * 2.0f;
      for (int y = opt.dense_step; y < gray.rows - opt.dense_step / 2; y += opt.dense_step)
        for (int x = opt.dense_step; x < gray.cols - opt.dense_step / 2; x += opt.dense_step)
          kp.emplace_back(static_cast<float>(x), static_cast<float>(y), size);
      sift->compute(gray, kp, desc);
    } else {
      sift->detectAndCompute(gray, cv::noArray(), kp, desc);
    }
    if (!desc.empty()) {
      desc.convertTo(desc, CV_32F);
      out.push_back(desc);
    }
  }
  return out;
}

}  // namespace episodic::eval
