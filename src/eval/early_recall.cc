#include "eval/early_recall.h"

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <numeric>
#include <set>
#include <cstring>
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
#include "viz/image_grid.h"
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

// Unit-length latents of `clips` (their first frames_in frames), in batches.
std::vector<std::vector<float>> unit_latents(CompositeModel& model, const std::vector<Clip>& clips,
                                             int frames_in, int batch) {
  std::vector<std::vector<float>> out;
  torch::NoGradGuard ng;
  for (size_t b = 0; b < clips.size(); b += static_cast<size_t>(batch)) {
    std::vector<torch::Tensor> in;
    for (size_t i = b; i < std::min(clips.size(), b + static_cast<size_t>(batch)); ++i)
      in.push_back(clip_to_tensor(clips[i]).slice(0, 0, frames_in));
    torch::Tensor v = model->encode(torch::stack(in)).to(torch::kCPU, torch::kFloat32).contiguous();
    for (int64_t k = 0; k < v.size(0); ++k)
      out.push_back(unit(std::vector<float>(v[k].data_ptr<float>(), v[k].data_ptr<float>() + v.size(1))));
  }
  return out;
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
  auto encode = [&](const std::vector<Clip>& cs) { return unit_latents(model, cs, fin, opt.batch); };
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

// ---- Still frames, recalled by object ----

std::map<std::string, std::string> read_clip_objects(const fs::path& root, std::string* source) {
  std::map<std::string, std::string> out;
  const fs::path synth = root / "episodic-synth.json";
  if (fs::exists(synth)) {
    const auto j = nlohmann::json::parse(read_file(synth), nullptr, false);
    if (j.is_discarded()) throw Error("'" + synth.string() + "': not valid JSON");
    for (const auto& c : j.value("clips", nlohmann::json::array()))
      if (c.contains("object_names") && c["object_names"].is_array() && !c["object_names"].empty())
        out[c.at("id").get<std::string>()] = c["object_names"][0].get<std::string>();
    if (out.empty())
      throw Error("'" + synth.string() +
                  "' names no objects (written before object names were recorded): write the dataset again "
                  "into a new folder with `episodic dataset synth`");
    if (source) *source = synth.string() + " (object_names)";
    return out;
  }
  bool any = false;
  for (const char* split : {"train", "validation"}) {
    const fs::path f = root / (std::string("something-something-v2-") + split + ".json");
    if (!fs::exists(f)) continue;
    any = true;
    const auto j = nlohmann::json::parse(read_file(f), nullptr, false);
    if (j.is_discarded() || !j.is_array()) throw Error("'" + f.string() + "': not a JSON array of clips");
    for (const auto& c : j) {
      if (!c.contains("placeholders") || !c["placeholders"].is_array() || c["placeholders"].empty()) continue;
      std::string name = c["placeholders"][0].get<std::string>();
      for (char& ch : name) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
      for (const char* article : {"a ", "an ", "the "})
        if (name.rfind(article, 0) == 0) name = name.substr(std::strlen(article));
      out[c.at("id").get<std::string>()] = name;
    }
  }
  if (out.empty())
    throw Error("'" + root.string() + "': no object names (" +
                (any ? std::string("its something-something-v2-*.json have no \"placeholders\"")
                     : std::string("neither episodic-synth.json nor something-something-v2-*.json")) +
                "); still-frame recall scores a match by the object a clip shows");
  if (source) *source = (root / "something-something-v2-*.json").string() + " (placeholders)";
  return out;
}

namespace {

// HSV histogram of an RGB frame, 8 × 4 × 4 bins, square-rooted, unit length.
std::vector<float> colour_histogram(const Clip& c, int t) {
  cv::Mat rgb(c.height, c.width, CV_8UC3, const_cast<uint8_t*>(c.frame(t))), hsv;
  cv::cvtColor(rgb, hsv, cv::COLOR_RGB2HSV);
  std::vector<float> h(8 * 4 * 4, 0.f);
  for (int y = 0; y < hsv.rows; ++y)
    for (int x = 0; x < hsv.cols; ++x) {
      const cv::Vec3b v = hsv.at<cv::Vec3b>(y, x);
      const int hb = std::min(7, v[0] * 8 / 180), sb = v[1] / 64, vb = v[2] / 64;
      h[static_cast<size_t>((hb * 4 + sb) * 4 + vb)] += 1.f;
    }
  for (float& x : h) x = std::sqrt(x);
  return unit(std::move(h));
}

}  // namespace

StillRecallResult evaluate_still_recall(CompositeModel& model, const std::vector<EarlyClip>& clips,
                                        const StillRecallOptions& opt) {
  if (clips.size() < 2)
    throw Error("still-frame recall needs at least 2 clips with object names, got " +
                std::to_string(clips.size()));
  model->eval();
  const int fin = static_cast<int>(model->options().frames_in());
  const int nf = static_cast<int>(model->options().frames_in() + model->options().frames_out());
  const size_t n = clips.size();
  auto encode = [&](const std::vector<Clip>& cs) { return unit_latents(model, cs, fin, opt.batch); };
  PixelOptions po;
  po.size = opt.pixel_size;
  po.frames_in = 1;
  std::vector<Clip> stills, whole;
  for (size_t i = 0; i < n; ++i) {
    stills.push_back(still_of(clips[i].frames, nf));
    whole.push_back(observed_prefix(clips[i].frames, 1.0, nf));
  }
  Progress bar("still recall", 3, "steps");
  const auto q_model = encode(stills);
  bar.advance(1);
  const auto m_model = encode(whole);
  bar.advance(1);
  std::vector<std::vector<float>> q_pix(n), m_pix(n), q_hist(n), m_hist(n);
  parallel_for(n, 0, [&](size_t i) {
    q_pix[i] = unit(pixel_descriptor(stills[i], PixelDescriptor::kConcat, po));
    m_pix[i] = unit(pixel_descriptor(whole[i], PixelDescriptor::kConcat, po));  // its first frame
    q_hist[i] = colour_histogram(stills[i], 0);
    m_hist[i] = colour_histogram(whole[i], 0);
  });
  bar.advance(1);
  bar.finish();

  std::vector<int> labels;
  for (const auto& c : clips) labels.push_back(c.label);
  const auto folds = make_folds(static_cast<int64_t>(n), opt.folds);
  RetrievalOptions ro;
  ro.top = opt.top;
  StillRecallResult r;
  r.chance = chance_level(labels, folds, ro);
  r.clips = static_cast<int64_t>(n);
  r.objects = static_cast<int64_t>(std::set<int>(labels.begin(), labels.end()).size());
  struct M {
    std::string name;
    const std::vector<std::vector<float>>*q, *m;
  };
  const std::vector<M> methods = {
      {"Deep Episodic Memory (latent of the still frame)", &q_model, &m_model},
      {"raw pixels of the frame (" + std::to_string(opt.pixel_size) + "²)", &q_pix, &m_pix},
      {"colour histogram of the frame (HSV 8×4×4)", &q_hist, &m_hist}};
  for (const M& m : methods) {
    std::vector<std::vector<std::vector<float>>> mem(n);
    for (size_t i = 0; i < n; ++i) mem[i] = {(*m.m)[i]};
    const Scores s = score_points({*m.q}, mem, labels, folds, opt.top);
    r.rows.push_back({m.name, s.p1[0], s.map[0]});
  }
  // Examples from the first fold: each method's top match.
  const Fold& f0 = folds.front();
  for (size_t e = 0; e < std::min<size_t>(static_cast<size_t>(opt.examples), f0.query.size()); ++e) {
    const int64_t q = f0.query[e * f0.query.size() / std::min<size_t>(opt.examples, f0.query.size())];
    StillRecallResult::Example ex;
    ex.query = viz::rgb_to_mat(stills[q].frame(0), stills[q].height, stills[q].width);
    for (const M& m : methods) {
      int64_t best = -1;
      double best_s = -2;
      for (int64_t k : f0.memory) {
        const double d = dot((*m.q)[q], (*m.m)[k]);
        if (d > best_s) best_s = d, best = k;
      }
      ex.matches.push_back(viz::rgb_to_mat(whole[best].frame(0), whole[best].height, whole[best].width));
      ex.same.push_back(labels[best] == labels[q]);
    }
    r.examples.push_back(std::move(ex));
  }
  return r;
}

std::string still_recall_markdown(const StillRecallResult& r, const StillRecallOptions& opt) {
  std::ostringstream os;
  os << "| method | same object P@1 | mAP@" << opt.top << " |\n|---|--:|--:|\n";
  for (const auto& row : r.rows)
    os << "| " << row.method << " | " << format_percent(row.p1) << " | " << format_percent(row.map) << " |\n";
  os << "| chance (object prior) | " << format_percent(r.chance.precision_first) << " | "
     << format_percent(r.chance.map) << " |\n\n"
     << r.clips << " clips, " << r.objects << " objects, " << opt.folds.folds << " folds of "
     << static_cast<int>(std::lround(100 * opt.folds.memory_fraction)) << " % memory (seed " << opt.folds.seed
     << ")\n";
  return os.str();
}

void write_still_recall(const StillRecallResult& r, const StillRecallOptions& opt, const fs::path& dir) {
  fs::create_directories(dir);
  const std::string intro =
      "Queries: the first frame of each query clip, alone (the scene before the action). Memory: whole "
      "clips. A match counts when the recalled episode shows the same manipulated object. Values in %, "
      "mean ± std over folds.\n\n";
  write_file_atomic(dir / "still.md", "# Still frames, recalled by object\n\n" +
                                          (r.description.empty() ? "" : r.description + "\n\n") + intro +
                                          still_recall_markdown(r, opt));
  std::ostringstream csv;
  csv << "method,p1_mean,p1_std,map_mean,map_std\n";
  nlohmann::json j;
  j["description"] = r.description;
  j["top"] = opt.top;
  j["clips"] = r.clips;
  j["objects"] = r.objects;
  j["folds"] = {
      {"folds", opt.folds.folds}, {"memory_fraction", opt.folds.memory_fraction}, {"seed", opt.folds.seed}};
  j["chance"] = {{"p1", r.chance.precision_first.mean}, {"map", r.chance.map.mean}};
  j["methods"] = nlohmann::json::array();
  for (const auto& row : r.rows) {
    char line[512];
    std::snprintf(line, sizeof line, "\"%s\",%.6f,%.6f,%.6f,%.6f\n", row.method.c_str(), row.p1.mean,
                  row.p1.std, row.map.mean, row.map.std);
    csv << line;
    j["methods"].push_back({{"method", row.method},
                            {"p1", {{"mean", row.p1.mean}, {"std", row.p1.std}}},
                            {"map", {{"mean", row.map.mean}, {"std", row.map.std}}}});
  }
  write_file_atomic(dir / "still.csv", csv.str());
  write_file_atomic(dir / "still.json", j.dump(1) + "\n");
  ReportSection sec;
  sec.name = "still-recall";
  sec.title = "Still frames, recalled by object";
  sec.order = 31;
  sec.markdown = (r.description.empty() ? "" : r.description + "\n\n") + intro +
                 still_recall_markdown(r, opt);
  if (!r.examples.empty()) {
    // One row per example: the query frame, then each method's top match,
    // framed green when it shows the same object and red when not.
    std::vector<std::vector<cv::Mat>> rows;
    viz::GridOptions go;
    go.title = "still queries, top matches";
    go.col_captions = {"query", "latent", "pixels", "histogram"};
    go.cell_width = go.cell_height = 128;
    for (const auto& ex : r.examples) {
      std::vector<cv::Mat> cells = {ex.query};
      for (size_t m = 0; m < ex.matches.size(); ++m) {
        cv::Mat c;
        cv::resize(ex.matches[m], c, cv::Size(128, 128 * ex.matches[m].rows / ex.matches[m].cols), 0, 0,
                   cv::INTER_NEAREST);
        cv::rectangle(c, {0, 0}, {c.cols - 1, c.rows - 1},
                      ex.same[m] ? cv::Scalar(40, 170, 40) : cv::Scalar(40, 40, 210), 4);
        cells.push_back(c);
      }
      cv::resize(cells[0], cells[0], cv::Size(128, 128 * cells[0].rows / cells[0].cols), 0, 0,
                 cv::INTER_NEAREST);
      rows.push_back(std::move(cells));
    }
    viz::save_image_grid(rows, go, dir / "still.png");
    sec.images = {{"still.png", "still-frame queries and each method's top match (green: the same object)"}};
  }
  write_report_section(dir, sec);
}

}  // namespace episodic::eval
