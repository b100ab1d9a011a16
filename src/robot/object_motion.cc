// The flow tracker (TrajectoryOptions::tracker = kFlow): camera motion
// removed, the blob method on the stabilised frames, the object's rotation
// and scale from the dense optical flow inside its region.
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <optional>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "robot/camera_motion.h"
#include "robot/object_trajectory.h"
#include "robot/trajectory_frames.h"

namespace episodic::robot {
namespace {

// Image motion below this (pixels per frame) is taken as standing still.
constexpr double kStillPx = 0.35;
// The object is followed in a disc of this fraction of its smaller side.
constexpr double kDiscFrac = 0.4;
// The candidate the tracker took before the contest (the blob track, else
// the first flow seed) wins unless another scores this many times more.
constexpr double kIncumbentPreference = 3.0;

std::vector<cv::Mat> to_gray(const std::vector<cv::Mat>& frames) {
  std::vector<cv::Mat> g(frames.size());
  for (size_t t = 0; t < frames.size(); ++t) cv::cvtColor(frames[t], g[t], cv::COLOR_BGR2GRAY);
  return g;
}

// Exposure and white balance drift (auto-exposure, flicker) changes every
// pixel and would all be foreground: each frame's channels are scaled by the
// gain that maps them onto frame 0's, the median of the pixel ratios (robust
// to the moving object and an arm, which cover a minority of the pixels).
std::vector<cv::Mat> match_exposure(std::vector<cv::Mat> frames) {
  if (frames.size() < 2 || frames[0].type() != CV_8UC3) return frames;
  const cv::Mat& ref = frames[0];
  const int step = std::max(1, static_cast<int>(std::sqrt(ref.total() / 4000.0)));
  std::vector<float> ratios[3];
  for (size_t t = 1; t < frames.size(); ++t) {
    for (auto& r : ratios) r.clear();
    for (int y = 0; y < ref.rows; y += step) {
      const uint8_t* a = ref.ptr<uint8_t>(y);
      const uint8_t* b = frames[t].ptr<uint8_t>(y);
      for (int x = 0; x < ref.cols; x += step)
        for (int k = 0; k < 3; ++k) {
          const int va = a[3 * x + k], vb = b[3 * x + k];
          if (va > 16 && vb > 16 && va < 245 && vb < 245) ratios[k].push_back(static_cast<float>(va) / vb);
        }
    }
    cv::Vec3d gain(1, 1, 1);
    bool change = false;
    for (int k = 0; k < 3; ++k) {
      if (ratios[k].size() < 50) continue;
      auto mid = ratios[k].begin() + ratios[k].size() / 2;
      std::nth_element(ratios[k].begin(), mid, ratios[k].end());
      gain[k] = *mid;
      if (std::abs(gain[k] - 1) > 0.01) change = true;
    }
    if (!change) continue;
    cv::Mat out;
    cv::multiply(frames[t], cv::Scalar(gain[0], gain[1], gain[2]), out);
    frames[t] = out;
  }
  return frames;
}

// The object's boxes in each frame's own pixels (world boxes moved by the
// camera), grown by `grow` about their centres, clipped to the frame.
std::vector<cv::Rect> image_boxes(const ObjectTrajectory& tr, const CameraMotion& cam, cv::Size size,
                                  double grow) {
  std::vector<cv::Rect> out(tr.points.size());
  for (size_t t = 0; t < tr.points.size(); ++t) {
    const TrajectoryPoint& p = tr.points[t];
    const cv::Point2d c = apply(invert(cam.to_first[t]), p.world);
    const double w = p.box.width * grow, h = p.box.height * grow;
    out[t] = cv::Rect(cv::Point(static_cast<int>(c.x - w / 2), static_cast<int>(c.y - h / 2)),
                      cv::Size(static_cast<int>(w + 1), static_cast<int>(h + 1))) &
             cv::Rect(0, 0, size.width, size.height);
  }
  return out;
}

// The blob method on the frames stabilised by `cam`; points' `world` and
// `center` both in the stabilised view (to_image() maps them back).
ObjectTrajectory blob_on_stabilised(const std::vector<cv::Mat>& frames, double fps, const CameraMotion& cam,
                                    const TrajectoryOptions& opt) {
  TrajectoryOptions o = opt;
  o.max_side = 0;  // already downscaled
  o.trim_arms = true;
  o.progress = false;
  const std::vector<cv::Mat> still = match_exposure(stabilise(frames, cam));
  ObjectTrajectory tr = extract_blob_trajectory(still, fps, o);
  for (auto& p : tr.points) p.world = p.center;  // world = the stabilised view
  (void)cam;
  return tr;
}

// Each point's centre and box in its own frame's pixels, from its world ones.
void to_image(ObjectTrajectory& tr, const CameraMotion& cam) {
  for (size_t t = 0; t < tr.points.size(); ++t) {
    TrajectoryPoint& p = tr.points[t];
    const cv::Matx23d back = invert(cam.to_first[t]);
    p.center = apply(back, p.world);
    const double s = scale_of(back);
    const cv::Point2d bc(p.box.x + p.box.width / 2, p.box.y + p.box.height / 2);
    const cv::Point2d ic = apply(back, bc);
    p.box = cv::Rect2d(ic.x - p.box.width * s / 2, ic.y - p.box.height * s / 2, p.box.width * s,
                       p.box.height * s);
  }
}

// The object's motion from frame f to frame g (stabilised, grey): a
// similarity fitted by RANSAC to the points of a disc around its centre `c`
// of radius `r`, followed by Lucas-Kanade (checked backwards), or sampled
// from the dense DIS flow where too few corners are found. Points that do not
// move are the table showing through the disc: left out, or the fit would
// prefer "no motion" (an object at rest leaves too few: nullopt, no change).
struct Step {
  cv::Matx23d m;         // frame f pixel -> frame g pixel
  bool corners = false;  // fitted to tracked corners (else to the DIS flow)
};
std::optional<Step> object_step(const cv::Mat& f, const cv::Mat& g, cv::Point2d c, double r,
                                cv::DISOpticalFlow& dis) {
  std::vector<cv::Point2f> a, b;
  cv::Mat disc(f.size(), CV_8U, cv::Scalar(0));
  cv::circle(disc, cv::Point(static_cast<int>(std::lround(c.x)), static_cast<int>(std::lround(c.y))),
             static_cast<int>(std::lround(r)), cv::Scalar(255), cv::FILLED);
  std::vector<cv::Point2f> p0, p1, back;
  cv::goodFeaturesToTrack(f, p0, 200, 0.005, 2, disc);
  if (p0.size() >= 8) {
    std::vector<uchar> st, st_back;
    std::vector<float> err;
    cv::calcOpticalFlowPyrLK(f, g, p0, p1, st, err, {11, 11}, 3);
    cv::calcOpticalFlowPyrLK(g, f, p1, back, st_back, err, {11, 11}, 3);
    for (size_t k = 0; k < p0.size(); ++k)
      if (st[k] && st_back[k] && cv::norm(back[k] - p0[k]) < 0.5) {
        a.push_back(p0[k]);
        b.push_back(p1[k]);
      }
  }
  const bool corners = a.size() >= 8;
  if (!corners) {
    a.clear();
    b.clear();
    cv::Mat flow;
    dis.calc(f, g, flow);
    const int step = std::max(1, static_cast<int>(r / 8));
    for (int y = static_cast<int>(c.y - r); y <= static_cast<int>(c.y + r); y += step)
      for (int x = static_cast<int>(c.x - r); x <= static_cast<int>(c.x + r); x += step) {
        if (x < 0 || y < 0 || x >= flow.cols || y >= flow.rows) continue;
        if ((x - c.x) * (x - c.x) + (y - c.y) * (y - c.y) > r * r) continue;
        const cv::Point2f d = flow.at<cv::Point2f>(y, x);
        a.emplace_back(static_cast<float>(x), static_cast<float>(y));
        b.emplace_back(static_cast<float>(x) + d.x, static_cast<float>(y) + d.y);
      }
  }
  const size_t all = a.size();
  size_t k = 0;
  for (size_t j = 0; j < a.size(); ++j)
    if (cv::norm(b[j] - a[j]) >= kStillPx) a[k] = a[j], b[k] = b[j], ++k;
  a.resize(k);
  b.resize(k);
  if (a.size() < 8 || a.size() * 5 < all) return std::nullopt;  // at rest
  std::vector<uchar> inl;
  cv::Mat m = cv::estimateAffinePartial2D(a, b, inl, cv::RANSAC, 0.7, 2000, 0.995, 10);
  const auto n_in = std::count(inl.begin(), inl.end(), 1);
  if (m.empty() || n_in < 8 || n_in * 3 < static_cast<long>(a.size())) return std::nullopt;
  const cv::Matx23d s(m.ptr<double>(0)[0], m.ptr<double>(0)[1], m.ptr<double>(0)[2], m.ptr<double>(1)[0],
                      m.ptr<double>(1)[1], m.ptr<double>(1)[2]);
  if (std::abs(rotation_deg(s)) > 30 || scale_of(s) < 0.8 || scale_of(s) > 1.25) return std::nullopt;
  return Step{s, corners};
}

// The object's rotation and scale in frame g against the seed frame, by
// direct image alignment (cv::findTransformECC, affine, over a disc of the
// seed's object), started from the chained estimate: no drift, where the
// frame-to-frame steps add up their errors. nullopt when the alignment does
// not converge, correlates below 0.6 or moves far from the start.
struct Pose {
  double angle_deg, log_scale;
};
std::optional<Pose> align_once(const cv::Mat& seed_gray, const cv::Mat& mask, cv::Point2d c_seed,
                               const cv::Mat& g, cv::Point2d c_g, const Pose& guess, double& rho) {
  const double k = std::exp(guess.log_scale), th = guess.angle_deg * CV_PI / 180;
  const double a = k * std::cos(th), b = k * std::sin(th);
  // seed pixel x -> frame g pixel: R (x - c_seed) + c_g
  cv::Mat w = (cv::Mat_<float>(2, 3) << a, -b, c_g.x - a * c_seed.x + b * c_seed.y, b, a,
               c_g.y - b * c_seed.x - a * c_seed.y);
  rho = 0;
  try {
    rho = cv::findTransformECC(seed_gray, g, w, cv::MOTION_AFFINE,
                               cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 50, 1e-5),
                               mask, 3);
  } catch (const cv::Exception&) {
    return std::nullopt;
  }
  const double a00 = w.at<float>(0, 0), a01 = w.at<float>(0, 1), a10 = w.at<float>(1, 0),
               a11 = w.at<float>(1, 1);
  const double angle = std::atan2(a10 - a01, a00 + a11) * 180 / CV_PI;
  const double scale = std::sqrt(std::max(1e-9, std::abs(a00 * a11 - a01 * a10)));
  const double d = std::remainder(angle - guess.angle_deg, 360.0);  // the turn nearest the guess
  if (std::abs(d) > 25 || std::abs(std::log(scale) - guess.log_scale) > 0.3) return std::nullopt;
  return Pose{guess.angle_deg + d, std::log(scale)};
}

std::optional<Pose> align_to_seed(const cv::Mat& seed_gray, const cv::Mat& mask, cv::Point2d c_seed,
                                  const cv::Mat& g, cv::Point2d c_g, const Pose& guess) {
  // The chained guess may lag a fast turn: a few starts around it, the best
  // correlation wins.
  std::optional<Pose> best;
  double best_rho = 0.6;
  for (double off : {0.0, 20.0, -20.0, 40.0, -40.0}) {
    double rho = 0;
    const auto p = align_once(seed_gray, mask, c_seed, g, c_g, {guess.angle_deg + off, guess.log_scale}, rho);
    if (p && rho > best_rho) best_rho = rho, best = p;
    if (best && best_rho > 0.9) break;
  }
  return best;
}

// The ring of radii 0.45 to 1.05 × `radius` around `c`, unwrapped into a
// polar image (cv::warpPolar: a row per 2°, clockwise on screen), smoothed.
constexpr int kRimRows = 180, kRimCols = 24;
constexpr double kRimInner = 0.45, kRimOuter = 1.05, kRimChanged = 12;
cv::Mat rim_polar(const cv::Mat& gray, cv::Point2d c, double radius) {
  // Samples outside the frame: without WARP_FILL_OUTLIERS warpPolar leaves
  // them unwritten (whatever the new matrix held); filled, they are black.
  // Either way they are not the object: NaN, with the samples the blur
  // mixed them into.
  const int flags = cv::INTER_LINEAR | cv::WARP_POLAR_LINEAR | cv::WARP_FILL_OUTLIERS;
  cv::Mat p, inside;
  cv::warpPolar(gray, p, {kRimCols, kRimRows}, c, kRimOuter * radius, flags);
  cv::warpPolar(cv::Mat(gray.size(), CV_8U, cv::Scalar(255)), inside, {kRimCols, kRimRows}, c,
                kRimOuter * radius, flags);
  p.convertTo(p, CV_32F);
  cv::GaussianBlur(p, p, {3, 3}, 0);
  cv::erode(inside == 255, inside, cv::Mat());
  p.setTo(std::numeric_limits<float>::quiet_NaN(), inside == 0);
  return p.colRange(static_cast<int>(std::ceil(kRimInner / kRimOuter * kRimCols)), kRimCols).clone();
}

// The pixels of the ring that differ between two polar images at no turn
// (samples outside the frame, NaN, never do), or nothing unless they go
// round the ring (40 % of its angles).
std::vector<cv::Point> rim_changed(const cv::Mat& pf, const cv::Mat& pg) {
  std::vector<cv::Point> changed;
  int rows = 0;
  for (int a = 0; a < pf.rows; ++a) {
    bool any = false;
    for (int r = 0; r < pf.cols; ++r)
      if (std::abs(pg.at<float>(a, r) - pf.at<float>(a, r)) > kRimChanged)
        changed.emplace_back(r, a), any = true;
    rows += any;
  }
  if (rows * 10 < pf.rows * 4 || changed.size() < 40) changed.clear();
  return changed;
}

// Mean difference over `changed` between pg and pf turned by `deg`, over
// the samples inside the frame in both (+inf where there are none).
double rim_cost(const cv::Mat& pf, const cv::Mat& pg, const std::vector<cv::Point>& changed, double deg) {
  const double rows = deg * kRimRows / 360.0;
  const int lo = static_cast<int>(std::floor(rows));
  const double w = rows - lo;
  double sum = 0;
  int n = 0;
  for (const cv::Point& p : changed) {
    const int a0 = ((p.y - lo) % kRimRows + kRimRows) % kRimRows, a1 = (a0 + kRimRows - 1) % kRimRows;
    const double v = (1 - w) * pf.at<float>(a0, p.x) + w * pf.at<float>(a1, p.x);
    const double d = std::abs(pg.at<float>(p.y, p.x) - v);
    if (std::isnan(d)) continue;
    sum += d;
    ++n;
  }
  return n ? sum / n : std::numeric_limits<double>::infinity();
}

}  // namespace

