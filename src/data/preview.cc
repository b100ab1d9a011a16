#include "data/preview.h"

#include <algorithm>
#include <map>
#include <mutex>
#include <opencv2/imgproc.hpp>

#include "util/parallel_for.h"
#include "util/error.h"
#include "video/clip.h"
#include "viz/image_grid.h"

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

  // One row per clip: its frames, then a column blending them all (a
  // time-lapse), so the path of whatever moves reads at a glance.
  viz::GridOptions g;
  g.title = list.format + ": " + list.root.filename().string() + "  (frames left to right in time)";
  for (int t = 0; t < opt.frames; ++t) g.col_captions.push_back("t" + std::to_string(t + 1));
  g.col_captions.push_back("blend");
  g.separator_before_col = opt.frames;
  g.cell_width = g.cell_height = opt.thumb;
  g.min_cell_px = 0;
  g.max_caption_px = 340;
  std::vector<std::vector<cv::Mat>> cells;
  int prev_group = -2;
  for (const auto& row : rows) {
    if (row.group != prev_group && prev_group != -2)
      g.rule_before_rows.push_back(static_cast<int>(cells.size()));
    prev_group = row.group;
    const ClipInfo& info = list.clips[row.clip];
    const std::string name = row.group >= 0 ? std::to_string(row.group) + ": " + list.classes[row.group]
                                            : std::string("(unlabelled)");
    std::string caption;
    for (const auto& line : wrap(name, 40)) caption += line + "\n";
    std::string id = "clip " + info.id + (info.split.empty() ? "" : " (" + info.split + ")");
    if (id.size() > 50) id = id.substr(0, 47) + "...";
    g.row_captions.push_back(caption + id);
    const Clip& c = decoded.at(row.clip);
    std::vector<cv::Mat> frames;
    cv::Mat sum = cv::Mat::zeros(c.height, c.width, CV_32FC3);
    for (int t = 0; t < c.frames; ++t) {
      frames.push_back(viz::rgb_to_mat(c.frame(t), c.height, c.width));
      cv::accumulate(frames.back(), sum);
    }
    cv::Mat blend;
    sum.convertTo(blend, CV_8UC3, 1.0 / c.frames);
    frames.push_back(blend);
    cells.push_back(std::move(frames));
  }
  viz::save_image_grid(cells, g, png);
  return static_cast<int>(rows.size());
}

}  // namespace episodic
