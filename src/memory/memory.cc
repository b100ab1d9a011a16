#include "memory/memory.h"

#include <unistd.h>

#include <cstdlib>
#include <map>

#include "util/error.h"
#include "util/file_util.h"
#include "util/progress.h"

namespace episodic {

std::string PcaSpec::name() const {
  switch (kind) {
    case kNone: return "none";
    case kPlain: return "pca:" + std::to_string(components);
    case kClassMean: return "class-mean:" + std::to_string(components);
  }
  return "none";
}

PcaSpec parse_pca_spec(const std::string& text) {
  auto number = [&](const std::string& s) -> int64_t {
    size_t used = 0;
    long long v = 0;
    try {
      v = std::stoll(s, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used != s.size() || s.empty() || v < 1)
      throw Error("bad --pca value '" + text +
                  "': expected none, K or class-mean:K with K a positive integer");
    return v;
  };
  PcaSpec p;
  if (text == "none" || text.empty()) return p;
  if (text.rfind("class-mean:", 0) == 0) {
    p.kind = PcaSpec::kClassMean;
    p.components = number(text.substr(11));
  } else if (text.rfind("pca:", 0) == 0) {
    p.kind = PcaSpec::kPlain;
    p.components = number(text.substr(4));
  } else {
    p.kind = PcaSpec::kPlain;
    p.components = number(text);
  }
  return p;
}

std::filesystem::path index_folder(const std::filesystem::path& db) { return db.string() + ".index"; }

std::string resolve_index_kind(const std::string& kind, int64_t episodes, int64_t dim) {
  if (kind == "exact" || kind == "ivf" || kind == "hnsw") return kind;
  if (kind != "auto") throw Error("unknown index '" + kind + "', expected exact, ivf, hnsw or auto");
  const double bytes = static_cast<double>(episodes) * static_cast<double>(dim) * 4.0;
  return bytes >= kAutoHnswMinBytes ? "hnsw" : "exact";
}

std::filesystem::path index_cache_folder(const MemoryStore& store) {
  if (store.locator().is_file()) return index_folder(store.path());
  std::filesystem::path base;
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) base = x;
  else if (const char* h = std::getenv("HOME"); h && *h) base = std::filesystem::path(h) / ".cache";
  else return {};
  const std::string who = store.locator().display + "|" + store.header().created_at + "|" +
                          store.header().model_fingerprint;
  return base / "episodic" / "index" / hex64(fnv1a64(who.data(), who.size()));
}

struct Memory::Cache {
  std::string key;     ///< everything the index depends on, stamp included
  std::string family;  ///< the key without the stamp (what an update keeps)
  int64_t seq = -1;    ///< change_seq() the index reflects
  std::optional<Pca> pca;
  std::unique_ptr<LatentIndex> index;
};

Memory::Memory(std::unique_ptr<MemoryStore> store, bool writable)
    : store_(std::move(store)), writable_(writable), cache_(std::make_unique<Cache>()) {}
Memory::Memory(Memory&&) noexcept = default;
Memory& Memory::operator=(Memory&&) noexcept = default;
Memory::~Memory() = default;

Memory Memory::open(const std::filesystem::path& path) {
  if (!parse_memory_locator(path.string()).is_file())  // the server decides what may be written
    return Memory(std::make_unique<MemoryStore>(MemoryStore::open(path)), true);
  std::error_code ec;
  const auto dir = path.has_parent_path() ? path.parent_path() : std::filesystem::path(".");
  const bool writable = std::filesystem::exists(path, ec) && ::access(path.c_str(), W_OK) == 0 &&
                        ::access(dir.c_str(), W_OK) == 0;
  MemoryStore::Options opt;
  opt.read_only = !writable;
  return Memory(std::make_unique<MemoryStore>(MemoryStore::open(path, opt)), writable);
}

std::optional<Pca> Memory::transform(const PcaSpec& spec) {
  if (spec.kind == PcaSpec::kNone) return std::nullopt;
  const std::string name = "pca/" + spec.name();
  const std::string stamp = store_->content_stamp();
  const std::string file = store_->path().string();
  if (auto blob = store_->get_blob(name); blob && blob->stamp == stamp)
    return Pca::deserialize(blob->bytes, "memory '" + file + "', transform " + spec.name());

  LatentTable t = store_->latents();
  Matrix x(t.size(), t.dim);
  x.data = std::move(t.data);
  Pca pca;
  if (spec.kind == PcaSpec::kPlain) {
    if (t.size() < 2)
      throw Error("PCA needs at least 2 episodes; memory '" + file + "' holds " + std::to_string(t.size()));
    pca = Pca::fit(x, spec.components);
  } else {
    std::map<std::string, int> classes;
    std::vector<int> labels;
    for (const auto& l : t.labels) {
      if (l.empty()) {
        labels.push_back(-1);
        continue;
      }
      auto it = classes.emplace(l, static_cast<int>(classes.size())).first;
      labels.push_back(it->second);
    }
    if (classes.size() < 2)
      throw Error("class-mean PCA needs labelled episodes of at least 2 classes; memory '" + file + "' has " +
                  std::to_string(classes.size()) + " class(es) — memorise with labels or use --pca K");
    pca = Pca::fit_class_mean(x, labels, spec.components);
  }
  if (writable_) store_->put_blob(name, {stamp, pca.serialize()});
  return pca;
}

void Memory::prepare(const RecallOptions& opt) {
  const PcaSpec spec = parse_pca_spec(opt.pca);
  const std::string stamp = store_->content_stamp();
  const int64_t seq = store_->change_seq();
  const int64_t out_dim = spec.kind == PcaSpec::kNone ? header().latent_dim
                                                      : std::min(spec.components, header().latent_dim);
  const std::string kind = resolve_index_kind(opt.index, store_->size(), out_dim);
  const std::string family = spec.name() + "|" + to_string(opt.metric) + "|" + kind + "|" +
                             std::to_string(opt.nprobe) + "|" + opt.robot;
  const std::string key = stamp + "|" + family;
  if (cache_->index && cache_->key == key) return;
  if (kind == "hnsw" && prepare_hnsw_update(spec, opt, family, stamp, seq)) return;

  // Index files beside a SQLite file, for the whole memory only.
  const bool sidecars = store_->locator().is_file() && opt.robot.empty();
  auto cache = std::make_unique<Cache>();
  cache->key = key;
  cache->family = family;
  cache->seq = seq;
  cache->pca = transform(spec);
  const int64_t dim = cache->pca ? cache->pca->components() : header().latent_dim;

  std::string pca_tag = spec.name();
  for (char& c : pca_tag)
    if (c == ':') c = '_';
  const std::string prefix = "ivf-" + to_string(opt.metric) + "-" + pca_tag + "-";
  const std::filesystem::path sidecar = sidecars ? index_folder(store_->path()) / (prefix + stamp + ".faiss")
                                                 : std::filesystem::path();
  std::error_code ec;
  if (kind == "ivf" && sidecars && std::filesystem::exists(sidecar, ec)) {
    auto ivf = IvfIndex::load(sidecar, dim, opt.metric);
    if (opt.nprobe > 0) ivf->set_nprobe(opt.nprobe);
    cache->index = std::move(ivf);
  } else {
    LatentTable t = store_->latents();
    if (!opt.robot.empty()) {  // keep the robot's rows only
      LatentTable f;
      f.dim = t.dim;
      for (int64_t i = 0; i < t.size(); ++i) {
        if (t.robots[i] != opt.robot) continue;
        f.ids.push_back(t.ids[i]);
        f.labels.push_back(t.labels[i]);
        f.robots.push_back(t.robots[i]);
        f.data.insert(f.data.end(), t.data.begin() + i * t.dim, t.data.begin() + (i + 1) * t.dim);
      }
      t = std::move(f);
    }
    std::vector<float> x = std::move(t.data);
    if (cache->pca) {
      Matrix m(t.size(), t.dim);
      m.data = std::move(x);
      x = cache->pca->transform(m).data;
    }
    if (kind == "exact") {
      auto exact = std::make_unique<ExactIndex>(dim, opt.metric);
      exact->add(x.data(), t.ids.data(), t.size());
      cache->index = std::move(exact);
    } else if (kind == "hnsw") {
      auto hnsw = std::make_unique<HnswIndex>(dim, opt.metric);
      // Minutes for a large memory: shown (once; later changes are applied
      // to the saved graph).
      std::optional<Progress> bar;
      if (t.size() >= 20000) bar.emplace("hnsw index", t.size(), "episodes");
      for (int64_t r0 = 0; r0 < t.size(); r0 += 4096) {
        const int64_t m = std::min<int64_t>(4096, t.size() - r0);
        hnsw->add(x.data() + r0 * dim, t.ids.data() + r0, m);
        if (bar) bar->advance(m);
      }
      if (bar) bar->finish();
      cache->index = std::move(hnsw);
      cache_ = std::move(cache);
      if (opt.robot.empty()) save_hnsw(spec, opt);
      return;
    } else {
      IvfOptions io;
      io.nprobe = opt.nprobe;
      auto ivf = std::make_unique<IvfIndex>(dim, opt.metric, io);
      if (t.size() > 0) {
        ivf->add(x.data(), t.ids.data(), t.size());
        if (writable_ && sidecars) {
          // Replace older indexes of the same kind; a failure to save only
          // costs a rebuild next time.
          std::filesystem::create_directories(sidecar.parent_path(), ec);
          for (const auto& f : std::filesystem::directory_iterator(sidecar.parent_path(), ec))
            if (f.path().filename().string().rfind(prefix, 0) == 0) std::filesystem::remove(f.path(), ec);
          try {
            ivf->save(sidecar);
          } catch (const Error&) {
          }
        }
      }
      cache->index = std::move(ivf);
    }
  }
  cache_ = std::move(cache);
}

namespace {

// "hnsw-<metric>-<pca>-rev<seq>.hnsw": the saved graph of the memory at
// change_seq() = seq. Only graphs without PCA can be brought up to date
// from the change log (a refitted PCA moves every vector).
std::string hnsw_prefix(const PcaSpec& spec, Metric metric) {
  std::string pca_tag = spec.name();
  for (char& c : pca_tag)
    if (c == ':') c = '_';
  return "hnsw-" + to_string(metric) + "-" + pca_tag + "-rev";
}

// The newest saved graph of this family in `folder` and its seq.
std::optional<std::pair<std::filesystem::path, int64_t>> newest_hnsw(const std::filesystem::path& folder,
                                                                     const std::string& prefix) {
  std::optional<std::pair<std::filesystem::path, int64_t>> best;
  std::error_code ec;
  for (const auto& f : std::filesystem::directory_iterator(folder, ec)) {
    const std::string name = f.path().filename().string();
    if (name.rfind(prefix, 0) != 0 || f.path().extension() != ".hnsw") continue;
    const std::string digits = name.substr(prefix.size(), name.size() - prefix.size() - 5);
    if (digits.empty() || digits.find_first_not_of("0123456789") != std::string::npos) continue;
    const int64_t seq = std::stoll(digits);
    if (!best || seq > best->second) best = {{f.path(), seq}};
  }
  return best;
}

}  // namespace

bool Memory::prepare_hnsw_update(const PcaSpec& spec, const RecallOptions& opt, const std::string& family,
                                 const std::string& stamp, int64_t seq) {
  if (spec.kind != PcaSpec::kNone || !opt.robot.empty()) return false;
  const int64_t dim = header().latent_dim;
  std::unique_ptr<HnswIndex> index;
  int64_t from = -1;
  if (cache_->index && cache_->family == family && cache_->seq >= 0 && cache_->seq <= seq) {
    // The graph in memory, brought up to date below.
    index.reset(static_cast<HnswIndex*>(cache_->index.release()));
    from = cache_->seq;
    cache_ = std::make_unique<Cache>();
  } else {
    const std::filesystem::path folder = index_cache_folder(*store_);
    if (folder.empty()) return false;
    auto saved = newest_hnsw(folder, hnsw_prefix(spec, opt.metric));
    if (!saved || saved->second > seq) return false;
    try {
      index = HnswIndex::load(saved->first, dim, opt.metric);
    } catch (const Error&) {
      return false;  // damaged or foreign: rebuilt, never searched
    }
    // ef_search is how a query searches, not part of the graph: a graph
    // saved by an older version is searched as a new one is.
    index->set_ef_search(HnswOptions{}.ef_search);
    from = saved->second;
  }
  const bool changed = from != seq;
  if (changed) {
    MemoryChanges c = store_->changes_since(from);
    if (c.reset) return false;
    for (const MemoryChange& ch : c.changes) {
      if (ch.removed) {
        index->remove(&ch.id, 1);
      } else if (std::optional<Episode> e = store_->get(ch.id, false)) {
        index->add(e->latent.data(), &ch.id, 1);
      }
    }
  }
  // Too many dead slots, or a graph that no longer matches the memory
  // (another database at the same path): rebuilt from the episodes.
  if (index->deleted() > std::max<int64_t>(1000, index->size()) || index->size() != store_->size())
    return false;
  cache_->key = stamp + "|" + family;
  cache_->family = family;
  cache_->seq = seq;
  cache_->index = std::move(index);
  if (changed) save_hnsw(spec, opt);
  return true;
}

void Memory::save_hnsw(const PcaSpec& spec, const RecallOptions& opt) {
  if (!writable_ && store_->locator().is_file()) return;
  const std::filesystem::path folder = index_cache_folder(*store_);
  if (folder.empty()) return;
  // A failure to save only costs a rebuild next time.
  std::error_code ec;
  std::filesystem::create_directories(folder, ec);
  const std::string prefix = hnsw_prefix(spec, opt.metric);
  const auto file = folder / (prefix + std::to_string(cache_->seq) + ".hnsw");
  try {
    static_cast<const HnswIndex&>(*cache_->index).save(file);
  } catch (const Error&) {
    return;
  }
  for (const auto& f : std::filesystem::directory_iterator(folder, ec)) {
    const std::string name = f.path().filename().string();
    if (name.rfind(prefix, 0) == 0 && f.path() != file && f.path().string() != file.string() + ".json")
      std::filesystem::remove(f.path(), ec);
  }
}

std::vector<std::vector<Match>> Memory::recall_batch(const float* latents, int64_t n,
                                                     const RecallOptions& opt) {
  if (opt.top < 1) throw Error("--top must be >= 1, got " + std::to_string(opt.top));
  prepare(opt);
  const int64_t d = header().latent_dim;
  std::vector<float> q(latents, latents + n * d);
  if (cache_->pca) {
    Matrix m(n, d);
    m.data = std::move(q);
    q = cache_->pca->transform(m).data;
  }
  SearchResult r = cache_->index->search(q.data(), n, opt.top);
  std::vector<std::vector<Match>> out(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) {
    for (int64_t j = 0; j < r.k; ++j) {
      const int64_t id = r.id(i, j);
      if (id < 0) break;
      std::optional<Episode> e = store_->get(id, opt.key_frames);
      if (!e) continue;  // removed since the index was built
      Match m;
      m.rank = static_cast<int>(out[i].size()) + 1;
      m.id = id;
      m.score = r.score(i, j);
      m.label = e->label;
      m.clip_id = e->clip_id;
      m.source = e->source;
      m.start_s = e->start_s;
      m.end_s = e->end_s;
      m.robot = e->robot;
      m.key_frames = std::move(e->key_frames);
      out[i].push_back(std::move(m));
    }
  }
  return out;
}

std::vector<Match> Memory::recall(const std::vector<float>& latent, const RecallOptions& opt) {
  if (static_cast<int64_t>(latent.size()) != header().latent_dim)
    throw Error("query latent has " + std::to_string(latent.size()) + " values; memory '" +
                store_->path().string() + "' holds " + std::to_string(header().latent_dim) + "-d latents");
  return recall_batch(latent.data(), 1, opt).front();
}

}  // namespace episodic
