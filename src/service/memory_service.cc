#include "service/memory_service.h"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <future>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <unordered_map>

#include <unistd.h>

#include "memory/alerts.h"
#include "memory/episode_encoder.h"
#include "memory/key_frames.h"
#include "memory/latent_index.h"
#include "memory/memory.h"
#include "memory/pca.h"
#include "memory/searcher.h"
#include "memory/recall.h"
#include "robot/act.h"
#include "robot/plan_output.h"
#include "util/error.h"
#include "util/file_util.h"
#include "video/video_writer.h"

namespace episodic::service {
namespace fs = std::filesystem;

namespace {

void check(const Cancelled& cancelled) {
  if (cancelled && cancelled()) throw ServiceError(499, "client_gone", "the client went away");
}

// The memory as one consistent read (memory/searcher.h) plus the searchers
// built from it on first use: published once, then immutable (the searcher
// cache is filled lazily under its own mutex).
struct Snapshot : MemorySnapshot {
  mutable std::mutex mu;
  mutable std::map<std::string, std::unique_ptr<const Searcher>> searchers;

  int64_t bytes() const {
    int64_t b = static_cast<int64_t>(table.data.size()) * 4;
    std::lock_guard<std::mutex> lk(mu);
    for (const auto& [k, s] : searchers) b += s->bytes();
    return b;
  }
};

// A recall's filter as the engine takes it.
RecallFilter filter_of(const std::vector<std::string>& label, const std::string& source_prefix,
                       const std::string& robot, const std::string& since, const std::string& until) {
  RecallFilter f;
  f.labels = label;
  f.source_prefix = source_prefix;
  f.robot = robot;
  f.since = since;
  f.until = until;
  return f;
}

class EncoderPool {
 public:
  EncoderPool(fs::path checkpoint, int cap, EpisodeEncoder first)
      : checkpoint_(std::move(checkpoint)), cap_(std::max(1, cap)) {
    free_.push_back(std::make_unique<EpisodeEncoder>(std::move(first)));
    created_ = 1;
  }
  struct Lease {
    EncoderPool* pool;
    std::unique_ptr<EpisodeEncoder> enc;
    ~Lease() {
      if (enc) pool->release(std::move(enc));
    }
    EpisodeEncoder* operator->() { return enc.get(); }
    EpisodeEncoder& operator*() { return *enc; }
  };
  Lease acquire(const Cancelled& cancelled) {
    std::unique_lock<std::mutex> lk(mu_);
    for (;;) {
      if (!free_.empty()) {
        auto e = std::move(free_.back());
        free_.pop_back();
        return {this, std::move(e)};
      }
      if (created_ < cap_) {
        ++created_;
        lk.unlock();
        try {
          return {this, std::make_unique<EpisodeEncoder>(EpisodeEncoder::load(checkpoint_))};
        } catch (...) {
          lk.lock();
          --created_;
          throw;
        }
      }
      cv_.wait_for(lk, std::chrono::milliseconds(100));
      lk.unlock();
      check(cancelled);
      lk.lock();
    }
  }
  const EpisodeEncoder& any() const { return *first_view_; }
  void set_view(const EpisodeEncoder* e) { first_view_ = e; }

 private:
  void release(std::unique_ptr<EpisodeEncoder> e) {
    std::lock_guard<std::mutex> lk(mu_);
    free_.push_back(std::move(e));
    cv_.notify_one();
  }
  fs::path checkpoint_;
  int cap_;
  int created_ = 0;
  std::mutex mu_;
  std::condition_variable cv_;
  std::vector<std::unique_ptr<EpisodeEncoder>> free_;
  const EpisodeEncoder* first_view_ = nullptr;
};

// The process's one connection to the memory, used under one mutex. One,
// because opening another MemoryStore in this process later would close a
// descriptor of the database file, which drops the process's POSIX locks on
// it: another process closing the memory could then take it for the last
// user and delete the WAL under this one's connections (they would stop
// seeing new commits). Reads on it are short (key frames, metadata, the
// change sequence); the snapshot serves recalls.
//
// While the database is unreachable (a PostgreSQL restart found by any call),
// a request that needs it gets MemoryUnavailable at once instead of waiting
// its own reconnect window; the poller alone probes for the way back.
class StoreGuard {
 public:
  struct Lease {
    std::unique_lock<std::mutex> lk;
    MemoryStore* s;
    MemoryStore* operator->() { return s; }
  };
  void set(std::unique_ptr<MemoryStore> s) { store_ = std::move(s); }
  Lease acquire() {
    std::unique_lock<std::mutex> lk(mu_);
    if (std::this_thread::get_id() != poller_)
      if (const auto s = store_->unreachable_for_s()) {
        char took[32];
        std::snprintf(took, sizeof took, "%.1f", *s);
        throw MemoryUnavailable("memory '" + store_->path().string() +
                                "' is unreachable (its database server has not answered for " + took +
                                " s); episodic serve reconnects by itself: try again shortly");
      }
    return {std::move(lk), store_.get()};
  }
  /// The poller's thread (set before any request comes).
  void set_poller(std::thread::id id) { poller_ = id; }

