#include "robot/camera_motion.h"

#include <algorithm>
#include <cmath>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "util/error.h"

namespace episodic::robot {

cv::Point2d apply(const cv::Matx23d& m, cv::Point2d p) {
  return {m(0, 0) * p.x + m(0, 1) * p.y + m(0, 2), m(1, 0) * p.x + m(1, 1) * p.y + m(1, 2)};
}

cv::Matx23d invert(const cv::Matx23d& m) {
  cv::Matx23d r;
  cv::invertAffineTransform(m, r);
  return r;
}

cv::Matx23d compose(const cv::Matx23d& a, const cv::Matx23d& b) {
  const cv::Matx33d A(a(0, 0), a(0, 1), a(0, 2), a(1, 0), a(1, 1), a(1, 2), 0, 0, 1);
  const cv::Matx33d B(b(0, 0), b(0, 1), b(0, 2), b(1, 0), b(1, 1), b(1, 2), 0, 0, 1);
  const cv::Matx33d C = A * B;
  return {C(0, 0), C(0, 1), C(0, 2), C(1, 0), C(1, 1), C(1, 2)};
}

double rotation_deg(const cv::Matx23d& m) { return std::atan2(m(1, 0), m(0, 0)) * 180.0 / CV_PI; }
double scale_of(const cv::Matx23d& m) { return std::hypot(m(0, 0), m(1, 0)); }

CameraMotion estimate_camera_motion(const std::vector<cv::Mat>& gray, const std::vector<cv::Rect>& exclude,
                                    const CameraMotionOptions& opt) {
  CameraMotion out;
  if (gray.empty()) return out;
  for (size_t t = 0; t < gray.size(); ++t)
    if (gray[t].size() != gray[0].size() || gray[t].type() != CV_8UC1)
      throw Error("camera motion: frame " + std::to_string(t) + " is not CV_8UC1 of the size of frame 0");
  const cv::Size size = gray[0].size();
  const cv::Point2d centre((size.width - 1) / 2.0, (size.height - 1) / 2.0);
  out.to_first.assign(gray.size(), cv::Matx23d(1, 0, 0, 0, 1, 0));
  out.reliable.assign(gray.size(), true);
  cv::Mat mask(size, CV_8U);
  for (size_t t = 1; t < gray.size(); ++t) {
    mask.setTo(255);
    if (!exclude.empty()) cv::rectangle(mask, exclude[t - 1], cv::Scalar(0), cv::FILLED);
    std::vector<cv::Point2f> p0, p1, back;
    // The strongest corners, and points on a regular grid: a textured
    // object would own most of the strongest corners, while the background
    // covers most of the grid. The backward check drops the points on plain
    // areas.
    cv::goodFeaturesToTrack(gray[t - 1], p0, opt.max_corners, opt.quality, opt.min_distance, mask);
    const int spacing = std::max(4, std::min(size.width, size.height) / std::max(1, opt.grid));
    // Only where there is texture to follow: Lucas-Kanade leaves a point on
    // a plain area where it is, a vote for "no motion".
    cv::Mat eig;
    cv::cornerMinEigenVal(gray[t - 1], eig, 5, 3);
    double eig_max = 0;
    cv::minMaxLoc(eig, nullptr, &eig_max);
    for (int y = spacing / 2; y < size.height; y += spacing)
      for (int x = spacing / 2; x < size.width; x += spacing)
        if (mask.at<uint8_t>(y, x) && eig.at<float>(y, x) >= opt.grid_texture * eig_max)
          p0.emplace_back(static_cast<float>(x), static_cast<float>(y));
    cv::Matx23d step(1, 0, 0, 0, 1, 0);  // frame t -> frame t-1
    bool ok = false;
    if (p0.size() >= static_cast<size_t>(opt.min_inliers)) {
      std::vector<uchar> st, st_back;
      std::vector<float> err;
      const cv::TermCriteria stop(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01);
      cv::calcOpticalFlowPyrLK(gray[t - 1], gray[t], p0, p1, st, err, {15, 15}, 2, stop);
      cv::calcOpticalFlowPyrLK(gray[t], gray[t - 1], p1, back, st_back, err, {15, 15}, 2, stop);
      std::vector<cv::Point2f> a, b;  // a in frame t, b in frame t-1
      for (size_t k = 0; k < p0.size(); ++k) {
        if (!st[k] || !st_back[k]) continue;
        if (cv::norm(back[k] - p0[k]) > 0.5) continue;  // forward-backward check
        a.push_back(p1[k]);
        b.push_back(p0[k]);
      }
      if (a.size() >= static_cast<size_t>(opt.min_inliers)) {
        std::vector<uchar> inl;
        cv::Mat m = cv::estimateAffinePartial2D(a, b, inl, cv::RANSAC, opt.ransac_px, 2000, 0.995, 10);
        const int n_in = static_cast<int>(std::count(inl.begin(), inl.end(), 1));
        // The agreeing points must spread over the view: many corners on a
        // textured object over a plain table agree too, on its motion.
        cv::Rect2f spread;
        {
          std::vector<cv::Point2f> in;
          for (size_t k = 0; k < b.size(); ++k)
            if (inl[k]) in.push_back(b[k]);
          if (!in.empty()) spread = cv::boundingRect(in);
        }
        const bool spread_ok = spread.width >= opt.min_spread * size.width &&
                               spread.height >= opt.min_spread * size.height;
        if (!m.empty() && n_in >= opt.min_inliers && spread_ok) {
          step = cv::Matx23d(m.ptr<double>(0)[0], m.ptr<double>(0)[1], m.ptr<double>(0)[2],
                             m.ptr<double>(1)[0], m.ptr<double>(1)[1], m.ptr<double>(1)[2]);
          ok = true;
          // A static camera stays exactly still: the median shift of the
          // inliers is tiny, or "no motion" explains nearly as many points
          // as the fitted motion (the simpler model wins).
          std::vector<double> d;
          int still = 0;
          for (size_t k = 0; k < a.size(); ++k) {
            if (inl[k]) d.push_back(cv::norm(a[k] - b[k]));
            if (cv::norm(a[k] - b[k]) < 2 * opt.still_px) ++still;
          }
          std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
          if ((d[d.size() / 2] < opt.still_px && std::abs(rotation_deg(step)) < 0.05) || still >= 0.8 * n_in)
            step = cv::Matx23d(1, 0, 0, 0, 1, 0);
        }
      }
    }
    out.reliable[t] = ok;
    out.to_first[t] = compose(out.to_first[t - 1], step);
    out.max_shift_px = std::max(out.max_shift_px, cv::norm(apply(out.to_first[t], centre) - centre));
  }
  // Under a pixel in all: a static camera whose steps picked up noise.
  if (out.max_shift_px < opt.min_shift_px) {
    out.to_first.assign(gray.size(), cv::Matx23d(1, 0, 0, 0, 1, 0));
    out.max_shift_px = 0;
  }
  return out;
}

std::vector<cv::Mat> stabilise(const std::vector<cv::Mat>& frames, const CameraMotion& motion) {
  EPISODIC_CHECK(frames.size() == motion.to_first.size(),
                 "stabilise: " << frames.size() << " frames, " << motion.to_first.size() << " transforms");
  std::vector<cv::Mat> out(frames.size());
  cv::Mat valid, ones(frames.empty() ? cv::Size() : frames[0].size(), CV_8U, cv::Scalar(255));
  for (size_t t = 0; t < frames.size(); ++t) {
    const cv::Matx23d& m = motion.to_first[t];
    if (t == 0 || m == cv::Matx23d(1, 0, 0, 0, 1, 0)) {
      out[t] = frames[t];
      continue;
    }
    cv::warpAffine(frames[t], out[t], m, frames[t].size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    // What frame t does not see is shown as frame 0 saw it: the same pixels
    // in every frame, so the uncovered border never looks like motion.
    cv::warpAffine(ones, valid, m, ones.size(), cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
    cv::erode(valid, valid, cv::Mat(), cv::Point(-1, -1), 1);
    frames[0].copyTo(out[t], ~valid);
  }
  return out;
}

}  // namespace episodic::robot
