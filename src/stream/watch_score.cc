#include "stream/watch_score.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <tuple>

#include "memory/memory_store.h"
#include "util/error.h"

namespace episodic {
namespace fs = std::filesystem;

BoundaryScore score_boundaries(const std::vector<double>& truth, const std::vector<double>& predicted,
                               double tolerance) {
  BoundaryScore s;
  s.truth = static_cast<int64_t>(truth.size());
  s.predicted = static_cast<int64_t>(predicted.size());
  std::vector<std::tuple<double, size_t, size_t>> pairs;
  for (size_t i = 0; i < truth.size(); ++i)
    for (size_t j = 0; j < predicted.size(); ++j) {
      const double d = std::fabs(truth[i] - predicted[j]);
      if (d <= tolerance + 1e-9) pairs.emplace_back(d, i, j);
    }
  std::sort(pairs.begin(), pairs.end());
  std::vector<bool> used_t(truth.size()), used_p(predicted.size());
  for (const auto& [d, i, j] : pairs) {
    if (used_t[i] || used_p[j]) continue;
    used_t[i] = used_p[j] = true;
    ++s.matched;
  }
  s.precision = s.predicted ? static_cast<double>(s.matched) / s.predicted : 0;
  s.recall = s.truth ? static_cast<double>(s.matched) / s.truth : 0;
  s.f1 = s.precision + s.recall > 0 ? 2 * s.precision * s.recall / (s.precision + s.recall) : 0;
  return s;
}

std::map<std::string, std::vector<SynthLongClip>> load_truth_folder(const fs::path& folder) {
  std::map<std::string, std::vector<SynthLongClip>> out;
  std::error_code ec;
  if (!fs::is_directory(folder, ec)) throw Error("--truth '" + folder.string() + "' is not a folder");
  for (const auto& e : fs::directory_iterator(folder))
    if (e.is_regular_file() && e.path().extension() == ".csv")
      out[e.path().stem().string()] = read_synth_long_csv(e.path());
  if (out.empty()) throw Error("--truth '" + folder.string() + "' holds no boundaries .csv file");
  return out;
}

namespace {

struct Labelled {
  std::vector<std::string> labels;
  std::vector<std::vector<float>> unit;  // L2-normalised latents
};

std::vector<float> normalised(const float* p, int64_t d) {
  double n = 0;
  for (int64_t i = 0; i < d; ++i) n += static_cast<double>(p[i]) * p[i];
  const double inv = n > 0 ? 1.0 / std::sqrt(n) : 0.0;
  std::vector<float> v(p, p + d);
  for (float& x : v) x = static_cast<float>(x * inv);
  return v;
}

struct MemoryView {
  std::vector<Episode> episodes;                 // by id order
  std::map<int64_t, std::vector<float>> latent;  // normalised
  Labelled memory;                               // the labelled episodes of memory_split
};

MemoryView read_memory(const fs::path& db, const std::string& memory_split) {
  MemoryStore s = MemoryStore::open(db, MemoryStore::read_only());
  MemoryView v;
  v.episodes = s.list();
  const LatentTable t = s.latents();
  std::map<int64_t, const Episode*> by_id;
  for (const auto& e : v.episodes) by_id[e.id] = &e;
  for (int64_t i = 0; i < t.size(); ++i) {
    auto u = normalised(t.data.data() + i * t.dim, t.dim);
    const Episode* e = by_id.count(t.ids[i]) ? by_id[t.ids[i]] : nullptr;
    if (e && !e->label.empty() && e->split == memory_split) {
      v.memory.labels.push_back(e->label);
      v.memory.unit.push_back(u);
    }
    v.latent[t.ids[i]] = std::move(u);
  }
  if (v.memory.labels.empty())
    throw Error("memory '" + db.string() + "' has no labelled episode of split '" + memory_split +
                "' to recall from (memorise the training clips first)");
  return v;
}

const std::string& top_label(const Labelled& m, const std::vector<float>& q) {
  size_t best = 0;
  double best_s = -2;
  for (size_t i = 0; i < m.unit.size(); ++i) {
    double s = 0;
    for (size_t k = 0; k < q.size(); ++k) s += static_cast<double>(q[k]) * m.unit[i][k];
    if (s > best_s) best_s = s, best = i;
  }
  return m.labels[best];
}

}  // namespace

WatchScore score_watched(const fs::path& db, const std::map<std::string, std::vector<SynthLongClip>>& truth,
                         const WatchScoreOptions& opt) {
  const MemoryView v = read_memory(db, opt.memory_split);
  WatchScore s;
  s.name = db.stem().string();
  std::map<std::string, std::vector<const Episode*>> by_source;
  for (const auto& e : v.episodes)
    if (e.start_s && e.end_s && truth.count(fs::path(e.source).stem().string()))
      by_source[e.source].push_back(&e);
  if (by_source.empty())
    throw Error("memory '" + db.string() + "' holds no episode of a stream with a truth file");
  for (const auto& [source, eps] : by_source) {
    const auto& clips = truth.at(fs::path(source).stem().string());
    ++s.sources;
    std::vector<double> t, p;
    for (size_t i = 1; i < clips.size(); ++i) t.push_back(clips[i].start_s);
    std::set<double> cuts;
    double first = 1e300, last = -1e300;
    for (const Episode* e : eps) {
      cuts.insert(*e->start_s);
      cuts.insert(*e->end_s);
      first = std::min(first, *e->start_s);
      last = std::max(last, *e->end_s);
    }
    for (double c : cuts)
      if (c != first && c != last) p.push_back(c);
    const BoundaryScore b = score_boundaries(t, p, opt.tolerance);
    s.boundaries.truth += b.truth;
    s.boundaries.predicted += b.predicted;
    s.boundaries.matched += b.matched;
    for (const Episode* e : eps) {
      ++s.episodes;
      // The true clip this episode overlaps most.
      const SynthLongClip* best = nullptr;
      double best_o = 0;
      for (const auto& c : clips) {
        const double o = std::min(c.end_s, *e->end_s) - std::max(c.start_s, *e->start_s);
        if (o > best_o) best_o = o, best = &c;
      }
      if (!best) continue;
      ++s.recalled;
      if (top_label(v.memory, v.latent.at(e->id)) == best->label) ++s.right;
    }
  }
  auto& b = s.boundaries;
  b.precision = b.predicted ? static_cast<double>(b.matched) / b.predicted : 0;
  b.recall = b.truth ? static_cast<double>(b.matched) / b.truth : 0;
  b.f1 = b.precision + b.recall > 0 ? 2 * b.precision * b.recall / (b.precision + b.recall) : 0;
  s.right_class_share = s.recalled ? static_cast<double>(s.right) / s.recalled : 0;
  return s;
}

WatchScore score_offline(const fs::path& db, const WatchScoreOptions& opt) {
  const MemoryView v = read_memory(db, opt.memory_split);
  WatchScore s;
  s.name = "offline clips (" + opt.query_split + ")";
  for (const auto& e : v.episodes) {
    if (e.label.empty() || e.split != opt.query_split) continue;
    ++s.episodes;
    ++s.recalled;
    if (top_label(v.memory, v.latent.at(e.id)) == e.label) ++s.right;
  }
  if (s.recalled == 0)
    throw Error("memory '" + db.string() + "' has no labelled episode of split '" + opt.query_split + "'");
  s.right_class_share = static_cast<double>(s.right) / s.recalled;
  return s;
}

}  // namespace episodic
