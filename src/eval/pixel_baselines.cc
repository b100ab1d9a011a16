#include "eval/pixel_baselines.h"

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

std::vector<float> pixel_descriptor(const Clip& clip, PixelDescriptor kind, const PixelOptions& opt) {
  if (kind == PixelDescriptor::kDifferences && opt.frames_in < 2)
    throw Error("frame-difference descriptor: needs at least 2 input frames, got " +
                std::to_string(opt.frames_in));
  const auto frames = downsampled_frames(clip, opt);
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
      for (size_t t = 1; t < frames.size(); ++t)
        for (size_t i = 0; i < n; ++i) out.push_back(frames[t][i] - frames[t - 1][i]);
      break;
  }
  return out;
}

std::string pixel_descriptor_name(PixelDescriptor kind, const PixelOptions& opt) {
  switch (kind) {
    case PixelDescriptor::kConcat: return "raw pixels (" + std::to_string(opt.frames_in) + " frames, " + std::to_string(opt.size) + "²)";
    case PixelDescriptor::kMeanFrame: return "mean frame (" + std::to_string(opt.size) + "²)";
    case PixelDescriptor::kDifferences: return "frame differences (" + std::to_string(opt.size) + "²)";
  }
  return "?";
}

}  // namespace episodic::eval
