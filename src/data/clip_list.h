// episodic/data/clip_list.h — the one clip list type for every dataset layout.
//
// Usage:
//   episodic::DatasetOptions opt;                 // format "auto"
//   episodic::ClipList list = episodic::load_dataset("/data/20bn-v2", opt);
//   for (const auto& c : list.clips) ... c.id, c.source, c.label, c.split
//   for (const auto& u : list.unusable) ... u.id, u.reason
//
// Layouts (../shared/spec/datasets.md; docs/datasets.md): 20bn-v1, 20bn-v2,
// activitynet, folder-per-class, csv manifest, unlabelled folder, and a single
// video file / frame folder / image. An unusable clip is listed in `unusable`
// with its reason and never shifts the label of another clip.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace episodic {

struct ClipInfo {
  std::string id;                       ///< unique within the list
  std::filesystem::path source;         ///< video file or frame folder
  std::optional<double> start_s, end_s; ///< segment, when the layout has one
  std::string label;                    ///< class name; empty when unlabelled
  int label_index = -1;                 ///< index into ClipList::classes, -1 when unlabelled
  std::string split;                    ///< "train", "validation", "test" or ""
};

struct UnusableClip {
  std::string id;
  std::filesystem::path source;
  std::string reason;  ///< e.g. "missing file", "id without label"
};

struct ClipList {
  std::string format;                ///< detected or forced layout name
  std::filesystem::path root;
  std::vector<std::string> classes;  ///< class names, index = label_index
  std::vector<ClipInfo> clips;       ///< usable clips, in the layout's order
  std::vector<UnusableClip> unusable;

  /// Clips of one split ("" = all).
  std::vector<ClipInfo> split(const std::string& name) const;
};

struct DatasetOptions {
  /// "auto", "20bn-v1", "20bn-v2", "activitynet", "folders", "csv", "unlabelled".
  std::string format = "auto";
  /// ActivityNet: "leaf" class or parent "category" from the taxonomy.
  std::string activitynet_level = "leaf";
  /// When true, load_dataset also opens every source to check it decodes and
  /// has enough frames (slower; what `dataset inspect` does).
  bool probe_sources = false;
  /// Frames a clip must have to be usable (with probe_sources).
  int min_frames = 10;
};

/// Detects (or uses the forced) layout under `root` and lists its clips.
/// Throws episodic::Error for an unreadable root or a malformed index file
/// (naming the file, and the line or record).
ClipList load_dataset(const std::filesystem::path& root, const DatasetOptions& opt);

}  // namespace episodic