 private:
  std::mutex mu_;
  std::unique_ptr<MemoryStore> store_;
  std::thread::id poller_;
};

std::string meta_blob_name(int64_t id) { return "serve/episode/" + std::to_string(id); }

std::string encode_png(const cv::Mat& bgr) {
  std::vector<uchar> buf;
  if (!cv::imencode(".png", bgr, buf)) throw Error("cannot encode a PNG");
  return std::string(buf.begin(), buf.end());
}

cv::Mat clip_frame_bgr(const Clip& c, int t) {
  cv::Mat rgb(c.height, c.width, CV_8UC3, const_cast<uint8_t*>(c.frame(t)));
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  return bgr;
}

}  // namespace

struct MemoryService::Impl {
  ServiceOptions opt;
  MemoryHeader header;
  fs::path db;
  fs::path uploads;  // <db>.uploads: memorised uploads, content-addressed
  std::unique_ptr<EncoderPool> encoders;
  std::string checkpoint;
  std::string fingerprint;
  StoreGuard store;  // every database access, reads and the one writer
  bool read_only = false;
  std::mutex write_mu, refresh_mu;

  mutable std::mutex snap_mu;
  std::shared_ptr<const Snapshot> snap;

  // The saved alerts as of store alerts_seq() `alerts_seq` (-1: not read yet).
  mutable std::mutex alerts_mu;
  std::shared_ptr<const AlertSet> alert_set = std::make_shared<AlertSet>();
  std::vector<Alert> alert_list;
  int64_t alerts_seq = -1;

  mutable std::mutex ev_mu;
  mutable std::condition_variable ev_cv;
  std::deque<MemoryEvent> events;
  int64_t ev_seq = 0;

  std::atomic<bool> stop{false};
  std::thread poller;

  explicit Impl(const ServiceOptions& o) : opt(o), db(o.memory) {}

  std::shared_ptr<const Snapshot> current() const {
    std::lock_guard<std::mutex> lk(snap_mu);
    return snap;
  }

  std::shared_ptr<Snapshot> load_snapshot() {
    auto poll_store = store.acquire();
    std::shared_ptr<MemorySnapshot> m = MemorySnapshot::read(*poll_store.s);
    auto s = std::make_shared<Snapshot>();
    static_cast<MemorySnapshot&>(*s) = std::move(*m);
    return s;
  }

  // The old snapshot plus the logged changes after it, without reading the
  // whole memory again. nullptr when the log does not reach back (reload).
  std::shared_ptr<Snapshot> follow(const Snapshot& old, const MemoryChanges& c) {
    if (c.reset) return nullptr;
    std::set<int64_t> removed;
    std::vector<int64_t> added;
    for (const MemoryChange& ch : c.changes) {
      if (ch.removed) {
        removed.insert(ch.id);
      } else {
        removed.erase(ch.id);
        if (!old.row.count(ch.id)) added.push_back(ch.id);
      }
    }
    auto poll_store = store.acquire();
    auto s = std::make_shared<Snapshot>();
    s->seq = c.seq;
    s->stamp = poll_store->content_stamp();
    s->table.dim = old.table.dim;
    const size_t dim = static_cast<size_t>(old.table.dim);
    for (size_t i = 0; i < old.episodes.size(); ++i) {
      if (removed.count(old.episodes[i].id)) continue;
      s->episodes.push_back(old.episodes[i]);
      s->table.ids.push_back(old.table.ids[i]);
      s->table.labels.push_back(old.table.labels[i]);
      if (i < old.table.robots.size()) s->table.robots.push_back(old.table.robots[i]);
      s->table.data.insert(s->table.data.end(), old.table.data.begin() + static_cast<std::ptrdiff_t>(i * dim),
                           old.table.data.begin() + static_cast<std::ptrdiff_t>((i + 1) * dim));
    }
    std::sort(added.begin(), added.end());
    added.erase(std::unique(added.begin(), added.end()), added.end());
    for (int64_t id : added) {
      auto e = poll_store->get(id, false);
      if (!e || removed.count(id)) continue;  // removed again later in the log
      if (!s->episodes.empty() && id < s->episodes.back().id) return nullptr;  // out of order: reload
      s->table.ids.push_back(id);
      s->table.labels.push_back(e->label);
      s->table.robots.push_back(e->robot);
      s->table.data.insert(s->table.data.end(), e->latent.begin(), e->latent.end());
      e->latent.clear();
      e->latent.shrink_to_fit();
      s->episodes.push_back(std::move(*e));
    }
    s->index_rows();
    return s;
  }

  // Rereads the alerts when the store's alerts_seq() moved (one meta read
  // otherwise). Returns the set to check episodes against.
  std::shared_ptr<const AlertSet> reload_alerts() {
    int64_t seq;
    std::vector<Alert> list;
    {
      auto st = store.acquire();
      seq = st->alerts_seq();
      {
        std::lock_guard<std::mutex> lk(alerts_mu);
        if (seq == alerts_seq) return alert_set;
      }
      list = st->alerts();
    }
    auto set = std::make_shared<const AlertSet>(list, header);
    std::lock_guard<std::mutex> lk(alerts_mu);
    if (seq < alerts_seq) return alert_set;  // a concurrent reload read a newer state
    alert_set = set;
    alert_list = std::move(list);
    alerts_seq = seq;
    return set;
  }

