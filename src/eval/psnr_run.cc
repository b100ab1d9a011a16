#include "eval/psnr_run.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>

#include "eval/report.h"
#include "util/error.h"
#include "util/file_util.h"
#include "viz/draw_util.h"
#include "viz/image_grid.h"
#include "viz/line_chart.h"

namespace episodic::eval {

namespace {
std::string pm(double m, double s) {
  char b[48];
  std::snprintf(b, sizeof b, "%.2f ± %.2f", m, s);
  return b;
}
}  // namespace

viz::Table psnr_table(const PsnrResult& r) {
  viz::Table t;
  t.header = {
      "frame", "part", "model PSNR (dB)", "mean-colour baseline (dB)", "copy-last-frame baseline (dB)",
      "clips"};
  const int n = r.frames_in + r.frames_out;
  for (int f = 0; f < n && f < static_cast<int>(r.model.mean.size()); ++f) {
    const int p = f - r.frames_in;  // prediction position
    const bool copy = p >= 0 && p < static_cast<int>(r.copy_last.mean.size());
    t.rows.push_back({std::to_string(f + 1), f < r.frames_in ? "reconstruction" : "prediction",
                      pm(r.model.mean[f], r.model.std[f]), pm(r.baseline.mean[f], r.baseline.std[f]),
                      copy ? pm(r.copy_last.mean[p], r.copy_last.std[p]) : "—",
                      std::to_string(r.model.count[f])});
  }
  t.align_right = {true, false, true, true, true, true};
  return t;
}

viz::Table write_psnr_outputs(const PsnrResult& r, const std::filesystem::path& dir,
                              const std::string& data_description) {
  const viz::Table t = psnr_table(r);
  const int n = r.frames_in + r.frames_out;
  EPISODIC_CHECK(static_cast<int>(r.model.mean.size()) == n && static_cast<int>(r.baseline.mean.size()) == n,
                 "PSNR curves of " << r.model.mean.size() << " positions, expected " << n);

  // Chart: reconstruction and prediction as separate curves (they come from
  // different decoders), each with its baseline.
  viz::Series rec{"reconstruction", {}, {}}, pred{"prediction", {}, {}};
  viz::Series brec{"baseline (recon frames)", {}, {}}, bpred{"baseline (future frames)", {}, {}};
  for (int f = 0; f < n; ++f) {
    viz::Series& m = f < r.frames_in ? rec : pred;
    viz::Series& b = f < r.frames_in ? brec : bpred;
    m.x.push_back(f + 1), m.y.push_back(r.model.mean[f]), m.band.push_back(r.model.std[f]);
    b.x.push_back(f + 1), b.y.push_back(r.baseline.mean[f]), b.band.push_back(r.baseline.std[f]);
  }
  viz::Series copy{"copy last input frame", {}, {}};
  for (size_t p = 0; p < r.copy_last.mean.size(); ++p)
    copy.x.push_back(r.frames_in + 1 + static_cast<double>(p)), copy.y.push_back(r.copy_last.mean[p]);
  copy.style = viz::LineStyle::kDashed;
  copy.colour = viz::palette_colour(2);
  rec.markers = pred.markers = true;
  brec.style = bpred.style = viz::LineStyle::kDashed;
  brec.colour = rec.colour = viz::palette_colour(0);
  bpred.colour = pred.colour = viz::palette_colour(1);
  brec.band.clear();
  bpred.band.clear();
  viz::LineChartOptions co;
  co.title = "PSNR per frame (" + std::to_string(r.clips) + " clips, mean +/- std)";
  co.x_label = "frame index (1-" + std::to_string(r.frames_in) + " reconstructed, " +
               std::to_string(r.frames_in + 1) + "-" + std::to_string(n) + " predicted)";
  co.y_label = "PSNR (dB)";
  co.x_min = 0.5;
  co.x_max = n + 0.5;
  std::vector<viz::Series> curves = {rec, pred, brec, bpred};
  if (!copy.x.empty()) curves.push_back(copy);
  viz::save_line_chart(curves, co, dir / "psnr.png");

  std::vector<std::string> images = {"psnr.png"};
  if (!r.examples.empty()) {
    std::vector<std::vector<cv::Mat>> rows;
    viz::GridOptions g;
    g.title = "ground truth / reconstruction + prediction";
    for (int f = 0; f < n; ++f)
      g.col_captions.push_back((f < r.frames_in ? "r" : "p") + std::to_string(f + 1));
    g.separator_before_col = r.frames_in;
    for (const auto& ex : r.examples) {
      std::vector<cv::Mat> truth, out;
      for (int f = 0; f < n && f < ex.truth.frames; ++f)
        truth.push_back(viz::rgb_to_mat(ex.truth.frame(f), ex.truth.height, ex.truth.width));
      for (int f = 0; f < n && f < ex.output.frames; ++f)
        out.push_back(viz::rgb_to_mat(ex.output.frame(f), ex.output.height, ex.output.width));
      rows.push_back(truth);
      rows.push_back(out);
      g.row_captions.push_back(ex.id + " truth");
      g.row_captions.push_back(ex.id + " model");
    }
    viz::save_image_grid(rows, g, dir / "psnr_examples.png");
    images.push_back("psnr_examples.png");
  }

  nlohmann::json j;
  j["data"] = data_description;
  j["clips"] = r.clips;
  j["resized_clips"] = r.resized;
  j["frames_in"] = r.frames_in;
  j["frames_out"] = r.frames_out;
  j["psnr_definition"] = "10*log10(1/MSE) over the whole frame, all channels, output clipped to [0,1]";
  j["capped_at_db"] = kPsnrCap;
  j["capped_values"] = r.model.capped;
  j["positions"] = nlohmann::json::array();
  for (int f = 0; f < n; ++f) {
    nlohmann::json pos = {{"frame", f + 1},
                          {"part", f < r.frames_in ? "reconstruction" : "prediction"},
                          {"model", {{"mean", r.model.mean[f]}, {"std", r.model.std[f]}}},
                          {"baseline", {{"mean", r.baseline.mean[f]}, {"std", r.baseline.std[f]}}},
                          {"clips", r.model.count[f]}};
    const int p = f - r.frames_in;
    if (p >= 0 && p < static_cast<int>(r.copy_last.mean.size()))
      pos["copy_last"] = {{"mean", r.copy_last.mean[p]}, {"std", r.copy_last.std[p]}};
    j["positions"].push_back(pos);
  }
  write_file_atomic(dir / "psnr.json", j.dump(2) + "\n");
  write_file_atomic(dir / "psnr.csv", t.to_csv());
  std::string md =
      "Data: " + data_description + ", " + std::to_string(r.clips) +
      " clips. PSNR = 10·log10(1/MSE) over the whole frame, all channels, on the output clipped to "
      "[0,1]; baselines: a constant frame of the per-channel mean colour of the " +
      std::to_string(r.frames_in) +
      " input frames, and (predicted frames) the last input frame copied. Mean ± "
      "std over clips.\n\n" +
      t.to_markdown();
  if (r.resized) md += "\n" + std::to_string(r.resized) + " clips were resized to the model's frame size.\n";
  write_file_atomic(dir / "psnr.md", md);
  ReportSection s;
  s.name = "psnr";
  s.title = "Reconstruction and prediction quality (paper Fig. 7)";
  s.order = 30;
  s.markdown = md;
  s.images.push_back({"psnr.png", "PSNR per frame position"});
  if (images.size() > 1) s.images.push_back({"psnr_examples.png", "examples: ground truth / model output"});
  write_report_section(dir, s);
  return t;
}

}  // namespace episodic::eval
