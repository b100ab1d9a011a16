// ClipCacheSource lives apart from the loader so that code using only
// in-memory sources does not pull in the cache implementation.
#include "data/clip_cache.h"
#include "train/batch_loader.h"

namespace episodic {

size_t ClipCacheSource::size() const { return cache_.size(); }
int ClipCacheSource::frames() const { return cache_.options().frames; }
int ClipCacheSource::height() const { return cache_.options().height; }
int ClipCacheSource::width() const { return cache_.options().width; }
void ClipCacheSource::read_into(size_t i, uint8_t* dst) const { cache_.read_into(i, dst); }

}  // namespace episodic
