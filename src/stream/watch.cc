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
#include "util/strings.h"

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

// One watch() run, its steps named: resume, the cut loop, the stream's end,
// commit (encode and store what was cut) and recall.
class Watcher {
 public:
  Watcher(const std::string& source, EpisodeEncoder& encoder, const fs::path& memory, const WatchOptions& opt)
      : opt_(opt),
        encoder_(encoder),
        surprise_(opt.cut == "surprise"),
        nframes_(static_cast<int>(encoder.options().frames_in() + encoder.options().frames_out())),
        size_(static_cast<int>(encoder.options().image_size())),
        half_(opt.window_s / 2),
        store_(open_store(memory, encoder)) {
    if (opt.recall) recall_memory_.emplace(Memory::open(memory));
    so_ = opt.stream;
    so_.width = so_.height = size_;
    so_.center_crop = opt.center_crop;
    resume(source);
    src_.emplace(source, so_);
    st_.source = src_->name();
    origin_ = surprise_ ? st_.resumed_from_s : 0.0;
    windows_.emplace(opt.window_s, opt.stride_s > 0 ? opt.stride_s : opt.window_s / 2, 0.0);
    cutter_.emplace(opt.surprise, origin_);
    bar_.emplace(
        "watch",
        src_->live() ? 0 : static_cast<int64_t>(std::llround(src_->stats().duration_s * src_->stats().fps)),
        "frames", opt.progress ? 10.0 : 1e9);
    wall0_ = wall_last_ = std::chrono::steady_clock::now();
  }

  WatchStats run() {
    const bool ended = cut_loop();
    const auto t_flush = std::chrono::steady_clock::now();
    cut_rest(ended);
    commit();
    // The time the last episodes take counts; a live source's wait for a
    // reconnection that never came does not.
    wall_last_ += std::chrono::steady_clock::now() - t_flush;
    const StreamStats ss = src_->stats();
    st_.dropped = ss.dropped;
    st_.reconnects = ss.reconnects;
    st_.error = src_->error();
    st_.stream_s = first_t_ >= 0 ? last_t_ - first_t_ + frame_step_ : 0;
    st_.wall_s = std::chrono::duration<double>(wall_last_ - wall0_).count();
    bar_->finish(status());
    return st_;
  }

 private:
  static MemoryStore open_store(const fs::path& memory, EpisodeEncoder& encoder) {
    MemoryStore::Options mo;  // a PostgreSQL restart: each batch waits for it, and says so
    mo.on_reconnect = [](const std::string& m) { std::fprintf(stderr, "episodic watch: %s\n", m.c_str()); };
    return MemoryStore::create_or_open(memory, encoder.memory_header(), mo);
  }

  // Resume: a file or folder restarts after its last stored episode.
  void resume(const std::string& source) {
    const SourceKind kind = FrameSource::classify(source);
    if ((kind != SourceKind::kFile && kind != SourceKind::kFolder) || so_.force_live) return;
    std::error_code ec;
    const std::string name = fs::absolute(source, ec).lexically_normal().string();
    for (const Episode& e : store_.list())
      if (e.source == name) {
        ++own_before_;
        if (e.end_s) st_.resumed_from_s = std::max(st_.resumed_from_s, *e.end_s);
      }
    if (st_.resumed_from_s > 0)
      so_.skip_until_s = surprise_ ? st_.resumed_from_s : std::max(0.0, st_.resumed_from_s - opt_.window_s);
  }

  bool stop_requested() const { return opt_.stop && opt_.stop->load(); }

  // The cut loop: frames until the stream ends (true) or a stop is asked
  // (false); episodes are committed in batches as they are cut.
  bool cut_loop() {
    StreamFrame f;
    int64_t since_status = 0;
    std::string stat_text;
    while (true) {
      if (stop_requested()) {
        st_.stopped = true;
        return false;
      }
      const FrameSource::Next r = src_->next(f, 0.1);
      if (r == FrameSource::Next::kTimeout) continue;
      if (r == FrameSource::Next::kEnd) {
        const bool ended = !stop_requested();
        st_.stopped = !ended;
        return ended;
      }
      ++st_.frames;
      if (first_t_ < 0) {
        first_t_ = f.t;
        wall0_ = std::chrono::steady_clock::now();
      }
      if (st_.frames > 1) frame_step_ = f.t - last_t_;
      last_t_ = f.t;
      const double t = f.t;
      history_.add(std::move(f));
      if (surprise_) {
        add_probes_until(t);
        run_probes(false);
        history_.drop_before(std::min(cutter_->last_cut(), probe_time(next_probe_) - half_));
      } else {
        for (const Segment& s : windows_->advance(t)) add_job(s);
        history_.drop_before(windows_->next_start());
      }
      if (static_cast<int>(jobs_.size()) >= opt_.batch || (src_->live() && !jobs_.empty())) commit();
      if (++since_status >= 25) {
        since_status = 0;
        stat_text = status();
      }
      wall_last_ = std::chrono::steady_clock::now();
      bar_->advance(1, stat_text);
    }
  }

