// episodic/data/clip_list.h — the one clip list type for every dataset layout.
//
// Usage:
//   episodic::DatasetOptions opt;                 // format "auto"
//   episodic::ClipList list = episodic::load_dataset("/data/20bn-v2", opt);
//   for (const auto& c : list.clips) ... c.id, c.source, c.label, c.split
//   for (const auto& u : list.unusable) ... u.id, u.reason
//
// Layouts (docs/datasets.md): 20bn-v1, 20bn-v2, activitynet, folders (one
// folder per class), csv manifest, unlabelled folder, and a single video file
// or frame folder ("file"). An unusable clip is listed in `unusable` with its
// reason and never shifts the label of another clip: label indices come from
// the layout's class list (label file, taxonomy, sorted folder or label
// names), never from the clips that happen to be usable.
//
// Without probe_sources only the index files and the existence of each
// source are checked (fast, no decoding); with it every source is decoded
// once (in parallel, with a progress bar) and clips that fail to decode or
// are too short move to `unusable`.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace episodic {

struct ClipInfo {
  std::string id;                        ///< unique within the list
  std::filesystem::path source;          ///< video file or frame folder
  std::optional<double> start_s, end_s;  ///< segment, when the layout has one
  std::string label;                     ///< class name; empty when unlabelled
  int label_index = -1;                  ///< index into ClipList::classes, -1 when unlabelled
  std::string split;                     ///< "train", "validation", "test" or ""
};

struct UnusableClip {
  std::string id;
  std::filesystem::path source;
  std::string reason;  ///< e.g. "missing file", "id without label"
};

struct ClipList {
  std::string format;  ///< detected or forced layout name
  std::filesystem::path root;
  std::vector<std::string> classes;  ///< class names, index = label_index
  std::vector<ClipInfo> clips;       ///< usable clips, in the layout's order
  std::vector<UnusableClip> unusable;

  /// Clips of one split ("" = all).
  std::vector<ClipInfo> split(const std::string& name) const;
};

struct DatasetOptions {
  /// "auto", "20bn-v1", "20bn-v2", "activitynet", "folders", "csv",
  /// "unlabelled" or "file" (dataset_formats()).
  std::string format = "auto";
  /// ActivityNet: "leaf" class or parent "category" from the taxonomy.
  std::string activitynet_level = "leaf";
  /// When true, load_dataset also opens every source to check it decodes and
  /// has enough frames (slower; what `dataset inspect` does).
  bool probe_sources = false;
  /// Frames a clip must have to be usable (with probe_sources).
  int min_frames = 10;
  /// Decoding threads for probe_sources; 0 = number of cores.
  int threads = 0;
};

/// The accepted values of DatasetOptions::format, "auto" first.
const std::vector<std::string>& dataset_formats();

/// The layout of `root` by its index files and folder structure: a
/// something-something-v2-labels.json (in root or root/labels) → "20bn-v2";
/// -v1-labels.csv → "20bn-v1"; a .json with "database" (the path itself or
/// in root) → "activitynet"; a .csv whose first line starts with "path,label"
/// (or a .csv path) → "csv"; a folder of images or a video path → "file";
/// clips directly in root → "unlabelled"; sub-folders holding clips →
/// "folders". Throws Error when nothing matches.
std::string detect_dataset_format(const std::filesystem::path& root);

/// Decodes every clip of `list` once and moves the ones that fail (with the
/// reason read_clips gives) from clips to unusable. `min_frames` frames must
/// be present (in the segment, when there is one).
void probe_sources(ClipList& list, int min_frames, int threads = 0);

/// Detects (or uses the forced) layout under `root` and lists its clips.
/// Throws episodic::Error for an unreadable root or a malformed index file
/// (naming the file, and the line or record).
ClipList load_dataset(const std::filesystem::path& root, const DatasetOptions& opt);

}  // namespace episodic
