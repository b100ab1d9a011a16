#include "robot/object_trajectory.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <numeric>
#include <optional>

#include <opencv2/imgproc.hpp>
#include <opencv2/tracking.hpp>

#include "util/error.h"
#include "util/progress.h"
#include "robot/trajectory_frames.h"

namespace episodic::robot {
namespace {

struct Blob {
  cv::Point2d c;
  cv::Rect box;
  double area = 0;
  bool arm = false;  // trimmed from a blob that touched the frame's edge
};

// detail::trim_arm (trajectory_frames.h) for a blob; the part keeps the
// edge's penalty (`arm`): an arm passing alone leaves its palm.
bool trim_arm_blob(const cv::Mat& label_mask, const cv::Rect& roi, cv::Size frame, double min_area,
                   Blob& out) {
  if (!detail::trim_arm(label_mask, roi, frame, min_area, out.c, out.box, out.area)) return false;
  out.arm = true;
  return true;
}

struct Track {
  std::vector<std::pair<int, int>> hits;  // (frame, blob index in that frame)
  int last_frame = -1;
  cv::Point2d last_c;
};

// Pixel count, coordinate sums and bounding box of every label of `labels`
// (n labels, CV_32S) over the set pixels of `mask`.
struct LabelStats {
  double n = 0, sx = 0, sy = 0;
  int x0 = INT32_MAX, y0 = INT32_MAX, x1 = -1, y1 = -1;
};
std::vector<LabelStats> label_stats(const cv::Mat& mask, const cv::Mat& labels, int n) {
  std::vector<LabelStats> a(n);
  for (int y = 0; y < mask.rows; ++y) {
    const uint8_t* m = mask.ptr<uint8_t>(y);
    const int* l = labels.ptr<int>(y);
    for (int x = 0; x < mask.cols; ++x) {
      if (!m[x]) continue;
      LabelStats& s = a[l[x]];
      s.n += 1;
      s.sx += x;
      s.sy += y;
      s.x0 = std::min(s.x0, x);
      s.x1 = std::max(s.x1, x);
      s.y0 = std::min(s.y0, y);
      s.y1 = std::max(s.y1, y);
    }
  }
  return a;
}

std::vector<int> sample_indices(int n, int k) {
  std::vector<int> idx;
  if (k <= 0 || k >= n) {
    idx.resize(n);
    std::iota(idx.begin(), idx.end(), 0);
    return idx;
  }
  for (int i = 0; i < k; ++i)
    idx.push_back(static_cast<int>(std::lround(static_cast<double>(i) * (n - 1) / (k - 1))));
  idx.erase(std::unique(idx.begin(), idx.end()), idx.end());
  return idx;
}

// Per-pixel, per-channel median over frames[idx]. A pixel inside
// exclude[frame] is left out for that frame; where fewer than a fifth of the
// samples (at least 3) remain, `fallback` is kept.
cv::Mat median_background(const std::vector<cv::Mat>& frames, const std::vector<int>& idx,
                          const std::vector<cv::Rect>* exclude, const cv::Mat& fallback) {
  const int h = frames[0].rows, w = frames[0].cols;
  cv::Mat bg(h, w, CV_8UC3);
  const int min_valid = std::max(3, static_cast<int>(idx.size()) / 5);
  std::vector<uint8_t> v[3];
  for (auto& c : v) c.reserve(idx.size());
  std::vector<const uint8_t*> rows(idx.size());
  for (int y = 0; y < h; ++y) {
    for (size_t k = 0; k < idx.size(); ++k) rows[k] = frames[idx[k]].ptr<uint8_t>(y);
    uint8_t* out = bg.ptr<uint8_t>(y);
    for (int x = 0; x < w; ++x) {
      for (auto& c : v) c.clear();
      for (size_t k = 0; k < idx.size(); ++k) {
        if (exclude && (*exclude)[idx[k]].contains(cv::Point(x, y))) continue;
        const uint8_t* p = rows[k] + 3 * x;
        v[0].push_back(p[0]);
        v[1].push_back(p[1]);
        v[2].push_back(p[2]);
      }
      if (static_cast<int>(v[0].size()) < min_valid && !fallback.empty()) {
        const uint8_t* f = fallback.ptr<uint8_t>(y) + 3 * x;
        out[3 * x] = f[0];
        out[3 * x + 1] = f[1];
        out[3 * x + 2] = f[2];
        continue;
      }
      for (int c = 0; c < 3; ++c) {
        auto mid = v[c].begin() + v[c].size() / 2;
        std::nth_element(v[c].begin(), mid, v[c].end());
        out[3 * x + c] = *mid;
      }
    }
  }
  return bg;
}

// Max over channels of |frame - bg|, CV_8U.
cv::Mat colour_difference(const cv::Mat& frame, const cv::Mat& bg) {
  cv::Mat d;
  cv::absdiff(frame, bg, d);
  cv::Mat ch[3];
  cv::split(d, ch);
  cv::Mat m = cv::max(ch[0], ch[1]);
  return cv::max(m, ch[2]);
}

class Detector {
 public:
  Detector(const std::vector<cv::Mat>& frames, const TrajectoryOptions& opt) : frames_(frames), opt_(opt) {
    const int h = frames[0].rows, w = frames[0].cols;
    width_ = w;
    height_ = h;
    min_area_ = std::max(6.0, opt.min_area_frac * w * h);
    diag_ = std::hypot(w, h);
    open_kernel_ = cv::getStructuringElement(cv::MORPH_ELLIPSE, {3, 3});
    const int g = std::max(0, opt.group_px);
    group_kernel_ = cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * g + 1, 2 * g + 1});
  }