  void refresh() {
    std::lock_guard<std::mutex> lk(refresh_mu);
    const std::shared_ptr<const AlertSet> alerts = reload_alerts();
    auto old = current();
    std::shared_ptr<Snapshot> s;
    if (old) {
      MemoryChanges c;
      {
        auto poll_store = store.acquire();
        c = poll_store->changes_since(old->seq);
        if (!c.reset && c.changes.empty() && c.seq == old->seq) return;
        if (c.reset && poll_store->content_stamp() == old->stamp) return;
      }
      s = follow(*old, c);
    }
    if (!s) s = load_snapshot();
    std::vector<int64_t> added, removed;
    if (old) {
      std::set_difference(s->table.ids.begin(), s->table.ids.end(), old->table.ids.begin(),
                          old->table.ids.end(), std::back_inserter(added));
      std::set_difference(old->table.ids.begin(), old->table.ids.end(), s->table.ids.begin(),
                          s->table.ids.end(), std::back_inserter(removed));
    }
    const int64_t n = s->table.size();
    // The new episodes against the saved alerts: one dot product each.
    std::vector<MemoryEvent> hits;
    for (int64_t id : added) {
      const size_t row = s->row.at(id);
      const Episode& e = s->episodes[row];
      for (const AlertHit& h :
           alerts->check(s->table.data.data() + row * s->table.dim, e.label, e.robot, e.source)) {
        MemoryEvent ev;
        ev.type = "alert";
        ev.ids = {id};
        ev.episodes = n;
        ev.alert = h.name;
        ev.score = h.score;
        ev.min_score = h.min_score;
        ev.episode = e;
        hits.push_back(std::move(ev));
      }
    }
    {
      std::lock_guard<std::mutex> l2(snap_mu);
      snap = std::move(s);
    }
    if (added.empty() && removed.empty()) return;
    std::lock_guard<std::mutex> l3(ev_mu);
    for (auto* v : {&added, &removed}) {
      if (v->empty()) continue;
      MemoryEvent e;
      e.seq = ++ev_seq;
      e.type = v == &added ? "memorised" : "removed";
      e.ids = *v;
      e.episodes = n;
      events.push_back(std::move(e));
    }
    for (MemoryEvent& e : hits) {
      e.seq = ++ev_seq;
      events.push_back(std::move(e));
    }
    while (events.size() > 1000) events.pop_front();
    ev_cv.notify_all();
  }

  Clip read_upload(const Upload& u, EpisodeEncoder& enc, std::optional<double> start_s = {},
                   std::optional<double> end_s = {}) {
    SampleOptions s = enc.sample_options();
    s.start_s = start_s;
    s.end_s = end_s;
    const std::string name = u.filename.empty() ? "(unnamed)" : u.filename;
    try {
      if (u.kind == Upload::kImage) {
        s.frames = static_cast<int>(enc.options().frames_in());
        return read_still(u.path, s);
      }
      return read_clip(u.path, s);
    } catch (const Error& e) {
      std::string m = e.what();
      for (size_t p; (p = m.find(u.path.string())) != std::string::npos;)
        m.replace(p, u.path.string().size(), name);
      throw ServiceError(422, "unreadable_upload",
                         "cannot read upload '" + name + "' (" + u.kind_name() + "): " + m);
    }
  }

  std::vector<float> check_latent(const std::vector<float>& v) const {
    if (static_cast<int64_t>(v.size()) != header.latent_dim)
      throw ServiceError(400, "bad_latent",
                         "the latent has " + std::to_string(v.size()) + " values; this memory's are " +
                             std::to_string(header.latent_dim));
    for (float x : v)
      if (!std::isfinite(x)) throw ServiceError(400, "bad_latent", "the latent holds a non-finite value");
    return v;
  }

  RecallResult search(const Snapshot& s, const std::vector<float>& latent, const RecallParams& p,
                      const Searcher& sr) {
    RecallResult res;
    res.stamp = s.stamp;
    res.searched = s.table.size();
    RecallFilter f = filter_of(p.label, p.source_prefix, p.robot, p.since, p.until);
    f.min_score = p.score_threshold;
    f.distinct_sources = p.group_by_source;
    const std::vector<std::vector<Hit>> hits = sr.search(latent.data(), 1, p.top, f, p.offset);
    for (const Hit& h : hits[0]) {
      RecallMatch m;
      m.rank = static_cast<int>(res.matches.size() + p.offset + 1);
      m.score = h.score;
      m.episode = *h.episode;
      res.matches.push_back(std::move(m));
    }
    return res;
  }

