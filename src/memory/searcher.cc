#include "memory/searcher.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <map>
#include <set>
#include <unordered_set>

#include "util/error.h"
#include "util/file_util.h"
#include "util/progress.h"

namespace episodic {
namespace fs = std::filesystem;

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

std::string resolve_index_kind(const std::string& kind, int64_t episodes, int64_t dim) {
  if (kind == "exact" || kind == "ivf" || kind == "hnsw") return kind;
  if (kind != "auto") throw Error("unknown index '" + kind + "', expected exact, ivf, hnsw or auto");
  const double bytes = static_cast<double>(episodes) * static_cast<double>(dim) * 4.0;
  return bytes >= kAutoHnswMinBytes ? "hnsw" : "exact";
}

std::optional<Pca> fit_pca(const LatentTable& t, const PcaSpec& spec, const std::string& what) {
  if (spec.kind == PcaSpec::kNone) return std::nullopt;
  Matrix x(t.size(), t.dim);
  x.data = t.data;
  if (spec.kind == PcaSpec::kPlain) {
    if (t.size() < 2)
      throw Error("PCA needs at least 2 episodes; " + what + " holds " + std::to_string(t.size()));
    return Pca::fit(x, spec.components);
  }
  std::map<std::string, int> classes;
  std::vector<int> labels;
  for (const auto& l : t.labels) {
    if (l.empty()) {
      labels.push_back(-1);
      continue;
    }
    labels.push_back(classes.emplace(l, static_cast<int>(classes.size())).first->second);
  }
  if (classes.size() < 2)
    throw Error("class-mean PCA needs labelled episodes of at least 2 classes; " + what + " has " +
                std::to_string(classes.size()) + " class(es) — memorise with labels or use --pca K");
  return Pca::fit_class_mean(x, labels, spec.components);
}

// ---- snapshot -----------------------------------------------------------------

const Episode* MemorySnapshot::find(int64_t id) const {
  auto it = row.find(id);
  return it == row.end() ? nullptr : &episodes[it->second];
}

void MemorySnapshot::index_rows() {
  row.clear();
  row.reserve(episodes.size());
  for (size_t i = 0; i < episodes.size(); ++i) row[episodes[i].id] = i;
}

std::shared_ptr<MemorySnapshot> MemorySnapshot::read(MemoryStore& store) {
  for (int attempt = 0;; ++attempt) {
    auto s = std::make_shared<MemorySnapshot>();
    // change_seq first: a batch committed during the reads is replayed by a
    // follower of the change log (additions are applied by id, idempotently).
    s->seq = store.change_seq();
    s->stamp = store.content_stamp();
    s->episodes = store.list();
    s->table = store.latents();
    bool same = store.content_stamp() == s->stamp && s->episodes.size() == s->table.ids.size();
    for (size_t i = 0; same && i < s->episodes.size(); ++i) same = s->episodes[i].id == s->table.ids[i];
    if (!same) {
      if (attempt > 20)
        throw Error("memory '" + redact_locator(store.path().string()) + "' keeps changing while it is read");
      continue;  // a writer committed between the reads: read again
    }
    for (auto& e : s->episodes) {
      e.latent.clear();
      e.latent.shrink_to_fit();
    }
    s->index_rows();
    return s;
  }
}

// ---- filter -------------------------------------------------------------------

bool RecallFilter::selects_episodes() const {
  return !labels.empty() || !robot.empty() || !source_prefix.empty() || !since.empty() || !until.empty();
}

bool RecallFilter::passes(const Episode& e) const {
  if (!robot.empty() && e.robot != robot) return false;
  if (!labels.empty() && std::find(labels.begin(), labels.end(), e.label) == labels.end()) return false;
  if (!source_prefix.empty() && e.source.rfind(source_prefix, 0) != 0) return false;
  if (!since.empty() && e.created_at < since) return false;
  if (!until.empty() && e.created_at.compare(0, until.size(), until) > 0) return false;
  return true;
}

bool is_iso_time_prefix(const std::string& text) {
  static const std::string form = "0000-00-00T00:00:00Z";
  if (text.size() < 4 || text.size() > form.size()) return false;
  for (size_t i = 0; i < text.size(); ++i) {
    const bool digit = form[i] == '0';
    if (digit ? !std::isdigit(static_cast<unsigned char>(text[i])) : text[i] != form[i]) return false;
  }
  // A prefix that stops on a separator ("2026-") is allowed; one that cuts
  // a field ("2026-1") compares wrongly ("2026-1" < "2026-12" but keeps
  // December): refused.
  const size_t n = text.size();
  return n == form.size() || form[n] != '0' || form[n - 1] != '0';
}

void RecallFilter::check_times(const std::string& since_what, const std::string& until_what) const {
  auto check = [](const std::string& v, const std::string& what) {
    if (!v.empty() && !is_iso_time_prefix(v))
      throw Error(what + " '" + v.substr(0, 64) +
                  "': expected an ISO 8601 UTC time or its prefix, e.g. 2026-12-16 or 2026-12-16T10:00:00Z");
  };
  check(since, since_what);
  check(until, until_what);
}

namespace {

// The filter as the index sees it: decided once per search for every
// snapshot row; ids outside the snapshot are never allowed. Episode ids are
// mostly dense (SQLite rowids, PostgreSQL serials), so allows() is one
// lookup in a flag per id of [min, max] when that range is at most 4x the
// rows, a hash lookup otherwise.
class RowFilter final : public IdFilter {
 public:
  RowFilter(const MemorySnapshot& s, const RecallFilter& f) : s_(s) {
    const auto& ids = s.table.ids;
    // Many labels: one hash lookup per episode instead of a scan of the list.
    RecallFilter rest = f;
    std::unordered_set<std::string> labels;
    if (f.labels.size() > 4) {
      labels.insert(f.labels.begin(), f.labels.end());
      rest.labels.clear();
    }
    std::vector<char> pass(s.episodes.size());
    for (size_t i = 0; i < s.episodes.size(); ++i) {
      pass[i] = (labels.empty() || labels.count(s.episodes[i].label)) && rest.passes(s.episodes[i]) ? 1 : 0;
      if (pass[i]) allowed_.push_back(s.episodes[i].id);
    }
    std::sort(allowed_.begin(), allowed_.end());
    if (!ids.empty()) {
      const auto [lo, hi] = std::minmax_element(ids.begin(), ids.end());
      if (*hi - *lo < 4 * static_cast<int64_t>(ids.size()) + 64) {
        lo_ = *lo;
        dense_.assign(static_cast<size_t>(*hi - *lo + 1), 0);
        for (int64_t id : allowed_) dense_[static_cast<size_t>(id - lo_)] = 1;
      } else {
        rows_ = std::move(pass);
      }
    }
  }
  bool allows(int64_t id) const override {
    if (!dense_.empty()) {
      const int64_t at = id - lo_;
      return at >= 0 && at < static_cast<int64_t>(dense_.size()) && dense_[static_cast<size_t>(at)];
    }
    auto it = s_.row.find(id);
    return it != s_.row.end() && rows_[it->second];
  }
  const std::vector<int64_t>* allowed_ids() const override { return &allowed_; }

