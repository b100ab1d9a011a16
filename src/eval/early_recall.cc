#include "eval/early_recall.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <numeric>
#include <sstream>

#include "util/parallel_for.h"
#include "eval/pixel_baselines.h"
#include "eval/report.h"
#include "eval/retrieval_metrics.h"
#include "model/clip_tensor.h"
#include "util/error.h"
#include "video/frame_sequence.h"
#include "util/file_util.h"
#include "util/progress.h"
#include "viz/line_chart.h"

namespace episodic::eval {
namespace fs = std::filesystem;

std::vector<EarlyClip> read_early_clips(const std::vector<ClipInfo>& clips, int size, int threads,
                                        std::vector<std::string>* skipped) {
  std::vector<EarlyClip> out(clips.size());
  std::vector<std::string> why(clips.size());
  Progress bar("decode", static_cast<int64_t>(clips.size()), "clips");
  parallel_for(clips.size(), threads, [&](size_t i) {
    ReadFramesOptions r;
    r.fit_width = r.fit_height = size;
    r.start_s = clips[i].start_s;
    r.end_s = clips[i].end_s;
    try {
      out[i].frames = to_clip(read_all_frames(clips[i].source, r));
      out[i].id = clips[i].id;
      out[i].label = clips[i].label_index;
    } catch (const Error& e) {
      why[i] = e.what();
    }
    bar.advance(1);
  });
  bar.finish();
  std::vector<EarlyClip> kept;
  for (size_t i = 0; i < clips.size(); ++i) {
    if (!why[i].empty() || clips[i].label_index < 0) {
      if (skipped && !why[i].empty()) skipped->push_back(clips[i].id + ": " + why[i]);
      continue;
    }
    kept.push_back(std::move(out[i]));
  }
  return kept;
}

Clip observed_prefix(const Clip& c, double ratio, int n) {
  EPISODIC_CHECK(c.frames >= 1 && n >= 1, "prefix of a " << c.frames << "-frame clip");
  const int m = std::clamp(static_cast<int>(std::ceil(ratio * c.frames - 1e-9)), 1, c.frames);
  Clip out;
  out.frames = n;
  out.height = c.height;
  out.width = c.width;
  out.rgb.resize(out.frame_bytes() * n);
  for (int i = 0; i < n; ++i) {
    // sample_frame_indices' rounding, allowing m < n (frames repeat).
    const int k = n == 1 ? (m - 1) / 2
                         : static_cast<int>((static_cast<long long>(i) * (m - 1) * 2 + (n - 1)) /
                                            (2LL * (n - 1)));
    std::copy(c.frame(k), c.frame(k) + c.frame_bytes(), out.frame(i));
    out.source_frame_index.push_back(c.source_frame_index.empty() ? k : c.source_frame_index[k]);
  }
  return out;
}

namespace {

Clip still_of(const Clip& c, int n) {
  Clip out = observed_prefix(c, 0.0, 1);
  Clip rep;
  rep.frames = n;
  rep.height = c.height;
  rep.width = c.width;
  for (int i = 0; i < n; ++i) {
    rep.rgb.insert(rep.rgb.end(), out.rgb.begin(), out.rgb.end());
    rep.source_frame_index.push_back(out.source_frame_index[0]);
  }
  return rep;
}

std::vector<float> unit(std::vector<float> v) {
  double n = 0;
  for (float x : v) n += static_cast<double>(x) * x;
  const double inv = n > 0 ? 1.0 / std::sqrt(n) : 0.0;
  for (float& x : v) x = static_cast<float>(x * inv);
  return v;
}

double dot(const std::vector<float>& a, const std::vector<float>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += static_cast<double>(a[i]) * b[i];
  return s;
}

// descriptors[point][clip] (unit vectors); memory rows per clip: whole[clip] plus extra[clip].
struct Scores {
  std::vector<MeanStd> p1, map;
};

Scores score_points(const std::vector<std::vector<std::vector<float>>>& queries,
                    const std::vector<std::vector<std::vector<float>>>& memory_rows,
                    const std::vector<int>& labels, const std::vector<Fold>& folds, int top) {
  Scores s;
  for (size_t p = 0; p < queries.size(); ++p) {
    std::vector<double> p1s, maps;
    for (const Fold& f : folds) {
      double p1 = 0, ap = 0;
      for (int64_t q : f.query) {
        std::vector<std::pair<double, int64_t>> sims;
        for (int64_t m : f.memory) {
          double best = -2;
          for (const auto& row : memory_rows[m]) best = std::max(best, dot(queries[p][q], row));
          sims.emplace_back(-best, m);  // ascending = best first, ties to the lower index
        }
        const size_t n = std::min<size_t>(top, sims.size());
        std::partial_sort(sims.begin(), sims.begin() + n, sims.end());
        std::vector<int> hit;
        for (size_t k = 0; k < n; ++k) hit.push_back(labels[sims[k].second] == labels[q] ? 1 : 0);
        p1 += precision_first(hit);
        ap += average_precision_at(hit, top);
      }
      p1s.push_back(p1 / static_cast<double>(f.query.size()));
      maps.push_back(ap / static_cast<double>(f.query.size()));
    }
    s.p1.push_back(mean_std(p1s));
    s.map.push_back(mean_std(maps));
  }
  return s;
}

}  // namespace

EarlyRecallResult evaluate_early_recall(CompositeModel& model, const std::vector<EarlyClip>& clips,
                                        const EarlyRecallOptions& opt) {
  if (clips.size() < 2)
    throw Error("early recall needs at least 2 labelled clips, got " + std::to_string(clips.size()));
  model->eval();
  const int fin = static_cast<int>(model->options().frames_in());
  const int nf = static_cast<int>(model->options().frames_in() + model->options().frames_out());
  const size_t n = clips.size();
  EarlyRecallResult r;
  if (opt.still) r.points.push_back("one frame"), r.x.push_back(0.0);
  for (double rho : opt.ratios) {
    char b[16];
    std::snprintf(b, sizeof b, "%.1f", rho);
    r.points.push_back(b);
    r.x.push_back(rho);
  }
  auto query_clip = [&](size_t p, size_t i) {
    return opt.still && p == 0 ? still_of(clips[i].frames, nf) : observed_prefix(clips[i].frames, r.x[p], nf);
  };
  // Latents of a list of clips, in batches.
  auto encode = [&](const std::vector<Clip>& cs) {
    std::vector<std::vector<float>> out;
    torch::NoGradGuard ng;
    for (size_t b = 0; b < cs.size(); b += static_cast<size_t>(opt.batch)) {
      std::vector<torch::Tensor> in;
      for (size_t i = b; i < std::min(cs.size(), b + opt.batch); ++i)
        in.push_back(clip_to_tensor(cs[i]).slice(0, 0, fin));
      torch::Tensor v = model->encode(torch::stack(in)).to(torch::kCPU, torch::kFloat32).contiguous();
      for (int64_t k = 0; k < v.size(0); ++k)
        out.push_back(unit(std::vector<float>(v[k].data_ptr<float>(), v[k].data_ptr<float>() + v.size(1))));
    }
    return out;
  };
  PixelOptions po;
  po.size = opt.pixel_size;
  po.frames_in = fin;

  std::vector<std::vector<std::vector<float>>> q_model(r.points.size()), q_diff(r.points.size());
  Progress bar("early recall", static_cast<int64_t>(r.points.size() + 1), "points");
  for (size_t p = 0; p < r.points.size(); ++p) {
    std::vector<Clip> cs;
    for (size_t i = 0; i < n; ++i) cs.push_back(query_clip(p, i));
    q_model[p] = encode(cs);
    for (const Clip& c : cs)
      q_diff[p].push_back(unit(pixel_descriptor(c, PixelDescriptor::kDifferences, po)));
    bar.advance(1);
  }
  // Memory rows: whole clips (ρ = 1), and with the prefixes.
  std::vector<Clip> whole;
  for (size_t i = 0; i < n; ++i) whole.push_back(observed_prefix(clips[i].frames, 1.0, nf));
  const auto whole_latent = encode(whole);
  std::vector<std::vector<std::vector<float>>> mem_model(n), mem_prefix(n), mem_diff(n);
  for (size_t i = 0; i < n; ++i) {
    mem_model[i] = {whole_latent[i]};
    mem_prefix[i] = {whole_latent[i]};
    mem_diff[i] = {unit(pixel_descriptor(whole[i], PixelDescriptor::kDifferences, po))};
  }
  for (double rho : opt.memory_prefixes) {
    std::vector<Clip> cs;
    for (size_t i = 0; i < n; ++i) cs.push_back(observed_prefix(clips[i].frames, rho, nf));
    const auto v = encode(cs);
    for (size_t i = 0; i < n; ++i) mem_prefix[i].push_back(v[i]);
  }
  bar.finish();

  std::vector<int> labels;
  int classes = 0;
  for (const auto& c : clips) labels.push_back(c.label), classes = std::max(classes, c.label + 1);
  const auto folds = make_folds(static_cast<int64_t>(n), opt.folds);
  RetrievalOptions ro;
  ro.top = opt.top;
  r.chance = chance_level(labels, folds, ro);
  r.clips = static_cast<int64_t>(n);
  r.classes = classes;
  auto add = [&](const std::string& name, const Scores& s) { r.curves.push_back({name, s.p1, s.map}); };
  add("Deep Episodic Memory", score_points(q_model, mem_model, labels, folds, opt.top));
  if (!opt.memory_prefixes.empty()) {
    std::string pre;
    for (double x : opt.memory_prefixes) {
      char b[16];
      std::snprintf(b, sizeof b, "%s%.1f", pre.empty() ? "" : ", ", x);
      pre += b;
    }
    add("Deep Episodic Memory + prefix latents (" + pre + ")",
        score_points(q_model, mem_prefix, labels, folds, opt.top));
  }
  add("frame differences", score_points(q_diff, mem_diff, labels, folds, opt.top));
  return r;
}

std::string early_recall_markdown(const EarlyRecallResult& r, const EarlyRecallOptions& opt) {
  std::ostringstream os;
  os << "| observed ρ |";
  for (const auto& c : r.curves) os << " " << c.method << " P@1 | mAP@" << opt.top << " |";
  os << "\n|---|";
  for (size_t i = 0; i < r.curves.size(); ++i) os << "---|---|";
  os << "\n";
  for (size_t p = 0; p < r.points.size(); ++p) {
    os << "| " << r.points[p] << " |";
    for (const auto& c : r.curves)
      os << " " << format_percent(c.p1[p]) << " | " << format_percent(c.map[p]) << " |";
    os << "\n";
  }
  os << "\nchance level (class prior): P@1 " << format_percent(r.chance.precision_first) << " %, mAP@"
     << opt.top << " " << format_percent(r.chance.map) << " %; " << r.clips << " clips, " << r.classes
     << " classes, " << opt.folds.folds << " folds of "
     << static_cast<int>(std::lround(100 * opt.folds.memory_fraction)) << " % memory (seed " << opt.folds.seed
     << ")\n";
  return os.str();
}

void write_early_recall(const EarlyRecallResult& r, const EarlyRecallOptions& opt, const fs::path& dir) {
  fs::create_directories(dir);
  std::string md = "# Early recall\n\n" + (r.description.empty() ? "" : r.description + "\n\n") +
                   "Values in %, mean ± std over folds.\n\n" + early_recall_markdown(r, opt);
  write_file_atomic(dir / "early.md", md);
  std::ostringstream csv;
  csv << "method,point,ratio,p1_mean,p1_std,map_mean,map_std\n";
  nlohmann::json j;
  j["description"] = r.description;
  j["top"] = opt.top;
  j["folds"] = {
      {"folds", opt.folds.folds}, {"memory_fraction", opt.folds.memory_fraction}, {"seed", opt.folds.seed}};
  j["chance"] = {{"p1", r.chance.precision_first.mean}, {"map", r.chance.map.mean}};
  j["points"] = r.points;
  j["curves"] = nlohmann::json::array();
  std::vector<viz::Series> series;
  const cv::Scalar colours[] = {cv::Scalar(180, 80, 30), cv::Scalar(40, 150, 40), cv::Scalar(30, 30, 200)};
  for (size_t c = 0; c < r.curves.size(); ++c) {
    const auto& cu = r.curves[c];
    nlohmann::json jc = {
        {"method", cu.method}, {"p1", nlohmann::json::array()}, {"map", nlohmann::json::array()}};
    viz::Series sp{cu.method + " P@1", r.x, {}}, sm{cu.method + " mAP@" + std::to_string(opt.top), r.x, {}};
    for (size_t p = 0; p < r.points.size(); ++p) {
      char line[512];
      std::snprintf(line, sizeof line, "\"%s\",%s,%.2f,%.6f,%.6f,%.6f,%.6f\n", cu.method.c_str(),
                    r.points[p].c_str(), r.x[p], cu.p1[p].mean, cu.p1[p].std, cu.map[p].mean, cu.map[p].std);
      csv << line;
      jc["p1"].push_back({{"mean", cu.p1[p].mean}, {"std", cu.p1[p].std}});
      jc["map"].push_back({{"mean", cu.map[p].mean}, {"std", cu.map[p].std}});
      sp.y.push_back(100 * cu.p1[p].mean);
      sm.y.push_back(100 * cu.map[p].mean);
    }
    sp.markers = sm.markers = true;
    sm.style = viz::LineStyle::kDashed;
    sp.colour = sm.colour = colours[c % 3];
    series.push_back(sp);
    series.push_back(sm);
    j["curves"].push_back(jc);
  }
  viz::Series chance{
      "chance P@1", {0.0, 1.0}, {100 * r.chance.precision_first.mean, 100 * r.chance.precision_first.mean}};
  chance.style = viz::LineStyle::kDashed;
  chance.colour = cv::Scalar(128, 128, 128);
  series.push_back(chance);
  write_file_atomic(dir / "early.csv", csv.str());
  write_file_atomic(dir / "early.json", j.dump(1) + "\n");
  viz::LineChartOptions lo;
  lo.title = "early recall: P@1 (solid), mAP@" + std::to_string(opt.top) +
             " (dashed); rho = 0: one still frame";
  lo.x_label = "observed share of the clip (rho)";
  lo.y_label = "%";
  lo.x_min = 0;
  lo.x_max = 1;
  lo.y_min = 0;
  lo.width = 900;
  lo.height = 560;
  viz::save_line_chart(series, lo, dir / "early.png");
  // A section of the folder's report page (eval/report.h), beside retrieval and PSNR.
  ReportSection sec;
  sec.name = "early-recall";
  sec.title = "Early recall (queries cut to their first rho)";
  sec.order = 30;
  sec.markdown = (r.description.empty() ? "" : r.description + "\n\n") +
                 "Memory: whole clips; queries: their first rho of frames, or one still frame (rho = 0). "
                 "Values in %, mean ± std over folds.\n\n" +
                 early_recall_markdown(r, opt);
  sec.images = {{"early.png", "P@1 (solid) and mAP@" + std::to_string(opt.top) + " (dashed) against rho"}};
  write_report_section(dir, sec);
}

}  // namespace episodic::eval
