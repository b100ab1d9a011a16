// episodic/data/preview.h — a contact sheet of a dataset, so a person can see it.
//
// Usage:
//   episodic::ClipList list = episodic::load_dataset("data/synth", {});
//   episodic::PreviewOptions opt;            // 2 clips per class, 6 frames each
//   episodic::write_preview(list, "synth-sheet.png", opt);
//
// One row per clip, grouped by class in class order (unlabelled clips last):
// the class index and name and the clip id on the left, then `frames` frames
// sampled equally spaced over the clip (or its segment), left to right in
// time, and a last column blending those frames (a time-lapse in which the
// path of whatever moves shows as a trail). Clips that fail to decode are skipped for the next clip of the class.
// The PNG is written under a temporary name and renamed.
#pragma once

#include <filesystem>

#include "data/clip_list.h"

namespace episodic {

struct PreviewOptions {
  /// Clips shown per class (the first ones of the list, training split first).
  int clips_per_class = 2;
  /// Frames shown per clip.
  int frames = 6;
  /// Height of one frame thumbnail in pixels (width follows the clip's aspect
  /// ratio, shown square).
  int thumb = 64;
  /// Decoding threads; 0 = number of cores.
  int threads = 0;
};

/// Writes the sheet; returns the number of clips shown. Throws Error when the
/// list has no clip that decodes, or the PNG cannot be written.
int write_preview(const ClipList& list, const std::filesystem::path& png, const PreviewOptions& opt);

}  // namespace episodic