 private:
  const MemorySnapshot& s_;
  std::vector<int64_t> allowed_;  ///< ascending
  int64_t lo_ = 0;
  std::vector<char> dense_;  ///< allowed flag of id lo_ + i (dense ids)
  std::vector<char> rows_;   ///< allowed flag of each snapshot row (sparse ids)
};

// The snapshot's latents after the transform: [n, dim].
std::vector<float> transformed(const MemorySnapshot& s, const std::optional<Pca>& pca) {
  if (!pca) return s.table.data;
  Matrix m(s.table.size(), s.table.dim);
  m.data = s.table.data;
  return pca->transform(m).data;
}

std::unique_ptr<LatentIndex> build_index(const std::string& kind, const MemorySnapshot& s,
                                         const std::optional<Pca>& pca, const SearcherOptions& o) {
  const int64_t dim = pca ? pca->components() : s.table.dim;
  const int64_t n = s.table.size();
  std::vector<float> x = transformed(s, pca);
  if (kind == "exact") {
    auto exact = std::make_unique<ExactIndex>(dim, o.metric);
    exact->reserve(n);
    exact->add(x.data(), s.table.ids.data(), n);
    return exact;
  }
  if (kind == "hnsw") {
    auto hnsw = std::make_unique<HnswIndex>(dim, o.metric);
    hnsw->reserve(n);  // added in batches below, for the bar
    // Minutes for a large memory: shown (once; later changes are applied to
    // the saved graph).
    std::optional<Progress> bar;
    if (n >= 20000) bar.emplace("hnsw index", n, "episodes");
    for (int64_t r0 = 0; r0 < n; r0 += 4096) {
      const int64_t m = std::min<int64_t>(4096, n - r0);
      hnsw->add(x.data() + r0 * dim, s.table.ids.data() + r0, m);
      if (bar) bar->advance(m);
    }
    if (bar) bar->finish();
    return hnsw;
  }
  IvfOptions io;
  io.nprobe = o.nprobe;
  auto ivf = std::make_unique<IvfIndex>(dim, o.metric, io);
  if (n > 0) ivf->add(x.data(), s.table.ids.data(), n);
  return ivf;
}

std::string pca_tag(const PcaSpec& spec) {
  std::string t = spec.name();
  for (char& c : t)
    if (c == ':') c = '_';
  return t;
}

// "hnsw-<metric>-<pca>-rev<seq>.hnsw": the saved graph of the memory at
// change_seq() = seq. Only graphs without PCA can be brought up to date
// from the change log (a refitted PCA moves every vector).
std::string hnsw_prefix(const PcaSpec& spec, Metric metric) {
  return "hnsw-" + to_string(metric) + "-" + pca_tag(spec) + "-rev";
}

// The newest saved graph of this family in `folder` and its seq.
std::optional<std::pair<fs::path, int64_t>> newest_hnsw(const fs::path& folder, const std::string& prefix) {
  std::optional<std::pair<fs::path, int64_t>> best;
  std::error_code ec;
  for (const auto& f : fs::directory_iterator(folder, ec)) {
    const std::string name = f.path().filename().string();
    if (name.rfind(prefix, 0) != 0 || f.path().extension() != ".hnsw") continue;
    const std::string digits = name.substr(prefix.size(), name.size() - prefix.size() - 5);
    if (digits.empty() || digits.find_first_not_of("0123456789") != std::string::npos) continue;
    const int64_t seq = std::stoll(digits);
    if (!best || seq > best->second) best = {{f.path(), seq}};
  }
  return best;
}

void save_hnsw(const HnswIndex& index, const PcaSpec& spec, Metric metric, int64_t seq,
               const IndexFiles& files) {
  if (!files.save || files.hnsw_folder.empty()) return;
  // A failure to save only costs a rebuild next time.
  std::error_code ec;
  fs::create_directories(files.hnsw_folder, ec);
  const std::string prefix = hnsw_prefix(spec, metric);
  const auto file = files.hnsw_folder / (prefix + std::to_string(seq) + ".hnsw");
  try {
    index.save(file);
  } catch (const Error&) {
    return;
  }
  for (const auto& f : fs::directory_iterator(files.hnsw_folder, ec)) {
    const std::string name = f.path().filename().string();
    if (name.rfind(prefix, 0) == 0 && f.path() != file && f.path().string() != file.string() + ".json")
      fs::remove(f.path(), ec);
  }
}

// A graph (no PCA) taken from `previous` or the newest saved one, brought to
// the snapshot by the change log; nullptr when it must be rebuilt.
std::unique_ptr<HnswIndex> updated_hnsw(const MemorySnapshot& s, const SearcherOptions& o,
                                        const IndexFiles& files, std::unique_ptr<Searcher>& previous,
                                        bool* changed) {
  if (o.pca.kind != PcaSpec::kNone || !files.changes_since) return nullptr;
  const int64_t dim = s.table.dim;
  std::unique_ptr<HnswIndex> index;
  int64_t from = -1;
  if (previous && previous->kind() == "hnsw" && previous->options().metric == o.metric &&
      previous->options().pca.kind == PcaSpec::kNone && previous->snapshot().seq <= s.seq) {
    from = previous->snapshot().seq;
    std::unique_ptr<LatentIndex> taken = std::move(*previous).take_index();
    previous.reset();
    index.reset(static_cast<HnswIndex*>(taken.release()));
  } else {
    if (files.hnsw_folder.empty()) return nullptr;
    auto saved = newest_hnsw(files.hnsw_folder, hnsw_prefix(o.pca, o.metric));
    if (!saved || saved->second > s.seq) return nullptr;
    try {
      index = HnswIndex::load(saved->first, dim, o.metric);
    } catch (const Error&) {
      return nullptr;  // damaged or foreign: rebuilt, never searched
    }
    // ef_search is how a query searches, not part of the graph: a graph
    // saved by an older version is searched as a new one is.
    index->set_ef_search(HnswOptions{}.ef_search);
    from = saved->second;
  }
  *changed = from != s.seq;
  if (*changed) {
    const MemoryChanges c = files.changes_since(from);
    if (c.reset) return nullptr;
    // The vectors come from the snapshot; an episode added after it was read
    // is left for the next snapshot (its id is not in this one).
    for (const MemoryChange& ch : c.changes) {
      if (ch.removed) {
        index->remove(&ch.id, 1);
      } else if (auto it = s.row.find(ch.id); it != s.row.end()) {
        index->add(s.table.data.data() + it->second * static_cast<size_t>(dim), &ch.id, 1);
      }
    }
  }
  // Too many dead slots, or a graph that no longer matches the snapshot
  // (another database at the same path, a commit between the reads):
  // rebuilt from the episodes.
  if (index->deleted() > std::max<int64_t>(1000, index->size()) || index->size() != s.size()) return nullptr;
  return index;
}

}  // namespace

// ---- searcher -----------------------------------------------------------------

Searcher::Searcher(std::shared_ptr<const MemorySnapshot> snapshot, SearcherOptions options,
                   std::optional<Pca> pca, std::unique_ptr<LatentIndex> index)
    : snapshot_(std::move(snapshot)),
      options_(std::move(options)),
      pca_(std::move(pca)),
      index_(std::move(index)) {
  EPISODIC_CHECK(snapshot_ && index_, "a searcher needs a snapshot and an index");
}

std::unique_ptr<Searcher> Searcher::build(std::shared_ptr<const MemorySnapshot> snapshot,
                                          const SearcherOptions& options, std::optional<Pca> pca) {
  const int64_t dim = pca ? pca->components() : snapshot->table.dim;
  const std::string kind = resolve_index_kind(options.index, snapshot->size(), dim);
  auto index = build_index(kind, *snapshot, pca, options);
  return std::make_unique<Searcher>(std::move(snapshot), options, std::move(pca), std::move(index));
}

int64_t Searcher::bytes() const { return index_->memory_bytes(); }

std::vector<std::vector<Hit>> Searcher::search(const float* q, int64_t n, int64_t top,
                                               const RecallFilter& filter, int64_t offset) const {
  if (top < 1) throw Error("--top must be >= 1, got " + std::to_string(top));
  std::vector<std::vector<Hit>> out(static_cast<size_t>(n));
  const int64_t size = index_->size();
  if (n == 0 || size == 0) return out;
  const int64_t d = snapshot_->table.dim;
  std::vector<float> qv(q, q + n * d);
  if (pca_) {
    Matrix m(n, d);
    m.data = std::move(qv);
    qv = pca_->transform(m).data;
  }
  std::optional<RowFilter> rows;
  if (filter.selects_episodes()) rows.emplace(*snapshot_, filter);
  const bool cosine = options_.metric == Metric::kCosine;
  const int64_t want = offset + top;
  const int64_t dim = index_->dim();
  for (int64_t i = 0; i < n; ++i) {
    const float* qi = qv.data() + i * dim;
    // distinct_sources drops matches after ranking: searched wider until
    // enough sources are found or everything was asked for.
    int64_t k = std::min(size, filter.distinct_sources ? std::max<int64_t>(want * 4, 64) : want);
    for (;;) {
      // An index of coarse codes hands more than k hits: ranked again by
      // the exact latents, its true k best are among them.
      const int64_t ask = std::min(size, index_->candidates(k));
      SearchResult r = rows ? index_->search_filtered(qi, 1, ask, *rows) : index_->search(qi, 1, ask);
      if (index_->rounded_scores()) rescore(qi, r);
      std::vector<Hit> got;
      std::set<std::string> sources;
      bool below = false;
      for (int64_t j = 0; j < k && static_cast<int64_t>(got.size()) < want; ++j) {
        const int64_t id = r.id(0, j);
        if (id < 0) break;
        const float score = r.score(0, j);
        if (filter.min_score && (cosine ? score < *filter.min_score : score > *filter.min_score)) {
          below = true;
          break;
        }
        const Episode* e = snapshot_->find(id);
        if (!e) continue;  // not in this snapshot
        if (filter.distinct_sources && !sources.insert(e->source).second) continue;
        got.push_back({id, score, e});
      }
      if (static_cast<int64_t>(got.size()) >= want || below || k == size || !filter.distinct_sources) {
        auto& o = out[static_cast<size_t>(i)];
        for (size_t j = static_cast<size_t>(std::min<int64_t>(offset, static_cast<int64_t>(got.size())));
             j < got.size(); ++j)
          o.push_back(got[j]);
        break;
      }
      k = std::min(size, k * 4);
    }
  }
  return out;
}

void Searcher::rescore(const float* q, SearchResult& r) const {
  const int64_t d = snapshot_->table.dim, dim = index_->dim();
  const bool cosine = options_.metric == Metric::kCosine;
  // The hits in this snapshot, their latents gathered and (with PCA)
  // transformed in one call; a hit not in it keeps its score (the caller
  // drops it).
  std::vector<int64_t> ids;
  std::vector<char> here;  // ids[j] is in this snapshot
  for (int64_t j = 0; j < r.k && r.id(0, j) >= 0; ++j) ids.push_back(r.id(0, j));
  Matrix x(0, d);
  for (int64_t id : ids) {
    const auto it = snapshot_->row.find(id);
    here.push_back(it != snapshot_->row.end());
    if (!here.back()) continue;
    ++x.rows;
    const float* row = snapshot_->table.data.data() + it->second * static_cast<size_t>(d);
    x.data.insert(x.data.end(), row, row + d);
  }
  if (pca_ && x.rows > 0) x = pca_->transform(x);
  std::vector<std::pair<float, int64_t>> hits;
  size_t found = 0;
  for (size_t j = 0; j < ids.size(); ++j) {
    if (!here[j]) {
      hits.push_back({r.score(0, static_cast<int64_t>(j)), ids[j]});
      continue;
    }
    const float* xj = x.data.data() + found++ * static_cast<size_t>(dim);
    double qq = 0, xx = 0, qx = 0, dd = 0;
    for (int64_t l = 0; l < dim; ++l) {
      qq += double(q[l]) * q[l];
      xx += double(xj[l]) * xj[l];
      qx += double(q[l]) * xj[l];
      const double e = double(q[l]) - xj[l];
      dd += e * e;
    }
    const double s = cosine ? (qq > 0 && xx > 0 ? qx / std::sqrt(qq * xx) : 0.0) : std::sqrt(dd);
    hits.push_back({static_cast<float>(s), ids[j]});
  }
  std::stable_sort(hits.begin(), hits.end(), [cosine](const auto& a, const auto& b) {
    return cosine ? a.first > b.first : a.first < b.first;
  });
  for (size_t j = 0; j < hits.size(); ++j) {
    r.scores[j] = hits[j].first;
    r.ids[j] = hits[j].second;
  }
}

// ---- index files --------------------------------------------------------------

IndexFiles IndexFiles::of(MemoryStore& store, bool writable) {
  IndexFiles f;
  if (store.locator().is_file()) f.ivf_folder = index_folder(store.path());
  f.hnsw_folder = index_cache_folder(store);
  // A SQLite file's folder is written only when the file may be; a
  // PostgreSQL memory's files live in the user's cache.
  f.save = writable || !store.locator().is_file();
  MemoryStore* s = &store;
  f.changes_since = [s](int64_t after) { return s->changes_since(after); };
  return f;
}

std::unique_ptr<Searcher> open_searcher(std::shared_ptr<const MemorySnapshot> snapshot,
                                        const SearcherOptions& options, std::optional<Pca> pca,
                                        const IndexFiles& files, std::unique_ptr<Searcher> previous) {
  const int64_t dim = pca ? pca->components() : snapshot->table.dim;
  const std::string kind = resolve_index_kind(options.index, snapshot->size(), dim);
  if (kind == "hnsw") {
    bool changed = false;
    if (auto g = updated_hnsw(*snapshot, options, files, previous, &changed)) {
      if (changed) save_hnsw(*g, options.pca, options.metric, snapshot->seq, files);
      return std::make_unique<Searcher>(std::move(snapshot), options, std::move(pca), std::move(g));
    }
    auto g = build_index(kind, *snapshot, pca, options);
    if (options.pca.kind == PcaSpec::kNone)
      save_hnsw(static_cast<const HnswIndex&>(*g), options.pca, options.metric, snapshot->seq, files);
    return std::make_unique<Searcher>(std::move(snapshot), options, std::move(pca), std::move(g));
  }
  if (kind == "ivf" && !files.ivf_folder.empty()) {
    const std::string prefix = "ivf-" + to_string(options.metric) + "-" + pca_tag(options.pca) + "-";
    const fs::path file = files.ivf_folder / (prefix + snapshot->stamp + ".faiss");
    std::error_code ec;
    if (fs::exists(file, ec)) {
      auto ivf = IvfIndex::load(file, dim, options.metric);
      if (options.nprobe > 0) ivf->set_nprobe(options.nprobe);
      return std::make_unique<Searcher>(std::move(snapshot), options, std::move(pca), std::move(ivf));
    }
    auto ivf = build_index(kind, *snapshot, pca, options);
    if (files.save && snapshot->size() > 0) {
      // Replace older indexes of the same kind; a failure to save only costs
      // a rebuild next time.
      fs::create_directories(files.ivf_folder, ec);
      for (const auto& f : fs::directory_iterator(files.ivf_folder, ec))
        if (f.path().filename().string().rfind(prefix, 0) == 0) fs::remove(f.path(), ec);
      try {
        static_cast<const IvfIndex&>(*ivf).save(file);
      } catch (const Error&) {
      }
    }
    return std::make_unique<Searcher>(std::move(snapshot), options, std::move(pca), std::move(ivf));
  }
  auto index = build_index(kind, *snapshot, pca, options);
  return std::make_unique<Searcher>(std::move(snapshot), options, std::move(pca), std::move(index));
}

fs::path index_folder(const fs::path& db) { return db.string() + ".index"; }

fs::path index_cache_folder(const MemoryStore& store) {
  if (store.locator().is_file()) return index_folder(store.path());
  fs::path base;
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) base = x;
  else if (const char* h = std::getenv("HOME"); h && *h) base = fs::path(h) / ".cache";
  else return {};
  const std::string who = store.locator().display + "|" + store.header().created_at + "|" +
                          store.header().model_fingerprint;
  return base / "episodic" / "index" / hex64(fnv1a64(who.data(), who.size()));
}

}  // namespace episodic
