#include "memory/key_frames.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstring>

#include "util/error.h"
#include "util/file_util.h"
#include "viz/image_grid.h"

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
      cv::resize(bgr, bgr,
                 cv::Size(std::max(1, static_cast<int>(clip.width * s)),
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

void write_sheet(const std::filesystem::path& path, const std::vector<SheetRow>& rows, int tile_height) {
  EPISODIC_CHECK(tile_height > 0, "tile height " << tile_height);
  std::vector<std::vector<cv::Mat>> tiles(rows.size());
  viz::GridOptions g;
  g.cell_height = tile_height;
  g.min_cell_px = 0;
  g.fit_column_widths = true;  // tiles keep their clip's aspect at tile_height
  g.margin = g.gap;            // rows of tile_height + gap, a gap around
  for (size_t r = 0; r < rows.size(); ++r) {
    const Clip& c = rows[r].frames;
    for (int t = 0; t < c.frames; ++t) tiles[r].push_back(viz::rgb_to_mat(c.frame(t), c.height, c.width));
    g.row_captions.push_back(rows[r].caption);
  }
  try {
    viz::save_image_grid(tiles, g, path);
  } catch (const Error& e) {
    throw Error("cannot write picture '" + path.string() + "': " + e.what());
  }
}

}  // namespace episodic
