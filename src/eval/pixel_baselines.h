// episodic/eval/pixel_baselines.h — cheap pixel descriptors a reviewer asks for.
//
// Usage:
//   episodic::eval::PixelOptions opt;            // 16×16, the 5 input frames
//   std::vector<float> d = episodic::eval::pixel_descriptor(clip, PixelDescriptor::kConcat, opt);
//
// All three work on the encoder's input frames (the first opt.frames_in of
// the clip), each resized to opt.size × opt.size with area averaging, RGB
// scaled to [0,1]:
// * kConcat:      the frames concatenated, frames_in·size²·3 values;
// * kMeanFrame:   the mean of the frames, size²·3 values;
// * kDifferences: the frames_in − 1 differences of consecutive frames
//                 (signed), (frames_in − 1)·size²·3 values;
// * kNormDifferences: the same differences after the per-frame
//                 standardisation of the models' input_norm "frame" (each
//                 frame's channels brought to the clip's average mean and
//                 standard deviation): the recipes' front end against
//                 exposure drift, given to the hand-made descriptor too.
// Evaluated raw and after a PCA fitted on the memory split.
// Torch-free; thread-safe.
#pragma once

#include <string>
#include <vector>

#include "video/clip.h"

namespace episodic::eval {

enum class PixelDescriptor { kConcat, kMeanFrame, kDifferences, kNormDifferences };

struct PixelOptions {
  int size = 16;      ///< side of the downsampled frame
  int frames_in = 5;  ///< input frames the descriptor sees
};

/// Throws episodic::Error for a clip with fewer than opt.frames_in frames
/// (or, for the differences, fewer than 2).
std::vector<float> pixel_descriptor(const Clip& clip, PixelDescriptor kind, const PixelOptions& opt);

/// The opt.frames_in input frames downsampled: [frames][size·size·3] RGB in [0,1].
std::vector<std::vector<float>> downsampled_frames(const Clip& clip, const PixelOptions& opt);

std::string pixel_descriptor_name(PixelDescriptor kind, const PixelOptions& opt);

}  // namespace episodic::eval
