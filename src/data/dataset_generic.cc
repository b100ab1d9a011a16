// Generic layouts: folder per class, CSV manifest, unlabelled folder, single
// clip; and the helpers the loaders share.
#include <algorithm>
#include <cctype>
#include <map>
#include <set>
#include <sstream>

#include "data/layouts.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/strings.h"
#include "video/clip.h"
#include "video/media_files.h"

namespace episodic::layouts {
namespace fs = std::filesystem;


fs::path find_index_file(const fs::path& root, const std::string& name) {
  std::error_code ec;
  for (const fs::path& p : {root / name, root / "labels" / name})
    if (fs::is_regular_file(p, ec)) return p;
  return {};
}

bool is_frame_folder(const fs::path& p) {
  std::error_code ec;
  if (!fs::is_directory(p, ec)) return false;
  for (const auto& e : fs::directory_iterator(p, ec))
    if (e.is_regular_file() && is_image_file(e.path())) return true;
  return false;
}

namespace {
int container_rank(const fs::path& p) {
  const std::string ext = p.extension().string();
  if (ext == ".webm") return 0;
  if (ext == ".mp4") return 1;
  return 2;
}

void collect_videos(const fs::path& dir, int depth, std::unordered_map<std::string, fs::path>& out) {
  std::error_code ec;
  std::vector<fs::path> subdirs;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (e.is_directory(ec)) {
      if (depth > 0 && e.path().filename().string().rfind('.', 0) != 0) subdirs.push_back(e.path());
      continue;
    }
    if (!is_video_file(e.path())) continue;
    const std::string stem = e.path().stem().string();
    auto it = out.find(stem);
    if (it == out.end() || container_rank(e.path()) < container_rank(it->second) ||
        (container_rank(e.path()) == container_rank(it->second) && e.path() < it->second))
      out[stem] = e.path();
  }
  std::sort(subdirs.begin(), subdirs.end());
  for (const auto& d : subdirs) collect_videos(d, depth - 1, out);
}

bool hidden(const fs::path& p) { return p.filename().string().rfind('.', 0) == 0; }

std::vector<fs::directory_entry> sorted_entries(const fs::path& dir) {
  std::vector<fs::directory_entry> v;
  for (const auto& e : fs::directory_iterator(dir))
    if (!hidden(e.path())) v.push_back(e);
  std::sort(v.begin(), v.end(),
            [](const fs::directory_entry& a, const fs::directory_entry& b) { return a.path() < b.path(); });
  return v;
}

// The clips directly in `dir`: video files and sub-folders (frame folders;
// a sub-folder without images is an unusable "empty frame folder").
void clips_in(const fs::path& dir, const fs::path& root, const std::string& label, const std::string& split,
              ClipList& list) {
  for (const auto& e : sorted_entries(dir)) {
    ClipInfo c;
    c.source = e.path();
    c.id = fs::relative(e.path(), root).generic_string();
    c.label = label;
    c.split = split;
    if (e.is_directory()) {
      if (!is_frame_folder(e.path())) {
        list.unusable.push_back({c.id, c.source, "empty frame folder (no jpg/png images)"});
        continue;
      }
    } else if (!is_video_file(e.path())) {
      continue;  // notes, thumbnails, index files
    }
    list.clips.push_back(std::move(c));
  }
}

const std::map<std::string, std::string>& split_dir_names() {
  static const std::map<std::string, std::string> m = {{"train", "train"},    {"training", "train"},
                                                       {"val", "validation"}, {"validation", "validation"},
                                                       {"test", "test"},      {"testing", "test"}};
  return m;
}

// CSV fields with optional double quotes ("a, b" and "" escapes).
std::vector<std::string> split_csv_line(const std::string& line) {
  std::vector<std::string> out;
  std::string cur;
  bool quoted = false;
  for (size_t i = 0; i < line.size(); ++i) {
    char ch = line[i];
    if (quoted) {
      if (ch == '"' && i + 1 < line.size() && line[i + 1] == '"') cur += '"', ++i;
      else if (ch == '"') quoted = false;
      else cur += ch;
    } else if (ch == '"') {
      quoted = true;
    } else if (ch == ',') {
      out.push_back(trim(cur));
      cur.clear();
    } else {
      cur += ch;
    }
  }
  out.push_back(trim(cur));
  return out;
}

double parse_seconds(const std::string& s, const fs::path& file, int ln, const char* what) {
  try {
    size_t used = 0;
    double v = std::stod(s, &used);
    if (used == s.size()) return v;
  } catch (const std::exception&) {
  }
  throw Error("'" + file.string() + "' line " + std::to_string(ln) + ": " + what +
              " must be a number of seconds, found '" + s + "'");
}

}  // namespace

std::unordered_map<std::string, fs::path> videos_by_stem(const fs::path& dir, int max_depth) {
  std::unordered_map<std::string, fs::path> out;
  collect_videos(dir, max_depth, out);
  return out;
}

