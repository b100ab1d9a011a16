// episodic/data/clip_cache.h — decoded, sampled clips on disk, read at memory speed.
//
// Usage:
//   episodic::CacheOptions copt;  copt.frames = 10; copt.height = copt.width = 64;
//   episodic::build_cache(list, "cache/synth-64", copt);   // no-op when up to date
//   episodic::ClipCache cache = episodic::ClipCache::open("cache/synth-64");
//   episodic::Clip c = cache.read(i);  const episodic::ClipInfo& info = cache.info(i);
//
// The format (magic, version, header, index, uint8 frames) is specified in
// docs/formats.md. Files are written under temporary names and renamed.
// Thread-safety: a ClipCache may be read from several threads at once.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "data/clip_list.h"
#include "video/clip.h"

namespace episodic {

struct CacheOptions {
  int frames = 10;           ///< frames sampled per clip
  int height = 128;          ///< stored frame size
  int width = 128;
  bool center_crop = false;  ///< centre square crop before resizing
  int threads = 0;           ///< decode threads; 0 = number of cores
};

/// Decodes every usable clip of `list` once (in parallel, with a progress bar)
/// into the cache folder `out`. Clips that fail to decode are recorded as
/// unusable in the cache's index (by id, with the reason). Re-running with the
/// same list and options is a no-op; different options → Error (use a new
/// folder). Returns the number of clips stored.
int64_t build_cache(const ClipList& list, const std::filesystem::path& out,
                    const CacheOptions& opt);

class ClipCache {
 public:
  /// Opens a cache; throws Error naming the file for a missing, truncated or
  /// corrupt shard, a wrong magic or version.
  static ClipCache open(const std::filesystem::path& dir);

  size_t size() const;
  const ClipInfo& info(size_t i) const;
  const std::vector<ClipInfo>& infos() const;
  const std::vector<std::string>& classes() const;
  const std::vector<UnusableClip>& unusable() const;
  const CacheOptions& options() const;
  /// The i-th clip, [frames, height, width, 3] RGB.
  Clip read(size_t i) const;
  /// Copies clip i into `dst` (frames*height*width*3 bytes), no allocation.
  void read_into(size_t i, uint8_t* dst) const;

  ClipCache(ClipCache&&) noexcept;
  ClipCache& operator=(ClipCache&&) noexcept;
  ~ClipCache();

 private:
  struct Impl;
  explicit ClipCache(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace episodic
