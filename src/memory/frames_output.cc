#include "memory/frames_output.h"

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>

#include "memory/episode_encoder.h"
#include "memory/key_frames.h"
#include "model/clip_tensor.h"
#include "util/error.h"
#include "util/file_util.h"
#include "video/video_writer.h"

namespace episodic {

Clip clip_range(const Clip& clip, int t0, int count) {
  EPISODIC_CHECK(t0 >= 0 && t0 + count <= clip.frames,
                 "frames [" << t0 << ", " << t0 + count << ") of " << clip.frames);
  Clip c;
  c.frames = count;
  c.height = clip.height;
  c.width = clip.width;
  c.rgb.assign(clip.frame(t0), clip.frame(t0) + clip.frame_bytes() * count);
  for (int t = t0; t < t0 + count; ++t)
    c.source_frame_index.push_back(
        t < static_cast<int>(clip.source_frame_index.size()) ? clip.source_frame_index[t] : t);
  return c;
}

FramesResult write_frames_output(const std::filesystem::path& dir, const std::string& name,
                                 const Clip& frames, const torch::Tensor& as_float, const Clip* truth,
                                 const std::string& caption) {
  std::filesystem::create_directories(dir);
  FramesResult r;
  nlohmann::json j;
  j["frames"] = frames.frames;
  if (truth) {
    if (truth->frames != frames.frames || truth->height != frames.height || truth->width != frames.width)
      throw Error("ground truth of " + std::to_string(truth->frames) + " frames of " +
                  std::to_string(truth->width) + "x" + std::to_string(truth->height) +
                  " does not match the " + std::to_string(frames.frames) + " output frames");
    r.psnr = psnr_per_frame(as_float, clip_to_tensor(*truth));
    double mean = 0;
    for (double p : r.psnr) mean += p;
    mean /= static_cast<double>(r.psnr.size());
    j["psnr_db"] = r.psnr;
    j["psnr_mean_db"] = mean;
  }
  std::vector<SheetRow> rows;
  if (truth) rows.push_back({"ground truth", *truth});
  std::string cap = caption;
  if (!r.psnr.empty()) {
    char buf[64];
    double mean = j["psnr_mean_db"].get<double>();
    std::snprintf(buf, sizeof(buf), "\nPSNR %.2f dB (mean)", mean);
    cap += buf;
  }
  rows.push_back({cap, frames});
  const int tile = std::max(96, frames.height);
  const auto strip = dir / (name + ".png");
  write_sheet(strip, rows, tile);
  r.files.push_back(strip);
  for (int t = 0; t < frames.frames; ++t) {
    const auto f = dir / (name + "-" + std::to_string(t) + ".png");
    cv::Mat rgb(frames.height, frames.width, CV_8UC3, const_cast<uint8_t*>(frames.frame(t))), bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    write_atomic_with(f, [&](const std::filesystem::path& tmp) {
      if (!cv::imwrite(tmp.string(), bgr)) throw Error("cannot write '" + f.string() + "'");
    });
    r.files.push_back(f);
  }
  const auto anim = dir / (name + ".webm");
  VideoWriteOptions vo;
  vo.fps = 4.0;
  vo.crf = 10;
  write_video(anim, frames, vo);  // VP9 WebM, atomic
  r.files.push_back(anim);
  const auto js = dir / (name + ".json");
  write_file_atomic(js, j.dump(2) + "\n");
  r.files.push_back(js);
  return r;
}

}  // namespace episodic
