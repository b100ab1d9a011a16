#include "memory/memorize.h"

#include <cstdio>
#include <future>
#include <set>

#include "memory/memory_store.h"
#include "util/error.h"
#include "util/progress.h"

namespace episodic {

ClipList resolve_inputs(const std::vector<std::filesystem::path>& inputs, const MemorizeOptions& opt) {
  ClipList all;
  std::set<std::string> seen;
  for (const auto& in : inputs) {
    std::error_code ec;
    if (!std::filesystem::exists(in, ec)) throw Error("no such file or folder '" + in.string() + "'");
    const auto abs = std::filesystem::absolute(in, ec).lexically_normal();
    ClipList part;
    if (looks_like_clip(abs)) {
      ClipInfo c;
      c.id = abs.filename().string();
      c.source = abs;
      part.clips.push_back(c);
    } else {
      DatasetOptions d;
      d.format = opt.format;
      part = load_dataset(abs, d);
    }
    if (!opt.split.empty() && !looks_like_clip(abs)) {
      const size_t before = part.clips.size();
      part.clips = part.split(opt.split);
      if (before > 0 && part.clips.empty())
        throw Error("dataset '" + in.string() + "' has no clip in split '" + opt.split + "'");
    }
    for (ClipInfo& c : part.clips) {
      c.source = std::filesystem::absolute(c.source, ec).lexically_normal();
      if (c.label.empty()) c.label = opt.label;
      if (seen.insert(source_key(c.source.string(), c.start_s, c.end_s)).second)
        all.clips.push_back(std::move(c));
    }
    all.unusable.insert(all.unusable.end(), part.unusable.begin(), part.unusable.end());
  }
  return all;
}

MemorizeStats memorize(const std::vector<std::filesystem::path>& inputs, EpisodeEncoder& encoder,
                       const std::filesystem::path& memory, const MemorizeOptions& opt) {
  if (opt.batch_size < 1) throw Error("--batch must be >= 1");
  ClipList list = resolve_inputs(inputs, opt);
  // A PostgreSQL server that restarts under the run: each batch waits for it
  // (MemoryStore's bounded back-off) and says so on stderr.
  MemoryStore::Options so;
  so.on_reconnect = [](const std::string& m) { std::fprintf(stderr, "episodic memorize: %s\n", m.c_str()); };
  MemoryStore store = MemoryStore::create_or_open(memory, encoder.memory_header(), so);
  MemorizeStats st;
  st.failed = list.unusable;
  std::vector<const ClipInfo*> todo;
  for (const ClipInfo& c : list.clips) {
    if (store.contains(source_key(c.source.string(), c.start_s, c.end_s))) ++st.skipped;
    else todo.push_back(&c);
  }
  SampleOptions sample = encoder.sample_options(opt.center_crop);
  Progress bar("memorize", static_cast<int64_t>(todo.size()), "clips", opt.progress ? 10.0 : 1e9);
  const size_t bs = static_cast<size_t>(opt.batch_size);
  // Decoding (and key frames) of batch b+1 runs on a thread while batch b is
  // encoded and stored: the model and the decoder each keep a core busy.
  struct Decoded {
    std::vector<Clip> clips;
    std::vector<const ClipInfo*> infos;
    std::vector<std::vector<KeyFrame>> key_frames;
    std::vector<UnusableClip> failed;
  };
  auto decode = [&todo, &sample, &opt, bs](size_t b) {
    Decoded d;
    for (size_t i = b; i < std::min(todo.size(), b + bs); ++i) {
      SampleOptions s = sample;
      s.start_s = todo[i]->start_s;
      s.end_s = todo[i]->end_s;
      try {
        d.clips.push_back(read_clip(todo[i]->source, s));
        d.infos.push_back(todo[i]);
        d.key_frames.push_back(make_key_frames(d.clips.back(), opt.key_frames));
      } catch (const Error& e) {
        if (d.clips.size() > d.key_frames.size()) d.clips.pop_back(), d.infos.pop_back();
        d.failed.push_back({todo[i]->id, todo[i]->source, e.what()});
      }
    }
    return d;
  };
  std::future<Decoded> next;
  if (!todo.empty()) next = std::async(std::launch::async, decode, size_t{0});
  for (size_t b = 0; b < todo.size(); b += bs) {
    Decoded cur = next.get();
    if (b + bs < todo.size()) next = std::async(std::launch::async, decode, b + bs);
    st.failed.insert(st.failed.end(), cur.failed.begin(), cur.failed.end());
    std::vector<NewEpisode> batch;
    if (!cur.clips.empty()) {
      auto latents = encoder.encode(cur.clips);
      for (size_t i = 0; i < cur.clips.size(); ++i) {
        NewEpisode e;
        e.source = cur.infos[i]->source.string();
        e.start_s = cur.infos[i]->start_s;
        e.end_s = cur.infos[i]->end_s;
        e.clip_id = cur.infos[i]->id;
        e.label = cur.infos[i]->label;
        e.split = cur.infos[i]->split;
        e.robot = opt.robot;
        e.latent = std::move(latents[i]);
        e.key_frames = std::move(cur.key_frames[i]);
        batch.push_back(std::move(e));
      }
      for (int64_t id : store.insert_batch(batch)) {
        if (id >= 0) ++st.stored;
        else ++st.skipped;  // stored meanwhile by another process
      }
    }
    bar.advance(static_cast<int64_t>(std::min(todo.size(), b + bs) - b),
                std::to_string(st.stored) + " stored");
  }
  bar.finish(std::to_string(st.stored) + " stored, " + std::to_string(st.skipped) + " skipped, " +
             std::to_string(st.failed.size()) + " failed");
  return st;
}

}  // namespace episodic