namespace detail {

// The object's turn from frame f to frame g by its rim, where a hand that
// holds it covers its middle: the frames around the centres `cf` and `cg`
// unwrapped into polar images (cv::warpPolar, 2° rows) over radii 0.45 to
// 1.05 × `radius`; the turn is the row shift that best explains the pixels
// that changed (a turn moves the rim's texture and outline along the angle,
// while a hand that holds the object stays where it is and does not change).
// nullopt unless the change goes round the rim (at least 40 % of the angles:
// an arm passing over one side is not a turn) and the best shift explains
// it clearly better than no turn.
std::optional<double> rim_turn_deg(const cv::Mat& f, const cv::Mat& g, cv::Point2d cf, cv::Point2d cg,
                                   double radius) {
  constexpr int kMaxShift = 15;  // rows: ±30°
  if (radius < 4) return std::nullopt;
  const cv::Mat pf = rim_polar(f, cf, radius), pg = rim_polar(g, cg, radius);
  const std::vector<cv::Point> changed = rim_changed(pf, pg);
  if (changed.empty()) return std::nullopt;
  std::array<double, 2 * kMaxShift + 1> cost{};
  for (int s = -kMaxShift; s <= kMaxShift; ++s)
    cost[s + kMaxShift] = rim_cost(pf, pg, changed, s * 360.0 / kRimRows);
  const int best = static_cast<int>(std::min_element(cost.begin(), cost.end()) - cost.begin());
  if (best == 0 || best == 2 * kMaxShift || cost[best] > 0.6 * cost[kMaxShift]) return std::nullopt;
  const double l = cost[best - 1], m = cost[best], h = cost[best + 1], den = l - 2 * m + h;
  const double sub = std::isfinite(den) && den > 1e-9 ? 0.5 * (l - h) / den : 0.0;
  return (best - kMaxShift + sub) * 360.0 / kRimRows;
}

}  // namespace detail