void assign_label_indices(ClipList& list) {
  std::unordered_map<std::string, int> index;
  for (size_t i = 0; i < list.classes.size(); ++i) index.emplace(list.classes[i], static_cast<int>(i));
  std::vector<ClipInfo> kept;
  kept.reserve(list.clips.size());
  for (auto& c : list.clips) {
    if (c.label.empty()) {
      c.label_index = -1;
      kept.push_back(std::move(c));
      continue;
    }
    auto it = index.find(c.label);
    if (it == index.end()) {
      list.unusable.push_back({c.id, c.source, "label not in the label list: '" + c.label + "'"});
      continue;
    }
    c.label_index = it->second;
    kept.push_back(std::move(c));
  }
  list.clips = std::move(kept);
}

ClipList load_folders(const fs::path& root) {
  ClipList list;
  list.format = "folders";
  list.root = root;
  // root/<split>/<class>/... when every sub-folder is a split name.
  std::vector<std::pair<fs::path, std::string>> bases;
  auto top = sorted_entries(root);
  bool all_splits = !top.empty();
  for (const auto& e : top)
    if (e.is_directory() && !split_dir_names().count(e.path().filename().string())) all_splits = false;
  if (all_splits) {
    for (const auto& e : top)
      if (e.is_directory()) bases.emplace_back(e.path(), split_dir_names().at(e.path().filename().string()));
  } else {
    bases.emplace_back(root, "");
  }
  std::set<std::string> classes;
  for (const auto& [base, split] : bases)
    for (const auto& e : sorted_entries(base)) {
      if (!e.is_directory()) continue;
      const std::string name = e.path().filename().string();
      classes.insert(name);
      clips_in(e.path(), root, name, split, list);
    }
  list.classes.assign(classes.begin(), classes.end());
  assign_label_indices(list);
  return list;
}

ClipList load_unlabelled(const fs::path& root) {
  ClipList list;
  list.format = "unlabelled";
  list.root = root;
  // Clips at any depth: a folder holding images is one clip; other folders are walked.
  std::vector<fs::path> stack = {root};
  while (!stack.empty()) {
    fs::path dir = stack.back();
    stack.pop_back();
    std::vector<fs::path> sub;
    for (const auto& e : sorted_entries(dir)) {
      if (e.is_directory()) {
        if (is_frame_folder(e.path())) {
          list.clips.push_back({fs::relative(e.path(), root).generic_string(), e.path(), {}, {}, "", -1, ""});
        } else {
          sub.push_back(e.path());
        }
      } else if (is_video_file(e.path())) {
        list.clips.push_back({fs::relative(e.path(), root).generic_string(), e.path(), {}, {}, "", -1, ""});
      }
    }
    for (auto it = sub.rbegin(); it != sub.rend(); ++it) stack.push_back(*it);
  }
  std::sort(list.clips.begin(), list.clips.end(),
            [](const ClipInfo& a, const ClipInfo& b) { return a.id < b.id; });
  return list;
}

ClipList load_csv(const fs::path& csv) {
  ClipList list;
  list.format = "csv";
  list.root = csv;
  const fs::path base = csv.parent_path();
  std::istringstream in(read_file(csv));
  std::string line;
  std::set<std::string> classes, ids;
  for (int ln = 1; std::getline(in, line); ++ln) {
    line = trim(line);
    if (line.empty() || line[0] == '#') continue;
    auto f = split_csv_line(line);
    if (ln == 1 && !f.empty() && f[0] == "path") continue;  // header
    if (f.size() != 2 && f.size() != 4)
      throw Error("'" + csv.string() + "' line " + std::to_string(ln) +
                  ": expected 'path,label' or 'path,label,start_s,end_s', found " + std::to_string(f.size()) +
                  " fields");
    if (f[0].empty()) throw Error("'" + csv.string() + "' line " + std::to_string(ln) + ": empty path");
    ClipInfo c;
    fs::path p = f[0];
    c.source = p.is_absolute() ? p : base / p;
    c.label = f[1];
    c.id = f[0];
    if (f.size() == 4 && !(f[2].empty() && f[3].empty())) {
      c.start_s = parse_seconds(f[2], csv, ln, "start_s");
      c.end_s = parse_seconds(f[3], csv, ln, "end_s");
      std::ostringstream os;
      os << f[0] << "@" << *c.start_s << "-" << *c.end_s;
      c.id = os.str();
    }
    if (!ids.insert(c.id).second) {
      list.unusable.push_back({c.id, c.source, "duplicate id (line " + std::to_string(ln) + ")"});
      continue;
    }
    if (!c.label.empty()) classes.insert(c.label);
    std::error_code ec;
    if (!fs::exists(c.source, ec)) {
      list.unusable.push_back({c.id, c.source, "missing file"});
      continue;
    }
    if (c.start_s && !(*c.end_s > *c.start_s)) {
      list.unusable.push_back({c.id, c.source, "empty segment (end_s <= start_s)"});
      continue;
    }
    list.clips.push_back(std::move(c));
  }
  list.classes.assign(classes.begin(), classes.end());
  assign_label_indices(list);
  return list;
}

ClipList load_single(const fs::path& source) {
  ClipList list;
  list.format = "file";
  list.root = source;
  list.clips.push_back({source.filename().string(), source, {}, {}, "", -1, ""});
  return list;
}

}  // namespace episodic::layouts
