#include "eval/pixel_baselines.h"

#include <cmath>

#include <opencv2/imgproc.hpp>

#include "util/error.h"

namespace episodic::eval {

std::vector<std::vector<float>> downsampled_frames(const Clip& clip, const PixelOptions& opt) {
  EPISODIC_CHECK(opt.size >= 1 && opt.frames_in >= 1, "size=" << opt.size << " frames_in=" << opt.frames_in);
  if (clip.frames < opt.frames_in)
    throw Error("pixel descriptor: clip has " + std::to_string(clip.frames) + " frames, expected at least " +
                std::to_string(opt.frames_in));
  EPISODIC_CHECK(clip.rgb.size() == clip.frame_bytes() * static_cast<size_t>(clip.frames),
                 "clip holds " << clip.rgb.size() << " bytes");
  std::vector<std::vector<float>> out;
  for (int t = 0; t < opt.frames_in; ++t) {
    cv::Mat f(clip.height, clip.width, CV_8UC3, const_cast<uint8_t*>(clip.frame(t)));
    cv::Mat small;
    cv::resize(f, small, {opt.size, opt.size}, 0, 0, cv::INTER_AREA);
    std::vector<float> v(static_cast<size_t>(opt.size) * opt.size * 3);
    const uint8_t* p = small.ptr<uint8_t>(0);
    for (size_t i = 0; i < v.size(); ++i) v[i] = p[i] / 255.0f;
    out.push_back(std::move(v));
  }
  return out;
}

namespace {

// Each frame's channels brought to the clip's average mean and standard
// deviation (as model/standardise_frames() does for the encoder's input).
void standardise(std::vector<std::vector<float>>& frames) {
  const size_t t = frames.size(), n = frames[0].size(), px = n / 3;
  std::vector<double> mu(t * 3, 0.0), sd(t * 3, 0.0), mu_avg(3, 0.0), sd_avg(3, 0.0);
  for (size_t f = 0; f < t; ++f)
    for (size_t c = 0; c < 3; ++c) {
      double s = 0, s2 = 0;
      for (size_t i = c; i < n; i += 3) s += frames[f][i];
      const double m = s / px;
      for (size_t i = c; i < n; i += 3) s2 += (frames[f][i] - m) * (frames[f][i] - m);
      mu[f * 3 + c] = m;
      sd[f * 3 + c] = std::sqrt(s2 / px + 1e-6);
      mu_avg[c] += m / t;
      sd_avg[c] += sd[f * 3 + c] / t;
    }
  for (size_t f = 0; f < t; ++f)
    for (size_t i = 0; i < n; ++i) {
      const size_t c = i % 3;
      frames[f][i] = static_cast<float>((frames[f][i] - mu[f * 3 + c]) / sd[f * 3 + c] * sd_avg[c] +
                                        mu_avg[c]);
    }
}

}  // namespace

std::vector<float> pixel_descriptor(const Clip& clip, PixelDescriptor kind, const PixelOptions& opt) {
  const bool diff = kind == PixelDescriptor::kDifferences || kind == PixelDescriptor::kNormDifferences;
  if (diff && opt.frames_in < 2)
    throw Error("frame-difference descriptor: needs at least 2 input frames, got " +
                std::to_string(opt.frames_in));
  auto frames = downsampled_frames(clip, opt);
  if (kind == PixelDescriptor::kNormDifferences) standardise(frames);
  const size_t n = frames[0].size();
  std::vector<float> out;
  switch (kind) {
    case PixelDescriptor::kConcat:
      for (const auto& f : frames) out.insert(out.end(), f.begin(), f.end());
      break;
    case PixelDescriptor::kMeanFrame:
      out.assign(n, 0.0f);
      for (const auto& f : frames)
        for (size_t i = 0; i < n; ++i) out[i] += f[i] / static_cast<float>(frames.size());
      break;
    case PixelDescriptor::kDifferences:
    case PixelDescriptor::kNormDifferences:
      for (size_t t = 1; t < frames.size(); ++t)
        for (size_t i = 0; i < n; ++i) out.push_back(frames[t][i] - frames[t - 1][i]);
      break;
  }
  return out;
}

std::string pixel_descriptor_name(PixelDescriptor kind, const PixelOptions& opt) {
  switch (kind) {
    case PixelDescriptor::kConcat:
      return "raw pixels (" + std::to_string(opt.frames_in) + " frames, " + std::to_string(opt.size) + "²)";
    case PixelDescriptor::kMeanFrame: return "mean frame (" + std::to_string(opt.size) + "²)";
    case PixelDescriptor::kDifferences: return "frame differences (" + std::to_string(opt.size) + "²)";
    case PixelDescriptor::kNormDifferences:
      return "frame differences (" + std::to_string(opt.size) + "², per-frame standardised)";
  }
  return "?";
}

}  // namespace episodic::eval