namespace {

// Where the object is first seen moving, from the dense flow alone: for the
// first frames t in turn, the DIS flow from t to t + 3 of the stabilised
// frames; pixels moving by more than 1 px form the moving region; an arm that
// holds the object is cut off (detail::trim_arm), and the largest part not
// touching the frame's edge is the seed. This finds a large object held all
// along (the median background holds it too) where the blob method sees only
// its edges. nullopt when nothing moves in the first half of the clip.
struct Seed {
  int frame = 0;
  cv::Point2d centre;
  cv::Rect box;
};
std::optional<Seed> flow_seed(const std::vector<cv::Mat>& still_gray, double min_area,
                              cv::DISOpticalFlow& dis, int from = 0, int until = -1) {
  const int n = static_cast<int>(still_gray.size());
  const cv::Size size = still_gray[0].size();
  cv::Mat flow, ch[2], mag, moving, labels, stats, centroids;
  if (until < 0) until = n / 2;
  for (int t = from; t + 1 < n && t <= until; ++t) {
    const int u = std::min(n - 1, t + 3);
    dis.calc(still_gray[t], still_gray[u], flow);
    cv::split(flow, ch);
    cv::magnitude(ch[0], ch[1], mag);
    // Parallax and the camera's residual move the background a little
    // everywhere: the threshold rises with the median motion.
    cv::Mat sorted = mag.reshape(1, 1).clone();
    cv::sort(sorted, sorted, cv::SORT_ASCENDING);
    const double median = sorted.at<float>(0, sorted.cols / 2);
    moving = mag > std::max(1.0, 3.0 * median);
    cv::morphologyEx(moving, moving, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_ELLIPSE, {5, 5}));
    const int k = cv::connectedComponentsWithStats(moving, labels, stats, centroids, 8, CV_32S);
    std::optional<Seed> best;
    double best_area = min_area;
    for (int i = 1; i < k; ++i) {
      const cv::Rect box(stats.at<int>(i, cv::CC_STAT_LEFT), stats.at<int>(i, cv::CC_STAT_TOP),
                         stats.at<int>(i, cv::CC_STAT_WIDTH), stats.at<int>(i, cv::CC_STAT_HEIGHT));
      double area = stats.at<int>(i, cv::CC_STAT_AREA);
      if (area < best_area) continue;
      cv::Point2d c(centroids.at<double>(i, 0), centroids.at<double>(i, 1));
      cv::Rect b = box;
      const bool edge = box.x == 0 || box.y == 0 || box.x + box.width == size.width ||
                        box.y + box.height == size.height;
      if (edge) {
        const cv::Mat lm = labels == i;
        if (!detail::trim_arm(lm, box, size, min_area, c, b, area) || area < best_area) continue;
      }
      best_area = area;
      best = Seed{t, c, b};
    }
    if (best) {
      // Grown to every pixel that moves with it (one rigid motion: a
      // similarity fitted to the flow of the part found), so that a large
      // object whose inside looks still to the threshold is found whole.
      std::vector<cv::Point2f> a, b;
      const cv::Rect r = best->box;
      const int step = std::max(1, static_cast<int>(std::sqrt(r.area() / 400.0)));
      for (int y = r.y; y < r.y + r.height; y += step)
        for (int x = r.x; x < r.x + r.width; x += step) {
          if (!moving.at<uint8_t>(y, x)) continue;
          const cv::Point2f d = flow.at<cv::Point2f>(y, x);
          a.emplace_back(static_cast<float>(x), static_cast<float>(y));
          b.emplace_back(static_cast<float>(x) + d.x, static_cast<float>(y) + d.y);
        }
      std::vector<uchar> inl;
      cv::Mat m = a.size() >= 8 ? cv::estimateAffinePartial2D(a, b, inl, cv::RANSAC, 1.0) : cv::Mat();
      if (!m.empty()) {
        cv::Mat rigid(size, CV_8U, cv::Scalar(0));
        const double* m0 = m.ptr<double>(0);
        const double* m1 = m.ptr<double>(1);
        for (int y = 0; y < size.height; ++y)
          for (int x = 0; x < size.width; ++x) {
            const cv::Point2f d = flow.at<cv::Point2f>(y, x);
            const double ex = m0[0] * x + m0[1] * y + m0[2] - (x + d.x),
                         ey = m1[0] * x + m1[1] * y + m1[2] - (y + d.y);
            if (ex * ex + ey * ey < 1.0 && mag.at<float>(y, x) > 0.5) rigid.at<uint8_t>(y, x) = 255;
          }
        cv::morphologyEx(rigid, rigid, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_ELLIPSE, {5, 5}));
        const int kk = cv::connectedComponentsWithStats(rigid, labels, stats, centroids, 8, CV_32S);
        const cv::Point sc(static_cast<int>(best->centre.x), static_cast<int>(best->centre.y));
        int lab = sc.inside(cv::Rect(0, 0, size.width, size.height)) ? labels.at<int>(sc) : 0;
        if (lab > 0 && lab < kk) {
          cv::Rect box(stats.at<int>(lab, cv::CC_STAT_LEFT), stats.at<int>(lab, cv::CC_STAT_TOP),
                       stats.at<int>(lab, cv::CC_STAT_WIDTH), stats.at<int>(lab, cv::CC_STAT_HEIGHT));
          cv::Point2d c(centroids.at<double>(lab, 0), centroids.at<double>(lab, 1));
          double area = stats.at<int>(lab, cv::CC_STAT_AREA);
          const bool edge = box.x == 0 || box.y == 0 || box.x + box.width == size.width ||
                            box.y + box.height == size.height;
          cv::Rect b2 = box;
          if (!edge || detail::trim_arm(labels == lab, box, size, min_area, c, b2, area))
            best = Seed{t, c, b2};
        }
      }
      return best;
    }
  }
  return std::nullopt;
}

