// Loaders for 20BN-something-something v1 (JPEG folders + CSV) and v2
// (WebM + JSON), as shipped (docs/datasets.md).
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <unordered_map>

#include "data/layouts.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/strings.h"

namespace episodic::layouts {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

json parse_json_file(const fs::path& p) {
  std::string text = read_file(p);
  try {
    return json::parse(text);
  } catch (const json::parse_error& e) {
    throw Error("'" + p.string() + "' is not valid JSON: " + e.what());
  }
}

// The class of a 20BN v2 record: its template with the placeholder brackets
// removed ("Putting [something] on [something]" → "Putting something on something").
std::string class_from_template(const std::string& t) {
  std::string out;
  out.reserve(t.size());
  for (char c : t)
    if (c != '[' && c != ']') out.push_back(c);
  return trim(out);
}

std::string json_id(const json& rec, const fs::path& file, size_t i) {
  if (!rec.is_object() || !rec.contains("id"))
    throw Error("'" + file.string() + "': record " + std::to_string(i) +
                " is not an object with an \"id\" (found " + rec.dump().substr(0, 80) + ")");
  const json& id = rec["id"];
  if (id.is_string()) return id.get<std::string>();
  if (id.is_number_integer()) return std::to_string(id.get<long long>());
  throw Error("'" + file.string() + "': record " + std::to_string(i) +
              " has an \"id\" that is neither a string nor an integer");
}

fs::path first_existing_dir(const fs::path& root, std::initializer_list<const char*> names) {
  for (const char* n : names) {
    std::error_code ec;
    if (fs::is_directory(root / n, ec)) return root / n;
  }
  return root;
}

void add_clip(ClipList& list, std::set<std::string>& seen, ClipInfo c, bool source_exists) {
  if (!seen.insert(c.id).second) {
    list.unusable.push_back({c.id, c.source,
                             "duplicate id (listed again in the " +
                                 (c.split.empty() ? std::string("index") : c.split) + " split)"});
    return;
  }
  if (!source_exists) {
    list.unusable.push_back({c.id, c.source, "missing file"});
    return;
  }
  list.clips.push_back(std::move(c));
}

}  // namespace

ClipList load_20bn_v2(const fs::path& root) {
  ClipList list;
  list.format = "20bn-v2";
  list.root = root;
  const fs::path labels_file = find_index_file(root, "something-something-v2-labels.json");
  if (labels_file.empty())
    throw Error("'" + root.string() +
                "' has no something-something-v2-labels.json (looked in the folder and in labels/)");
  json labels = parse_json_file(labels_file);
  if (!labels.is_object())
    throw Error("'" + labels_file.string() +
                "': expected an object {\"class name\": \"index\", ...}, found " +
                std::string(labels.type_name()));
  list.classes.assign(labels.size(), "");
  for (auto it = labels.begin(); it != labels.end(); ++it) {
    long long idx = -1;
    if (it.value().is_string()) {
      try {
        size_t used = 0;
        idx = std::stoll(it.value().get<std::string>(), &used);
        if (used != it.value().get<std::string>().size()) idx = -1;
      } catch (const std::exception&) {
        idx = -1;
      }
    } else if (it.value().is_number_integer()) {
      idx = it.value().get<long long>();
    }
    if (idx < 0 || idx >= static_cast<long long>(list.classes.size()) || !list.classes[idx].empty())
      throw Error("'" + labels_file.string() + "': class '" + it.key() + "' has index " + it.value().dump() +
                  "; expected distinct indices 0.." + std::to_string(list.classes.size() - 1));
    list.classes[idx] = it.key();
  }

  const fs::path video_dir = first_existing_dir(root, {"20bn-something-something-v2", "videos"});
  const auto videos = videos_by_stem(video_dir);
  std::set<std::string> seen;
  const std::pair<const char*, const char*> splits[] = {
      {"train", "something-something-v2-train.json"},
      {"validation", "something-something-v2-validation.json"},
      {"test", "something-something-v2-test.json"}};
  bool any_split = false;
  for (const auto& [split, name] : splits) {
    const fs::path file = find_index_file(labels_file.parent_path(), name);
    if (file.empty()) continue;
    any_split = true;
    json recs = parse_json_file(file);
    if (!recs.is_array())
      throw Error("'" + file.string() + "': expected a list of records, found " +
                  std::string(recs.type_name()));
    for (size_t i = 0; i < recs.size(); ++i) {
      ClipInfo c;
      c.id = json_id(recs[i], file, i);
      c.split = split;
      auto v = videos.find(c.id);
      c.source = v != videos.end() ? v->second : video_dir / (c.id + ".webm");
      const bool labelled_split = std::string(split) != "test";
      if (labelled_split) {
        const json& rec = recs[i];
        if (!rec.contains("template") || !rec["template"].is_string()) {
          list.unusable.push_back(
              {c.id, c.source, "id without label (no \"template\" in " + file.filename().string() + ")"});
          seen.insert(c.id);
          continue;
        }
        c.label = class_from_template(rec["template"].get<std::string>());
      }
      add_clip(list, seen, std::move(c), v != videos.end());
    }
  }
  if (!any_split)
    throw Error("'" + root.string() +
                "' has no something-something-v2-train.json, -validation.json or -test.json");
  assign_label_indices(list);
  return list;
}

