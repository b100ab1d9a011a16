#include "memory/memorize.h"

#include <cstdio>
#include <future>
#include <set>

#include "memory/memory_store.h"
#include "memory/reencode.h"
#include "memory/searcher.h"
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

namespace {

// What encode_into did.
struct EncodeRun {
  int64_t stored = 0, skipped = 0;
  std::vector<std::pair<size_t, std::string>> failed;  ///< index into todo, reason
};

// Reads each of `todo` (a NewEpisode with its metadata and segment set, no
// latent or key frames) from its source, encodes it and stores it, in
// batches of `bs` (one transaction each). Decoding (and key frames) of batch
// b+1 runs on a thread while batch b is encoded and stored: the model and
// the decoder each keep a core busy. The memorize and reencode loop.
EncodeRun encode_into(const std::vector<NewEpisode>& todo, EpisodeEncoder& encoder, MemoryStore& store,
                      const SampleOptions& sample, const KeyFrameOptions& key_frames, size_t bs,
                      Progress& bar) {
  EncodeRun run;
  struct Decoded {
    std::vector<Clip> clips;
    std::vector<size_t> rows;
    std::vector<std::vector<KeyFrame>> key_frames;
    std::vector<std::pair<size_t, std::string>> failed;
  };
  auto decode = [&todo, &sample, &key_frames, bs](size_t b) {
    Decoded d;
    for (size_t i = b; i < std::min(todo.size(), b + bs); ++i) {
      SampleOptions s = sample;
      s.start_s = todo[i].start_s;
      s.end_s = todo[i].end_s;
      try {
        d.clips.push_back(read_clip(todo[i].source, s));
        d.rows.push_back(i);
        d.key_frames.push_back(make_key_frames(d.clips.back(), key_frames));
      } catch (const Error& e) {
        if (d.clips.size() > d.key_frames.size()) d.clips.pop_back(), d.rows.pop_back();
        d.failed.push_back({i, e.what()});
      }
    }
    return d;
  };
  std::future<Decoded> next;
  if (!todo.empty()) next = std::async(std::launch::async, decode, size_t{0});
  for (size_t b = 0; b < todo.size(); b += bs) {
    Decoded cur = next.get();
    if (b + bs < todo.size()) next = std::async(std::launch::async, decode, b + bs);
    run.failed.insert(run.failed.end(), cur.failed.begin(), cur.failed.end());
    if (!cur.clips.empty()) {
      auto latents = encoder.encode(cur.clips);
      std::vector<NewEpisode> batch;
      for (size_t i = 0; i < cur.clips.size(); ++i) {
        NewEpisode e = todo[cur.rows[i]];
        e.latent = std::move(latents[i]);
        e.key_frames = std::move(cur.key_frames[i]);
        batch.push_back(std::move(e));
      }
      for (int64_t id : store.insert_batch(batch)) {
        if (id >= 0) ++run.stored;
        else ++run.skipped;  // stored meanwhile by another process
      }
    }
    bar.advance(static_cast<int64_t>(std::min(todo.size(), b + bs) - b),
                std::to_string(run.stored) + " stored");
  }
  return run;
}

}  // namespace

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
  std::vector<const ClipInfo*> infos;
  std::vector<NewEpisode> todo;
  for (const ClipInfo& c : list.clips) {
    if (store.contains(source_key(c.source.string(), c.start_s, c.end_s))) {
      ++st.skipped;
      continue;
    }
    NewEpisode e;
    e.source = c.source.string();
    e.start_s = c.start_s;
    e.end_s = c.end_s;
    e.clip_id = c.id;
    e.label = c.label;
    e.split = c.split;
    e.robot = opt.robot;
    infos.push_back(&c);
    todo.push_back(std::move(e));
  }
  Progress bar("memorize", static_cast<int64_t>(todo.size()), "clips", opt.progress ? 10.0 : 1e9);
  const EncodeRun run = encode_into(todo, encoder, store, encoder.sample_options(opt.center_crop),
                                    opt.key_frames, static_cast<size_t>(opt.batch_size), bar);
  st.stored = run.stored;
  st.skipped += run.skipped;
  for (const auto& [i, why] : run.failed) st.failed.push_back({infos[i]->id, infos[i]->source, why});
  bar.finish(std::to_string(st.stored) + " stored, " + std::to_string(st.skipped) + " skipped, " +
             std::to_string(st.failed.size()) + " failed");
  return st;
}

