#include "eval/retrieval_run.h"

#include <nlohmann/json.hpp>

#include <cstdio>
#include <regex>
#include <set>

#include "eval/report.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/strings.h"
#include "viz/heatmap.h"

namespace episodic::eval {
namespace fs = std::filesystem;

namespace {

std::string slug(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (std::isalnum(static_cast<unsigned char>(c)))
      o += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    else if (!o.empty() && o.back() != '-') o += '-';
  }
  while (!o.empty() && o.back() == '-') o.pop_back();
  return o.empty() ? "method" : o;
}


nlohmann::json ms(const MeanStd& m) { return {{"mean", m.mean}, {"std", m.std}}; }

}  // namespace

RetrievalRunResult run_retrieval(const std::vector<Method>& methods, const std::vector<int>& labels,
                                 const std::vector<std::string>& classes, const RetrievalRunOptions& opt) {
  RetrievalRunResult res;
  res.clips = static_cast<int64_t>(labels.size());
  res.classes = static_cast<int64_t>(classes.size());
  for (int y : labels)
    if (y < 0 || y >= static_cast<int>(classes.size()))
      throw Error("retrieval: label " + std::to_string(y) + " outside the " + std::to_string(classes.size()) +
                  " classes");
  const auto folds = make_folds(res.clips, opt.folds);
  res.chance = chance_level(labels, folds, opt.retrieval);
  const std::set<std::string> structure_of(opt.structure_of.begin(), opt.structure_of.end());
  for (const Method& m : methods) {
    std::vector<RetrievalRow> rows;
    try {
      rows = evaluate_method(m, labels, folds, opt.retrieval);
    } catch (const Error& e) {
      res.failures.push_back(m.name + ": " + e.what());
      RetrievalRow r;
      r.method = m.name;
      r.variant = "failed";
      r.note = e.what();
      res.rows.push_back(r);
      continue;
    }
    res.rows.insert(res.rows.end(), rows.begin(), rows.end());
    if (!structure_of.count(m.name)) continue;
    StructureResult s;
    s.method = m.name;
    const cv::Mat desc = m.describe(folds[0], 0);
    s.raw = class_similarity(desc, labels, static_cast<int>(classes.size()));
    const cv::Mat z = project(Variant::kClassMeanPca, desc, folds[0].memory, labels,
                              opt.retrieval.pca_components, &s.pca_components);
    s.pca = class_similarity(z, labels, static_cast<int>(classes.size()));
    if (!opt.out_dir.empty()) {
      const std::string base = "similarity_" + slug(m.name);
      viz::HeatmapOptions h;
      h.x_label = h.y_label = "class";
      h.title = m.name + ": mean cosine similarity (raw)";
      s.png_raw = base + "_raw.png";
      viz::save_heatmap(s.raw.matrix, classes, classes, h, opt.out_dir / s.png_raw);
      h.title = m.name + ": mean cosine similarity (class-mean PCA, K=" + std::to_string(s.pca_components) +
                ")";
      s.png_pca = base + "_pca.png";
      viz::save_heatmap(s.pca.matrix, classes, classes, h, opt.out_dir / s.png_pca);
    }
    res.structure.push_back(std::move(s));
  }
  res.table = retrieval_table(res.rows, res.chance, opt.retrieval);
  res.structure_table.header = {"method", "variant", "mean diagonal", "mean off-diagonal", "difference"};
  for (const auto& s : res.structure) {
    res.structure_table.rows.push_back({s.method, "raw", fixed(s.raw.mean_diagonal, 3),
                                        fixed(s.raw.mean_off_diagonal, 3), fixed(s.raw.separation(), 3)});
    res.structure_table.rows.push_back(
        {s.method, "class-mean PCA (K=" + std::to_string(s.pca_components) + ")",
         fixed(s.pca.mean_diagonal, 3), fixed(s.pca.mean_off_diagonal, 3), fixed(s.pca.separation(), 3)});
  }

  if (!opt.out_dir.empty()) {
    char chance_line[160];
    std::snprintf(chance_line, sizeof chance_line,
                  "Chance level (class prior, random ranking): P@1 %.2f %%, mAP@%d %.2f %%.",
                  100 * res.chance.precision_first.mean, opt.retrieval.top, 100 * res.chance.map.mean);
    std::string md = "Data: " + opt.data_description + ". " + std::to_string(res.clips) +
                     " labelled clips, " + std::to_string(res.classes) + " classes; " +
                     std::to_string(opt.folds.folds) + " seeded random folds (seed " +
                     std::to_string(opt.folds.seed) + "), " +
                     std::to_string(static_cast<int>(opt.folds.memory_fraction * 100 + 0.5)) +
                     " % memory / rest queries; PCA fitted on each fold's memory split only. Values: mean ± "
                     "std over folds, in %." +
                     (opt.retrieval.compat_map
                          ? " AP uses the original code's off-by-one formula (--compat-map)."
                          : "") +
                     "\n\n" + res.table.to_markdown() + "\n" + chance_line + "\n";
    for (const auto& f : res.failures) md += "\n- failed: " + f;
    write_file_atomic(opt.out_dir / "retrieval.md", md);
    write_file_atomic(opt.out_dir / "retrieval.csv", res.table.to_csv());
    write_file_atomic(opt.out_dir / "retrieval.json", retrieval_json(res, opt));
    ReportSection sec;
    sec.name = "retrieval";
    sec.title = "Retrieval (paper Table I)";
    sec.order = 10;
    sec.markdown = md;
    write_report_section(opt.out_dir, sec);
    if (!res.structure.empty()) {
      ReportSection st;
      st.name = "latent-structure";
      st.title = "Latent structure (paper Fig. 5)";
      st.order = 20;
      st.markdown =
          "Mean pairwise cosine similarity between the clips of two classes (diagonal: pairs within a class, "
          "self-pairs excluded); class-mean PCA fitted on the first fold's memory split.\n\n" +
          res.structure_table.to_markdown();
      for (const auto& s : res.structure) {
        st.images.push_back({s.png_raw, s.method + ", raw"});
        st.images.push_back(
            {s.png_pca, s.method + ", class-mean PCA (K=" + std::to_string(s.pca_components) + ")"});
      }
      write_file_atomic(opt.out_dir / "latent_structure.md", st.markdown);
      write_report_section(opt.out_dir, st);
    }
  }
  return res;
}

