// episodic/viz/draw_util.h — small drawing primitives shared by the viz charts.
//
// Usage:
//   cv::Mat img(400, 600, CV_8UC3, cv::Scalar(255, 255, 255));
//   episodic::viz::draw_text(img, "PSNR", {10, 20}, 0.5, episodic::viz::kBlack);
//   episodic::viz::draw_text_vertical(img, "dB", {5, 200}, 0.5, episodic::viz::kBlack);
//   episodic::viz::save_png(img, "out/chart.png");   // atomic, throws naming the file
//
// All images are 8-bit BGR (OpenCV's order). Text uses OpenCV's Hershey
// simplex font, so nothing beyond OpenCV is needed to render.
#pragma once

#include <opencv2/core.hpp>

#include <filesystem>
#include <string>

namespace episodic::viz {

inline const cv::Scalar kBlack(0, 0, 0);
inline const cv::Scalar kWhite(255, 255, 255);
inline const cv::Scalar kGrid(225, 225, 225);

/// The i-th colour of a 10-colour qualitative palette (matplotlib "tab10"),
/// BGR; i wraps around.
cv::Scalar palette_colour(int i);

/// Size in pixels of `text` at font `scale` (Hershey simplex, thickness 1),
/// including the descender.
cv::Size text_size(const std::string& text, double scale, int thickness = 1);

/// Font scale at which a line of text is `pixel_height` pixels tall.
double font_scale_for_height(double pixel_height);

/// Draws `text` with its baseline-left corner at `org` (OpenCV convention).
void draw_text(cv::Mat& img, const std::string& text, cv::Point org, double scale, const cv::Scalar& colour,
               int thickness = 1);

/// Draws `text` rotated 90° counter-clockwise (reading bottom to top), so
/// that the text's box has its top-left corner at `top_left`. Clipped to img.
void draw_text_vertical(cv::Mat& img, const std::string& text, cv::Point top_left, double scale,
                        const cv::Scalar& colour, int thickness = 1);

/// Shortens `text` to at most `max_px` pixels wide at `scale`, ending with
/// ".." when cut.
std::string fit_text(const std::string& text, double scale, int max_px);

/// Formats a tick value compactly ("0.5", "12", "1e-05").
std::string format_tick(double v);

/// Writes img as PNG atomically (temporary name, rename). Creates parent
/// folders. Throws episodic::Error naming the path when encoding or writing
/// fails or img is empty.
void save_png(const cv::Mat& img, const std::filesystem::path& path);

}  // namespace episodic::viz