  // Foreground blobs of every frame against `bg`.
  std::vector<std::vector<Blob>> detect(const cv::Mat& bg, const std::vector<int>& idx) const {
    // Noise level: the median colour difference over the sampled frames.
    std::vector<double> hist(256, 0.0);
    double total = 0;
    for (int i : idx) {
      cv::Mat d = colour_difference(frames_[i], bg);
      for (int y = 0; y < d.rows; ++y) {
        const uint8_t* p = d.ptr<uint8_t>(y);
        for (int x = 0; x < d.cols; ++x) hist[p[x]] += 1;
      }
      total += d.total();
    }
    double acc = 0;
    int median = 0;
    for (; median < 255; ++median) {
      acc += hist[median];
      if (acc >= total / 2) break;
    }
    thr_ = std::max(opt_.diff_threshold, opt_.noise_factor * median);

    std::vector<std::vector<Blob>> blobs(frames_.size());
    cv::Mat grouped, labels;
    for (size_t f = 0; f < frames_.size(); ++f) {
      if (bar_) bar_->advance();
      cv::Mat mask = foreground(static_cast<int>(f), bg);
      cv::dilate(mask, grouped, group_kernel_);
      const int n = cv::connectedComponents(grouped, labels, 8, CV_32S);
      if (n <= 1) continue;
      const std::vector<LabelStats> a = label_stats(mask, labels, n);
      for (int k = 1; k < n; ++k) {
        if (a[k].n < min_area_) continue;
        Blob b;
        b.area = a[k].n;
        b.c = {a[k].sx / a[k].n, a[k].sy / a[k].n};
        b.box = cv::Rect(a[k].x0, a[k].y0, a[k].x1 - a[k].x0 + 1, a[k].y1 - a[k].y0 + 1);
        const bool edge = b.box.x == 0 || b.box.y == 0 || b.box.x + b.box.width == width_ ||
                          b.box.y + b.box.height == height_;
        if (edge && opt_.trim_arms) {
          cv::Mat lm = (labels == k) & mask;
          Blob t;
          if (trim_arm_blob(lm, b.box, {width_, height_}, min_area_, t)) b = t;
        }
        blobs[f].push_back(b);
      }
    }
    return blobs;
  }

  // The cleaned foreground mask of frame f (CV_8U 0/255), with the
  // threshold of the last detect().
  cv::Mat foreground(int f, const cv::Mat& bg) const {
    cv::Mat mask;
    cv::threshold(colour_difference(frames_[f], bg), mask, thr_, 255, cv::THRESH_BINARY);
    cv::morphologyEx(mask, mask, cv::MORPH_OPEN, open_kernel_);
    return mask;
  }

  double min_area() const { return min_area_; }
  void set_progress(Progress* bar) { bar_ = bar; }
  double threshold() const { return thr_; }
  void set_threshold(double t) { thr_ = t; }
  double gate() const { return opt_.max_jump_frac * diag_; }

  static double median_area_of(const Track& t, const std::vector<std::vector<Blob>>& blobs) {
    std::vector<double> a;
    for (auto [f, b] : t.hits) a.push_back(blobs[f][b].area);
    std::nth_element(a.begin(), a.begin() + a.size() / 2, a.end());
    return a[a.size() / 2];
  }