std::string retrieval_json(const RetrievalRunResult& r, const RetrievalRunOptions& opt) {
  nlohmann::json j;
  j["data"] = opt.data_description;
  j["clips"] = r.clips;
  j["classes"] = r.classes;
  j["folds"] = opt.folds.folds;
  j["seed"] = opt.folds.seed;
  j["memory_fraction"] = opt.folds.memory_fraction;
  j["top"] = opt.retrieval.top;
  j["compat_map"] = opt.retrieval.compat_map;
  j["pca_components"] = opt.retrieval.pca_components;
  j["chance"] = {{"precision_first", ms(r.chance.precision_first)}, {"map", ms(r.chance.map)}};
  j["rows"] = nlohmann::json::array();
  for (const auto& row : r.rows) {
    nlohmann::json jr = {{"method", row.method},
                         {"variant", row.variant},
                         {"dim", row.dim},
                         {"seconds", row.seconds},
                         {"clips_per_s", row.seconds > 0 ? row.clips / row.seconds : 0.0},
                         {"note", row.note}};
    const char* sims[2] = {"cosine", "euclidean"};
    for (int s = 0; s < 2; ++s) {
      nlohmann::json folds = nlohmann::json::array();
      for (const auto& f : row.folds[s])
        folds.push_back({{"precision_first", f.precision_first}, {"map", f.map}, {"queries", f.queries}});
      jr[sims[s]] = {
          {"precision_first", ms(row.precision_first[s])}, {"map", ms(row.map[s])}, {"folds", folds}};
    }
    j["rows"].push_back(jr);
  }
  j["latent_structure"] = nlohmann::json::array();
  for (const auto& s : r.structure)
    j["latent_structure"].push_back(
        {{"method", s.method},
         {"raw", {{"mean_diagonal", s.raw.mean_diagonal}, {"mean_off_diagonal", s.raw.mean_off_diagonal}}},
         {"class_mean_pca",
          {{"components", s.pca_components},
           {"mean_diagonal", s.pca.mean_diagonal},
           {"mean_off_diagonal", s.pca.mean_off_diagonal}}},
         {"png_raw", s.png_raw},
         {"png_pca", s.png_pca}});
  j["failures"] = r.failures;
  return j.dump(2) + "\n";
}

}  // namespace episodic::eval