  // The episodes the stream's end closes (one frame past the last one), or,
  // after a stop, those the probes in hand already decided.
  void cut_rest(bool ended) {
    if (ended) {
      const double fps = src_->stats().fps;
      const double end_t = last_t_ + (frame_step_ > 0 ? frame_step_ : (fps > 0 ? 1.0 / fps : 0.0));
      if (surprise_) {
        add_probes_until(end_t);
        run_probes(true);
        for (const Segment& s : cutter_->finish(end_t)) add_job(s);
      } else {
        for (const Segment& s : windows_->finish(end_t)) add_job(s);
      }
    } else if (surprise_) {
      run_probes(true);
    }
  }

  std::string status() {
    const StreamStats ss = src_->stats();
    st_.wall_s = std::chrono::duration<double>(wall_last_ - wall0_).count();
    char b[160];
    std::snprintf(b, sizeof b, "t %.1f s, %lld episodes, %lld dropped, %.2fx real time", last_t_,
                  static_cast<long long>(st_.stored + st_.skipped), static_cast<long long>(ss.dropped),
                  st_.real_time_factor());
    return std::string(b);
  }

  double probe_time(int64_t k) const { return origin_ + half_ + static_cast<double>(k) * opt_.probe_step_s; }

  void add_job(const Segment& s) {
    if (s.start_s < so_.skip_until_s - 1e-6) return;  // before the resume point: stored already
    Job j;
    j.seg = s;
    auto c = history_.sample(s.start_s, s.end_s, nframes_, size_, size_, &j.first, &j.last);
    if (!c) {
      ++st_.too_short;
      return;
    }
    j.clip = std::move(*c);
    jobs_.push_back(std::move(j));
  }

  void run_probes(bool all) {
    if (probes_.empty() || (!all && static_cast<int>(probes_.size()) < opt_.batch && !src_->live())) return;
    std::vector<Clip> clips;
    for (auto& p : probes_) clips.push_back(std::move(p.second));
    const auto err = prediction_errors(encoder_, clips);
    for (size_t i = 0; i < probes_.size(); ++i) {
      ++st_.probes;
      if (opt_.on_probe) opt_.on_probe(probes_[i].first, err[i]);
      for (const Segment& s : cutter_->push(probes_[i].first, err[i])) add_job(s);
    }
    probes_.clear();
  }

  // Probes whose window [p − half, p + half) is complete by t.
  void add_probes_until(double t) {
    for (; probe_time(next_probe_) + half_ <= t + 1e-9; ++next_probe_) {
      const double p = probe_time(next_probe_);
      auto c = history_.sample(p - half_, p + half_, nframes_, size_, size_, nullptr, nullptr);
      if (c) probes_.emplace_back(p, std::move(*c));
    }
  }

