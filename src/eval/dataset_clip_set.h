// episodic/eval/dataset_clip_set.h — the labelled clips of a dataset split, from a cache or from videos.
//
// Usage:
//   episodic::SampleOptions s;  s.frames = 10; s.height = s.width = 64;
//   auto clips = episodic::eval::open_labelled_split("cache/synth-64", "validation", s, {});
//   clips.set->size(); clips.description;   // "cache 'cache/synth-64', split validation: 120 clips, 12 classes"
//
// `data` is either a clip cache folder (data/clip_cache.h; recognised by its
// index.json) — read at memory speed, frames as stored — or a dataset root in
// any layout load_dataset() knows, whose clips are decoded with `sample` on
// each read. Only labelled clips of the split count; split "" means every
// clip. Throws episodic::Error when the split has no labelled clip, naming
// the splits that exist.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "data/clip_list.h"
#include "eval/clip_set.h"
#include "video/clip.h"

namespace episodic::eval {

struct LabelledSplit {
  std::unique_ptr<ClipSet> set;
  std::string description;  ///< for logs and reports
  int64_t skipped_unlabelled = 0;
};

LabelledSplit open_labelled_split(const std::filesystem::path& data, const std::string& split,
                                  const SampleOptions& sample, const DatasetOptions& dataset);

}  // namespace episodic::eval