  // Joins a track that ends with one that starts shortly after (or up to 3
  // frames before) near where the first was heading: an object split by an
  // occluder, or hidden for a few frames, continues as one track.
  void stitch(std::vector<Track>& tracks, const std::vector<std::vector<Blob>>& blobs) const {
    const double gate = opt_.max_jump_frac * diag_;
    for (bool merged = true; merged;) {
      merged = false;
      std::sort(tracks.begin(), tracks.end(),
                [](const Track& a, const Track& b) { return a.hits.front().first < b.hits.front().first; });
      for (size_t i = 0; i < tracks.size() && !merged; ++i) {
        Track& a = tracks[i];
        const int a_last = a.hits.back().first;
        const auto [lf, lb] = a.hits.back();
        const cv::Point2d last_c = blobs[lf][lb].c;
        cv::Point2d v(0, 0);
        if (a.hits.size() >= 2) {
          const size_t k = a.hits.size() >= 4 ? a.hits.size() - 4 : 0;
          const auto [kf, kb] = a.hits[k];
          if (lf > kf) v = (last_c - blobs[kf][kb].c) / static_cast<double>(lf - kf);
        }
        int best = -1;
        double best_d = 0;
        for (size_t j = 0; j < tracks.size(); ++j) {
          if (j == i) continue;
          const Track& b = tracks[j];
          const int b_first = b.hits.front().first;
          if (b_first <= a.hits.front().first || b_first < a_last - 3 || b.hits.back().first <= a_last)
            continue;
          const int gap = b_first - a_last;
          if (gap - 1 > opt_.max_gap) continue;
          const cv::Point2d pred = last_c + v * static_cast<double>(gap);
          const auto [bf, bb] = b.hits.front();
          const cv::Point2d dc = blobs[bf][bb].c - pred;
          const double d = std::hypot(dc.x, dc.y);
          if (d > gate) continue;
          // Of one object: similar sizes.
          const double ra = median_area_of(a, blobs), rb = median_area_of(b, blobs);
          if (ra > opt_.area_ratio * rb || rb > opt_.area_ratio * ra) continue;
          if (best < 0 || d < best_d) {
            best = static_cast<int>(j);
            best_d = d;
          }
        }
        if (best < 0) continue;
        for (const auto& h : tracks[best].hits)
          if (h.first > a_last) a.hits.push_back(h);
        a.last_frame = a.hits.back().first;
        tracks.erase(tracks.begin() + best);
        merged = true;
      }
    }
  }

  // Links blobs over time and returns the track of the object that moves
  // most and is seen longest; empty when there is no blob at all.
  Track select(const std::vector<std::vector<Blob>>& blobs) const {
    std::vector<Track> tracks;
    const double gate = opt_.max_jump_frac * diag_;
    for (int f = 0; f < static_cast<int>(blobs.size()); ++f) {
      struct Pair {
        double d;
        int t, b;
      };
      std::vector<Pair> pairs;
      for (int t = 0; t < static_cast<int>(tracks.size()); ++t) {
        const int gap = f - tracks[t].last_frame;
        if (gap - 1 > opt_.max_gap) continue;
        for (int b = 0; b < static_cast<int>(blobs[f].size()); ++b) {
          const cv::Point2d dc = blobs[f][b].c - tracks[t].last_c;
          const double d = std::hypot(dc.x, dc.y);
          if (d <= gate * gap) pairs.push_back({d, t, b});
        }
      }
      std::sort(pairs.begin(), pairs.end(), [](const Pair& a, const Pair& b) { return a.d < b.d; });
      std::vector<char> track_used(tracks.size(), 0), blob_used(blobs[f].size(), 0);
      for (const Pair& p : pairs) {
        if (track_used[p.t] || blob_used[p.b]) continue;
        track_used[p.t] = blob_used[p.b] = 1;
        tracks[p.t].hits.push_back({f, p.b});
        tracks[p.t].last_frame = f;
        tracks[p.t].last_c = blobs[f][p.b].c;
      }
      for (int b = 0; b < static_cast<int>(blobs[f].size()); ++b) {
        if (blob_used[b]) continue;
        Track t;
        t.hits.push_back({f, b});
        t.last_frame = f;
        t.last_c = blobs[f][b].c;
        tracks.push_back(t);
      }
    }
    stitch(tracks, blobs);
    double best_score = -1;
    Track best;
    for (const Track& t : tracks) {
      double mx = 0, my = 0;
      std::vector<double> areas;
      for (auto [f, b] : t.hits) {
        mx += blobs[f][b].c.x;
        my += blobs[f][b].c.y;
        areas.push_back(blobs[f][b].area);
      }
      const double n = static_cast<double>(t.hits.size());
      mx /= n;
      my /= n;
      double var = 0;
      for (auto [f, b] : t.hits) var += std::pow(blobs[f][b].c.x - mx, 2) + std::pow(blobs[f][b].c.y - my, 2);
      const double spread = std::sqrt(var / n);
      std::nth_element(areas.begin(), areas.begin() + areas.size() / 2, areas.end());
      const double size = std::sqrt(areas[areas.size() / 2]);
      // A blob that touches the frame's edge is mostly an arm reaching in
      // (or the object leaving); the manipulated object sits inside.
      double inside = 0;
      for (auto [f, b] : t.hits) {
        const cv::Rect& r = blobs[f][b].box;
        if (!blobs[f][b].arm && r.x > 0 && r.y > 0 && r.x + r.width < width_ && r.y + r.height < height_)
          inside += 1;
      }
      const double score = n * (1.0 + spread / std::max(1.0, size)) * (0.02 + 0.98 * inside / n);
      if (score > best_score) {
        best_score = score;
        best = t;
      }
    }
    return best;
  }

 private:
  const std::vector<cv::Mat>& frames_;
  const TrajectoryOptions& opt_;
  double min_area_ = 0, diag_ = 0;
  int width_ = 0, height_ = 0;
  Progress* bar_ = nullptr;
  mutable double thr_ = 0;
  cv::Mat open_kernel_, group_kernel_;
};

