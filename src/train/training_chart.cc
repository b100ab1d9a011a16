#include "train/training_chart.h"

#include "util/error.h"
#include "viz/draw_util.h"
#include "viz/line_chart.h"

namespace episodic {
namespace {

std::vector<double> to_vector(const nlohmann::json& a) {
  std::vector<double> v;
  for (const auto& x : a) v.push_back(x.is_number() ? x.get<double>() : NAN);
  return v;
}

double mean_of(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? NAN : s / static_cast<double>(v.size());
}

}  // namespace

cv::Mat render_training_chart(const std::vector<nlohmann::json>& records) {
  using viz::Series;
  Series train{"train loss", {}, {}}, val{"validation loss", {}, {}};
  Series psnr_r{"reconstruction", {}, {}}, psnr_p{"prediction", {}, {}},
      psnr_b{"mean-colour baseline", {}, {}};
  psnr_b.style = viz::LineStyle::kDashed;
  val.markers = psnr_r.markers = psnr_p.markers = psnr_b.markers = true;
  const nlohmann::json* last_val = nullptr;
  for (const auto& r : records) {
    const double step = r.at("step").get<double>();
    const std::string kind = r.at("kind").get<std::string>();
    if (kind == "train") {
      train.x.push_back(step);
      train.y.push_back(r.at("loss").get<double>());
    } else if (kind == "val") {
      val.x.push_back(step);
      val.y.push_back(r.at("loss").get<double>());
      psnr_r.x.push_back(step);
      psnr_r.y.push_back(mean_of(to_vector(r.at("psnr_recon"))));
      psnr_p.x.push_back(step);
      psnr_p.y.push_back(mean_of(to_vector(r.at("psnr_pred"))));
      psnr_b.x.push_back(step);
      psnr_b.y.push_back(mean_of(to_vector(r.at("psnr_baseline"))));
      last_val = &r;
    }
  }
  if (train.x.empty() && val.x.empty()) throw Error("no training or validation records to chart");

  viz::LineChartOptions o;
  o.width = 640;
  o.height = 460;
  o.x_label = "step";

  o.title = "loss";
  o.y_label = "loss";
  o.log_y = true;
  cv::Mat loss_img = viz::render_line_chart({train, val}, o);

  o.title = "validation PSNR (mean over frames)";
  o.y_label = "PSNR [dB]";
  o.log_y = false;
  cv::Mat psnr_img = viz::render_line_chart({psnr_r, psnr_p, psnr_b}, o);

  std::vector<Series> per_frame;
  o.x_label = "frame (1-5 reconstructed, 6-10 predicted)";
  if (last_val != nullptr) {
    Series r{"reconstruction", {}, to_vector(last_val->at("psnr_recon"))};
    Series p{"prediction", {}, to_vector(last_val->at("psnr_pred"))};
    Series b{"mean-colour baseline", {}, to_vector(last_val->at("psnr_baseline"))};
    r.band = to_vector(last_val->value("psnr_recon_std", nlohmann::json::array()));
    p.band = to_vector(last_val->value("psnr_pred_std", nlohmann::json::array()));
    if (r.band.size() != r.y.size()) r.band.clear();
    if (p.band.size() != p.y.size()) p.band.clear();
    for (size_t i = 0; i < r.y.size(); ++i) r.x.push_back(static_cast<double>(i + 1));
    for (size_t i = 0; i < p.y.size(); ++i) p.x.push_back(static_cast<double>(r.y.size() + i + 1));
    for (size_t i = 0; i < b.y.size(); ++i) b.x.push_back(static_cast<double>(i + 1));
    r.markers = p.markers = b.markers = true;
    b.style = viz::LineStyle::kDashed;
    r.colour = viz::palette_colour(0);
    p.colour = viz::palette_colour(1);
    b.colour = viz::palette_colour(2);
    per_frame = {r, p, b};
    o.title = "PSNR per frame, step " + std::to_string(last_val->at("step").get<int64_t>());
  } else {
    o.title = "PSNR per frame (no validation yet)";
  }
  cv::Mat frame_img = viz::render_line_chart(per_frame, o);

  cv::Mat out;
  cv::hconcat(std::vector<cv::Mat>{loss_img, psnr_img, frame_img}, out);
  return out;
}

void save_training_chart(const std::vector<nlohmann::json>& records, const std::filesystem::path& png) {
  viz::save_png(render_training_chart(records), png);
}

}  // namespace episodic