  // The searcher of `p`'s PCA, metric and index over snapshot `s`, built on
  // first use (a transform the CLI stored for this very content is reused,
  // else fitted here and never written: the service's one writer stores
  // episodes only). The pointer keeps the snapshot alive.
  std::shared_ptr<const Searcher> searcher_for(const std::shared_ptr<const Snapshot>& s,
                                               const RecallParams& p) {
    SearcherOptions so;
    try {
      so.pca = parse_pca_spec(p.pca);
      so.metric = metric_from_string(p.metric);
      so.index = resolve_index_kind(
          p.index.empty() ? opt.index : p.index, s->size(),
          so.pca.kind == PcaSpec::kNone ? s->table.dim : std::min(so.pca.components, s->table.dim));
    } catch (const Error& e) {
      throw ServiceError(400, "bad_parameter", e.what());
    }
    const std::string key = so.pca.name() + "|" + to_string(so.metric) + "|" + so.index;
    std::lock_guard<std::mutex> lk(s->mu);
    auto it = s->searchers.find(key);
    if (it == s->searchers.end()) {
      std::optional<Pca> pca;
      IndexFiles files;
      {
        auto st = store.acquire();
        if (so.pca.kind != PcaSpec::kNone)
          if (auto b = st->get_blob("pca/" + so.pca.name()); b && b->stamp == s->stamp)
            pca = Pca::deserialize(b->bytes, "memory transform " + so.pca.name());
        files = IndexFiles::of(*st.s, !read_only);
      }
      files.changes_since = [this](int64_t after) { return store.acquire()->changes_since(after); };
      if (so.pca.kind != PcaSpec::kNone && !pca) {
        try {
          pca = fit_pca(s->table, so.pca, "the memory");
        } catch (const Error& e) {
          throw ServiceError(400, "bad_parameter", e.what());
        }
      }
      // The searcher lives inside the snapshot: it holds it without owning it.
      std::shared_ptr<const MemorySnapshot> view(std::shared_ptr<const MemorySnapshot>(), s.get());
      it = s->searchers.emplace(key, open_searcher(std::move(view), so, std::move(pca), files)).first;
    }
    return std::shared_ptr<const Searcher>(s, it->second.get());
  }

  void fill_key_frames(std::vector<RecallMatch>& ms) {
    if (ms.empty()) return;
    auto st = store.acquire();
    for (auto& m : ms) {
      auto e = st->get(m.episode.id, true);
      m.key_frames = e ? static_cast<int>(e->key_frames.size()) : 0;
    }
  }

  std::vector<float> latent_of(int64_t id) {
    auto s = current();
    auto it = s->row.find(id);
    if (it == s->row.end())
      throw ServiceError(404, "unknown_episode", "no episode " + std::to_string(id) + " in this memory");
    const float* p = s->table.data.data() + it->second * s->table.dim;
    return std::vector<float>(p, p + s->table.dim);
  }

  // The episode's own clip, for a model whose decoders read its last observed
  // frame besides the latent (nothing for other models).
  std::optional<Clip> context_clip_of(int64_t id, EpisodeEncoder& enc) {
    if (!enc.reads_context()) return std::nullopt;
    auto s = current();
    auto it = s->row.find(id);
    if (it == s->row.end())
      throw ServiceError(404, "unknown_episode", "no episode " + std::to_string(id) + " in this memory");
    const Episode& e = s->episodes[it->second];
    SampleOptions so = enc.sample_options();
    so.start_s = e.start_s;
    so.end_s = e.end_s;
    try {
      return read_clip(e.source, so);
    } catch (const Error& err) {
      throw ServiceError(409, "source_gone",
                         "episode " + std::to_string(id) +
                             ": the model decodes from the latent and the episode's last observed frame, and "
                             "its source cannot be read: " +
                             err.what());
    }
  }

  EncodedFrames encode_frames(const Clip& c, const std::string& format) {
    EncodedFrames out;
    if (format == "png") {
      std::vector<cv::Mat> tiles;
      for (int t = 0; t < c.frames; ++t) tiles.push_back(clip_frame_bgr(c, t));
      cv::Mat strip;
      cv::hconcat(tiles, strip);
      out.content_type = "image/png";
      out.bytes = encode_png(strip);
    } else if (format == "webm") {
      TempDir dir(opt.temp_dir /
                  ("video-" + hex64(fnv1a64(&c, sizeof c) ^
                                    static_cast<uint64_t>(
                                        std::chrono::steady_clock::now().time_since_epoch().count()))));
      const fs::path f = dir.path() / "frames.webm";
      VideoWriteOptions vo;
      vo.fps = 4.0;
      write_video(f, c, vo);
      out.content_type = "video/webm";
      out.bytes = read_file(f);
    } else {
      throw ServiceError(400, "bad_parameter", "format '" + format + "': expected png or webm");
    }
    return out;
  }

  // Writes (memorise, remove, alerts) refuse a memory opened read-only.
  void require_writable() const {
    if (read_only)
      throw ServiceError(409, "read_only",
                         "the memory '" + redact_locator(db.string()) + "' is open read-only");
  }