double median_area(const Track& t, const std::vector<std::vector<Blob>>& blobs) {
  std::vector<double> a;
  for (auto [f, b] : t.hits) a.push_back(blobs[f][b].area);
  std::nth_element(a.begin(), a.begin() + a.size() / 2, a.end());
  return a[a.size() / 2];
}

// A box per frame for the selected track: its detections, linearly
// interpolated between them, the nearest detection before the first / after
// the last. Used to keep the object out of the refined background.
std::vector<cv::Rect> boxes_for_exclusion(const Track& t, const std::vector<std::vector<Blob>>& blobs, int n,
                                          cv::Size size, double gate) {
  std::vector<cv::Rect> out(n);
  std::vector<int> known(n, -1);
  for (auto [f, b] : t.hits) known[f] = b;
  auto inflate = [&](cv::Rect2d r) {
    const double mx = 0.25 * r.width + 3, my = 0.25 * r.height + 3;
    cv::Rect q(static_cast<int>(std::floor(r.x - mx)), static_cast<int>(std::floor(r.y - my)),
               static_cast<int>(std::ceil(r.width + 2 * mx)), static_cast<int>(std::ceil(r.height + 2 * my)));
    return q & cv::Rect(0, 0, size.width, size.height);
  };
  // Before the track's first frame (after its last) the object most likely
  // rested where it was first (last) seen, so well that the median holds it
  // and what shows there is its ghost: the blobs around the first (last)
  // position belong to it too.
  auto end_box = [&](int f) {
    const Blob& hit = blobs[f][known[f]];
    cv::Rect r = hit.box;
    const double reach = 0.5 * std::hypot(hit.box.width, hit.box.height) + gate;
    for (const Blob& b : blobs[f])
      if (std::hypot(b.c.x - hit.c.x, b.c.y - hit.c.y) <= reach) r |= b.box;
    return inflate(r);
  };
  const cv::Rect before = end_box(t.hits.front().first), after = end_box(t.hits.back().first);
  int prev = -1;
  for (int f = 0; f < n; ++f) {
    if (known[f] >= 0) {
      prev = f;
      out[f] = inflate(blobs[f][known[f]].box);
      continue;
    }
    int next = f + 1;
    while (next < n && known[next] < 0) ++next;
    if (prev < 0 && next >= n) continue;
    if (prev < 0) {
      out[f] = before;
      continue;
    }
    if (next >= n) {
      out[f] = after;
      continue;
    }
    const double a = static_cast<double>(f - prev) / (next - prev);
    const cv::Rect& p = blobs[prev][known[prev]].box;
    const cv::Rect& q = blobs[next][known[next]].box;
    // The union of the two boxes' interpolation and both ends: the object is
    // somewhere between them during the gap.
    cv::Rect2d r(p.x + a * (q.x - p.x), p.y + a * (q.y - p.y), p.width + a * (q.width - p.width),
                 p.height + a * (q.height - p.height));
    out[f] = inflate(r) | inflate(p) | inflate(q);
  }
  return out;
}

// P(object | colour) over 8x8x8 BGR bins, learnt from the object's
// foreground pixels against the rest of the frames. It finds the object where
// background subtraction cannot: where it covers the same pixels for most of
// the video (it rests, grows towards the camera, turns in place), its pixels
// match the median background.
struct ColourModel {
  std::vector<float> prob = std::vector<float>(512, 0.f);
  bool usable = false;
};

inline int colour_bin(const uint8_t* p) { return (p[0] >> 5) << 6 | (p[1] >> 5) << 3 | (p[2] >> 5); }

ColourModel learn_colour_model(const std::vector<cv::Mat>& frames, const Detector& det, const cv::Mat& bg,
                               const Track& track, const std::vector<std::vector<Blob>>& blobs) {
  std::vector<double> ho(512, 0.0), hb(512, 0.0);
  const size_t step = std::max<size_t>(1, track.hits.size() / 24);
  const cv::Rect all(0, 0, frames[0].cols, frames[0].rows);
  for (size_t k = 0; k < track.hits.size(); k += step) {
    const auto [f, b] = track.hits[k];
    const cv::Rect box = blobs[f][b].box;
    const cv::Rect outer = cv::Rect(box.x - box.width / 2 - 2, box.y - box.height / 2 - 2, 2 * box.width + 4,
                                    2 * box.height + 4) &
                           all;
    const cv::Mat mask = det.foreground(f, bg);
    for (int y = 0; y < frames[f].rows; ++y) {
      const uint8_t* p = frames[f].ptr<uint8_t>(y);
      const uint8_t* m = mask.ptr<uint8_t>(y);
      for (int x = 0; x < frames[f].cols; ++x) {
        const int c = colour_bin(p + 3 * x);
        if (box.contains({x, y})) {
          if (m[x]) ho[c] += 1;
        } else if (!outer.contains({x, y})) {
          hb[c] += 1;
        }
      }
    }
  }
  const double so = std::accumulate(ho.begin(), ho.end(), 0.0);
  const double sb = std::accumulate(hb.begin(), hb.end(), 0.0);
  ColourModel m;
  if (so <= 0 || sb <= 0) return m;
  double recall = 0, false_pos = 0;
  for (int c = 0; c < 512; ++c) {
    const double po = ho[c] / so, pb = hb[c] / sb;
    m.prob[c] = static_cast<float>(po / (po + pb + 1e-12));
    if (m.prob[c] > 0.5f) {
      recall += po;
      false_pos += pb;
    }
  }
  // Discriminative enough: most of the object's pixels and almost none of
  // the background's fall in "object" colours.
  m.usable = recall > 0.5 && false_pos < 0.01;
  return m;
}

