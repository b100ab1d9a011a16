// Loader for ActivityNet (v1.1 .. v1.3 JSON): one clip per annotated segment.
#include <algorithm>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "data/layouts.h"
#include "util/error.h"
#include "util/file_util.h"

namespace episodic::layouts {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

std::string subset_to_split(const std::string& s) {
  if (s == "training") return "train";
  if (s == "validation") return "validation";
  if (s == "testing") return "test";
  return s;
}

std::string str_field(const json& o, const char* key) {
  auto it = o.find(key);
  if (it == o.end() || it->is_null()) return "";
  if (it->is_string()) return it->get<std::string>();
  return it->dump();
}

}  // namespace

ClipList load_activitynet(const fs::path& root, const std::string& level) {
  if (level != "leaf" && level != "category")
    throw Error("ActivityNet level must be 'leaf' or 'category', got '" + level + "'");
  // The index is `root` itself or the one JSON in `root` holding "database".
  fs::path file, video_root;
  std::error_code ec;
  if (fs::is_regular_file(root, ec)) {
    file = root;
    video_root = root.parent_path().empty() ? fs::path(".") : root.parent_path();
  } else {
    video_root = root;
    std::vector<fs::path> cands;
    for (const auto& e : fs::directory_iterator(root))
      if (e.is_regular_file() && e.path().extension() == ".json") cands.push_back(e.path());
    std::sort(cands.begin(), cands.end());
    for (const auto& c : cands)
      if (read_file(c).find("\"database\"") != std::string::npos) {
        file = c;
        break;
      }
    if (file.empty())
      throw Error("'" + root.string() + "' holds no ActivityNet JSON (a .json with \"database\")");
  }
  json doc;
  try {
    doc = json::parse(read_file(file));
  } catch (const json::parse_error& e) {
    throw Error("'" + file.string() + "' is not valid JSON: " + e.what());
  }
  if (!doc.is_object() || !doc.contains("database") || !doc["database"].is_object())
    throw Error("'" + file.string() + "': expected an object with a \"database\" object");

  ClipList list;
  list.format = "activitynet";
  list.root = root;

  // Taxonomy: leaves are nodes that are nobody's parent; a leaf's category is
  // its parent's name.
  std::map<std::string, std::string> parent_of;
  std::vector<std::string> leaves, categories;
  if (doc.contains("taxonomy") && doc["taxonomy"].is_array()) {
    std::set<std::string> parent_ids, seen_leaf, seen_cat;
    for (const auto& n : doc["taxonomy"]) parent_ids.insert(str_field(n, "parentId"));
    for (const auto& n : doc["taxonomy"]) {
      const std::string name = str_field(n, "nodeName"), id = str_field(n, "nodeId");
      if (name.empty() || parent_ids.count(id)) continue;
      if (!seen_leaf.insert(name).second) continue;
      leaves.push_back(name);
      std::string parent = str_field(n, "parentName");
      if (parent.empty()) parent = name;
      parent_of[name] = parent;
      if (seen_cat.insert(parent).second) categories.push_back(parent);
    }
  }
  const bool have_taxonomy = !leaves.empty();
  if (level == "category" && !have_taxonomy)
    throw Error("'" + file.string() + "': the category level needs a \"taxonomy\" list");

  // Videos under the folder (and up to two levels below), by stem.
  const auto videos = videos_by_stem(video_root, 2);
  auto find_video = [&](const std::string& id) -> std::optional<fs::path> {
    for (const std::string& stem : {id, "v_" + id}) {
      auto it = videos.find(stem);
      if (it != videos.end()) return it->second;
    }
    return std::nullopt;
  };

  std::set<std::string> labels_seen;
  for (auto it = doc["database"].begin(); it != doc["database"].end(); ++it) {
    const std::string vid = it.key();
    const json& v = it.value();
    if (!v.is_object()) throw Error("'" + file.string() + "': database entry '" + vid + "' is not an object");
    const std::string split = subset_to_split(str_field(v, "subset"));
    const double duration = v.contains("duration") && v["duration"].is_number() ? v["duration"].get<double>()
                                                                                : 0;
    const auto video = find_video(vid);
    const fs::path source = video ? *video : video_root / (vid + ".mp4");
    const json anns = v.contains("annotations") && v["annotations"].is_array() ? v["annotations"]
                                                                               : json::array();
    if (anns.empty()) {
      ClipInfo c;
      c.id = vid, c.source = source, c.split = split;
      if (split != "test") {
        list.unusable.push_back({vid, source, "id without label (no annotations)"});
      } else if (!video) {
        list.unusable.push_back({vid, source, "missing file"});
      } else {
        list.clips.push_back(std::move(c));
      }
      continue;
    }
    for (size_t k = 0; k < anns.size(); ++k) {
      const json& a = anns[k];
      ClipInfo c;
      c.id = vid + "_" + std::to_string(k);
      c.source = source;
      c.split = split;
      if (!a.is_object() || !a.contains("segment") || !a["segment"].is_array() || a["segment"].size() != 2 ||
          !a["segment"][0].is_number() || !a["segment"][1].is_number())
        throw Error("'" + file.string() + "': video '" + vid + "' annotation " + std::to_string(k) +
                    ": expected {\"segment\": [start_s, end_s], \"label\": ...}");
      double s = std::max(0.0, a["segment"][0].get<double>());
      double e = a["segment"][1].get<double>();
      if (duration > 0) e = std::min(e, duration);
      c.start_s = s, c.end_s = e;
      const std::string leaf = str_field(a, "label");
      if (leaf.empty()) {
        list.unusable.push_back({c.id, source, "id without label (annotation has no \"label\")"});
        continue;
      }
      if (have_taxonomy && !parent_of.count(leaf)) {
        list.unusable.push_back({c.id, source, "label not in the label list: '" + leaf + "'"});
        continue;
      }
      c.label = level == "category" ? parent_of.at(leaf) : leaf;
      labels_seen.insert(c.label);
      if (!(e > s)) {
        list.unusable.push_back(
            {c.id, source, "empty segment [" + std::to_string(s) + ", " + std::to_string(e) + "] s"});
        continue;
      }
      if (!video) {
        list.unusable.push_back({c.id, source, "missing file"});
        continue;
      }
      list.clips.push_back(std::move(c));
    }
  }
  if (have_taxonomy) list.classes = level == "category" ? categories : leaves;
  else list.classes.assign(labels_seen.begin(), labels_seen.end());
  assign_label_indices(list);
  return list;
}

}  // namespace episodic::layouts
