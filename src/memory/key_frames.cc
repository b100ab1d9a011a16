#include "memory/key_frames.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstring>

#include "util/error.h"
#include "util/file_util.h"

namespace episodic {
namespace {

cv::Mat frame_mat(const Clip& c, int t) {  // RGB view
  return cv::Mat(c.height, c.width, CV_8UC3, const_cast<uint8_t*>(c.frame(t)));
}

}  // namespace

std::vector<KeyFrame> make_key_frames(const Clip& clip, const KeyFrameOptions& opt) {
  EPISODIC_CHECK(opt.format == "jpg" || opt.format == "png", "key frame format " << opt.format);
  std::vector<KeyFrame> out;
  if (clip.frames < 1 || opt.count < 1) return out;
  const int n = std::min(opt.count, clip.frames);
  for (int i = 0; i < n; ++i) {
    const int t = n == 1 ? 0 : static_cast<int>(std::lround(i * (clip.frames - 1.0) / (n - 1)));
    cv::Mat bgr;
    cv::cvtColor(frame_mat(clip, t), bgr, cv::COLOR_RGB2BGR);
    const int side = std::max(clip.width, clip.height);
    if (side > opt.max_side) {
      const double s = static_cast<double>(opt.max_side) / side;
      cv::resize(bgr, bgr, cv::Size(std::max(1, static_cast<int>(clip.width * s)),
                                    std::max(1, static_cast<int>(clip.height * s))),
                 0, 0, cv::INTER_AREA);
    }
    std::vector<uchar> buf;
    std::vector<int> params;
    if (opt.format == "jpg") params = {cv::IMWRITE_JPEG_QUALITY, opt.jpeg_quality};
    EPISODIC_CHECK(cv::imencode("." + opt.format, bgr, buf, params), "imencode failed");
    out.push_back({t, opt.format, std::string(buf.begin(), buf.end())});
  }
  return out;
}

Clip decode_key_frame(const KeyFrame& frame, const std::string& context) {
  std::vector<uchar> buf(frame.bytes.begin(), frame.bytes.end());
  cv::Mat bgr = buf.empty() ? cv::Mat() : cv::imdecode(buf, cv::IMREAD_COLOR);
  if (bgr.empty())
    throw Error(context + ": key frame " + std::to_string(frame.index) + " is not a readable " +
                frame.format + " image");
  Clip c;
  c.frames = 1;
  c.height = bgr.rows;
  c.width = bgr.cols;
  c.rgb.resize(c.frame_bytes());
  cv::Mat rgb(c.height, c.width, CV_8UC3, c.rgb.data());
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  c.source_frame_index = {frame.index};
  return c;
}

void append_frames(Clip& into, const Clip& more) {
  if (into.frames == 0) {
    into = more;
    return;
  }
  for (int t = 0; t < more.frames; ++t) {
    cv::Mat f;
    cv::resize(frame_mat(more, t), f, cv::Size(into.width, into.height), 0, 0, cv::INTER_AREA);
    into.rgb.insert(into.rgb.end(), f.data, f.data + into.frame_bytes());
    ++into.frames;
    into.source_frame_index.push_back(
        t < static_cast<int>(more.source_frame_index.size()) ? more.source_frame_index[t] : t);
  }
}

void write_sheet(const std::filesystem::path& path, const std::vector<SheetRow>& rows,
                 int tile_height) {
  EPISODIC_CHECK(tile_height > 0, "tile height " << tile_height);
  const int pad = 4, caption_w = 260;
  std::vector<std::vector<cv::Mat>> tiles(rows.size());
  int max_w = 0;
  for (size_t r = 0; r < rows.size(); ++r) {
    int w = 0;
    for (int t = 0; t < rows[r].frames.frames; ++t) {
      const Clip& c = rows[r].frames;
      cv::Mat bgr, scaled;
      cv::cvtColor(frame_mat(c, t), bgr, cv::COLOR_RGB2BGR);
      const int tw = std::max(1, static_cast<int>(std::lround(
                                     static_cast<double>(c.width) * tile_height / c.height)));
      cv::resize(bgr, scaled, cv::Size(tw, tile_height), 0, 0,
                 tile_height > c.height ? cv::INTER_NEAREST : cv::INTER_AREA);
      tiles[r].push_back(scaled);
      w += tw + pad;
    }
    max_w = std::max(max_w, w);
  }
  const int width = caption_w + max_w + pad;
  const int height = static_cast<int>(rows.size()) * (tile_height + pad) + pad;
  cv::Mat sheet(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  for (size_t r = 0; r < rows.size(); ++r) {
    const int y = pad + static_cast<int>(r) * (tile_height + pad);
    // Caption: split on '\n' into lines.
    std::vector<std::string> lines;
    std::string cap = rows[r].caption;
    for (size_t p; (p = cap.find('\n')) != std::string::npos; cap = cap.substr(p + 1))
      lines.push_back(cap.substr(0, p));
    lines.push_back(cap);
    for (size_t l = 0; l < lines.size(); ++l)
      cv::putText(sheet, lines[l].substr(0, 40), cv::Point(pad, y + 18 + 18 * static_cast<int>(l)),
                  cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    int x = caption_w;
    for (const cv::Mat& t : tiles[r]) {
      t.copyTo(sheet(cv::Rect(x, y, t.cols, t.rows)));
      x += t.cols + pad;
    }
  }
  write_atomic_with(path, [&](const std::filesystem::path& tmp) {
    if (!cv::imwrite(tmp.string(), sheet))
      throw Error("cannot write picture '" + path.string() + "'");
  });
}

}  // namespace episodic