// The object-coloured blob of `frame` with the largest area within `gate`
// of `near`; nullopt if none.
std::optional<Blob> colour_blob(const cv::Mat& frame, const ColourModel& model, cv::Point2d near, double gate,
                                double min_area, int group_px) {
  cv::Mat mask(frame.size(), CV_8U);
  for (int y = 0; y < frame.rows; ++y) {
    const uint8_t* p = frame.ptr<uint8_t>(y);
    uint8_t* m = mask.ptr<uint8_t>(y);
    for (int x = 0; x < frame.cols; ++x) m[x] = model.prob[colour_bin(p + 3 * x)] > 0.5f ? 255 : 0;
  }
  cv::morphologyEx(mask, mask, cv::MORPH_OPEN, cv::getStructuringElement(cv::MORPH_ELLIPSE, {3, 3}));
  const int g = std::max(0, group_px);
  cv::Mat grouped, labels;
  cv::dilate(mask, grouped, cv::getStructuringElement(cv::MORPH_ELLIPSE, {2 * g + 1, 2 * g + 1}));
  const int n = cv::connectedComponents(grouped, labels, 8, CV_32S);
  const std::vector<LabelStats> a = label_stats(mask, labels, n);
  std::optional<Blob> best;
  for (int k = 1; k < n; ++k) {
    if (a[k].n < min_area) continue;
    const cv::Point2d c(a[k].sx / a[k].n, a[k].sy / a[k].n);
    if (std::hypot(c.x - near.x, c.y - near.y) > gate) continue;
    if (best && best->area >= a[k].n) continue;
    Blob b;
    b.area = a[k].n;
    b.c = c;
    b.box = cv::Rect(a[k].x0, a[k].y0, a[k].x1 - a[k].x0 + 1, a[k].y1 - a[k].y0 + 1);
    best = b;
  }
  return best;
}

cv::Rect tracker_box(const cv::Rect2d& r, cv::Size size) {
  const double side = 10;
  cv::Point2d c(r.x + (r.width - 1) / 2, r.y + (r.height - 1) / 2);
  const double w = std::max(side, r.width), h = std::max(side, r.height);
  cv::Rect q(static_cast<int>(std::lround(c.x - (w - 1) / 2)),
             static_cast<int>(std::lround(c.y - (h - 1) / 2)), static_cast<int>(std::lround(w)),
             static_cast<int>(std::lround(h)));
  return q & cv::Rect(0, 0, size.width, size.height);
}

// Follows the object from frame `from` (box known there) through `order`
// with CSRT; writes kTracked points, or kHeld ones after a failure.
void track_gap(const std::vector<cv::Mat>& frames, int from, const std::vector<int>& order,
               std::vector<TrajectoryPoint>& pts, bool use_tracker) {
  cv::Ptr<cv::Tracker> tracker;
  const cv::Size size = frames[0].size();
  const cv::Rect start = tracker_box(pts[from].box, size);
  if (use_tracker && start.area() > 0) {
    try {
      cv::TrackerCSRT::Params p;
      p.use_segmentation = true;
      tracker = cv::TrackerCSRT::create(p);
      tracker->init(frames[from], start);
    } catch (const cv::Exception&) {
      tracker.release();
    }
  }
  TrajectoryPoint last = pts[from];
  for (int f : order) {
    TrajectoryPoint& p = pts[f];
    p.frame = f;
    cv::Rect box;
    bool ok = false;
    if (tracker) {
      try {
        ok = tracker->update(frames[f], box) && box.area() > 0;
      } catch (const cv::Exception&) {
        ok = false;
      }
      if (!ok) tracker.release();
    }
    if (ok) {
      // The tracker keeps the initial (possibly enlarged) box size; keep the
      // object's size from the last detection and the tracker's centre.
      const cv::Point2d c(box.x + (box.width - 1) / 2.0, box.y + (box.height - 1) / 2.0);
      p.center = c;
      p.box = cv::Rect2d(c.x - (last.box.width - 1) / 2, c.y - (last.box.height - 1) / 2, last.box.width,
                         last.box.height);
      p.area = 0;
      p.confidence = 0.5;
      p.source = PointSource::kTracked;
    } else {
      p.center = last.center;
      p.box = last.box;
      p.area = 0;
      p.confidence = 0.0;
      p.source = PointSource::kHeld;
    }
    last = p;
  }
}

}  // namespace

