// episodic/data/clip_cache.h — decoded, sampled clips on disk, read at memory speed.
//
// Usage:
//   episodic::CacheOptions copt;  copt.frames = 10; copt.height = copt.width = 64;
//   episodic::build_cache(list, "cache/synth-64", copt);   // no-op when up to date
//   episodic::ClipCache cache = episodic::ClipCache::open("cache/synth-64");
//   episodic::Clip c = cache.read(i);  const episodic::ClipInfo& info = cache.info(i);
//
// A cache is a folder: index.json (settings, classes, one record per clip with
// its shard, slot and checksum, the unusable clips with their reasons) and
// shard-NNNNN.bin files (a 64-byte header — magic, version, frame count, size,
// channel order — then clips of frames*height*width*3 bytes each, [T,H,W,3]
// RGB). The format is specified in docs/cache-format.md. The whole folder is
// built under a temporary name and renamed, so a cache is either complete or
// absent. Shards are memory-mapped: read() is a memcpy.
// Concurrent builders (processes) of one folder: the first takes the folder's
// build lock (data/cache_lock.h) and builds; the others wait for it, saying
// whom they wait for, then take the complete cache as it is. open() of a
// folder whose build is under way waits for the build too.
// Thread-safety: a ClipCache may be read from several threads at once.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "data/clip_list.h"
#include "video/clip.h"

namespace episodic {

struct CacheOptions {
  int frames = 10;   ///< frames sampled per clip
  int height = 128;  ///< stored frame size
  int width = 128;
  bool center_crop = false;  ///< centre square crop before resizing
  int threads = 0;           ///< decode threads; 0 = number of cores
};

/// Decodes every usable clip of `list` once (in parallel, with a progress bar)
/// into the cache folder `out`, in list order. Clips that fail to decode are
/// recorded as unusable in the cache's index (by id, with the reason), as are
/// the list's own unusable clips. Re-running with the same list and options
/// is a no-op; other options or another list → Error naming both settings
/// (use a new folder); an existing non-cache folder that is not empty →
/// Error. While another process builds `out`, waits for it (a line on stderr
/// names its pid), then checks its cache like an existing one. Unfinished
/// builds of stopped builders (`<out>.tmp-<pid>`) are removed. Returns the
/// number of clips stored.
int64_t build_cache(const ClipList& list, const std::filesystem::path& out, const CacheOptions& opt);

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
  /// The i-th clip, [frames, height, width, 3] RGB (source_frame_index is
  /// not stored and reads as -1).
  Clip read(size_t i) const;
  /// Copies clip i into `dst` (frames*height*width*3 bytes), no allocation.
  void read_into(size_t i, uint8_t* dst) const;
  /// The clip with this id, if stored.
  std::optional<size_t> find(const std::string& id) const;
  /// Recomputes every clip's checksum; throws Error naming the shard and clip
  /// on a mismatch (open() checks sizes and headers only, to stay fast).
  void verify() const;
  const std::filesystem::path& dir() const;

  ClipCache(ClipCache&&) noexcept;
  ClipCache& operator=(ClipCache&&) noexcept;
  ~ClipCache();

 private:
  friend int64_t build_cache(const ClipList&, const std::filesystem::path&, const CacheOptions&);
  struct Impl;
  explicit ClipCache(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace episodic
