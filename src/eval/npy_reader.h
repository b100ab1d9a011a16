// episodic/eval/npy_reader.h — reads user-supplied per-frame features (.npy).
//
// Usage:
//   cv::Mat f = episodic::eval::read_npy_matrix("features/clip-17.npy");  // [T, D] CV_32F
//   cv::Mat f = episodic::eval::read_feature_file(dir, "clip-17");       // dir/clip-17.npy
//
// Accepts what util/npy.h reads (NumPy format 1.0/2.0/3.0, C-order
// little-endian float32 or float64), 1-D (read as one row) or 2-D; higher
// dimensions are flattened after the first. This is how features
// computed elsewhere (e.g. VGG-16 fc1 or ResNet-50 activations of each frame,
// made with weights the user has) enter the Fisher-vector and composite-LSTM
// baselines. Throws episodic::Error naming the file for anything else.
#pragma once

#include <opencv2/core.hpp>

#include <filesystem>
#include <string>

namespace episodic::eval {

cv::Mat read_npy_matrix(const std::filesystem::path& path);

/// dir / (id + ".npy"), with '/' in ids replaced by '_'. Throws naming the
/// expected file when it is missing.
cv::Mat read_feature_file(const std::filesystem::path& dir, const std::string& clip_id);

}  // namespace episodic::eval