const char* to_string(PointSource s) {
  switch (s) {
    case PointSource::kDetected: return "detected";
    case PointSource::kTracked: return "tracked";
    case PointSource::kInterpolated: return "interpolated";
    case PointSource::kHeld: return "held";
  }
  return "?";
}

double ObjectTrajectory::detected_fraction() const {
  if (points.empty()) return 0.0;
  const auto n = std::count_if(points.begin(), points.end(),
                               [](const TrajectoryPoint& p) { return p.source == PointSource::kDetected; });
  return static_cast<double>(n) / points.size();
}

cv::Point2d ObjectTrajectory::displacement() const {
  if (points.empty()) return {0, 0};
  return points.back().center - points.front().center;
}

namespace detail {

bool trim_arm(const cv::Mat& label_mask, const cv::Rect& roi, cv::Size frame, double min_area,
              cv::Point2d& centre, cv::Rect& box, double& area) {
  cv::Mat m;
  cv::copyMakeBorder(label_mask(roi), m, 1, 1, 1, 1, cv::BORDER_CONSTANT, cv::Scalar(0));
  cv::Mat dt;
  cv::distanceTransform(m, dt, cv::DIST_L2, 3);
  double R = 0;
  cv::minMaxLoc(dt, nullptr, &R);
  if (R < 3) return false;
  const double r = 0.6 * R;
  cv::Mat core = dt >= r, grown;
  const int k = 2 * static_cast<int>(std::ceil(r)) + 1;
  cv::dilate(core, grown, cv::getStructuringElement(cv::MORPH_ELLIPSE, {k, k}));
  grown &= m;
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(grown, labels, stats, centroids, 8, CV_32S);
  int best = -1;
  for (int i = 1; i < n; ++i)
    if (best < 0 || stats.at<int>(i, cv::CC_STAT_AREA) > stats.at<int>(best, cv::CC_STAT_AREA)) best = i;
  if (best < 0 || stats.at<int>(best, cv::CC_STAT_AREA) < min_area) return false;
  const int x0 = stats.at<int>(best, cv::CC_STAT_LEFT) - 1 + roi.x,
            y0 = stats.at<int>(best, cv::CC_STAT_TOP) - 1 + roi.y;
  const int w = stats.at<int>(best, cv::CC_STAT_WIDTH), h = stats.at<int>(best, cv::CC_STAT_HEIGHT);
  if (x0 <= 0 || y0 <= 0 || x0 + w >= frame.width || y0 + h >= frame.height) return false;
  area = stats.at<int>(best, cv::CC_STAT_AREA);
  centre = {centroids.at<double>(best, 0) - 1 + roi.x, centroids.at<double>(best, 1) - 1 + roi.y};
  box = cv::Rect(x0, y0, w, h);
  return true;
}

// Step 1: the frames are non-empty, of one size and type.
void check_input(const std::vector<cv::Mat>& input, double fps) {
  if (input.size() < 2)
    throw Error("trajectory extraction needs at least 2 frames, got " + std::to_string(input.size()));
  if (!(fps > 0)) throw Error("trajectory extraction: fps must be > 0, got " + std::to_string(fps));
  const cv::Size in_size = input[0].size();
  const int in_type = input[0].type();
  if (in_type != CV_8UC3 && in_type != CV_8UC1)
    throw Error("trajectory extraction: frame 0 has OpenCV type " + std::to_string(in_type) +
                ", expected CV_8UC3 (BGR) or CV_8UC1");
  for (size_t i = 0; i < input.size(); ++i) {
    if (input[i].size() != in_size || input[i].type() != in_type)
      throw Error("trajectory extraction: frame " + std::to_string(i) + " is " +
                  std::to_string(input[i].cols) + "x" + std::to_string(input[i].rows) + " type " +
                  std::to_string(input[i].type()) + ", expected " + std::to_string(in_size.width) + "x" +
                  std::to_string(in_size.height) + " type " + std::to_string(in_type) + " like frame 0");
  }
}

// Step 2: processing copies, BGR, longer side <= max_side; `scale` is their
// pixels per input pixel.
std::vector<cv::Mat> processing_frames(const std::vector<cv::Mat>& input, const TrajectoryOptions& opt,
                                       double& scale) {
  const cv::Size in_size = input[0].size();
  const int in_type = input[0].type();
  scale = 1.0;
  const int side = std::max(in_size.width, in_size.height);
  if (opt.max_side > 0 && side > opt.max_side) scale = static_cast<double>(opt.max_side) / side;
  const cv::Size size(std::max(1, static_cast<int>(std::lround(in_size.width * scale))),
                      std::max(1, static_cast<int>(std::lround(in_size.height * scale))));
  std::vector<cv::Mat> frames(input.size());
  for (size_t i = 0; i < input.size(); ++i) {
    cv::Mat bgr = input[i];
    if (in_type == CV_8UC1) cv::cvtColor(input[i], bgr, cv::COLOR_GRAY2BGR);
    if (size != in_size) cv::resize(bgr, frames[i], size, 0, 0, cv::INTER_AREA);
    else frames[i] = bgr;
  }
  return frames;
}

}  // namespace detail

