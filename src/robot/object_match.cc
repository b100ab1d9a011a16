#include "robot/object_match.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "robot/scene_object.h"
#include "util/error.h"

namespace episodic::robot {
namespace {

cv::Mat gray_of(const cv::Mat& img) {
  if (img.channels() == 1) return img;
  cv::Mat g;
  cv::cvtColor(img, g, cv::COLOR_BGR2GRAY);
  return g;
}

std::optional<ObjectMatch> by_features(const cv::Mat& scene_gray, const cv::Mat& patch_gray,
                                       cv::Point2d patch_origin, cv::Point2d centre_in_patch,
                                       cv::Size2d expected, const ObjectMatchOptions& opt) {
  cv::Ptr<cv::SIFT> sift = cv::SIFT::create();
  std::vector<cv::KeyPoint> kp_p, kp_s;
  cv::Mat d_p, d_s;
  sift->detectAndCompute(patch_gray, cv::noArray(), kp_p, d_p);
  if (kp_p.size() < static_cast<size_t>(opt.min_inliers)) return std::nullopt;
  sift->detectAndCompute(scene_gray, cv::noArray(), kp_s, d_s);
  if (kp_s.size() < static_cast<size_t>(opt.min_inliers)) return std::nullopt;
  cv::BFMatcher matcher(cv::NORM_L2);
  std::vector<std::vector<cv::DMatch>> knn;
  matcher.knnMatch(d_p, d_s, knn, 2);
  std::vector<cv::Point2f> a, b;
  for (const auto& m : knn)
    if (m.size() == 2 && m[0].distance < opt.ratio * m[1].distance) {
      a.push_back(kp_p[m[0].queryIdx].pt);
      b.push_back(kp_s[m[0].trainIdx].pt);
    }
  if (a.size() < static_cast<size_t>(opt.min_inliers)) return std::nullopt;
  std::vector<uchar> inl;
  cv::Mat H = cv::findHomography(a, b, cv::RANSAC, 3.0, inl, 2000, 0.995);
  if (H.empty()) return std::nullopt;
  const int n_in = static_cast<int>(std::count(inl.begin(), inl.end(), 1));
  if (n_in < opt.min_inliers) return std::nullopt;
  const double w = patch_gray.cols, h = patch_gray.rows;
  std::vector<cv::Point2f> quad = {{0, 0},
                                   {static_cast<float>(w), 0},
                                   {static_cast<float>(w), static_cast<float>(h)},
                                   {0, static_cast<float>(h)}},
                           proj;
  cv::perspectiveTransform(quad, proj, H);
  if (!cv::isContourConvex(proj)) return std::nullopt;
  const double area = std::abs(cv::contourArea(proj));
  const double ratio = area / std::max(1.0, w * h);
  if (ratio < 1.0 / 16 || ratio > 16) return std::nullopt;
  std::vector<cv::Point2f> c = {cv::Point2f(static_cast<float>(centre_in_patch.x),
                                            static_cast<float>(centre_in_patch.y)),
                                cv::Point2f(static_cast<float>(centre_in_patch.x + 10),
                                            static_cast<float>(centre_in_patch.y))},
                           pc;
  cv::perspectiveTransform(c, pc, H);
  ObjectMatch m;
  m.method = "features";
  m.center = pc[0];
  m.angle_deg = std::atan2(pc[1].y - pc[0].y, pc[1].x - pc[0].x) * 180 / CV_PI;
  m.scale = std::sqrt(ratio);
  m.box = cv::Rect2d(m.center.x - expected.width * m.scale / 2, m.center.y - expected.height * m.scale / 2,
                     expected.width * m.scale, expected.height * m.scale);
  m.inliers = n_in;
  m.score = static_cast<double>(n_in) / a.size();
  (void)patch_origin;
  return m;
}

std::optional<ObjectMatch> by_template(const cv::Mat& scene_gray, const cv::Mat& patch_gray,
                                       cv::Point2d centre_in_patch, cv::Size2d expected,
                                       const ObjectMatchOptions& opt) {
  std::optional<ObjectMatch> best;
  for (double s : {1.0, 0.85, 1.18, 0.7, 1.4}) {
    cv::Mat t;
    const cv::Size ts(std::max(4, static_cast<int>(std::lround(patch_gray.cols * s))),
                      std::max(4, static_cast<int>(std::lround(patch_gray.rows * s))));
    if (ts.width >= scene_gray.cols || ts.height >= scene_gray.rows) continue;
    cv::resize(patch_gray, t, ts, 0, 0, s < 1 ? cv::INTER_AREA : cv::INTER_LINEAR);
    cv::Mat r;
    cv::matchTemplate(scene_gray, t, r, cv::TM_CCOEFF_NORMED);
    double mx = 0;
    cv::Point at;
    cv::minMaxLoc(r, nullptr, &mx, nullptr, &at);
    if (mx < opt.min_correlation || (best && best->score >= mx)) continue;
    ObjectMatch m;
    m.method = "template";
    m.scale = s;
    m.center = cv::Point2d(at.x + (centre_in_patch.x + 0.5) * ts.width / patch_gray.cols - 0.5,
                           at.y + (centre_in_patch.y + 0.5) * ts.height / patch_gray.rows - 0.5);
    m.box = cv::Rect2d(m.center.x - expected.width * s / 2, m.center.y - expected.height * s / 2,
                       expected.width * s, expected.height * s);
    m.score = mx;
    best = m;
  }
  return best;
}

}  // namespace

std::optional<ObjectMatch> match_object(const cv::Mat& scene, const cv::Mat& episode_frame,
                                        const cv::Rect2d& object_box, cv::Point2d object_center,
                                        const ObjectMatchOptions& opt) {
  if (scene.empty() || episode_frame.empty()) throw Error("object match: empty scene or episode frame");
  const cv::Rect2d frame(0, 0, episode_frame.cols, episode_frame.rows);
  const double mx = object_box.width * opt.patch_margin, my = object_box.height * opt.patch_margin;
  const cv::Rect2d grown(object_box.x - mx, object_box.y - my, object_box.width + 2 * mx,
                         object_box.height + 2 * my);
  const cv::Rect2d inside = grown & frame;
  if (inside.width < 2 || inside.height < 2)
    throw Error("object match: the object's box (" + std::to_string(object_box.x) + ", " +
                std::to_string(object_box.y) + ", " + std::to_string(object_box.width) + ", " +
                std::to_string(object_box.height) + ") does not overlap the episode frame");
  // The episode at the scene's resolution.
  const double sx = static_cast<double>(scene.cols) / episode_frame.cols;
  const double sy = static_cast<double>(scene.rows) / episode_frame.rows;
  cv::Mat ep = episode_frame;
  if (sx != 1 || sy != 1)
    cv::resize(episode_frame, ep, scene.size(), 0, 0, sx < 1 ? cv::INTER_AREA : cv::INTER_LINEAR);
  auto sc = [&](cv::Point2d p) { return cv::Point2d((p.x + 0.5) * sx - 0.5, (p.y + 0.5) * sy - 0.5); };
  cv::Rect r(static_cast<int>(std::floor(inside.x * sx)), static_cast<int>(std::floor(inside.y * sy)),
             static_cast<int>(std::ceil(inside.width * sx)), static_cast<int>(std::ceil(inside.height * sy)));
  r &= cv::Rect(0, 0, ep.cols, ep.rows);
  if (r.width < 4 || r.height < 4) return std::nullopt;
  const cv::Mat scene_gray = gray_of(scene), ep_gray = gray_of(ep);
  const cv::Mat patch_gray = ep_gray(r).clone();
  const cv::Point2d c = sc(object_center) - cv::Point2d(r.x, r.y);
  const cv::Size2d expected(object_box.width * sx, object_box.height * sy);
  if (auto m = by_features(scene_gray, patch_gray, cv::Point2d(r.x, r.y), c, expected, opt)) return m;
  // The template is the box itself: the table around the object would
  // match the table elsewhere.
  const cv::Rect2d tb = object_box & frame;
  cv::Rect rt(static_cast<int>(std::floor(tb.x * sx)), static_cast<int>(std::floor(tb.y * sy)),
              static_cast<int>(std::ceil(tb.width * sx)), static_cast<int>(std::ceil(tb.height * sy)));
  rt &= cv::Rect(0, 0, ep.cols, ep.rows);
  if (rt.width < 4 || rt.height < 4) return std::nullopt;
  return by_template(scene_gray, ep_gray(rt).clone(), sc(object_center) - cv::Point2d(rt.x, rt.y), expected,
                     opt);
}

SceneObjectFound find_recalled_object(const cv::Mat& scene, const std::vector<cv::Mat>& episode_frames,
                                      const ObjectTrajectory& trajectory, const ObjectMatchOptions& opt) {
  SceneObjectFound out;
  if (trajectory.found() && !episode_frames.empty()) {
    // The object in the episode's first frame, when it was located there
    // (detected, tracked or interpolated), else its first detection.
    const TrajectoryPoint* at = &trajectory.points.front();
    if (at->source == PointSource::kHeld)
      for (const auto& p : trajectory.points)
        if (p.source == PointSource::kDetected) {
          at = &p;
          break;
        }
    const cv::Mat& frame = episode_frames[static_cast<size_t>(at->frame)];
    // The trajectory is in the frames' pixels; the frames given may be at
    // another resolution (e.g. the source video).
    const double fx = static_cast<double>(frame.cols) / trajectory.width;
    const double fy = static_cast<double>(frame.rows) / trajectory.height;
    const cv::Rect2d box(at->box.x * fx, at->box.y * fy, at->box.width * fx, at->box.height * fy);
    const cv::Point2d c((at->center.x + 0.5) * fx - 0.5, (at->center.y + 0.5) * fy - 0.5);
    out.episode_frame = at->frame;
    const cv::Rect2d inside = box & cv::Rect2d(0, 0, frame.cols, frame.rows);
    if (inside.width >= 2 && inside.height >= 2) {
      if (auto m = match_object(scene, frame, box, c, opt)) {
        out.center = m->center;
        out.box = m->box;
        out.from = m->method;
        out.match = m;
        return out;
      }
    }
  }
  if (const auto s = find_salient_object(scene)) {
    out.center = s->center;
    out.box = s->box;
    out.from = "salient blob";
    return out;
  }
  out.from = "";
  return out;
}

}  // namespace episodic::robot