// Share of the trajectory's detections whose box touches the edge of its
// own frame (world boxes moved back by the camera, `cam`).
double edge_share(const ObjectTrajectory& tr, const CameraMotion& cam, cv::Size size) {
  int n = 0, edge = 0;
  for (size_t t = 0; t < tr.points.size(); ++t) {
    const TrajectoryPoint& p = tr.points[t];
    if (p.source != PointSource::kDetected) continue;
    ++n;
    const cv::Point2d c = apply(invert(cam.to_first[t]),
                                {p.box.x + p.box.width / 2, p.box.y + p.box.height / 2});
    if (c.x - p.box.width / 2 <= 1 || c.y - p.box.height / 2 <= 1 ||
        c.x + p.box.width / 2 >= size.width - 1 || c.y + p.box.height / 2 >= size.height - 1)
      ++edge;
  }
  return n ? static_cast<double>(edge) / n : 1.0;
}

// True when the track stays put in the image while the camera moves: it is
// carried with the camera (the holder's body or hand at the frame's edge),
// not an object in the scene. World centres in `tr`, camera in `cam`.
bool moves_with_camera(const ObjectTrajectory& tr, const CameraMotion& cam) {
  std::vector<cv::Point2d> img, world;
  for (size_t t = 0; t < tr.points.size(); ++t)
    if (tr.points[t].source == PointSource::kDetected) {
      world.push_back(tr.points[t].world);
      img.push_back(apply(invert(cam.to_first[t]), tr.points[t].world));
    }
  auto spread = [](const std::vector<cv::Point2d>& p) {
    double s = 0;
    for (const auto& q : p) s = std::max(s, cv::norm(q - p.front()));
    return s;
  };
  if (world.size() < 2) return false;
  const double w = spread(world), i = spread(img);
  return w > 5 && i < 0.3 * w;
}

