#include "stream/watch.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <optional>
#include <set>

#include "memory/memory_store.h"
#include "memory/recall.h"
#include "model/clip_tensor.h"
#include "util/error.h"
#include "util/progress.h"

namespace episodic {
namespace fs = std::filesystem;

std::vector<double> prediction_errors(EpisodeEncoder& encoder, const std::vector<Clip>& clips) {
  if (clips.empty()) return {};
  const int64_t fin = encoder.options().frames_in(), fout = encoder.options().frames_out();
  std::vector<torch::Tensor> in, future;
  for (const Clip& c : clips) {
    EPISODIC_CHECK(c.frames >= fin + fout, "probe of " << c.frames << " frames, needs " << fin + fout);
    torch::Tensor t = clip_to_tensor(c);
    in.push_back(t.slice(0, 0, fin));
    future.push_back(t.slice(0, fin, fin + fout));
  }
  torch::NoGradGuard no_grad;
  CompositeModel& m = encoder.model();
  const torch::Tensor x = torch::stack(in);
  torch::Tensor pred = m->decode_prediction(m->encode(x), m->context_frame(x));
  torch::Tensor mse =
      (pred.to(torch::kCPU, torch::kFloat32) - torch::stack(future)).pow(2).flatten(1).mean(1);
  std::vector<double> out;
  for (int64_t i = 0; i < mse.size(0); ++i) out.push_back(mse[i].item<double>());
  return out;
}

namespace {

std::string fmt_s(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.2f", v);
  return b;
}

// The stream's recent frames, by time.
class History {
 public:
  void add(StreamFrame f) { frames_.push_back(std::move(f)); }
  void drop_before(double t) {
    while (!frames_.empty() && frames_.front().t < t - 1e-6) frames_.pop_front();
  }
  size_t size() const { return frames_.size(); }
  // The training rule on [a, b): n frames equally spaced among those with
  // a <= t < b (read_clip's segment rule). nullopt when fewer than n.
  std::optional<Clip> sample(double a, double b, int n, int w, int h, int64_t* first, int64_t* last) const {
    std::vector<const StreamFrame*> in;
    for (const StreamFrame& f : frames_)
      if (f.t >= a - 1e-6 && f.t < b - 1e-6) in.push_back(&f);
    if (static_cast<int>(in.size()) < n) return std::nullopt;
    Clip c;
    c.frames = n;
    c.height = h;
    c.width = w;
    c.rgb.resize(c.frame_bytes() * n);
    const std::vector<int> idx = sample_frame_indices(static_cast<int>(in.size()), n);
    for (int i = 0; i < n; ++i) {
      std::copy(in[idx[i]]->rgb.begin(), in[idx[i]]->rgb.end(), c.frame(i));
      c.source_frame_index.push_back(static_cast<int>(in[idx[i]]->index));
    }
    if (first) *first = in.front()->index;
    if (last) *last = in.back()->index;
    return c;
  }

