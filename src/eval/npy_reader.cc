#include "eval/npy_reader.h"

#include <algorithm>

#include "util/error.h"
#include "util/npy.h"

namespace episodic::eval {

cv::Mat read_npy_matrix(const std::filesystem::path& path) {
  const NpyArray a = read_npy(path);
  if (a.shape.empty()) throw Error("'" + path.string() + "': scalar array, expected [frames, features]");
  int64_t rows = a.shape.size() == 1 ? 1 : a.shape[0], cols = a.shape.size() == 1 ? a.shape[0] : 1;
  for (size_t i = 1; i < a.shape.size(); ++i) cols *= a.shape[i];
  cv::Mat out(static_cast<int>(rows), static_cast<int>(cols), CV_32F);
  std::copy(a.data.begin(), a.data.end(), out.ptr<float>(0));
  return out;
}

cv::Mat read_feature_file(const std::filesystem::path& dir, const std::string& clip_id) {
  std::string name = clip_id;
  for (char& c : name)
    if (c == '/') c = '_';
  const auto p = dir / (name + ".npy");
  if (!std::filesystem::exists(p))
    throw Error("features for clip '" + clip_id + "': expected the file '" + p.string() + "'");
  return read_npy_matrix(p);
}

}  // namespace episodic::eval
