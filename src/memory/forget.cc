#include "memory/forget.h"

#include <algorithm>
#include <cmath>
#include <ctime>
#include <map>

#include "util/error.h"

namespace episodic {
namespace fs = std::filesystem;

std::string resolve_time_cut(const std::string& text, const std::string& now, const std::string& what) {
  if (text.empty()) return "";
  if (is_iso_time_prefix(text)) return text;
  const char unit = text.back();
  const std::string digits = text.substr(0, text.size() - 1);
  const bool number = !digits.empty() && digits.find_first_not_of("0123456789") == std::string::npos &&
                      digits.size() <= 9;
  const std::map<char, int64_t> seconds = {{'m', 60}, {'h', 3600}, {'d', 86400}, {'w', 7 * 86400}};
  if (!number || !seconds.count(unit))
    throw Error(what + " '" + text.substr(0, 64) +
                "': expected a duration (90m, 12h, 30d, 8w) or an ISO 8601 UTC time such as 2026-12-01");
  std::time_t t = std::time(nullptr);
  if (!now.empty()) {
    std::tm tm{};
    if (!strptime(now.c_str(), "%Y-%m-%dT%H:%M:%S", &tm))
      throw Error("forget: 'now' = '" + now + "' is not an ISO 8601 UTC time");
    t = timegm(&tm);
  }
  t -= static_cast<std::time_t>(std::stoll(digits) * seconds.at(unit));
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

ForgetPlan plan_forget(const MemorySnapshot& s, const ForgetOptions& o) {
  if (o.keep_last < -1) throw Error("--keep-last must be >= 0, got " + std::to_string(o.keep_last));
  if (o.merge_duplicates && !(*o.merge_duplicates >= -1.0 && *o.merge_duplicates <= 1.0))
    throw Error("--merge-duplicates " + std::to_string(*o.merge_duplicates) +
                ": expected a cosine similarity in [-1, 1]");
  ForgetPlan plan;
  plan.cut = resolve_time_cut(o.older_than, o.now, "--older-than");
  const bool retention = !plan.cut.empty() || o.keep_last >= 0;
  if (!retention && !o.merge_duplicates && !o.scope.selects_episodes())
    throw Error(
        "forget: nothing selects what to forget: give --older-than, --keep-last or --merge-duplicates, or "
        "--label / --robot / --source to forget those episodes");

  // The scope in time order (created_at, then id: the commit order).
  std::vector<size_t> rows;
  for (size_t i = 0; i < s.episodes.size(); ++i)
    if (o.scope.passes(s.episodes[i])) rows.push_back(i);
  plan.considered = static_cast<int64_t>(rows.size());
  std::sort(rows.begin(), rows.end(), [&](size_t a, size_t b) {
    const Episode &x = s.episodes[a], &y = s.episodes[b];
    return x.created_at != y.created_at ? x.created_at < y.created_at : x.id < y.id;
  });

  std::vector<char> gone(s.episodes.size(), 0);
  if (o.merge_duplicates) {
    const int64_t d = s.table.dim;
    auto latent = [&](size_t r) { return s.table.data.data() + r * static_cast<size_t>(d); };
    std::vector<double> norm(s.episodes.size(), 0);
    std::map<std::string, std::vector<size_t>> kept;  // source -> kept rows, in time order
    for (size_t r : rows) {
      double n2 = 0;
      for (int64_t j = 0; j < d; ++j) n2 += static_cast<double>(latent(r)[j]) * latent(r)[j];
      norm[r] = std::sqrt(n2);
      auto& k = kept[s.episodes[r].source];
      bool dup = false;
      for (size_t q : k) {
        double dot = 0;
        for (int64_t j = 0; j < d; ++j) dot += static_cast<double>(latent(r)[j]) * latent(q)[j];
        const double cos = norm[r] > 0 && norm[q] > 0 ? dot / (norm[r] * norm[q]) : 0.0;
        if (cos >= *o.merge_duplicates) {
          dup = true;
          break;
        }
      }
      if (dup) {
        gone[r] = 1;
        ++plan.duplicates;
      } else {
        k.push_back(r);
      }
    }
  }
  if (retention || !o.merge_duplicates) {
    // Newest first: the first keep_last of each group survive the count.
    std::map<std::string, int64_t> seen;
    for (auto it = rows.rbegin(); it != rows.rend(); ++it) {
      const size_t r = *it;
      if (gone[r]) continue;
      const Episode& e = s.episodes[r];
      // Keeps: recent (when an age is given) or among the newest N of its
      // group (when a count is given). Without retention (the scope alone)
      // nothing is kept.
      const std::string& group = o.keep_last_per == ForgetOptions::kPerRobot ? e.robot : e.label;
      const bool recent = !plan.cut.empty() && e.created_at >= plan.cut;
      const bool counted = o.keep_last >= 0 && seen[group]++ < o.keep_last;
      if (!recent && !counted) {
        gone[r] = 1;
        ++plan.retention;
      }
    }
  }
  for (size_t i = 0; i < gone.size(); ++i)
    if (gone[i]) plan.ids.push_back(s.episodes[i].id);
  std::sort(plan.ids.begin(), plan.ids.end());
  return plan;
}

namespace {

// The saved HNSW graphs brought up to date from the change log (marked
// deleted; rebuilt when dead slots outnumber live ones), and IVF files of
// another content removed. A failure here only costs a rebuild at the next
// recall: the episodes are already removed.
void refresh_index_files(MemoryStore& store) {
  const IndexFiles files = IndexFiles::of(store, true);
  std::error_code ec;
  std::shared_ptr<const MemorySnapshot> snap;
  if (!files.hnsw_folder.empty()) {
    for (const std::string metric : {"cosine", "euclidean"}) {
      bool saved = false;
      const std::string prefix = "hnsw-" + metric + "-none-rev";
      for (const auto& f : fs::directory_iterator(files.hnsw_folder, ec))
        saved = saved ||
                (f.path().filename().string().rfind(prefix, 0) == 0 && f.path().extension() == ".hnsw");
      if (!saved) continue;
      try {
        if (!snap) snap = MemorySnapshot::read(store);
        SearcherOptions o;
        o.metric = metric_from_string(metric);
        o.index = "hnsw";
        open_searcher(snap, o, std::nullopt, files);
      } catch (const Error&) {
      }
    }
  }
  if (!files.ivf_folder.empty()) {
    const std::string stamp = "-" + store.content_stamp() + ".faiss";
    for (const auto& f : fs::directory_iterator(files.ivf_folder, ec)) {
      const std::string name = f.path().filename().string();
      if (name.rfind("ivf-", 0) == 0 && f.path().extension() == ".faiss" &&
          (name.size() < stamp.size() || name.compare(name.size() - stamp.size(), stamp.size(), stamp) != 0))
        fs::remove(f.path(), ec);
    }
  }
}

}  // namespace

ForgetStats forget(MemoryStore& store, const ForgetOptions& o, bool dry_run) {
  ForgetStats st;
  st.plan = plan_forget(*MemorySnapshot::read(store), o);
  if (!dry_run && !st.plan.ids.empty()) {
    st.removed = store.remove_batch(st.plan.ids);
    refresh_index_files(store);
  }
  st.episodes_after = store.size();
  return st;
}

}  // namespace episodic
