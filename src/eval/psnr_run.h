// episodic/eval/psnr_run.h — PSNR results to files: table, chart, example grids (paper Fig. 7).
//
// Usage:
//   episodic::eval::PsnrResult r = episodic::eval::evaluate_psnr(model, clips, {});
//   auto t = episodic::eval::write_psnr_outputs(r, "runs/x/report", "synth validation");
//   std::cout << t.to_markdown();
//
// Writes (atomic): psnr.md, psnr.csv, psnr.json (per frame position: model
// and baseline mean ± std, counts), psnr.png (PSNR vs frame index: the
// reconstruction and prediction curves with shaded ± std, the mean-colour
// baseline dashed), psnr_examples.png (for each example clip a ground-truth
// row and a reconstruction + prediction row, a separator between the two
// decoders), and the report section sections/psnr.json. Torch-free.
#pragma once

#include <filesystem>
#include <string>

#include "eval/psnr.h"
#include "viz/table.h"

namespace episodic::eval {

/// The per-position table (frame, part, model, baseline).
viz::Table psnr_table(const PsnrResult& r);

/// Writes every file into `dir`; returns psnr_table(r).
viz::Table write_psnr_outputs(const PsnrResult& r, const std::filesystem::path& dir,
                              const std::string& data_description);

}  // namespace episodic::eval