// Follows the object through the stabilised frames from a seed: `given` (a
// flow seed), or the first detection of the blob method. From frame to frame the object's similarity
// (object_step) moves its centre and changes its scale and angle; where the
// blob method detected the object close to where it was carried (within a
// quarter of its size) the centre is reset to the detection (no drift). The
// points' world centre, box, scale, angle and source are rewritten; scale and
// angle are relative to frame 0.
//
// Returns what the candidates are compared by (extract_flow_trajectory).
struct FollowStats {
  int seed_frame = -1;  // where the object was seeded; -1: no seed, nothing followed
  double moved = 0;     // the path of the flow's steps, pixels (turn and scale at the rim included)
  double extent = 0;    // extent of the result's path, turn and size change, pixels
  int detected = 0;     // frames where a blob detection agreed with the followed position
};
FollowStats follow_object(const std::vector<cv::Mat>& still_gray, ObjectTrajectory& tr,
                          const std::optional<Seed>& given) {
  FollowStats stats;
  const int n = static_cast<int>(still_gray.size());
  std::vector<TrajectoryPoint>& pts = tr.points;
  int seed = -1;
  if (given) {
    // The flow's seed: the blob method's detections are not trusted to pull
    // the object away (they followed something else).
    seed = given->frame;
    pts[seed].world = given->centre;
    pts[seed].box = cv::Rect2d(given->box);
    pts[seed].source = PointSource::kDetected;
  } else {
    for (int t = 0; t < n && seed < 0; ++t)
      if (pts[t].source == PointSource::kDetected) seed = t;
  }
  if (seed < 0) return stats;
  stats.seed_frame = seed;
  cv::Ptr<cv::DISOpticalFlow> dis = cv::DISOpticalFlow::create(cv::DISOpticalFlow::PRESET_MEDIUM);
  const cv::Size2d size0(pts[seed].box.width, pts[seed].box.height);
  std::vector<cv::Point2d> c(n);
  std::vector<double> ang(n, 0), lsc(n, 0);
  std::vector<PointSource> src(n, PointSource::kHeld);
  std::vector<char> blob_ok(n, 0);
  for (int t = 0; t < n; ++t) blob_ok[t] = t != seed && pts[t].source == PointSource::kDetected;
  c[seed] = pts[seed].world;
  src[seed] = PointSource::kDetected;
  int measured = 0;
  const double seed_area = given ? 0.0 : pts[seed].area;
  // The alignment's template: a disc of the seed's object.
  cv::Mat mask0(still_gray[seed].size(), CV_8U, cv::Scalar(0));
  cv::circle(mask0,
             cv::Point(static_cast<int>(std::lround(c[seed].x)), static_cast<int>(std::lround(c[seed].y))),
             static_cast<int>(std::lround(std::max(3.0, kDiscFrac * std::min(size0.width, size0.height)))),
             cv::Scalar(255), cv::FILLED);
  // The ring the turn is read on (rim_turn_deg): half the seed's smaller
  // side, times the scale; the seed's own ring for checking the alignment.
  const double rim0 = 0.5 * std::min(size0.width, size0.height);
  const cv::Mat seed_ring = rim_polar(still_gray[seed], c[seed], rim0);
  auto run = [&](int from, int to, int dir) {
    int disagree = 0;
    for (int g = from; g != to; g += dir) {
      const int f = g - dir;
      const double k = std::exp(lsc[f]);
      const double r = std::max(3.0, kDiscFrac * std::min(size0.width, size0.height) * k);
      cv::Point2d next = c[f];
      PointSource how = PointSource::kHeld;
      bool rim_turned = false;
      ang[g] = ang[f];
      lsc[g] = lsc[f];
      if (const auto st = object_step(still_gray[f], still_gray[g], c[f], r, *dis)) {
        next = apply(st->m, c[f]);
        ang[g] = ang[f] + rotation_deg(st->m);
        // The turn, where the ring tells it: corners on a hand that holds
        // the object, and on the table at its rim, pull the fitted turn
        // towards none.
        if (const auto turn = detail::rim_turn_deg(still_gray[f], still_gray[g], c[f], next, rim0 * k))
          ang[g] = ang[f] + *turn;
        lsc[g] = lsc[f] + std::log(scale_of(st->m));
        // The DIS flow on a plain patch (a wall, the sky) is noise: only
        // the motion of tracked corners counts in full.
        stats.moved += (st->corners ? 1.0 : 0.2) *
                       (cv::norm(next - c[f]) + r * (std::abs(rotation_deg(st->m)) * CV_PI / 180 +
                                                     std::abs(std::log(scale_of(st->m)))));
        how = PointSource::kTracked;
        ++measured;
      } else if (src[f] != PointSource::kHeld) {
        how = PointSource::kTracked;  // at rest: carried unchanged
        // ... or turning under a hand that holds its middle still.
        const double rim = rim0 * k;
        if (const auto turn = detail::rim_turn_deg(still_gray[f], still_gray[g], c[f], c[f], rim)) {
          ang[g] = ang[f] + *turn;
          stats.moved += 0.2 * rim * std::abs(*turn) * CV_PI / 180;
          rim_turned = true;
          ++measured;
        }
      }
      if (how == PointSource::kTracked && !rim_turned) {
        const Pose guess{ang[g] - ang[seed], lsc[g] - lsc[seed]};
        if (const auto p = align_to_seed(still_gray[seed], mask0, c[seed], still_gray[g], next, guess)) {
          // The alignment can lock onto a hand that holds the object (the
          // one thing in the disc that does not turn): its turn is kept
          // only where it explains the ring's change no worse than the
          // chained one.
          bool keep = true;
          if (std::abs(std::remainder(p->angle_deg - guess.angle_deg, 360.0)) > 5) {
            const cv::Mat pg = rim_polar(still_gray[g], next, rim0 * std::exp(p->log_scale));
            const std::vector<cv::Point> changed = rim_changed(seed_ring, pg);
            if (!changed.empty())
              keep = rim_cost(seed_ring, pg, changed, p->angle_deg) <=
                     rim_cost(seed_ring, pg, changed, guess.angle_deg);
          }
          if (keep) {
            ang[g] = ang[seed] + p->angle_deg;
            lsc[g] = lsc[seed] + p->log_scale;
          }
        }
      }
      const double size = std::min(size0.width, size0.height) * std::exp(lsc[g]);
      const double gate = std::max(2.0, 0.25 * size);
      if (blob_ok[g] && cv::norm(pts[g].world - next) <= gate) {
        next = pts[g].world;
        how = PointSource::kDetected;
        disagree = 0;
        // A small or plain object gives the flow too few points for its
        // scale: the detection's pixel count (independent of the turn) does.
        if (seed_area > 0 && pts[g].area > 0) lsc[g] = lsc[seed] + 0.5 * std::log(pts[g].area / seed_area);
      } else if (!given && blob_ok[g] && blob_ok[f] && cv::norm(pts[g].world - pts[f].world) <= 0.5 * size &&
                 ++disagree >= 3) {
        // The detections form a steady track elsewhere: the carried
        // position drifted (a fast motion); the detections win.
        next = pts[g].world;
        how = PointSource::kDetected;
        disagree = 0;
      } else if (!blob_ok[g] || !blob_ok[f]) {
        disagree = 0;
      }
      c[g] = next;
      src[g] = how;
    }
  };
  run(seed + 1, n, +1);
  run(seed - 1, -1, -1);
  for (int t = 0; t < n; ++t) {
    TrajectoryPoint& p = pts[t];
    const double k = std::exp(lsc[t] - lsc[0]);
    p.world = c[t];
    p.angle_deg = ang[t] - ang[0];
    p.scale = k;
    if (p.source != PointSource::kDetected || src[t] != PointSource::kDetected) {
      const double ks = std::exp(lsc[t] - lsc[seed]);
      p.box = cv::Rect2d(c[t].x - size0.width * ks / 2, c[t].y - size0.height * ks / 2, size0.width * ks,
                         size0.height * ks);
      p.area = 0;
    }
    p.source = src[t];
    p.confidence = src[t] == PointSource::kDetected ? 1.0 : src[t] == PointSource::kTracked ? 0.5 : 0.0;
  }
  tr.has_pose = measured > 0;
  // How far the object went: the extent of its centres, of its turn and of
  // its change of size (at the rim: radius x radians, radius x log scale).
  {
    double x0 = 1e9, x1 = -1e9, y0 = 1e9, y1 = -1e9, a0 = 1e9, a1 = -1e9, l0 = 1e9, l1 = -1e9;
    for (int t = 0; t < n; ++t) {
      if (src[t] == PointSource::kHeld) continue;
      x0 = std::min(x0, c[t].x), x1 = std::max(x1, c[t].x), y0 = std::min(y0, c[t].y),
      y1 = std::max(y1, c[t].y);
      a0 = std::min(a0, ang[t]), a1 = std::max(a1, ang[t]), l0 = std::min(l0, lsc[t]),
      l1 = std::max(l1, lsc[t]);
    }
    const double r = 0.5 * std::min(size0.width, size0.height);
    stats.extent = x1 < x0 ? 0.0 : std::hypot(x1 - x0, y1 - y0) + r * ((a1 - a0) * CV_PI / 180 + (l1 - l0));
  }
  for (int t = 0; t < n; ++t) stats.detected += src[t] == PointSource::kDetected;
  return stats;
}

}  // namespace