namespace {

using Blobs = std::vector<std::vector<Blob>>;
using detail::check_input;
using detail::processing_frames;

// Step 3: the moving object's track over a median background, the
// background then refined without the object (kept when the second pass
// finds a track). Sets `bg_used` and `blobs` to the pass that was kept.
Track find_track(const std::vector<cv::Mat>& frames, Detector& det, const TrajectoryOptions& opt,
                 cv::Mat& bg_used, Blobs& blobs) {
  const int n = static_cast<int>(frames.size());
  const std::vector<int> idx = sample_indices(n, opt.background_samples);
  cv::Mat bg = median_background(frames, idx, nullptr, cv::Mat());
  bg_used = bg;
  blobs = det.detect(bg, idx);
  Track track = det.select(blobs);
  if (track.hits.empty() || !opt.refine_background) return track;
  const auto exclude = boxes_for_exclusion(track, blobs, n, frames[0].size(), det.gate());
  cv::Mat bg2 = median_background(frames, idx, &exclude, bg);
  const double thr1 = det.threshold();
  auto blobs2 = det.detect(bg2, idx);
  Track track2 = det.select(blobs2);
  if (track2.hits.empty()) {
    det.set_threshold(thr1);  // keep the first pass, with its threshold
  } else {
    bg_used = bg2;
    blobs = std::move(blobs2);
    track = std::move(track2);
  }
  return track;
}

// Step 4: where the track is in every frame (its blobs, interpolated between
// them, held at the ends): the place to look for the object's colour.
std::vector<cv::Point2d> track_positions(const Track& track, const Blobs& blobs, int n) {
  std::vector<cv::Point2d> near(n);
  std::vector<int> at(n, -1);
  for (auto [f, b] : track.hits) at[f] = b;
  int prev = -1;
  for (int f = 0; f < n; ++f) {
    if (at[f] >= 0) {
      prev = f;
      near[f] = blobs[f][at[f]].c;
      continue;
    }
    int next = f + 1;
    while (next < n && at[next] < 0) ++next;
    if (prev < 0) near[f] = blobs[next][at[next]].c;
    else if (next >= n) near[f] = blobs[prev][at[prev]].c;
    else {
      const double a = static_cast<double>(f - prev) / (next - prev);
      near[f] = blobs[prev][at[prev]].c * (1 - a) + blobs[next][at[next]].c * a;
    }
  }
  return near;
}

// Step 5: reliable detections, marked in `reliable`: the object's colour blob
// where its colours set it apart, else the track's foreground blob when its
// area is plausible.
void detect_points(const std::vector<cv::Mat>& frames, const Detector& det, const TrajectoryOptions& opt,
                   const cv::Mat& bg_used, const Track& track, const Blobs& blobs, Progress* bar,
                   std::vector<TrajectoryPoint>& pts, std::vector<char>& reliable) {
  const int n = static_cast<int>(frames.size());
  const std::vector<cv::Point2d> near = track_positions(track, blobs, n);
  const ColourModel colours = learn_colour_model(frames, det, bg_used, track, blobs);
  const double area_med = median_area(track, blobs);
  auto set_detected = [&](int f, const Blob& bl, double conf) {
    TrajectoryPoint& p = pts[f];
    p.frame = f;
    p.center = bl.c;
    p.box = cv::Rect2d(bl.box);
    p.area = bl.area;
    p.confidence = conf;
    p.source = PointSource::kDetected;
    reliable[f] = 1;
  };
  if (opt.use_colour_model && colours.usable) {
    // Sweep forwards from the track's first frame, then backwards from it;
    // each detection is looked for near the previous one (or near the track
    // while there is none yet).
    const int first = track.hits.front().first;
    auto sweep = [&](int from, int to, int step, std::optional<cv::Point2d> last, int last_f) {
      for (int f = from; f != to; f += step) {
        const int gap = last ? std::min(std::abs(f - last_f), opt.max_gap + 1) : 1;
        const cv::Point2d guess = last ? *last : near[f];
        if (bar) bar->advance();
        auto cb = colour_blob(frames[f], colours, guess, det.gate() * gap, det.min_area(), opt.group_px);
        if (!cb) continue;
        set_detected(f, *cb, 1.0);
        last = cb->c;
        last_f = f;
      }
    };
    sweep(first, n, +1, std::nullopt, first);
    if (reliable[first]) sweep(first - 1, -1, -1, pts[first].center, first);
    else sweep(first - 1, -1, -1, std::nullopt, first);
  } else {
    for (auto [f, b] : track.hits) {
      const Blob& bl = blobs[f][b];
      if (bl.area > opt.area_ratio * area_med || bl.area * opt.area_ratio < area_med) continue;
      set_detected(f, bl, std::min(1.0, bl.area / (0.75 * area_med)));
    }
  }
}

// Step 6: the gaps between reliable points: tracked forward from the
// detection before, backwards for a gap at the start.
void fill_gaps(const std::vector<cv::Mat>& frames, const Detector& det, const TrajectoryOptions& opt,
               const std::vector<char>& reliable, std::vector<TrajectoryPoint>& pts) {
  const int n = static_cast<int>(frames.size());
  for (int f = 0; f < n;) {
    if (reliable[f]) {
      ++f;
      continue;
    }
    int e = f;
    while (e < n && !reliable[e]) ++e;  // gap [f, e)
    std::vector<int> order;
    if (f > 0) {
      for (int g = f; g < e; ++g) order.push_back(g);
      track_gap(frames, f - 1, order, pts, opt.use_tracker);
      // A gap between two detections: the tracker is trusted where it ends
      // near the detection after the gap (it followed the object); else (it
      // locked onto an occluder or lost the object) the positions are
      // interpolated between the detections on both sides.
      if (e < n) {
        const cv::Point2d d = pts[e - 1].center - pts[e].center;
        const bool held = std::any_of(order.begin(), order.end(),
                                      [&](int g) { return pts[g].source == PointSource::kHeld; });
        if (held || std::hypot(d.x, d.y) > det.gate()) {
          const TrajectoryPoint a = pts[f - 1], b = pts[e];
          for (int g = f; g < e; ++g) {
            const double u = static_cast<double>(g - (f - 1)) / (e - (f - 1));
            TrajectoryPoint& p = pts[g];
            p.frame = g;
            p.center = a.center * (1 - u) + b.center * u;
            p.box = cv::Rect2d(a.box.x * (1 - u) + b.box.x * u, a.box.y * (1 - u) + b.box.y * u,
                               a.box.width * (1 - u) + b.box.width * u,
                               a.box.height * (1 - u) + b.box.height * u);
            p.area = 0;
            p.confidence = 0.4;
            p.source = PointSource::kInterpolated;
          }
        }
      }
    } else {
      for (int g = e - 1; g >= f; --g) order.push_back(g);
      track_gap(frames, e, order, pts, opt.use_tracker);
    }
    f = e;
  }
}

// Step 7: times, and positions back in the input's pixels.
void to_input_pixels(std::vector<TrajectoryPoint>& pts, double scale, double fps) {
  const double inv = 1.0 / scale;
  for (size_t f = 0; f < pts.size(); ++f) {
    TrajectoryPoint& p = pts[f];
    p.frame = static_cast<int>(f);
    p.t = static_cast<double>(f) / fps;
    // Pixel centres sit at integer coordinates in both resolutions.
    p.center = (p.center + cv::Point2d(0.5, 0.5)) * inv - cv::Point2d(0.5, 0.5);
    p.box = cv::Rect2d(p.box.x * inv, p.box.y * inv, p.box.width * inv, p.box.height * inv);
    p.area *= inv * inv;
  }
}

}  // namespace