ReencodeStats reencode(const std::string& memory, EpisodeEncoder& encoder, const ReencodeOptions& opt) {
  if (opt.batch_size < 1) throw Error("--batch must be >= 1");
  const MemoryLocator loc = parse_memory_locator(memory);
  MemoryStore old = MemoryStore::open(memory, MemoryStore::read_only());
  const MemoryHeader was = old.header();
  if (was.model_fingerprint == encoder.fingerprint())
    throw Error("memory '" + old.path().string() + "' is already encoded with model " +
                encoder.checkpoint().string() + " (fingerprint " + encoder.fingerprint() + ")");
  const bool in_place = opt.out.empty();
  if (in_place && !loc.is_file())
    throw Error("memory reencode: a PostgreSQL memory is re-encoded into another memory: give --out");
  if (!in_place && parse_memory_locator(opt.out).text == loc.text)
    throw Error("memory reencode: --out is the memory itself; leave --out out to replace it in place");
  ReencodeStats st;
  const std::string target = in_place ? memory + ".reencode-" + encoder.fingerprint() + ".db" : opt.out;
  MemoryStore::Options so;
  so.on_reconnect = [](const std::string& m) {
    std::fprintf(stderr, "episodic memory reencode: %s\n", m.c_str());
  };
  // Refuses a target of a third model, naming it.
  MemoryStore out = MemoryStore::create_or_open(target, encoder.memory_header(), so);
  const SampleOptions sample = encoder.sample_options();
  Progress bar("reencode", old.size(), "episodes", opt.progress ? 10.0 : 1e9);
  std::set<int64_t> seen;
  // Until the old memory holds nothing new (episodes committed during the run).
  for (;;) {
    std::vector<NewEpisode> todo;
    for (const Episode& e : old.list()) {
      if (!seen.insert(e.id).second) continue;
      ++st.episodes;
      if (out.get(e.id, false)) {  // an earlier run's
        ++st.skipped;
        bar.advance(1);
        continue;
      }
      NewEpisode n;
      n.id = e.id;
      n.source = e.source;
      n.start_s = e.start_s;
      n.end_s = e.end_s;
      n.start_frame = e.start_frame;
      n.end_frame = e.end_frame;
      n.clip_id = e.clip_id;
      n.label = e.label;
      n.split = e.split;
      n.robot = e.robot;
      n.created_at = e.created_at;
      todo.push_back(std::move(n));
    }
    if (todo.empty()) break;
    const EncodeRun run = encode_into(todo, encoder, out, sample, opt.key_frames,
                                      static_cast<size_t>(opt.batch_size), bar);
    st.encoded += run.stored;
    st.skipped += run.skipped;
    for (const auto& [i, why] : run.failed)
      st.missing.push_back({todo[i].id.value_or(0), todo[i].source, why});
  }
  bar.finish(std::to_string(st.encoded) + " encoded, " + std::to_string(st.skipped) + " already there, " +
             std::to_string(st.missing.size()) + " without a readable source");
  st.memory = in_place ? memory : opt.out;
  if (!in_place) return st;
  namespace fs = std::filesystem;
  // The old memory moves aside (or goes), then the new one takes its name:
  // renames in one folder. Each file's last connection closing folds its WAL
  // back into it; a WAL still there means another process has the memory
  // open, and the swap is refused (the new file stays, complete, for a
  // rerun once it is closed).
  { MemoryStore closed_old = std::move(old), closed_out = std::move(out); }
  { MemoryStore w = MemoryStore::open(memory); }
  { MemoryStore w = MemoryStore::open(target); }
  std::error_code ec;
  for (const std::string& f : {memory, target})
    if (fs::exists(f + "-wal", ec) && fs::file_size(f + "-wal", ec) > 0)
      throw Error("memory reencode: '" + f +
                  "' is open in another process (its write-ahead log is in use); stop "
                  "it and run the same command again to finish");
  const fs::path db(memory);
  if (!opt.drop_missing) {
    // A second name for the old file first, so that the memory's own name
    // never goes missing: the rename below replaces it in one step.
    const fs::path kept = memory + ".model-" + was.model_fingerprint + ".db";
    if (fs::exists(kept, ec))
      throw Error("memory reencode: '" + kept.string() +
                  "' already exists (an earlier re-encoding's old memory); move it away and run the same "
                  "command again to finish");
    fs::create_hard_link(db, kept, ec);
    if (ec)
      throw Error("memory reencode: cannot keep the old memory as '" + kept.string() + "': " + ec.message());
    st.kept_old = kept.string();
  }
  for (const char* side : {"-wal", "-shm"}) fs::remove(memory + side, ec);
  fs::remove_all(index_folder(db), ec);  // the old model's indexes
  fs::rename(target, db, ec);
  if (ec) throw Error("memory reencode: cannot move '" + target + "' onto '" + memory + "': " + ec.message());
  return st;
}

}  // namespace episodic
