// episodic/robot/scene_object.h — where the object is in a still scene image
// when the user does not say.
//
// Usage:
//   cv::Mat scene = cv::imread("table.png");
//   if (auto obj = episodic::robot::find_salient_object(scene))
//     use(obj->center, obj->box);
//
// The most salient blob by colour contrast: the scene is blurred and turned
// into CIE Lab; the background colour is the median of the image border; the
// distance of every pixel to it is thresholded (Otsu, at least
// `min_contrast`); among the connected blobs the one with the largest summed
// contrast wins, blobs that touch the border counting a quarter (they are
// usually table edges or walls). A heuristic for a single object on a plain
// or textured table, as in the paper's pilot; give the object's position
// explicitly for cluttered scenes.
#pragma once

#include <optional>

#include <opencv2/core.hpp>

namespace episodic::robot {

struct SalientObjectOptions {
  /// Gaussian blur before measuring colour (pixels, sigma); removes texture.
  double blur_sigma = 2.0;
  /// Smallest Lab distance to the background colour that counts as object.
  double min_contrast = 18.0;
  /// Blobs smaller than this fraction of the image are ignored.
  double min_area_frac = 0.002;
  /// Width of the border strip that defines the background colour (pixels).
  int border_px = 4;
};

struct SceneObject {
  cv::Point2d center;   ///< centroid of the blob, pixels
  cv::Rect2d box;       ///< bounding box, pixels
  double contrast = 0;  ///< mean Lab distance of the blob to the background
};

/// image: CV_8UC3 BGR (or CV_8UC1), at least 8x8. std::nullopt when no blob
/// stands out. Throws episodic::Error for an empty or too small image.
std::optional<SceneObject> find_salient_object(const cv::Mat& image, const SalientObjectOptions& opt = {});

}  // namespace episodic::robot