const char* to_string(Tracker t) { return t == Tracker::kFlow ? "flow" : "blob"; }

Tracker parse_tracker(const std::string& text) {
  if (text == "flow") return Tracker::kFlow;
  if (text == "blob") return Tracker::kBlob;
  throw Error("unknown tracker '" + text + "': expected 'flow' or 'blob'");
}

ObjectTrajectory extract_object_trajectory(const std::vector<cv::Mat>& input, double fps,
                                           const TrajectoryOptions& opt) {
  return opt.tracker == Tracker::kFlow ? extract_flow_trajectory(input, fps, opt)
                                       : extract_blob_trajectory(input, fps, opt);
}

ObjectTrajectory extract_blob_trajectory(const std::vector<cv::Mat>& input, double fps,
                                         const TrajectoryOptions& opt) {
  check_input(input, fps);
  double scale = 1.0;
  const std::vector<cv::Mat> frames = processing_frames(input, opt, scale);
  const int n = static_cast<int>(frames.size());

  ObjectTrajectory out;
  out.width = input[0].cols;
  out.height = input[0].rows;
  out.fps = fps;

  Detector det(frames, opt);
  std::unique_ptr<Progress> bar;
  if (opt.progress) {
    bar = std::make_unique<Progress>("track object",
                                     static_cast<int64_t>(n) * (opt.refine_background ? 3 : 2), "frames");
    det.set_progress(bar.get());
  }
  cv::Mat bg_used;
  Blobs blobs;
  const Track track = find_track(frames, det, opt, bg_used, blobs);
  if (track.hits.empty()) return out;

  std::vector<TrajectoryPoint> pts(n);
  std::vector<char> reliable(n, 0);
  detect_points(frames, det, opt, bg_used, track, blobs, bar.get(), pts, reliable);
  if (std::none_of(reliable.begin(), reliable.end(), [](char r) { return r != 0; })) return out;
  fill_gaps(frames, det, opt, reliable, pts);
  if (bar) bar->finish();
  to_input_pixels(pts, scale, fps);
  for (auto& p : pts) p.world = p.center;
  out.tracker = Tracker::kBlob;
  out.points = std::move(pts);
  return out;
}

}  // namespace episodic::robot