ClipList load_20bn_v1(const fs::path& root) {
  ClipList list;
  list.format = "20bn-v1";
  list.root = root;
  const fs::path labels_file = find_index_file(root, "something-something-v1-labels.csv");
  if (labels_file.empty())
    throw Error("'" + root.string() +
                "' has no something-something-v1-labels.csv (looked in the folder and in labels/)");
  {
    std::istringstream in(read_file(labels_file));
    std::string line;
    std::set<std::string> names;
    for (int ln = 1; std::getline(in, line); ++ln) {
      line = trim(line);
      if (line.empty()) continue;
      if (!names.insert(line).second)
        throw Error("'" + labels_file.string() + "' line " + std::to_string(ln) + ": class '" + line +
                    "' is listed twice");
      list.classes.push_back(line);
    }
  }
  const fs::path frames_dir = first_existing_dir(root, {"20bn-something-something-v1", "frames"});
  std::set<std::string> seen;
  const std::pair<const char*, const char*> splits[] = {
      {"train", "something-something-v1-train.csv"},
      {"validation", "something-something-v1-validation.csv"},
      {"test", "something-something-v1-test.csv"}};
  bool any_split = false;
  for (const auto& [split, name] : splits) {
    const fs::path file = find_index_file(labels_file.parent_path(), name);
    if (file.empty()) continue;
    any_split = true;
    std::istringstream in(read_file(file));
    std::string line;
    for (int ln = 1; std::getline(in, line); ++ln) {
      line = trim(line);
      if (line.empty()) continue;
      ClipInfo c;
      c.split = split;
      const auto semi = line.find(';');
      c.id = trim(line.substr(0, semi));
      if (c.id.empty())
        throw Error("'" + file.string() + "' line " + std::to_string(ln) +
                    ": expected '<id>;<label>', found '" + line + "'");
      c.source = frames_dir / c.id;
      const bool labelled_split = std::string(split) != "test";
      if (labelled_split) {
        c.label = semi == std::string::npos ? "" : trim(line.substr(semi + 1));
        if (c.label.empty()) {
          seen.insert(c.id);
          list.unusable.push_back(
              {c.id, c.source,
               "id without label (line " + std::to_string(ln) + " of " + file.filename().string() + ")"});
          continue;
        }
      }
      std::error_code ec;
      add_clip(list, seen, std::move(c), fs::is_directory(frames_dir / trim(line.substr(0, semi)), ec));
    }
  }
  if (!any_split)
    throw Error("'" + root.string() +
                "' has no something-something-v1-train.csv, -validation.csv or -test.csv");
  assign_label_indices(list);
  return list;
}

}  // namespace episodic::layouts