ObjectTrajectory extract_flow_trajectory(const std::vector<cv::Mat>& input, double fps,
                                         const TrajectoryOptions& opt) {
  detail::check_input(input, fps);
  double scale = 1.0;
  const std::vector<cv::Mat> frames = detail::processing_frames(input, opt, scale);
  const std::vector<cv::Mat> gray = to_gray(frames);

  // Pass 1: the camera from all the points; pass 2 leaves out the object
  // found in pass 1 (a large object would pull the fit towards its motion).
  CameraMotion cam = estimate_camera_motion(gray);
  ObjectTrajectory tr = blob_on_stabilised(frames, fps, cam, opt);
  if (tr.found() && cam.moving()) {
    CameraMotion cam2 = estimate_camera_motion(gray, image_boxes(tr, cam, frames[0].size(), 1.3));
    ObjectTrajectory tr2 = blob_on_stabilised(frames, fps, cam2, opt);
    if (tr2.found()) {
      cam = std::move(cam2);
      tr = std::move(tr2);
    }
  }
  ObjectTrajectory out;
  out.width = input[0].cols;
  out.height = input[0].rows;
  out.fps = fps;
  out.tracker = Tracker::kFlow;
  out.camera_shift_px = cam.max_shift_px / scale;
  std::vector<cv::Mat> still_gray = to_gray(match_exposure(stabilise(frames, cam)));
  // The followed object back in each frame's own pixels, then in the
  // input's (pixel centres at integer coordinates).
  auto finish = [&](ObjectTrajectory& t) {
    to_image(t, cam);
    const double inv = 1.0 / scale;
    auto up = [&](cv::Point2d p) { return (p + cv::Point2d(0.5, 0.5)) * inv - cv::Point2d(0.5, 0.5); };
    for (auto& p : t.points) {
      p.center = up(p.center);
      p.world = up(p.world);
      p.box = cv::Rect2d(p.box.x * inv, p.box.y * inv, p.box.width * inv, p.box.height * inv);
      p.area *= inv * inv;
    }
    out.has_pose = t.has_pose;
    out.points = std::move(t.points);
    return out;
  };

  // Candidates for the object: the blob method's track, unless it keeps to
  // the frame's edge (the camera holder's body, an arm) or moves with the
  // camera; and seeds from the dense flow alone, looked for from the start
  // and from a third and two thirds into the clip (what moves first may be
  // an arm passing over, or a patch of texture the stabilisation left). Each
  // is followed through the clip and scored (below); the best is kept.
  const int n_frames = static_cast<int>(frames.size());
  const double min_area = std::max(6.0, opt.min_area_frac * frames[0].total());
  cv::Ptr<cv::DISOpticalFlow> dis = cv::DISOpticalFlow::create(cv::DISOpticalFlow::PRESET_MEDIUM);
  const double blob_edge = tr.found() ? edge_share(tr, cam, frames[0].size()) : 1.0;
  const bool blob_ok = tr.found() && blob_edge < 0.5 && !moves_with_camera(tr, cam);
  ObjectTrajectory best;
  double best_score = -1;
  auto consider = [&](ObjectTrajectory& cand, const FollowStats& st, bool incumbent) {
    if (st.seed_frame < 0) return;
    // The motion the flow measured (the path of its steps) or the extent of
    // the result (which the blob method's detections can stretch by jumping
    // between things), the smaller: a seed on the background (texture,
    // clutter, the stabilised border) is found at rest and scores next to
    // nothing. Less for a seed found late, which is followed back over more
    // frames to the first (the scene the object is looked for in). The
    // candidate taken before there was a contest (the blob track, else the
    // first flow seed) is kept unless another shows clearly more motion:
    // the contest is there to catch a seed on the wrong thing, not to trade
    // one good seed for another.
    const double score = std::min(st.extent, st.moved) * (1.0 - 0.6 * st.seed_frame / std::max(1, n_frames)) *
                         (incumbent ? kIncumbentPreference : 1.0);
    if (score > best_score) best_score = score, best = std::move(cand);
  };
  if (blob_ok) {
    ObjectTrajectory cand = tr;
    const FollowStats st = follow_object(still_gray, cand, std::nullopt);
    // Seen by the blob method in nearly every frame, away from the edge
    // (the drawn scenes it was made for): taken as it is.
    if (st.seed_frame >= 0 && st.detected >= 0.9 * n_frames && blob_edge <= 0.1) return finish(cand);
    consider(cand, st, true);
  }
  std::vector<Seed> seeds;
  for (int from : {0, n_frames / 3, 2 * n_frames / 3}) {
    const int until = from == 0 ? n_frames / 2 : std::min(n_frames - 2, from + n_frames / 3);
    if (auto sd = flow_seed(still_gray, min_area, *dis, from, until)) {
      bool dup = false;
      for (const Seed& o : seeds)
        dup |= o.frame == sd->frame ||
               (std::abs(o.frame - sd->frame) < 3 && cv::norm(o.centre - sd->centre) < 3);
      if (!dup) seeds.push_back(*sd);
    }
    if (from == 0 && seeds.empty() && !blob_ok && cam.moving()) {
      // A large object in the middle of the view may have pulled the
      // camera's fit: once more from the points of the outer band only.
      const cv::Size sz = frames[0].size();
      const std::vector<cv::Rect> centre(frames.size(),
                                         cv::Rect(sz.width / 4, sz.height / 4, sz.width / 2, sz.height / 2));
      CameraMotion outer = estimate_camera_motion(gray, centre);
      std::vector<cv::Mat> outer_gray = to_gray(match_exposure(stabilise(frames, outer)));
      if (auto sd = flow_seed(outer_gray, min_area, *dis)) {
        cam = std::move(outer);
        still_gray = std::move(outer_gray);
        out.camera_shift_px = cam.max_shift_px / scale;
        // The blob method's points are in the old view: only the seed is kept.
        for (auto& p : tr.points) p.source = PointSource::kHeld;
        seeds.push_back(*sd);
        break;
      }
    }
  }
  if (!tr.found() && !seeds.empty()) {
    tr.points.assign(frames.size(), TrajectoryPoint());
    for (size_t t = 0; t < frames.size(); ++t) {
      tr.points[t].frame = static_cast<int>(t);
      tr.points[t].t = t / fps;
    }
  }
  for (size_t k = 0; k < seeds.size(); ++k) {
    ObjectTrajectory cand = tr;
    const FollowStats st = follow_object(still_gray, cand, seeds[k]);
    consider(cand, st, !blob_ok && k == 0 && seeds[k].frame <= n_frames / 2);
  }
  if (best_score < 0) return out;
  return finish(best);
}

}  // namespace episodic::robot
