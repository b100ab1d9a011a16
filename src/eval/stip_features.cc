#include "eval/stip_features.h"

#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include <algorithm>
#include <cmath>

#include "util/error.h"

namespace episodic::eval {
namespace {

using Volume = std::vector<cv::Mat>;  // T frames, CV_32F

Volume spatial_blur(const Volume& v, double sigma2) {
  Volume out(v.size());
  const double s = std::sqrt(sigma2);
  for (size_t t = 0; t < v.size(); ++t)
    cv::GaussianBlur(v[t], out[t], cv::Size(0, 0), s, s, cv::BORDER_REPLICATE);
  return out;
}

Volume temporal_blur(const Volume& v, double tau2) {
  const double tau = std::sqrt(tau2);
  const int r = std::max(1, static_cast<int>(std::ceil(3.0 * tau)));
  std::vector<double> w(2 * r + 1);
  double sum = 0;
  for (int j = -r; j <= r; ++j) sum += w[j + r] = std::exp(-0.5 * j * j / tau2);
  for (double& x : w) x /= sum;
  const int T = static_cast<int>(v.size());
  Volume out(v.size());
  for (int t = 0; t < T; ++t) {
    out[t] = cv::Mat::zeros(v[0].size(), CV_32F);
    for (int j = -r; j <= r; ++j) {
      const int s = std::clamp(t + j, 0, T - 1);
      cv::scaleAdd(v[s], w[j + r], out[t], out[t]);
    }
  }
  return out;
}

Volume smooth(const Volume& v, double sigma2, double tau2) {
  return temporal_blur(spatial_blur(v, sigma2), tau2);
}

}  // namespace

std::vector<InterestPoint> harris3d(const std::vector<cv::Mat>& frames_in, const StipOptions& opt) {
  std::vector<InterestPoint> all;
  if (frames_in.empty()) return all;
  Volume frames;
  for (const auto& f : frames_in) {
    EPISODIC_CHECK(f.size() == frames_in[0].size(), "frames of different sizes");
    cv::Mat g;
    f.convertTo(g, CV_32F);
    frames.push_back(g);
  }
  const int T = static_cast<int>(frames.size()), H = frames[0].rows, W = frames[0].cols;
  for (double s2 : opt.sigma2)
    for (double t2 : opt.tau2) {
      const Volume L = smooth(frames, s2, t2);
      Volume lx(T), ly(T), lt(T);
      for (int t = 0; t < T; ++t) {
        cv::Sobel(L[t], lx[t], CV_32F, 1, 0, 1, 0.5, 0, cv::BORDER_REPLICATE);
        cv::Sobel(L[t], ly[t], CV_32F, 0, 1, 1, 0.5, 0, cv::BORDER_REPLICATE);
        const int a = std::max(0, t - 1), b = std::min(T - 1, t + 1);
        lt[t] = b > a ? (L[b] - L[a]) / static_cast<float>(b - a) : cv::Mat::zeros(H, W, CV_32F);
      }
      // Second-moment matrix entries, integrated at s·σ², s·τ².
      auto product = [&](const Volume& a, const Volume& b) {
        Volume p(T);
        for (int t = 0; t < T; ++t) p[t] = a[t].mul(b[t]);
        return smooth(p, opt.integration * s2, opt.integration * t2);
      };
      const Volume xx = product(lx, lx), yy = product(ly, ly), tt = product(lt, lt);
      const Volume xy = product(lx, ly), xt = product(lx, lt), yt = product(ly, lt);
      Volume R(T);
      double rmax = 0;
      for (int t = 0; t < T; ++t) {
        R[t] = cv::Mat(H, W, CV_32F);
        for (int y = 0; y < H; ++y)
          for (int x = 0; x < W; ++x) {
            const double a = xx[t].at<float>(y, x), b = yy[t].at<float>(y, x), c = tt[t].at<float>(y, x);
            const double d = xy[t].at<float>(y, x), e = xt[t].at<float>(y, x), f = yt[t].at<float>(y, x);
            const double det = a * (b * c - f * f) - d * (d * c - f * e) + e * (d * f - b * e);
            const double tr = a + b + c;
            const double h = det - opt.k * tr * tr * tr;
            R[t].at<float>(y, x) = static_cast<float>(h);
            rmax = std::max(rmax, h);
          }
      }
      if (!(rmax > 0)) continue;
      const double thr = opt.relative_threshold * rmax;
      for (int t = 0; t < T; ++t)
        for (int y = 1; y < H - 1; ++y)
          for (int x = 1; x < W - 1; ++x) {
            const float h = R[t].at<float>(y, x);
            if (h <= thr) continue;
            bool is_max = true;
            for (int dt = -1; dt <= 1 && is_max; ++dt) {
              const int tn = t + dt;
              if (tn < 0 || tn >= T) continue;
              for (int dy = -1; dy <= 1 && is_max; ++dy)
                for (int dx = -1; dx <= 1; ++dx) {
                  if (!dt && !dy && !dx) continue;
                  if (R[tn].at<float>(y + dy, x + dx) > h) {
                    is_max = false;
                    break;
                  }
                }
            }
            if (is_max) all.push_back({static_cast<float>(x), static_cast<float>(y), t, s2, t2, h});
          }
    }
  std::stable_sort(all.begin(), all.end(),
                   [](const InterestPoint& a, const InterestPoint& b) { return a.response > b.response; });
  if (static_cast<int>(all.size()) > opt.max_points)
    all.resize(static_cast<size_t>(std::max(0, opt.max_points)));
  return all;
}

cv::Mat stip_descriptors(const Clip& clip, const StipOptions& opt, std::vector<InterestPoint>* points_out) {
  const int T = std::min(clip.frames, std::max(1, opt.frames_in));
  if (T < 1) throw Error("STIP descriptors: clip has no frames");
  std::vector<cv::Mat> gray8(T), gray(T);
  for (int t = 0; t < T; ++t) {
    cv::Mat rgb(clip.height, clip.width, CV_8UC3, const_cast<uint8_t*>(clip.frame(t)));
    cv::cvtColor(rgb, gray8[t], cv::COLOR_RGB2GRAY);
    gray8[t].convertTo(gray[t], CV_32F, 1.0 / 255.0);
  }
  const std::vector<InterestPoint> pts = harris3d(gray, opt);
  if (points_out) *points_out = pts;
  cv::Mat out(0, kStipHogSize + kStipHofSize, CV_32F);
  if (pts.empty()) return out;

  // Per-frame gradients and flows.
  const int H = clip.height, W = clip.width;
  std::vector<cv::Mat> gmag(T), gang(T), fmag(T), fang(T);
  for (int t = 0; t < T; ++t) {
    cv::Mat gx, gy;
    cv::Sobel(gray[t], gx, CV_32F, 1, 0, 3);
    cv::Sobel(gray[t], gy, CV_32F, 0, 1, 3);
    cv::cartToPolar(gx, gy, gmag[t], gang[t]);
  }
  std::vector<cv::Mat> flows(T);
  for (int t = 0; t + 1 < T; ++t)
    cv::calcOpticalFlowFarneback(gray8[t], gray8[t + 1], flows[t], 0.5, 2, 9, 3, 5, 1.1, 0);
  if (T == 1) flows[0] = cv::Mat::zeros(H, W, CV_32FC2);
  else flows[T - 1] = flows[T - 2];
  for (int t = 0; t < T; ++t) {
    std::vector<cv::Mat> ch;
    cv::split(flows[t], ch);
    cv::cartToPolar(ch[0], ch[1], fmag[t], fang[t]);
  }

  constexpr int kGrid = 3, kGridT = 2, kHog = 4, kHof = 5;
  for (const InterestPoint& p : pts) {
    const double hx = 9.0 * std::sqrt(p.sigma2), ht = 4.0 * std::sqrt(p.tau2);
    const int x0 = std::max(0, static_cast<int>(std::floor(p.x - hx)));
    const int x1 = std::min(W - 1, static_cast<int>(std::ceil(p.x + hx)));
    const int y0 = std::max(0, static_cast<int>(std::floor(p.y - hx)));
    const int y1 = std::min(H - 1, static_cast<int>(std::ceil(p.y + hx)));
    const int t0 = std::max(0, static_cast<int>(std::floor(p.t - ht)));
    const int t1 = std::min(T - 1, static_cast<int>(std::ceil(p.t + ht)));
    std::vector<float> hog(kStipHogSize, 0.0f), hof(kStipHofSize, 0.0f);
    const int nx = x1 - x0 + 1, ny = y1 - y0 + 1, nt = t1 - t0 + 1;
    for (int t = t0; t <= t1; ++t) {
      const int ct = std::min(kGridT - 1, (t - t0) * kGridT / nt);
      for (int y = y0; y <= y1; ++y) {
        const int cy = std::min(kGrid - 1, (y - y0) * kGrid / ny);
        for (int x = x0; x <= x1; ++x) {
          const int cx = std::min(kGrid - 1, (x - x0) * kGrid / nx);
          const int cell = (ct * kGrid + cy) * kGrid + cx;
          // HOG: unsigned orientation in [0, π) into 4 bins.
          float a = gang[t].at<float>(y, x);
          if (a >= CV_PI) a -= static_cast<float>(CV_PI);
          const int hb = std::min(kHog - 1, static_cast<int>(a / CV_PI * kHog));
          hog[cell * kHog + hb] += gmag[t].at<float>(y, x);
          // HOF: 4 directions weighted by magnitude, bin 4 = no motion.
          const float m = fmag[t].at<float>(y, x);
          if (m < opt.min_flow) {
            hof[cell * kHof + 4] += 1.0f;
          } else {
            const float fa = fang[t].at<float>(y, x);  // [0, 2π)
            const int fb = std::min(3, static_cast<int>(fa / (2 * CV_PI) * 4));
            hof[cell * kHof + fb] += m;
          }
        }
      }
    }
    auto l2 = [](std::vector<float>& v) {
      double s = 0;
      for (float x : v) s += static_cast<double>(x) * x;
      if (s > 0)
        for (float& x : v) x = static_cast<float>(x / std::sqrt(s));
    };
    l2(hog);
    l2(hof);
    cv::Mat row(1, kStipHogSize + kStipHofSize, CV_32F);
    std::copy(hog.begin(), hog.end(), row.ptr<float>(0));
    std::copy(hof.begin(), hof.end(), row.ptr<float>(0) + kStipHogSize);
    out.push_back(row);
  }
  return out;
}

}  // namespace episodic::eval
