// episodic/data/layouts.h — internal: one loader per dataset layout.
//
// Each loader fills a ClipList (format, root, classes, clips, unusable) from
// the index files of its layout; none of them opens a video (probing is done
// afterwards by load_dataset). They throw episodic::Error naming the file and
// the line or record for a malformed index file. Spec: docs/datasets.md.
#pragma once

#include <filesystem>
#include <string>
#include <unordered_map>
#include <vector>

#include "data/clip_list.h"

namespace episodic::layouts {

ClipList load_20bn_v1(const std::filesystem::path& root);
ClipList load_20bn_v2(const std::filesystem::path& root);
ClipList load_activitynet(const std::filesystem::path& root, const std::string& level);
ClipList load_folders(const std::filesystem::path& root);
ClipList load_csv(const std::filesystem::path& csv);
ClipList load_unlabelled(const std::filesystem::path& root);
ClipList load_single(const std::filesystem::path& source);

// ---- helpers shared by the loaders

/// The file `name` in `root` or in `root`/labels, if present.
std::filesystem::path find_index_file(const std::filesystem::path& root, const std::string& name);
/// Video files (by extension) directly in `dir`, keyed by stem; when a stem
/// has several containers, .webm then .mp4 then the first by name wins.
std::unordered_map<std::string, std::filesystem::path> videos_by_stem(const std::filesystem::path& dir,
                                                                      int max_depth = 0);
/// A folder that directly holds at least one image.
bool is_frame_folder(const std::filesystem::path& p);
/// Sets label_index of every clip from `classes` (label "" → -1) and moves
/// clips whose label is not among the classes to `unusable`.
void assign_label_indices(ClipList& list);

}  // namespace episodic::layouts
