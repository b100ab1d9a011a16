#include "data/preview.h"

#include <algorithm>
#include <map>
#include <mutex>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "util/parallel_for.h"
#include "util/error.h"
#include "util/file_util.h"
#include "video/clip.h"

namespace episodic {
namespace fs = std::filesystem;

namespace {

std::vector<std::string> wrap(const std::string& text, size_t width) {
  std::vector<std::string> lines;
  std::string cur, word;
  auto flush_word = [&] {
    if (word.empty()) return;
    if (!cur.empty() && cur.size() + 1 + word.size() > width) lines.push_back(cur), cur.clear();
    cur += (cur.empty() ? "" : " ") + word;
    word.clear();
  };
  for (char c : text) {
    if (c == ' ') flush_word();
    else word += c;
  }
  flush_word();
  if (!cur.empty()) lines.push_back(cur);
  return lines;
}

}  // namespace

int write_preview(const ClipList& list, const fs::path& png, const PreviewOptions& opt) {
  if (opt.clips_per_class < 1 || opt.frames < 1 || opt.thumb < 8)
    throw Error("preview needs clips_per_class >= 1, frames >= 1 and thumb >= 8");
  // Candidates per group (class index, -1 = unlabelled), training clips first.
  std::map<int, std::vector<size_t>> cands;
  for (int pass = 0; pass < 2; ++pass)
    for (size_t i = 0; i < list.clips.size(); ++i)
      if ((list.clips[i].split == "train") == (pass == 0)) cands[list.clips[i].label_index].push_back(i);
  std::vector<int> groups;
  for (auto& [g, v] : cands)
    if (g >= 0) groups.push_back(g);
  if (cands.count(-1)) groups.push_back(-1);

  SampleOptions so;
  so.frames = opt.frames;
  so.height = so.width = opt.thumb;
  // Decode up to 3x the wanted clips per group in parallel, keep the first that work.
  std::vector<size_t> todo;
  for (int g : groups)
    for (size_t k = 0; k < cands[g].size() && k < static_cast<size_t>(3 * opt.clips_per_class); ++k)
      todo.push_back(cands[g][k]);
  std::map<size_t, Clip> decoded;
  std::mutex mu;
  parallel_for(todo.size(), opt.threads, [&](size_t j) {
    SampleOptions o = so;
    o.start_s = list.clips[todo[j]].start_s;
    o.end_s = list.clips[todo[j]].end_s;
    auto r = read_clips(list.clips[todo[j]].source, {o});
    if (r[0].clip) {
      std::lock_guard<std::mutex> lock(mu);
      decoded.emplace(todo[j], std::move(*r[0].clip));
    }
  });

  struct Row {
    int group;
    size_t clip;
  };
  std::vector<Row> rows;
  for (int g : groups) {
    int shown = 0;
    for (size_t i : cands[g])
      if (shown < opt.clips_per_class && decoded.count(i)) rows.push_back({g, i}), ++shown;
  }
  if (rows.empty()) throw Error("nothing to preview: no clip of '" + list.root.string() + "' decodes");

  const int gap = 4, text_w = 340, T = opt.thumb;
  const int row_h = T + gap * 2, header_h = 28;
  // The last column blends all shown frames (a time-lapse), so the path of
  // whatever moves reads at a glance.
  const int blend_x = text_w + opt.frames * (T + gap) + 3 * gap;
  const int width = blend_x + T + gap;
  cv::Mat sheet(header_h + static_cast<int>(rows.size()) * row_h, width, CV_8UC3, cv::Scalar(245, 245, 245));
  const double fs_big = 0.42, fs_small = 0.36;
  cv::putText(sheet, list.format + ": " + list.root.filename().string() + "  (frames left to right in time)",
              {6, 18}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(20, 20, 20), 1, cv::LINE_AA);
  cv::putText(sheet, "blend", {blend_x + 4, 18}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(20, 20, 20), 1,
              cv::LINE_AA);
  int y = header_h;
  int prev_group = -2;
  for (const auto& row : rows) {
    if (row.group != prev_group) cv::line(sheet, {0, y}, {width, y}, cv::Scalar(120, 120, 120), 1);
    prev_group = row.group;
    const ClipInfo& info = list.clips[row.clip];
    const std::string name =
        row.group >= 0 ? std::to_string(row.group) + ": " + list.classes[row.group] : std::string("(unlabelled)");
    int ty = y + 16;
    for (const auto& line : wrap(name, 40)) {
      cv::putText(sheet, line, {6, ty}, cv::FONT_HERSHEY_SIMPLEX, fs_big, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
      ty += 15;
    }
    std::string id = "clip " + info.id + (info.split.empty() ? "" : " (" + info.split + ")");
    if (id.size() > 50) id = id.substr(0, 47) + "...";
    cv::putText(sheet, id, {6, std::min(ty + 2, y + row_h - 6)}, cv::FONT_HERSHEY_SIMPLEX, fs_small,
                cv::Scalar(90, 90, 90), 1, cv::LINE_AA);
    const Clip& c = decoded.at(row.clip);
    cv::Mat sum = cv::Mat::zeros(T, T, CV_32FC3);
    for (int t = 0; t < c.frames; ++t) {
      cv::Mat rgb(c.height, c.width, CV_8UC3, const_cast<uint8_t*>(c.frame(t))), bgr;
      cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
      bgr.copyTo(sheet(cv::Rect(text_w + gap + t * (T + gap), y + gap, T, T)));
      cv::accumulate(bgr, sum);
    }
    sum.convertTo(sheet(cv::Rect(blend_x, y + gap, T, T)), CV_8UC3, 1.0 / c.frames);
    y += row_h;
  }
  write_atomic_with(png, [&](const fs::path& tmp) {
    if (!cv::imwrite(tmp.string(), sheet)) throw Error("cannot write '" + png.string() + "'");
  });
  return static_cast<int>(rows.size());
}

}  // namespace episodic
