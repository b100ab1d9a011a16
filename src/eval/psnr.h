// episodic/eval/psnr.h — reconstruction / prediction quality per frame position (paper Fig. 7).
//
// Usage:
//   double db = episodic::psnr(output, truth, n);                  // util/psnr.h
//   episodic::eval::PsnrTable t(10);                                // 5 recon + 5 pred
//   t.add(frame_position, db);  ...
//   auto curve = t.summary();                                       // mean ± std per frame
//
// PSNR itself is util/psnr.h's (output clipped to [0, peak], 10·log10(peak² /
// MSE) over the whole frame; docs/evaluation.md). A perfect frame (MSE = 0)
// has infinite PSNR; the table caps it at kPsnrCap dB so means stay finite,
// and counts how often. Two baselines: the per-channel mean colour of the
// input frames (mean_colour_frame) at every position, and, for the predicted
// positions, the last input frame copied.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "util/psnr.h"
#include "video/clip.h"

namespace episodic::eval {

/// The per-channel mean colour of `frames` HWC RGB frames (each h*w*3 floats),
/// as a constant frame of the same size.
std::vector<float> mean_colour_frame(const std::vector<const float*>& frames, int height, int width);

struct PsnrCurve {
  std::vector<double> mean, std;  ///< per frame position (sample std, n − 1)
  std::vector<int64_t> count;     ///< clips per position
  int64_t capped = 0;             ///< values that hit kPsnrCap
};

/// PSNR values of many clips at `positions` frame positions.
class PsnrTable {
 public:
  explicit PsnrTable(int positions);
  /// Adds one value (dB); +inf is recorded as kPsnrCap.
  void add(int position, double db);
  PsnrCurve summary() const;
  int positions() const { return static_cast<int>(values_.size()); }

 private:
  std::vector<std::vector<double>> values_;
  int64_t capped_ = 0;
};

/// One example for the grids: frames as uint8 RGB [T, H, W, 3].
struct PsnrExample {
  std::string id;
  Clip truth;   ///< frames_in + frames_out ground-truth frames
  Clip output;  ///< frames_in reconstructed + frames_out predicted frames
};

/// Reconstruction and prediction quality of a model on a set of clips.
struct PsnrResult {
  int frames_in = 0, frames_out = 0;
  PsnrCurve model;     ///< frames_in + frames_out positions: reconstruction, then prediction
  PsnrCurve baseline;  ///< the mean colour of the input frames vs each ground-truth frame
  /// The last input frame copied vs each ground-truth future frame (the
  /// standard video-prediction baseline): frames_out positions, the predicted ones.
  PsnrCurve copy_last;
  std::vector<PsnrExample> examples;
  int64_t clips = 0, resized = 0;
};

}  // namespace episodic::eval
