#include "robot/scene_object.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "util/error.h"

namespace episodic::robot {

std::optional<SceneObject> find_salient_object(const cv::Mat& image, const SalientObjectOptions& opt) {
  if (image.empty() || image.cols < 8 || image.rows < 8)
    throw Error("salient object: the scene image is empty or smaller than 8x8 (" +
                std::to_string(image.cols) + "x" + std::to_string(image.rows) + ")");
  if (image.type() != CV_8UC3 && image.type() != CV_8UC1)
    throw Error("salient object: the scene image has OpenCV type " + std::to_string(image.type()) +
                ", expected CV_8UC3 or CV_8UC1");
  cv::Mat bgr = image;
  if (image.type() == CV_8UC1) cv::cvtColor(image, bgr, cv::COLOR_GRAY2BGR);
  cv::Mat blurred, f, lab;
  cv::GaussianBlur(bgr, blurred, {0, 0}, opt.blur_sigma);
  blurred.convertTo(f, CV_32F, 1.0 / 255.0);
  cv::cvtColor(f, lab, cv::COLOR_BGR2Lab);

  const int b = std::max(1, std::min(opt.border_px, std::min(image.cols, image.rows) / 4));
  std::vector<float> ch[3];
  for (int y = 0; y < lab.rows; ++y) {
    const cv::Vec3f* row = lab.ptr<cv::Vec3f>(y);
    for (int x = 0; x < lab.cols; ++x) {
      if (y >= b && y < lab.rows - b && x >= b && x < lab.cols - b) continue;
      for (int c = 0; c < 3; ++c) ch[c].push_back(row[x][c]);
    }
  }
  cv::Vec3f bg;
  for (int c = 0; c < 3; ++c) {
    auto mid = ch[c].begin() + ch[c].size() / 2;
    std::nth_element(ch[c].begin(), mid, ch[c].end());
    bg[c] = *mid;
  }
  cv::Mat dist(lab.size(), CV_32F);
  for (int y = 0; y < lab.rows; ++y) {
    const cv::Vec3f* row = lab.ptr<cv::Vec3f>(y);
    float* d = dist.ptr<float>(y);
    for (int x = 0; x < lab.cols; ++x) d[x] = static_cast<float>(cv::norm(row[x] - bg));
  }
  double max_d = 0;
  cv::minMaxLoc(dist, nullptr, &max_d);
  if (max_d < opt.min_contrast) return std::nullopt;
  cv::Mat d8;
  dist.convertTo(d8, CV_8U, 255.0 / max_d);
  cv::Mat mask;
  const double otsu = cv::threshold(d8, mask, 0, 255, cv::THRESH_BINARY | cv::THRESH_OTSU);
  const double thr = std::max(otsu * max_d / 255.0, opt.min_contrast);
  cv::threshold(dist, mask, thr, 255, cv::THRESH_BINARY);
  mask.convertTo(mask, CV_8U);
  cv::morphologyEx(mask, mask, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_ELLIPSE, {3, 3}));

  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
  const double min_area = std::max(4.0, opt.min_area_frac * image.total());
  std::vector<double> mass(n, 0.0);
  for (int y = 0; y < labels.rows; ++y) {
    const int* l = labels.ptr<int>(y);
    const float* d = dist.ptr<float>(y);
    for (int x = 0; x < labels.cols; ++x)
      if (l[x] > 0) mass[l[x]] += d[x];
  }
  int best = -1;
  double best_score = 0;
  for (int k = 1; k < n; ++k) {
    const int area = stats.at<int>(k, cv::CC_STAT_AREA);
    if (area < min_area) continue;
    const int x0 = stats.at<int>(k, cv::CC_STAT_LEFT), y0 = stats.at<int>(k, cv::CC_STAT_TOP);
    const int w = stats.at<int>(k, cv::CC_STAT_WIDTH), h = stats.at<int>(k, cv::CC_STAT_HEIGHT);
    const bool touches = x0 == 0 || y0 == 0 || x0 + w == image.cols || y0 + h == image.rows;
    const double score = mass[k] * (touches ? 0.25 : 1.0);
    if (score > best_score) {
      best_score = score;
      best = k;
    }
  }
  if (best < 0) return std::nullopt;
  SceneObject o;
  o.center = {centroids.at<double>(best, 0), centroids.at<double>(best, 1)};
  o.box = cv::Rect2d(stats.at<int>(best, cv::CC_STAT_LEFT), stats.at<int>(best, cv::CC_STAT_TOP),
                     stats.at<int>(best, cv::CC_STAT_WIDTH), stats.at<int>(best, cv::CC_STAT_HEIGHT));
  o.contrast = mass[best] / stats.at<int>(best, cv::CC_STAT_AREA);
  return o;
}

}  // namespace episodic::robot