  // Uploads are kept by content (their hash), written under a name of this
  // request's own and renamed into place, so two requests keeping the same
  // content at once both succeed and one copy stays.
  fs::path keep_upload(const Upload& u) {
    static std::atomic<uint64_t> uploads_kept{0};
    const std::string mine = std::to_string(++uploads_kept);
    fs::create_directories(uploads);
    if (u.kind == Upload::kFrames) {
      const fs::path dest = uploads / ("frames-" + u.hash);
      if (!fs::exists(dest)) {
        const fs::path tmp = uploads / (".tmp-frames-" + u.hash + "-" + mine);
        fs::remove_all(tmp);
        fs::create_directories(tmp);
        for (const auto& f : fs::directory_iterator(u.path))
          write_file_atomic(tmp / f.path().filename(), read_file(f.path()));
        std::error_code ec;
        fs::rename(tmp, dest, ec);
        if (ec) fs::remove_all(tmp);  // another request kept the same frames first
      }
      return dest;
    }
    const fs::path dest = uploads / (u.hash + "." + u.extension);
    if (!fs::exists(dest)) {
      const fs::path tmp = uploads / (".tmp-" + u.hash + "-" + mine + "." + u.extension);
      write_file_atomic(tmp, read_file(u.path));
      std::error_code ec;
      fs::rename(tmp, dest, ec);  // the same content: replacing another request's copy is harmless
      if (ec) {
        fs::remove(tmp, ec);
        if (!fs::exists(dest)) throw Error("cannot keep the upload as '" + dest.string() + "'");
      }
    }
    return dest;
  }
};

MemoryService::MemoryService(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

MemoryService::~MemoryService() {
  impl_->stop = true;
  if (impl_->poller.joinable()) impl_->poller.join();
}

std::unique_ptr<MemoryService> MemoryService::open(const ServiceOptions& options) {
  auto impl = std::make_unique<Impl>(options);
  Impl& d = *impl;
  if (d.opt.temp_dir.empty())
    d.opt.temp_dir = fs::temp_directory_path() / ("episodic-serve-" + std::to_string(::getpid()));
  fs::create_directories(d.opt.temp_dir);
  std::error_code ec;
  const MemoryLocator where = parse_memory_locator(d.db.string());
  if (where.is_file() && !fs::exists(d.db, ec))
    throw Error("memory '" + redact_locator(d.db.string()) +
                "' does not exist (episodic memorize creates it)");
  {
    std::unique_ptr<MemoryStore> st;
    MemoryStore::Options so;
    so.reconnect_timeout_ms = std::max(0, d.opt.reconnect_ms);
    so.on_reconnect = [](const std::string& m) {
      const bool lost = m.rfind("lost", 0) == 0;
      std::fprintf(stderr, "episodic serve: %s%s\n", m.c_str(),
                   lost ? "; until then requests that need the database answer 503" : "");
    };
    try {
      st = std::make_unique<MemoryStore>(MemoryStore::open(d.db, so));
    } catch (const Error&) {
      // Not writable (permissions, a read-only mount): serve reads only.
      so.read_only = true;
      st = std::make_unique<MemoryStore>(MemoryStore::open(d.db, so));
      d.read_only = true;
    }
    d.header = st->header();
    d.store.set(std::move(st));
  }
  d.uploads = !d.opt.uploads_dir.empty() ? d.opt.uploads_dir
              : where.is_file()          ? fs::path(d.db.string() + ".uploads")
                                         : fs::path("episodic-uploads");
  fs::path ckpt = d.opt.model;
  if (ckpt.empty()) {
    ckpt = d.header.model_checkpoint;
    if (ckpt.empty())
      throw Error("memory '" + redact_locator(d.db.string()) + "' records no checkpoint; pass --model");
    if (!fs::exists(ckpt, ec))
      throw Error("memory '" + redact_locator(d.db.string()) + "' was built with checkpoint " +
                  ckpt.string() + " (fingerprint " + d.header.model_fingerprint +
                  "), which no longer exists; pass --model with that model");
  }
  EpisodeEncoder first = EpisodeEncoder::load(ckpt);
  check_model_matches(*d.store.acquire().s, first);
  d.checkpoint = fs::absolute(ckpt).string();
  d.fingerprint = first.fingerprint();
  d.encoders = std::make_unique<EncoderPool>(ckpt, d.opt.encoders, std::move(first));
  d.refresh();
  auto svc = std::unique_ptr<MemoryService>(new MemoryService(std::move(impl)));
  Impl* p = svc->impl_.get();
  std::promise<void> started;
  p->poller = std::thread([p, &started] {
    p->store.set_poller(std::this_thread::get_id());
    started.set_value();
    const auto period = std::chrono::milliseconds(std::min(20, std::max(10, p->opt.poll_ms)));
    auto last = std::chrono::steady_clock::now();
    // While the database is unreachable the poller probes it with one quick
    // attempt at a time, backing off from 100 ms to 1 s; the store logs the
    // outage once and its end.
    auto pause = std::chrono::milliseconds(0);
    while (!p->stop) {
      std::this_thread::sleep_for(pause > period ? pause : period);
      try {
        bool changed;
        {
          auto lease = p->store.acquire();
          // Down: one quick attempt to reconnect, holding the connection briefly.
          if (lease->unreachable_for_s() && !lease->try_reconnect()) throw MemoryUnavailable("down");
          // The change sequence is one small read; a full check at least every poll_ms.
          changed = lease->change_seq() != p->current()->seq;
        }
        pause = std::chrono::milliseconds(0);
        if (!changed && std::chrono::steady_clock::now() - last < std::chrono::milliseconds(p->opt.poll_ms))
          continue;
        last = std::chrono::steady_clock::now();
        p->refresh();
      } catch (const MemoryUnavailable&) {
        pause = std::min(std::max(pause * 2, std::chrono::milliseconds(100)),
                         std::chrono::milliseconds(1000));
      } catch (const std::exception& e) {
        std::fprintf(stderr, "episodic serve: cannot reload the memory: %s\n", e.what());
      }
    }
  });
  started.get_future().wait();
  return svc;
}

const MemoryHeader& MemoryService::header() const { return impl_->header; }
int64_t MemoryService::episodes() const { return impl_->current()->table.size(); }
int64_t MemoryService::index_bytes() const { return impl_->current()->bytes(); }
std::string MemoryService::model_checkpoint() const { return impl_->checkpoint; }
void MemoryService::refresh() { impl_->refresh(); }

RecallResult MemoryService::recall_latent(const std::vector<float>& latent, const RecallParams& p,
                                          const Cancelled& cancelled) {
  auto r = recall_batch({latent}, p, cancelled);
  return std::move(r.at(0));
}

std::vector<float> MemoryService::encode_upload(const Upload& upload, const Cancelled& cancelled) {
  auto enc = impl_->encoders->acquire(cancelled);
  check(cancelled);
  Clip c = impl_->read_upload(upload, *enc);
  check(cancelled);
  return enc->encode(c);
}

RecallResult MemoryService::recall_upload(const Upload& upload, const RecallParams& p,
                                          const Cancelled& cancelled) {
  return recall_latent(encode_upload(upload, cancelled), p, cancelled);
}

std::vector<RecallResult> MemoryService::recall_batch(const std::vector<std::vector<float>>& latents,
                                                      const RecallParams& p, const Cancelled& cancelled) {
  if (p.top < 1 || p.top > 1000)
    throw ServiceError(400, "bad_parameter", "top " + std::to_string(p.top) + ": expected 1..1000");
  if (p.offset < 0) throw ServiceError(400, "bad_parameter", "offset must be >= 0");
  for (const auto& l : latents) impl_->check_latent(l);
  auto s = impl_->current();  // one snapshot for the whole batch
  auto sr = impl_->searcher_for(s, p);
  std::vector<RecallResult> out;
  for (const auto& l : latents) {
    check(cancelled);
    out.push_back(impl_->search(*s, l, p, *sr));
    impl_->fill_key_frames(out.back().matches);
  }
  return out;
}

EpisodePage MemoryService::list(const ListParams& p) const {
  if (p.offset < 0 || p.limit < 1 || p.limit > 1000)
    throw ServiceError(400, "bad_parameter", "expected offset >= 0 and limit 1..1000");
  auto s = impl_->current();
  const RecallFilter keep = filter_of(p.label, p.source_prefix, p.robot, p.since, p.until);
  EpisodePage page;
  std::vector<RecallMatch> out;
  for (const Episode& e : s->episodes) {
    if (!keep.passes(e)) continue;
    if (page.total >= p.offset && page.total < p.offset + p.limit) {
      RecallMatch m;
      m.rank = static_cast<int>(page.total + 1);
      m.episode = e;
      out.push_back(std::move(m));
    }
    ++page.total;
  }
  impl_->fill_key_frames(out);
  page.episodes = std::move(out);
  return page;
}

std::optional<Episode> MemoryService::get(int64_t id, bool with_latent, bool with_key_frames) const {
  auto s = impl_->current();
  if (!s->row.count(id)) return std::nullopt;
  auto st = impl_->store.acquire();
  auto e = st->get(id, with_key_frames);
  if (!e) {
    // Removed by another process since the snapshot: answer from the snapshot.
    e = s->episodes[s->row.at(id)];
  }
  if (with_latent) {
    const float* p = s->table.data.data() + s->row.at(id) * s->table.dim;
    e->latent.assign(p, p + s->table.dim);
  } else {
    e->latent.clear();
  }
  return e;
}

nlohmann::json MemoryService::metadata(int64_t id) const {
  auto st = impl_->store.acquire();
  auto b = st->get_blob(meta_blob_name(id));
  if (!b || b->bytes.empty()) return nullptr;
  auto j = nlohmann::json::parse(b->bytes, nullptr, false);
  return j.is_discarded() ? nlohmann::json(nullptr) : j;
}

std::optional<std::string> MemoryService::key_frame_png(int64_t id, int k) const {
  auto st = impl_->store.acquire();
  auto e = st->get(id, true);
  if (!e || k < 0 || k >= static_cast<int>(e->key_frames.size())) return std::nullopt;
  const KeyFrame& f = e->key_frames[static_cast<size_t>(k)];
  if (f.format == "png") return f.bytes;
  const Clip c = decode_key_frame(f, "episode " + std::to_string(id));
  return encode_png(clip_frame_bgr(c, 0));
}

std::vector<MemorizeItem> MemoryService::memorize(const std::vector<NewUpload>& uploads,
                                                  const Cancelled& cancelled) {
  Impl& d = *impl_;
  std::vector<NewEpisode> batch;
  std::vector<MemorizeItem> items(uploads.size());
  std::vector<std::string> meta(uploads.size());
  {
    auto enc = d.encoders->acquire(cancelled);
    std::vector<Clip> clips;
    for (size_t i = 0; i < uploads.size(); ++i) {
      check(cancelled);
      const NewUpload& u = uploads[i];
      if (u.upload.kind == Upload::kImage)
        throw ServiceError(422, "unreadable_upload",
                           "upload '" + u.upload.filename +
                               "' is a still image; an episode is a clip (video or frames archive)");
      clips.push_back(d.read_upload(u.upload, *enc, u.start_s, u.end_s));
    }
    check(cancelled);
    auto latents = enc->encode(clips);
    KeyFrameOptions kf;
    kf.count = d.opt.key_frames;
    for (size_t i = 0; i < uploads.size(); ++i) {
      const NewUpload& u = uploads[i];
      NewEpisode e;
      const fs::path kept = d.keep_upload(u.upload);
      e.source = u.source.empty() ? kept.string() : u.source;
      e.start_s = u.start_s;
      e.end_s = u.end_s;
      e.clip_id = !u.clip_id.empty()           ? u.clip_id
                  : !u.upload.filename.empty() ? u.upload.filename
                                               : u.upload.hash;
      e.label = u.label;
      e.latent = std::move(latents[i]);
      e.key_frames = make_key_frames(clips[i], kf);
      nlohmann::json m;
      if (!u.metadata.is_null()) m["metadata"] = u.metadata;
      m["upload"] = kept.string();
      if (!u.upload.filename.empty()) m["filename"] = u.upload.filename;
      meta[i] = m.dump();
      items[i].source = e.source;
      batch.push_back(std::move(e));
    }
  }
  check(cancelled);  // last point to stop: from here the batch is committed whole
  d.require_writable();
  {
    std::lock_guard<std::mutex> lk(d.write_mu);
    auto writer = d.store.acquire();
    std::vector<NewEpisode> fresh;
    std::vector<size_t> fresh_at;
    std::map<std::string, size_t> first_of_key;
    for (size_t i = 0; i < batch.size(); ++i) {
      const std::string key = source_key(batch[i].source, batch[i].start_s, batch[i].end_s);
      if (writer->contains(key) || first_of_key.count(key)) continue;
      first_of_key[key] = i;
      fresh_at.push_back(i);
      fresh.push_back(std::move(batch[i]));
    }
    const std::vector<int64_t> ids = fresh.empty() ? std::vector<int64_t>{} : writer->insert_batch(fresh);
    for (size_t j = 0; j < ids.size(); ++j) {
      if (ids[j] < 0) continue;  // another writer stored this segment first
      items[fresh_at[j]].id = ids[j];
      items[fresh_at[j]].stored = true;
      writer->put_blob(meta_blob_name(ids[j]), {"", meta[fresh_at[j]]});
    }
  }
  d.refresh();
  // Ids of the segments that were there already (or twice in this batch).
  auto s = d.current();
  for (size_t i = 0; i < items.size(); ++i) {
    if (items[i].stored) continue;
    const NewUpload& u = uploads[i];
    const std::string key = source_key(items[i].source, u.start_s, u.end_s);
    for (const Episode& e : s->episodes)
      if (source_key(e.source, e.start_s, e.end_s) == key) {
        items[i].id = e.id;
        break;
      }
  }
  return items;
}

bool MemoryService::remove(int64_t id) {
  Impl& d = *impl_;
  d.require_writable();
  bool ok;
  {
    std::lock_guard<std::mutex> lk(d.write_mu);
    auto writer = d.store.acquire();
    ok = writer->remove(id);
    if (ok && writer->get_blob(meta_blob_name(id))) writer->put_blob(meta_blob_name(id), {"", ""});
  }
  if (ok) d.refresh();
  return ok;
}

EncodedFrames MemoryService::reconstruct(int64_t id, const std::string& format, const Cancelled& cancelled) {
  const auto latent = impl_->latent_of(id);
  auto enc = impl_->encoders->acquire(cancelled);
  check(cancelled);
  const std::optional<Clip> input = impl_->context_clip_of(id, *enc);
  const Clip c = enc->reconstruct(latent, nullptr, input ? &*input : nullptr);
  check(cancelled);
  return impl_->encode_frames(c, format);
}

EncodedFrames MemoryService::predict(std::optional<int64_t> id, const Upload* upload,
                                     const std::string& format, const Cancelled& cancelled) {
  if (format != "png" && format != "webm")
    throw ServiceError(400, "bad_parameter", "format '" + format + "': expected png or webm");
  std::vector<float> latent;
  if (id) latent = impl_->latent_of(*id);
  auto enc = impl_->encoders->acquire(cancelled);
  std::optional<Clip> input;
  if (!id) {
    if (!upload) throw ServiceError(400, "bad_parameter", "give an episode id or upload a clip");
    input = impl_->read_upload(*upload, *enc);
    latent = enc->encode(*input);
  } else {
    input = impl_->context_clip_of(*id, *enc);
  }
  check(cancelled);
  const Clip c = enc->predict(latent, nullptr, input ? &*input : nullptr);
  check(cancelled);
  return impl_->encode_frames(c, format);
}

Alert MemoryService::add_alert(const NewAlert& a, const Cancelled& cancelled) {
  Impl& d = *impl_;
  if (const std::string why = alert_name_problem(a.name); !why.empty())
    throw ServiceError(400, "bad_parameter", "'name': " + why);
  if (!(a.min_score >= -1.0 && a.min_score <= 1.0))
    throw ServiceError(
        400, "bad_parameter",
        "'min_score' = " + std::to_string(a.min_score) + ": expected a cosine similarity in [-1, 1]");
  if (a.episode.has_value() == (a.upload != nullptr))
    throw ServiceError(400, "bad_parameter", "give the query as 'episode' (an id) or an upload, not both");
  d.require_writable();
  Alert al;
  al.name = a.name;
  al.min_score = a.min_score;
  al.label = a.label;
  al.robot = a.robot;
  al.source_prefix = a.source_prefix;
  al.model_fingerprint = d.fingerprint;
  if (a.episode) {
    al.latent = d.latent_of(*a.episode);
    al.query = "episode " + std::to_string(*a.episode);
  } else {
    al.latent = encode_upload(*a.upload, cancelled);
    al.query = a.upload->filename.empty() ? a.upload->kind_name() + " upload" : a.upload->filename;
  }
  check(cancelled);
  al.created_at = utc_now_iso();
  {
    std::lock_guard<std::mutex> lk(d.write_mu);
    if (!d.store.acquire()->add_alert(al))
      throw ServiceError(409, "alert_exists",
                         "an alert named '" + a.name + "' is saved already; remove it first");
  }
  d.reload_alerts();
  return al;
}

std::vector<Alert> MemoryService::alerts() const {
  std::lock_guard<std::mutex> lk(impl_->alerts_mu);
  return impl_->alert_list;
}

bool MemoryService::remove_alert(const std::string& name) {
  Impl& d = *impl_;
  d.require_writable();
  bool ok;
  {
    std::lock_guard<std::mutex> lk(d.write_mu);
    ok = d.store.acquire()->remove_alert(name);
  }
  if (ok) d.reload_alerts();
  return ok;
}

std::vector<MemoryEvent> MemoryService::wait_events(int64_t after, int timeout_ms, int64_t* last_seq) const {
  std::unique_lock<std::mutex> lk(impl_->ev_mu);
  impl_->ev_cv.wait_for(lk, std::chrono::milliseconds(timeout_ms), [&] { return impl_->ev_seq > after; });
  std::vector<MemoryEvent> out;
  for (const auto& e : impl_->events)
    if (e.seq > after) out.push_back(e);
  if (last_seq) *last_seq = impl_->ev_seq;
  return out;
}

nlohmann::json MemoryService::act(const Upload& scene_upload, const ActParams& p,
                                  const Cancelled& cancelled) {
  Impl& d = *impl_;
  if (scene_upload.kind != Upload::kImage)
    throw ServiceError(415, "unsupported_media", "the scene must be a still image (png, jpg, bmp)");
  const cv::Mat scene = cv::imread(scene_upload.path.string(), cv::IMREAD_COLOR);
  if (scene.empty())
    throw ServiceError(422, "unreadable_upload",
                       "scene '" + scene_upload.filename + "' is not a decodable image");
  // The episode: this service's recall (its snapshot, its loaded model).
  RecallParams rp;
  rp.top = 1;
  rp.pca = p.pca;
  const RecallResult rr = recall_upload(scene_upload, rp, cancelled);
  if (rr.matches.empty()) throw ServiceError(409, "empty_memory", "the memory holds no episode to recall");
  const RecallMatch& m = rr.matches[0];
  // An uploaded episode is read from the copy the service kept.
  std::string video = m.episode.source;
  const nlohmann::json meta = metadata(m.episode.id);
  if (meta.is_object() && meta.contains("upload")) video = meta["upload"].get<std::string>();
  std::error_code ec;
  if (!fs::exists(video, ec))
    throw ServiceError(409, "source_missing",
                       "recalled episode " + std::to_string(m.episode.id) + ": its source '" + video +
                           "' no longer exists; the trajectory is extracted from the source video");
  check(cancelled);
  robot::ActRequest req;
  robot::ActEpisode ep;
  ep.source = video;
  ep.start_s = m.episode.start_s;
  ep.end_s = m.episode.end_s;
  ep.id = m.episode.id;
  ep.label = m.episode.label;
  ep.clip_id = m.episode.clip_id;
  ep.robot = m.episode.robot;
  ep.split = m.episode.split;
  ep.created_at = m.episode.created_at;
  ep.score = m.score;
  req.recalled = ep;
  req.scene_path = scene_upload.path;
  req.scene = scene;
  if (p.object) req.object = cv::Point2d((*p.object)[0], (*p.object)[1]);
  if (p.object_box)
    req.object_box = cv::Rect2d((*p.object_box)[0], (*p.object_box)[1], (*p.object_box)[2],
                                (*p.object_box)[3]);
  robot::ActResult r;
  try {
    r = robot::act(req);
  } catch (const MemoryUnavailable&) {
    throw;
  } catch (const Error& e) {
    std::string msg = e.what();
    for (size_t at; (at = msg.find(scene_upload.path.string())) != std::string::npos;)
      msg.replace(at, scene_upload.path.string().size(),
                  scene_upload.filename.empty() ? "scene" : scene_upload.filename);
    throw ServiceError(422, "act_failed", msg);
  }
  nlohmann::json j = robot::act_json(r, req);
  j["episode"]["source"] = m.episode.source;
  j["scene"]["image"] = scene_upload.filename;
  j.erase("recall");
  j["recall"] = {{"pca", p.pca}, {"model_fingerprint", d.fingerprint}};
  j["trajectory_csv"] = robot::trajectory_csv(r.plan.adapted);
  const std::vector<uint8_t> png = robot::png_bytes(r.picture);
  j["picture_png"] = std::string(png.begin(), png.end());  // the HTTP layer makes it a data URL
  return j;
}

}  // namespace episodic::service
