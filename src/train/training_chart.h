// episodic/train/training_chart.h — the picture of a training run.
//
// Usage:
//   auto records = episodic::read_metrics("runs/x/metrics.jsonl");
//   episodic::save_training_chart(records, "runs/x/training.png");
//   // or: `episodic train report runs/x`
//
// One PNG with three panels side by side:
//  1. training loss (every logged window) and validation loss over steps
//     (log scale);
//  2. validation PSNR over steps: mean over the reconstructed frames, mean
//     over the predicted frames, and the mean-colour baseline;
//  3. PSNR per frame position at the last validation: frames 1..5
//     reconstructed, 6..10 predicted (± std over clips, shaded), the baseline
//     dashed.
// Throws Error when `records` hold no training or validation record.
// No libtorch.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <vector>

#include <opencv2/core.hpp>

namespace episodic {

/// The chart as an 8-bit BGR image.
cv::Mat render_training_chart(const std::vector<nlohmann::json>& records);
/// render_training_chart, written atomically as PNG.
void save_training_chart(const std::vector<nlohmann::json>& records, const std::filesystem::path& png);

}  // namespace episodic