 private:
  std::deque<StreamFrame> frames_;
};

struct Job {
  Segment seg;
  Clip clip;
  int64_t first = 0, last = 0;
};

}  // namespace

WatchStats watch(const std::string& source, EpisodeEncoder& encoder, const fs::path& memory,
                 const WatchOptions& opt) {
  if (opt.cut != "window" && opt.cut != "surprise")
    throw Error("--cut must be window or surprise, got '" + opt.cut + "'");
  if (!(opt.window_s > 0)) throw Error("--window must be > 0 s");
  if (opt.batch < 1) throw Error("--batch must be >= 1");
  if (opt.cut == "surprise" && !(opt.probe_step_s > 0)) throw Error("--probe-step must be > 0 s");
  const bool surprise = opt.cut == "surprise";
  const double stride = opt.stride_s > 0 ? opt.stride_s : opt.window_s / 2;
  const int fin = static_cast<int>(encoder.options().frames_in());
  const int nframes = static_cast<int>(encoder.options().frames_in() + encoder.options().frames_out());
  const int size = static_cast<int>(encoder.options().image_size());

  MemoryStore::Options mo;  // a PostgreSQL restart: each batch waits for it, and says so
  mo.on_reconnect = [](const std::string& m) { std::fprintf(stderr, "episodic watch: %s\n", m.c_str()); };
  MemoryStore store = MemoryStore::create_or_open(memory, encoder.memory_header(), mo);
  std::optional<Memory> recall_memory;
  if (opt.recall) recall_memory.emplace(Memory::open(memory));

  StreamOptions so = opt.stream;
  so.width = so.height = size;
  so.center_crop = opt.center_crop;
  WatchStats st;

  // Resume a file or folder after its last stored episode.
  const SourceKind kind = FrameSource::classify(source);
  const bool maybe_file = (kind == SourceKind::kFile || kind == SourceKind::kFolder) && !so.force_live;
  int64_t own_before = 0;
  if (maybe_file) {
    std::error_code ec;
    const std::string name = fs::absolute(source, ec).lexically_normal().string();
    for (const Episode& e : store.list())
      if (e.source == name) {
        ++own_before;
        if (e.end_s) st.resumed_from_s = std::max(st.resumed_from_s, *e.end_s);
      }
    if (st.resumed_from_s > 0)
      so.skip_until_s = surprise ? st.resumed_from_s : std::max(0.0, st.resumed_from_s - opt.window_s);
  }
  FrameSource src(source, so);
  st.source = src.name();
  const double origin = surprise ? st.resumed_from_s : 0.0;
  WindowCutter windows(opt.window_s, stride, 0.0);
  SurpriseCutter cutter(opt.surprise, origin);
  const double half = opt.window_s / 2;
  int64_t next_probe = 0;  // probe k at origin + half + k·step
  auto probe_time = [&](int64_t k) { return origin + half + static_cast<double>(k) * opt.probe_step_s; };

  std::set<int64_t> own_ids;
  History history;
  std::vector<Job> jobs;
  std::vector<std::pair<double, Clip>> probes;
  auto wall0 = std::chrono::steady_clock::now();
  auto wall_last = wall0;
  double first_t = -1, last_t = 0, frame_step = 0;
  Progress bar("watch",
               src.live() ? 0 : static_cast<int64_t>(std::llround(src.stats().duration_s * src.stats().fps)),
               "frames", opt.progress ? 10.0 : 1e9);

  auto status = [&] {
    const StreamStats ss = src.stats();
    st.wall_s = std::chrono::duration<double>(wall_last - wall0).count();
    char b[160];
    std::snprintf(b, sizeof b, "t %.1f s, %lld episodes, %lld dropped, %.2fx real time", last_t,
                  static_cast<long long>(st.stored + st.skipped), static_cast<long long>(ss.dropped),
                  st.real_time_factor());
    return std::string(b);
  };

  auto run_jobs = [&] {
    if (jobs.empty()) return;
    std::vector<NewEpisode> batch;
    std::vector<WatchEpisode> events;
    std::vector<Clip> clips;
    const double off = src.epoch_start_s();
    const std::string stem = src.live() ? st.source : fs::path(st.source).filename().string();
    for (Job& j : jobs) {
      WatchEpisode ev;
      ev.source = st.source;
      ev.segment = j.seg;
      ev.start_s = off + j.seg.start_s;
      ev.end_s = off + j.seg.end_s;
      ev.start_frame = j.first;
      ev.end_frame = j.last + 1;
      if (store.contains(source_key(st.source, ev.start_s, ev.end_s))) {
        ++st.skipped;
        if (opt.on_episode) opt.on_episode(ev);
        continue;
      }
      NewEpisode e;
      e.source = st.source;
      e.start_s = ev.start_s;
      e.end_s = ev.end_s;
      e.start_frame = ev.start_frame;
      e.end_frame = ev.end_frame;
      e.clip_id = stem + "@" + fmt_s(ev.start_s) + "-" + fmt_s(ev.end_s);
      e.label = opt.label;
      e.robot = opt.robot;
      e.key_frames = make_key_frames(j.clip, opt.key_frames);
      batch.push_back(std::move(e));
      events.push_back(ev);
      clips.push_back(std::move(j.clip));
    }
    jobs.clear();
    if (batch.empty()) return;
    auto latents = encoder.encode(clips);
    for (size_t i = 0; i < batch.size(); ++i) batch[i].latent = latents[i];
    const auto ids = store.insert_batch(batch);
    for (size_t i = 0; i < ids.size(); ++i) {
      events[i].id = ids[i];
      if (ids[i] >= 0) {
        ++st.stored;
        own_ids.insert(ids[i]);
      } else {
        ++st.skipped;
      }
    }
    if (recall_memory) {
      RecallOptions ro = opt.recall_options;
      const int64_t excluded = src.live() ? static_cast<int64_t>(own_ids.size())
                                          : own_before + st.stored + st.skipped;
      ro.top = opt.recall_options.top + excluded;
      for (size_t i = 0; i < batch.size(); ++i) {
        std::vector<Match> m = recall_memory->recall(batch[i].latent, ro);
        std::vector<Match> kept;
        for (Match& x : m) {
          const bool own = src.live() ? own_ids.count(x.id) > 0 : x.source == st.source;
          if (own || static_cast<int64_t>(kept.size()) >= opt.recall_options.top) continue;
          x.rank = static_cast<int>(kept.size()) + 1;
          kept.push_back(std::move(x));
        }
        events[i].matches = std::move(kept);
      }
    }
    if (opt.on_episode)
      for (const auto& ev : events) opt.on_episode(ev);
  };

  auto add_job = [&](const Segment& s) {
    if (s.start_s < so.skip_until_s - 1e-6) return;  // before the resume point: stored already
    Job j;
    j.seg = s;
    auto c = history.sample(s.start_s, s.end_s, nframes, size, size, &j.first, &j.last);
    if (!c) {
      ++st.too_short;
      return;
    }
    j.clip = std::move(*c);
    jobs.push_back(std::move(j));
  };

  auto run_probes = [&](bool all) {
    if (probes.empty() || (!all && static_cast<int>(probes.size()) < opt.batch && !src.live())) return;
    std::vector<Clip> clips;
    for (auto& p : probes) clips.push_back(std::move(p.second));
    const auto err = prediction_errors(encoder, clips);
    for (size_t i = 0; i < probes.size(); ++i) {
      ++st.probes;
      if (opt.on_probe) opt.on_probe(probes[i].first, err[i]);
      for (const Segment& s : cutter.push(probes[i].first, err[i])) add_job(s);
    }
    probes.clear();
  };

  auto add_probes_until = [&](double t) {
    // Probes whose window [p − half, p + half) is complete by t.
    for (; probe_time(next_probe) + half <= t + 1e-9; ++next_probe) {
      const double p = probe_time(next_probe);
      auto c = history.sample(p - half, p + half, nframes, size, size, nullptr, nullptr);
      if (c) probes.emplace_back(p, std::move(*c));
    }
  };

  auto stop_requested = [&] { return opt.stop && opt.stop->load(); };
  StreamFrame f;
  int64_t since_status = 0;
  std::string stat_text;
  bool ended = false;
  while (true) {
    if (stop_requested()) {
      st.stopped = true;
      break;
    }
    const FrameSource::Next r = src.next(f, 0.1);
    if (r == FrameSource::Next::kTimeout) continue;
    if (r == FrameSource::Next::kEnd) {
      ended = !stop_requested();
      st.stopped = !ended;
      break;
    }
    ++st.frames;
    if (first_t < 0) {
      first_t = f.t;
      wall0 = std::chrono::steady_clock::now();
    }
    if (st.frames > 1) frame_step = f.t - last_t;
    last_t = f.t;
    const double t = f.t;
    history.add(std::move(f));
    if (surprise) {
      add_probes_until(t);
      run_probes(false);
      history.drop_before(std::min(cutter.last_cut(), probe_time(next_probe) - half));
    } else {
      for (const Segment& s : windows.advance(t)) add_job(s);
      history.drop_before(windows.next_start());
    }
    if (static_cast<int>(jobs.size()) >= opt.batch || (src.live() && !jobs.empty())) run_jobs();
    if (++since_status >= 25) {
      since_status = 0;
      stat_text = status();
    }
    wall_last = std::chrono::steady_clock::now();
    bar.advance(1, stat_text);
  }
  const auto t_flush = std::chrono::steady_clock::now();
  if (ended) {
    // The stream's end: one frame past the last one.
    const double fps = src.stats().fps;
    const double end_t = last_t + (frame_step > 0 ? frame_step : (fps > 0 ? 1.0 / fps : 0.0));
    if (surprise) {
      add_probes_until(end_t);
      run_probes(true);
      for (const Segment& s : cutter.finish(end_t)) add_job(s);
    } else {
      for (const Segment& s : windows.finish(end_t)) add_job(s);
    }
  } else if (surprise) {
    run_probes(true);  // cuts already decided by the probes in hand
  }
  run_jobs();
  // The time the last episodes take counts; a live source's wait for a
  // reconnection that never came does not.
  wall_last += std::chrono::steady_clock::now() - t_flush;
  const StreamStats ss = src.stats();
  st.dropped = ss.dropped;
  st.reconnects = ss.reconnects;
  st.error = src.error();
  st.stream_s = first_t >= 0 ? last_t - first_t + frame_step : 0;
  st.wall_s = std::chrono::duration<double>(wall_last - wall0).count();
  bar.finish(status());
  return st;
}

}  // namespace episodic
