#include "eval/dataset_clip_set.h"

#include <map>
#include <set>

#include "data/clip_cache.h"
#include "util/error.h"

namespace episodic::eval {
namespace fs = std::filesystem;

namespace {

class CacheSet : public ClipSet {
 public:
  CacheSet(ClipCache cache, std::vector<size_t> idx) : cache_(std::move(cache)), idx_(std::move(idx)) {}
  size_t size() const override { return idx_.size(); }
  Clip read(size_t i) const override { return cache_.read(idx_.at(i)); }
  int label(size_t i) const override { return cache_.info(idx_.at(i)).label_index; }
  const std::string& id(size_t i) const override { return cache_.info(idx_.at(i)).id; }
  const std::vector<std::string>& classes() const override { return cache_.classes(); }

 private:
  ClipCache cache_;
  std::vector<size_t> idx_;
};

class VideoSet : public ClipSet {
 public:
  VideoSet(std::vector<ClipInfo> clips, std::vector<std::string> classes, SampleOptions s)
      : clips_(std::move(clips)), classes_(std::move(classes)), sample_(s) {}
  size_t size() const override { return clips_.size(); }
  Clip read(size_t i) const override {
    SampleOptions s = sample_;
    s.start_s = clips_.at(i).start_s;
    s.end_s = clips_.at(i).end_s;
    return read_clip(clips_[i].source, s);
  }
  int label(size_t i) const override { return clips_.at(i).label_index; }
  const std::string& id(size_t i) const override { return clips_.at(i).id; }
  const std::vector<std::string>& classes() const override { return classes_; }

 private:
  std::vector<ClipInfo> clips_;
  std::vector<std::string> classes_;
  SampleOptions sample_;
};

std::string split_list(const std::map<std::string, int64_t>& counts) {
  std::string s;
  for (const auto& [name, n] : counts)
    s += (s.empty() ? "" : ", ") + (name.empty() ? "(none)" : name) + " " + std::to_string(n);
  return s.empty() ? "no clips at all" : s;
}

}  // namespace

LabelledSplit open_labelled_split(const fs::path& data, const std::string& split, const SampleOptions& sample,
                                  const DatasetOptions& dataset) {
  LabelledSplit out;
  std::map<std::string, int64_t> splits;
  if (fs::is_directory(data) && fs::exists(data / "index.json")) {
    ClipCache cache = ClipCache::open(data);
    std::vector<size_t> idx;
    for (size_t i = 0; i < cache.size(); ++i) {
      const ClipInfo& c = cache.info(i);
      ++splits[c.split];
      if (!split.empty() && c.split != split) continue;
      if (c.label_index < 0) {
        ++out.skipped_unlabelled;
        continue;
      }
      idx.push_back(i);
    }
    if (idx.empty())
      throw Error("'" + data.string() + "': no labelled clip in split '" + split +
                  "' (splits: " + split_list(splits) + ")");
    const size_t n = idx.size(), classes = cache.classes().size();
    out.set = std::make_unique<CacheSet>(std::move(cache), std::move(idx));
    out.description = "cache '" + data.string() + "', split " + (split.empty() ? "all" : split) + ": " +
                      std::to_string(n) + " clips, " + std::to_string(classes) + " classes";
    return out;
  }
  ClipList list = load_dataset(data, dataset);
  std::vector<ClipInfo> clips;
  for (const ClipInfo& c : list.clips) {
    ++splits[c.split];
    if (!split.empty() && c.split != split) continue;
    if (c.label_index < 0) {
      ++out.skipped_unlabelled;
      continue;
    }
    clips.push_back(c);
  }
  if (clips.empty())
    throw Error("'" + data.string() + "': no labelled clip in split '" + split +
                "' (splits: " + split_list(splits) + ")");
  out.description = list.format + " dataset '" + data.string() + "', split " +
                    (split.empty() ? "all" : split) + ": " + std::to_string(clips.size()) + " clips, " +
                    std::to_string(list.classes.size()) + " classes";
  out.set = std::make_unique<VideoSet>(std::move(clips), list.classes, sample);
  return out;
}

}  // namespace episodic::eval
