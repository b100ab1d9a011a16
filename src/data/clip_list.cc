#include "data/clip_list.h"

#include <algorithm>
#include <cctype>
#include <fstream>
#include <map>

#include "data/layouts.h"
#include "util/parallel_for.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/progress.h"
#include "util/strings.h"
#include "video/clip.h"
#include "video/media_files.h"

namespace episodic {
namespace fs = std::filesystem;

std::vector<ClipInfo> ClipList::split(const std::string& name) const {
  if (name.empty()) return clips;
  std::vector<ClipInfo> out;
  for (const auto& c : clips)
    if (c.split == name) out.push_back(c);
  return out;
}

const std::vector<std::string>& dataset_formats() {
  static const std::vector<std::string> f = {"auto",    "20bn-v1", "20bn-v2",    "activitynet",
                                             "folders", "csv",     "unlabelled", "file"};
  return f;
}

namespace {

bool starts_with_path_label(const fs::path& csv) {
  std::ifstream in(csv);
  std::string line;
  std::getline(in, line);
  line = trim(line);
  return line.rfind("path,label", 0) == 0;
}

bool dir_has_clip_children(const fs::path& dir) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (e.path().filename().string().rfind('.', 0) == 0) continue;
    if (e.is_regular_file() && is_video_file(e.path())) return true;
    if (e.is_directory() && layouts::is_frame_folder(e.path())) return true;
  }
  return false;
}

}  // namespace

std::string detect_dataset_format(const fs::path& root) {
  std::error_code ec;
  if (!fs::exists(root, ec)) throw Error("dataset '" + root.string() + "' does not exist");
  if (fs::is_regular_file(root, ec)) {
    std::string ext = root.extension().string();
    for (auto& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    if (ext == ".json") return "activitynet";
    if (ext == ".csv") return "csv";
    if (is_video_file(root) || is_image_file(root)) return "file";
    throw Error("'" + root.string() +
                "' is neither a dataset folder, an ActivityNet .json, a .csv manifest nor a video");
  }
  if (!layouts::find_index_file(root, "something-something-v2-labels.json").empty()) return "20bn-v2";
  if (!layouts::find_index_file(root, "something-something-v1-labels.csv").empty()) return "20bn-v1";
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(root, ec))
    if (e.is_regular_file()) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  for (const auto& f : files)
    if (f.extension() == ".json" && read_file(f).find("\"database\"") != std::string::npos)
      return "activitynet";
  for (const auto& f : files)
    if (f.extension() == ".csv" && starts_with_path_label(f)) return "csv";
  if (layouts::is_frame_folder(root)) return "file";
  if (dir_has_clip_children(root)) return "unlabelled";
  // Sub-folders (or split folders) holding clips: folder per class.
  for (const auto& e : fs::directory_iterator(root, ec)) {
    if (!e.is_directory()) continue;
    if (dir_has_clip_children(e.path())) return "folders";
    for (const auto& e2 : fs::directory_iterator(e.path(), ec))
      if (e2.is_directory() && dir_has_clip_children(e2.path())) return "folders";
  }
  throw Error("cannot tell the layout of '" + root.string() +
              "': no 20BN label file, ActivityNet JSON, 'path,label' CSV, clip files or class "
              "folders found (force one with --format)");
}

void probe_sources(ClipList& list, int min_frames, int threads) {
  // Clips of one source (ActivityNet segments) are probed in one decoding pass.
  std::vector<std::pair<size_t, size_t>> groups;  // [begin, end) into list.clips
  for (size_t i = 0; i < list.clips.size();) {
    size_t j = i + 1;
    while (j < list.clips.size() && list.clips[j].source == list.clips[i].source) ++j;
    groups.emplace_back(i, j);
    i = j;
  }
  std::vector<std::string> reason(list.clips.size());
  Progress bar("probe", static_cast<int64_t>(list.clips.size()), "clips");
  parallel_for(groups.size(), threads, [&](size_t g) {
    std::vector<SampleOptions> reqs;
    for (size_t i = groups[g].first; i < groups[g].second; ++i) {
      SampleOptions o;
      o.frames = std::max(1, min_frames);
      o.height = o.width = 8;
      o.start_s = list.clips[i].start_s;
      o.end_s = list.clips[i].end_s;
      reqs.push_back(o);
    }
    auto res = read_clips(list.clips[groups[g].first].source, reqs);
    for (size_t k = 0; k < res.size(); ++k)
      if (!res[k].clip) reason[groups[g].first + k] = res[k].reason;
    bar.advance(static_cast<int64_t>(res.size()));
  });
  bar.finish();
  std::vector<ClipInfo> kept;
  for (size_t i = 0; i < list.clips.size(); ++i) {
    if (reason[i].empty()) kept.push_back(std::move(list.clips[i]));
    else list.unusable.push_back({list.clips[i].id, list.clips[i].source, reason[i]});
  }
  list.clips = std::move(kept);
}

ClipList load_dataset(const fs::path& root, const DatasetOptions& opt) {
  const auto& formats = dataset_formats();
  if (std::find(formats.begin(), formats.end(), opt.format) == formats.end()) {
    std::string all;
    for (const auto& f : formats) all += (all.empty() ? "" : ", ") + f;
    throw Error("unknown dataset format '" + opt.format + "'; expected one of " + all);
  }
  std::error_code ec;
  if (!fs::exists(root, ec)) throw Error("dataset '" + root.string() + "' does not exist");
  const std::string format = opt.format == "auto" ? detect_dataset_format(root) : opt.format;
  ClipList list;
  if (format == "20bn-v2") list = layouts::load_20bn_v2(root);
  else if (format == "20bn-v1") list = layouts::load_20bn_v1(root);
  else if (format == "activitynet") list = layouts::load_activitynet(root, opt.activitynet_level);
  else if (format == "folders") list = layouts::load_folders(root);
  else if (format == "unlabelled") list = layouts::load_unlabelled(root);
  else if (format == "file") list = layouts::load_single(root);
  else if (format == "csv") {
    fs::path csv = root;
    if (fs::is_directory(root, ec)) {
      csv.clear();
      std::vector<fs::path> files;
      for (const auto& e : fs::directory_iterator(root))
        if (e.is_regular_file() && e.path().extension() == ".csv") files.push_back(e.path());
      std::sort(files.begin(), files.end());
      for (const auto& f : files)
        if (starts_with_path_label(f) || files.size() == 1) {
          csv = f;
          break;
        }
      if (csv.empty()) throw Error("'" + root.string() + "' holds no 'path,label' CSV manifest");
    }
    list = layouts::load_csv(csv);
  }
  if (opt.probe_sources) probe_sources(list, opt.min_frames, opt.threads);
  return list;
}

}  // namespace episodic