  // Commit: the cut episodes not stored yet, encoded and stored in one
  // batch; then recalled and announced (stored or not).
  void commit() {
    if (jobs_.empty()) return;
    std::vector<NewEpisode> batch;
    std::vector<WatchEpisode> events;
    std::vector<Clip> clips;
    const double off = src_->epoch_start_s();
    const std::string stem = src_->live() ? st_.source : fs::path(st_.source).filename().string();
    for (Job& j : jobs_) {
      WatchEpisode ev;
      ev.source = st_.source;
      ev.segment = j.seg;
      ev.start_s = off + j.seg.start_s;
      ev.end_s = off + j.seg.end_s;
      ev.start_frame = j.first;
      ev.end_frame = j.last + 1;
      if (store_.contains(source_key(st_.source, ev.start_s, ev.end_s))) {
        ++st_.skipped;
        if (opt_.on_episode) opt_.on_episode(ev);
        continue;
      }
      NewEpisode e;
      e.source = st_.source;
      e.start_s = ev.start_s;
      e.end_s = ev.end_s;
      e.start_frame = ev.start_frame;
      e.end_frame = ev.end_frame;
      e.clip_id = stem + "@" + fixed(ev.start_s, 2) + "-" + fixed(ev.end_s, 2);
      e.label = opt_.label;
      e.robot = opt_.robot;
      e.key_frames = make_key_frames(j.clip, opt_.key_frames);
      batch.push_back(std::move(e));
      events.push_back(ev);
      clips.push_back(std::move(j.clip));
    }
    jobs_.clear();
    if (batch.empty()) return;
    auto latents = encoder_.encode(clips);
    for (size_t i = 0; i < batch.size(); ++i) batch[i].latent = latents[i];
    const auto ids = store_.insert_batch(batch);
    for (size_t i = 0; i < ids.size(); ++i) {
      events[i].id = ids[i];
      if (ids[i] >= 0) {
        ++st_.stored;
        own_ids_.insert(ids[i]);
      } else {
        ++st_.skipped;
      }
    }
    if (recall_memory_) {
      reload_alerts();
      for (size_t i = 0; i < batch.size(); ++i) {
        events[i].matches = recall(batch[i].latent);
        if (ids[i] >= 0)
          events[i].alerts = alerts_.check(batch[i].latent.data(), batch[i].label, batch[i].robot,
                                           batch[i].source);
      }
    }
    if (opt_.on_episode)
      for (const auto& ev : events) opt_.on_episode(ev);
  }

  // The saved alerts, reread when the memory's alerts_seq() moved (one meta
  // read per commit otherwise).
  void reload_alerts() {
    const int64_t seq = store_.alerts_seq();
    if (seq == alerts_seq_) return;
    alerts_ = AlertSet(store_.alerts(), store_.header());
    alerts_seq_ = seq;
  }

  // Recall: the top matches among other sources' episodes (a file), or those
  // stored before this run (a live source).
  std::vector<Match> recall(const std::vector<float>& latent) {
    RecallOptions ro = opt_.recall_options;
    const int64_t excluded = src_->live() ? static_cast<int64_t>(own_ids_.size())
                                          : own_before_ + st_.stored + st_.skipped;
    ro.top = opt_.recall_options.top + excluded;
    std::vector<Match> kept;
    for (Match& x : recall_memory_->recall(latent, ro)) {
      const bool own = src_->live() ? own_ids_.count(x.id) > 0 : x.source == st_.source;
      if (own || static_cast<int64_t>(kept.size()) >= opt_.recall_options.top) continue;
      x.rank = static_cast<int>(kept.size()) + 1;
      kept.push_back(std::move(x));
    }
    return kept;
  }

  const WatchOptions& opt_;
  EpisodeEncoder& encoder_;
  const bool surprise_;
  const int nframes_, size_;
  const double half_;
  MemoryStore store_;
  std::optional<Memory> recall_memory_;
  AlertSet alerts_;
  int64_t alerts_seq_ = -1;
  StreamOptions so_;
  WatchStats st_;
  int64_t own_before_ = 0;  // episodes of this file stored before the run
  std::optional<FrameSource> src_;
  double origin_ = 0;
  std::optional<WindowCutter> windows_;
  std::optional<SurpriseCutter> cutter_;
  std::optional<Progress> bar_;
  int64_t next_probe_ = 0;  // probe k at origin + half + k·step
  std::set<int64_t> own_ids_;
  History history_;
  std::vector<Job> jobs_;
  std::vector<std::pair<double, Clip>> probes_;
  std::chrono::steady_clock::time_point wall0_, wall_last_;
  double first_t_ = -1, last_t_ = 0, frame_step_ = 0;
};

}  // namespace

WatchStats watch(const std::string& source, EpisodeEncoder& encoder, const fs::path& memory,
                 const WatchOptions& opt) {
  if (opt.cut != "window" && opt.cut != "surprise")
    throw Error("--cut must be window or surprise, got '" + opt.cut + "'");
  if (!(opt.window_s > 0)) throw Error("--window must be > 0 s");
  if (opt.batch < 1) throw Error("--batch must be >= 1");
  if (opt.cut == "surprise" && !(opt.probe_step_s > 0)) throw Error("--probe-step must be > 0 s");
  return Watcher(source, encoder, memory, opt).run();
}

}  // namespace episodic
