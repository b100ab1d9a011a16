#include "memory/memory_copy.h"

#include <cstdio>
#include <cstring>
#include <set>

#include "util/error.h"
#include "util/progress.h"

namespace episodic {

std::string latent_checksum(const LatentTable& t) {
  uint64_t h = 1469598103934665603ull;
  auto mix = [&](const void* p, size_t n) {
    const auto* b = static_cast<const unsigned char*>(p);
    for (size_t i = 0; i < n; ++i) {
      h ^= b[i];
      h *= 1099511628211ull;
    }
  };
  for (int64_t i = 0; i < t.size(); ++i) {
    const int64_t id = t.ids[i];
    unsigned char le[8];
    for (int k = 0; k < 8; ++k)
      le[k] = static_cast<unsigned char>((static_cast<uint64_t>(id) >> (8 * k)) & 0xff);
    mix(le, 8);
    mix(t.data.data() + i * t.dim, static_cast<size_t>(t.dim) * sizeof(float));
  }
  char buf[20];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

CopyStats copy_memory(const std::string& source, const std::string& dest, const CopyOptions& opt) {
  if (opt.batch_size < 1) throw Error("--batch must be >= 1");
  if (parse_memory_locator(source).text == parse_memory_locator(dest).text)
    throw Error("memory copy: source and destination are the same memory '" + redact_locator(source) + "'");
  MemoryStore src = MemoryStore::open(source, MemoryStore::read_only());
  // A snapshot of the source: what is copied and checked.
  const LatentTable snap = src.latents();
  MemoryStore dst = MemoryStore::create_or_open(dest, src.header());
  const std::string s_name = src.path().string(), d_name = dst.path().string();

  std::set<int64_t> snap_ids(snap.ids.begin(), snap.ids.end());
  std::set<int64_t> have;
  for (const Episode& e : dst.list()) {
    const auto it = snap_ids.find(e.id);
    const auto se = it == snap_ids.end() ? std::nullopt : src.get(e.id, false);
    if (!se || se->source != e.source || se->start_s != e.start_s || se->end_s != e.end_s)
      throw Error("memory '" + d_name + "' is not a copy of '" + s_name + "': its episode " +
                  std::to_string(e.id) + " (" + e.source + ") is not the source's; copy into a new memory");
    have.insert(e.id);
  }

  CopyStats st;
  st.source_episodes = snap.size();
  st.skipped = static_cast<int64_t>(have.size());
  Progress bar("memory copy", snap.size(), "episodes", opt.progress ? 10.0 : 1e9);
  bar.advance(st.skipped);
  std::vector<NewEpisode> batch;
  auto flush = [&] {
    if (batch.empty()) return;
    for (int64_t id : dst.insert_batch(batch)) (id >= 0 ? st.copied : st.skipped) += 1;
    bar.advance(static_cast<int64_t>(batch.size()), std::to_string(st.copied) + " copied");
    batch.clear();
  };
  for (int64_t id : snap.ids) {
    if (have.count(id)) continue;
    std::optional<Episode> e = src.get(id, true);
    if (!e)
      throw Error("memory '" + s_name + "': episode " + std::to_string(id) +
                  " was removed during the copy; run the copy again");
    NewEpisode n;
    n.id = e->id;
    n.source = e->source;
    n.start_s = e->start_s;
    n.end_s = e->end_s;
    n.start_frame = e->start_frame;
    n.end_frame = e->end_frame;
    n.clip_id = e->clip_id;
    n.label = e->label;
    n.split = e->split;
    n.latent = std::move(e->latent);
    n.key_frames = std::move(e->key_frames);
    n.robot = e->robot;
    n.created_at = e->created_at;
    batch.push_back(std::move(n));
    if (static_cast<int>(batch.size()) >= opt.batch_size) flush();
  }
  flush();
  // Saved queries of the memory's model go along (a name already there is kept).
  for (const Alert& a : src.alerts())
    if (a.model_fingerprint == dst.header().model_fingerprint) dst.add_alert(a);

  const LatentTable out = dst.latents();
  st.dest_episodes = out.size();
  st.source_checksum = latent_checksum(snap);
  st.dest_checksum = latent_checksum(out);
  bar.finish(std::to_string(st.copied) + " copied, " + std::to_string(st.skipped) + " already there");
  if (st.dest_episodes != st.source_episodes || st.source_checksum != st.dest_checksum)
    throw Error("memory copy: '" + d_name + "' holds " + std::to_string(st.dest_episodes) +
                " episodes (latent checksum " + st.dest_checksum + "), '" + s_name + "' held " +
                std::to_string(st.source_episodes) + " (checksum " + st.source_checksum + ")");
  return st;
}

}  // namespace episodic
