// TrainingData::open lives apart from the split logic so that code training
// from an in-memory source does not pull in the dataset and cache readers.
#include "data/clip_cache.h"
#include "data/clip_list.h"
#include "train/training_data.h"
#include "util/error.h"

namespace episodic {
namespace fs = std::filesystem;

namespace {
struct CacheHolder {
  ClipCache cache;
  ClipCacheSource source;
  explicit CacheHolder(ClipCache c) : cache(std::move(c)), source(cache) {}
};
}  // namespace

TrainingData TrainingData::open(const TrainOptions& opt, int frames, int image_size) {
  fs::path cache_dir = opt.data.cache;
  if (!opt.data.dataset.empty()) {
    if (cache_dir.empty()) {
      fs::path parent = fs::absolute(opt.out).parent_path();
      std::string name = fs::absolute(opt.data.dataset).lexically_normal().filename().string();
      if (name.empty()) name = "dataset";
      cache_dir = parent / "cache" / (name + "-" + std::to_string(frames) + "x" + std::to_string(image_size));
    }
    DatasetOptions dopt;
    dopt.format = opt.data.dataset_format;
    ClipList list = load_dataset(opt.data.dataset, dopt);
    CacheOptions copt;
    copt.frames = frames;
    copt.height = copt.width = image_size;
    copt.center_crop = opt.data.center_crop;
    build_cache(list, cache_dir, copt);
  }
  auto holder = std::make_shared<CacheHolder>(ClipCache::open(cache_dir));
  const CacheOptions& co = holder->cache.options();
  if (co.frames != frames || co.height != image_size || co.width != image_size)
    throw Error("cache '" + cache_dir.string() + "' holds clips of " + std::to_string(co.frames) +
                " frames of " + std::to_string(co.width) + "x" + std::to_string(co.height) +
                "; the model needs " + std::to_string(frames) + " frames of " + std::to_string(image_size) +
                "x" + std::to_string(image_size) +
                " (build a cache with those settings, or pass --data to build it)");
  std::vector<std::string> ids, splits;
  std::vector<int> labels;
  for (const ClipInfo& c : holder->cache.infos()) {
    ids.push_back(c.id);
    splits.push_back(c.split);
    labels.push_back(c.label_index);
  }
  std::shared_ptr<const ClipSource> src(holder, &holder->source);
  TrainingData d = from_source(src, std::move(ids), std::move(splits), opt.data,
                               "cache " + fs::absolute(cache_dir).lexically_normal().string(),
                               std::move(labels));
  d.owner_ = holder;
  return d;
}

}  // namespace episodic
