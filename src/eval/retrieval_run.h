// episodic/eval/retrieval_run.h — one retrieval evaluation, start to files: Table I and Fig. 5.
//
// Usage:
//   episodic::eval::RetrievalRunOptions opt;  opt.out_dir = "runs/x/eval";
//   std::vector<episodic::eval::Method> methods = {latent_method, ...baselines};
//   auto result = episodic::eval::run_retrieval(methods, labels, classes, opt);
//   std::cout << result.table.to_markdown();
//
// Every method is scored on the same folds (made once from opt.folds). A
// method that fails (e.g. a Fisher vocabulary with too few descriptors) gets
// a row saying why instead of stopping the run. For methods with
// `structure_of` set, the class × class cosine-similarity matrix is computed
// raw and after class-mean PCA (fitted on the first fold's memory split) and
// drawn as labelled heatmaps.
//
// Files in opt.out_dir (atomic): retrieval.md (table + chance line),
// retrieval.csv, retrieval.json (every fold's scores, the options, the
// chance level), similarity_<method>_{raw,pca}.png, and the report section
// sections/retrieval.json (see eval/report.h).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "eval/latent_structure.h"
#include "eval/retrieval.h"
#include "viz/table.h"

namespace episodic::eval {

struct RetrievalRunOptions {
  FoldOptions folds;
  RetrievalOptions retrieval;
  std::filesystem::path out_dir;  ///< empty = write nothing
  std::string data_description;   ///< shown in the files and the report
  /// Methods (by name) whose latent structure is drawn.
  std::vector<std::string> structure_of;
};

struct StructureResult {
  std::string method;
  ClassSimilarity raw, pca;
  int64_t pca_components = 0;
  std::string png_raw, png_pca;  ///< relative to out_dir ("" when not written)
};

struct RetrievalRunResult {
  std::vector<RetrievalRow> rows;
  ChanceLevel chance;
  viz::Table table;
  std::vector<StructureResult> structure;
  viz::Table structure_table;         ///< method, variant, mean diagonal, mean off-diagonal, difference
  std::vector<std::string> failures;  ///< "method: reason"
  int64_t clips = 0, classes = 0;
};

RetrievalRunResult run_retrieval(const std::vector<Method>& methods, const std::vector<int>& labels,
                                 const std::vector<std::string>& classes, const RetrievalRunOptions& opt);

/// The JSON document written to retrieval.json.
std::string retrieval_json(const RetrievalRunResult& r, const RetrievalRunOptions& opt);

}  // namespace episodic::eval
