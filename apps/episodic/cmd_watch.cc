// `episodic watch` (memorise a long video or a live stream) and `episodic eval watch`
// (its boundaries and recalls against the true ones). Design: docs/watch.md.
#include <nlohmann/json.hpp>

#include <cstdio>
#include <iostream>
#include <map>
#include <sstream>

#include "apps/episodic/commands.h"
#include "data/clip_list.h"
#include "eval/early_recall.h"
#include "eval/report.h"
#include "model/checkpoint.h"
#include "memory/episode_json.h"
#include "memory/memory.h"
#include "stream/watch.h"
#include "stream/watch_score.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/stop_signal.h"

namespace episodic::cli {
namespace {

nlohmann::json watch_episode_json(const WatchEpisode& e) {
  nlohmann::json j;
  j["type"] = "episode";
  j["source"] = e.source;
  j["start_s"] = e.start_s;
  j["end_s"] = e.end_s;
  j["stream_start_s"] = e.segment.start_s;
  j["stream_end_s"] = e.segment.end_s;
  j["start_frame"] = e.start_frame;
  j["end_frame"] = e.end_frame;
  j["stored"] = e.id >= 0;
  j["id"] = e.id >= 0 ? nlohmann::json(e.id) : nlohmann::json(nullptr);
  j["matches"] = matches_json(e.matches);
  return j;
}

// One `{"type":"alert",...}` line: a saved alert the new episode matched.
nlohmann::json watch_alert_json(const WatchEpisode& e, const AlertHit& h) {
  return {{"type", "alert"},          {"alert", h.name},  {"score", h.score},
          {"min_score", h.min_score}, {"id", e.id},       {"source", e.source},
          {"start_s", e.start_s},     {"end_s", e.end_s}, {"start_frame", e.start_frame},
          {"end_frame", e.end_frame}};
}

struct WatchArgs {
  std::string source, model, memory, metric = "cosine";
  bool json = false;
  WatchOptions opt;
};

void run_watch(WatchArgs& a) {
  a.opt.recall_options.metric = metric_from_string(a.metric);
  a.opt.recall_options.key_frames = false;
  StopSignal stop("\nstopping after this episode; signal again to quit now\n");
  a.opt.stop = &stop.flag();
  a.opt.progress = true;
  a.opt.on_episode = [&a](const WatchEpisode& e) {
    if (a.json) {
      std::cout << watch_episode_json(e).dump() << "\n";
      for (const AlertHit& h : e.alerts) std::cout << watch_alert_json(e, h).dump() << "\n";
      std::cout << std::flush;
      return;
    }
    std::printf("episode %s  %.2f-%.2f s  frames %lld-%lld  %s\n",
                e.id >= 0 ? std::to_string(e.id).c_str() : "-", e.start_s, e.end_s,
                static_cast<long long>(e.start_frame), static_cast<long long>(e.end_frame),
                e.id >= 0 ? "stored" : "already in memory");
    for (const Match& x : e.matches)
      std::printf("  #%d  id %lld  %s  %.4f  %s\n", x.rank, static_cast<long long>(x.id),
                  x.label.empty() ? "-" : x.label.c_str(), x.score, x.clip_id.c_str());
    for (const AlertHit& h : e.alerts)
      std::printf("  alert '%s'  score %.4f >= %.4f\n", h.name.c_str(), h.score, h.min_score);
    std::fflush(stdout);
  };
  EpisodeEncoder enc = EpisodeEncoder::load(a.model);
  const WatchStats st = watch(a.source, enc, a.memory, a.opt);
  if (a.json) {
    nlohmann::json j = {{"type", "summary"},
                        {"source", st.source},
                        {"frames", st.frames},
                        {"dropped", st.dropped},
                        {"reconnects", st.reconnects},
                        {"stored", st.stored},
                        {"skipped", st.skipped},
                        {"too_short", st.too_short},
                        {"probes", st.probes},
                        {"resumed_from_s", st.resumed_from_s},
                        {"stream_s", st.stream_s},
                        {"wall_s", st.wall_s},
                        {"real_time_factor", st.real_time_factor()},
                        {"stopped", st.stopped},
                        {"error", st.error}};
    std::cout << j.dump() << "\n" << std::flush;
  } else {
    std::printf(
        "%s: %lld frames (%.1f s of stream%s), %lld episodes stored, %lld already in memory, "
        "%lld too short, %lld frames dropped, %lld reconnects; %.2fx real time%s\n",
        st.source.c_str(), static_cast<long long>(st.frames), st.stream_s,
        st.resumed_from_s > 0 ? (", resumed at " + std::to_string(st.resumed_from_s) + " s").c_str() : "",
        static_cast<long long>(st.stored), static_cast<long long>(st.skipped),
        static_cast<long long>(st.too_short), static_cast<long long>(st.dropped),
        static_cast<long long>(st.reconnects), st.real_time_factor(), st.stopped ? " (stopped)" : "");
  }
  if (!st.error.empty()) throw Error("'" + st.source + "' ended early: " + st.error);
}

// The `eval` command, when the tool has one (nullptr otherwise).
CLI::App* eval_command(CLI::App& app) {
  try {
    return app.get_subcommand("eval");
  } catch (const CLI::OptionNotFound&) {
    return nullptr;
  }
}

// The retrieval protocol's folds and n of mAP@n, as `eval retrieval` names them.
void add_fold_options(CLI::App* c, eval::FoldOptions& folds, int& top) {
  c->add_option("--folds", folds.folds, "Random memory/query splits (as eval retrieval)")
      ->check(CLI::PositiveNumber);
  c->add_option("--memory-fraction", folds.memory_fraction, "Share of each fold stored as memory")
      ->check(CLI::Range(0.01, 0.99));
  c->add_option("--seed", folds.seed, "Seed of the folds");
  c->add_option("--top", top, "Matches scored per query (n of mAP@n)")->check(CLI::PositiveNumber);
}

void add_eval_watch(CLI::App& app) {
  CLI::App* ev = eval_command(app);
  if (!ev) return;
  auto* c = ev->add_subcommand("watch",
                               "Boundaries (precision, recall, F1 within ±tolerance) and top-recall class of "
                               "watched long videos, beside the offline clips");
  static std::string truth;
  static std::vector<std::string> dbs;
  static WatchScoreOptions so;
  static bool json = false;
  static std::string report;
  c->add_option("--truth", truth, "Folder of the long videos' boundary CSVs (dataset synth --long)")
      ->required();
  c->add_option("--memory", dbs, "Memory a watch run stored into (repeatable: one row each)")->required();
  c->add_option("--tolerance", so.tolerance, "Seconds a cut may be off a true boundary")
      ->check(CLI::PositiveNumber);
  c->add_option("--memory-split", so.memory_split, "Split of the labelled episodes recalled from");
  c->add_option("--query-split", so.query_split, "Split of the offline clips of the first row");
  c->add_flag("--json", json, "Print JSON");
  c->add_option("--report", report, "Also write watch.md and a section of the report page in this folder");
  c->callback([] {
    const auto t = load_truth_folder(truth);
    std::vector<WatchScore> rows;
    try {
      rows.push_back(score_offline(dbs.front(), so));
    } catch (const Error& e) {
      std::fprintf(stderr, "episodic eval watch: no offline row: %s\n", e.what());
    }
    for (const auto& db : dbs) rows.push_back(score_watched(db, t, so));
    if (json) {
      nlohmann::json a = nlohmann::json::array();
      for (const auto& r : rows)
        a.push_back({{"name", r.name},
                     {"streams", r.sources},
                     {"episodes", r.episodes},
                     {"true_boundaries", r.boundaries.truth},
                     {"predicted_boundaries", r.boundaries.predicted},
                     {"matched", r.boundaries.matched},
                     {"precision", r.boundaries.precision},
                     {"recall", r.boundaries.recall},
                     {"f1", r.boundaries.f1},
                     {"right_class_share", r.right_class_share},
                     {"tolerance_s", so.tolerance}});
      std::cout << a.dump(2) << "\n";
      return;
    }
    std::string md;
    auto line = [&md](const char* fmt, auto... args) {
      char buf[1024];
      std::snprintf(buf, sizeof buf, fmt, args...);
      md += buf;
    };
    line(
        "| episodes from | streams | episodes | boundary precision | boundary recall | F1 (±%.2g s) | top "
        "recall right class |\n",
        so.tolerance);
    line("|---|---|---|---|---|---|---|\n");
    for (const auto& r : rows) {
      if (r.sources == 0) {
        line("| %s | - | %lld | - | - | - | %.1f %% (%lld/%lld) |\n", r.name.c_str(),
             static_cast<long long>(r.episodes), 100 * r.right_class_share, static_cast<long long>(r.right),
             static_cast<long long>(r.recalled));
        continue;
      }
      line("| %s | %lld | %lld | %.1f %% (%lld/%lld) | %.1f %% (%lld/%lld) | %.3f | %.1f %% (%lld/%lld) |\n",
           r.name.c_str(), static_cast<long long>(r.sources), static_cast<long long>(r.episodes),
           100 * r.boundaries.precision, static_cast<long long>(r.boundaries.matched),
           static_cast<long long>(r.boundaries.predicted), 100 * r.boundaries.recall,
           static_cast<long long>(r.boundaries.matched), static_cast<long long>(r.boundaries.truth),
           r.boundaries.f1, 100 * r.right_class_share, static_cast<long long>(r.right),
           static_cast<long long>(r.recalled));
    }
    std::fputs(md.c_str(), stdout);
    if (!report.empty()) {
      // watch.md and a section of the report page in that folder (eval/report.h).
      char tol[32];
      std::snprintf(tol, sizeof tol, "%.2g s", so.tolerance);
      const std::string head = "Long videos '" + truth + "'; a cut counts within ±" + tol +
                               " of a true boundary; recall: the top match among the memory's labelled '" +
                               so.memory_split +
                               "' episodes has the class of the clip the episode overlaps most.\n\n";
      std::filesystem::create_directories(report);
      write_file_atomic(std::filesystem::path(report) / "watch.md", "# Watching long videos\n\n" + head + md);
      eval::ReportSection sec;
      sec.name = "watch";
      sec.title = "Watching long videos (episode boundaries and recall)";
      sec.order = 35;
      sec.markdown = head + md;
      eval::write_report_section(report, sec);
    }
  });
}

std::vector<double> parse_ratios(const std::string& s, const std::string& what) {
  std::vector<double> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) {
    if (item.empty()) continue;
    try {
      size_t used = 0;
      const double v = std::stod(item, &used);
      if (used != item.size() || !(v > 0) || v > 1) throw std::invalid_argument(item);
      out.push_back(v);
    } catch (const std::exception&) {
      throw Error(what + ": '" + item + "' is not a share in (0, 1]");
    }
  }
  return out;
}

void add_eval_early(CLI::App& app) {
  CLI::App* ev = eval_command(app);
  if (!ev) return;
  auto* c = ev->add_subcommand(
      "early",
      "Early recall: the retrieval protocol with queries cut to their first rho "
      "(0.1 ... 1.0) and one still frame, memory = whole clips, beside frame differences");
  struct Args {
    std::string model, data, split = "validation", format = "auto", out,
                             ratios = "0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1.0", prefixes = "0.3,0.6";
    eval::EarlyRecallOptions opt;
    bool json = false;
  };
  auto a = std::make_shared<Args>();
  c->add_option("--model", a->model, "Model checkpoint")->required();
  c->add_option("--data", a->data,
                "Dataset root (videos or frame folders; a clip cache holds too few frames)")
      ->required();
  c->add_option("--split", a->split, "Labelled split to evaluate (\"\" = every clip)");
  c->add_option("--format", a->format, "Dataset layout");
  add_fold_options(c, a->opt.folds, a->opt.top);
  c->add_option("--ratios", a->ratios, "Observed shares rho, comma separated");
  c->add_option(
      "--memory-prefixes", a->prefixes,
      "Prefix shares stored beside each memory clip's latent in the second model row (\"\" = no such row)");
  c->add_option("--pixel-size", a->opt.pixel_size, "Side of the frame-difference baseline's frames")
      ->check(CLI::PositiveNumber);
  c->add_option("--batch", a->opt.batch, "Clips per forward pass")->check(CLI::PositiveNumber);
  c->add_option("--out", a->out, "Folder for early.md/.csv/.json/.png (default runs/eval)");
  c->add_flag("--json", a->json, "Print early.json instead of the table");
  c->callback([a] {
    a->opt.ratios = parse_ratios(a->ratios, "--ratios");
    a->opt.memory_prefixes = parse_ratios(a->prefixes, "--memory-prefixes");
    if (std::filesystem::exists(std::filesystem::path(a->data) / "index.json"))
      throw Error("--data '" + a->data +
                  "' is a clip cache, which keeps a few frames per clip; early recall needs "
                  "every frame: give the dataset root");
    Checkpoint ck = load_checkpoint(a->model);
    DatasetOptions d;
    d.format = a->format;
    const ClipList list = load_dataset(a->data, d);
    std::vector<ClipInfo> clips;
    for (const auto& x : list.clips)
      if ((a->split.empty() || x.split == a->split) && x.label_index >= 0) clips.push_back(x);
    if (clips.empty()) throw Error("'" + a->data + "': no labelled clip in split '" + a->split + "'");
    std::vector<std::string> skipped;
    auto early = eval::read_early_clips(clips, static_cast<int>(ck.options.image_size()),
                                        global_options().threads, &skipped);
    for (const auto& s : skipped) std::fprintf(stderr, "episodic eval early: skipped %s\n", s.c_str());
    eval::EarlyRecallResult r = eval::evaluate_early_recall(ck.model, early, a->opt);
    r.description = list.format + " dataset '" + a->data + "', split " +
                    (a->split.empty() ? "all" : a->split) + ": " + std::to_string(r.clips) + " clips, " +
                    std::to_string(r.classes) + " classes; model " + ck.options.name() + " (" + a->model +
                    ")";
    const std::filesystem::path out = a->out.empty() ? std::filesystem::path("runs/eval")
                                                     : std::filesystem::path(a->out);
    eval::write_early_recall(r, a->opt, out);
    if (a->json) std::cout << read_file(out / "early.json");
    else std::cout << r.description << "\n\n" << eval::early_recall_markdown(r, a->opt);
    std::fprintf(stderr, "results in %s (early.md, early.csv, early.json, early.png)\n", out.c_str());
  });
}

void add_eval_still(CLI::App& app) {
  CLI::App* ev = eval_command(app);
  if (!ev) return;
  auto* c = ev->add_subcommand(
      "still",
      "Still frames recalled by object: the first frame of each query clip against the memorised clips, "
      "a match when the recalled episode shows the same object; beside raw pixels and a colour histogram");
  struct Args {
    std::string model, data, split = "validation", format = "auto", out;
    eval::StillRecallOptions opt;
    bool json = false;
  };
  auto a = std::make_shared<Args>();
  c->add_option("--model", a->model, "Model checkpoint")->required();
  c->add_option(
       "--data", a->data,
       "Dataset root with object names (an episodic synthetic dataset, or 20BN-v2 with placeholders)")
      ->required();
  c->add_option("--split", a->split, "Split to evaluate (\"\" = every clip)");
  c->add_option("--format", a->format, "Dataset layout");
  add_fold_options(c, a->opt.folds, a->opt.top);
  c->add_option("--pixel-size", a->opt.pixel_size, "Side of the raw-pixel baseline's frame")
      ->check(CLI::PositiveNumber);
  c->add_option("--batch", a->opt.batch, "Clips per forward pass")->check(CLI::PositiveNumber);
  c->add_option("--out", a->out, "Folder for still.md/.csv/.json/.png (default runs/eval)");
  c->add_flag("--json", a->json, "Print still.json instead of the table");
  c->callback([a] {
    if (std::filesystem::exists(std::filesystem::path(a->data) / "index.json"))
      throw Error("--data '" + a->data +
                  "' is a clip cache, which has no object names: give the dataset root");
    std::string names_from;
    const auto objects = eval::read_clip_objects(a->data, &names_from);
    Checkpoint ck = load_checkpoint(a->model);
    DatasetOptions d;
    d.format = a->format;
    const ClipList list = load_dataset(a->data, d);
    std::map<std::string, int> object_index;
    std::vector<ClipInfo> clips;
    size_t unnamed = 0;
    for (auto x : list.clips) {
      if (!a->split.empty() && x.split != a->split) continue;
      auto it = objects.find(x.id);
      if (it == objects.end()) {
        ++unnamed;
        continue;
      }
      x.label_index = object_index.emplace(it->second, static_cast<int>(object_index.size())).first->second;
      clips.push_back(x);
    }
    if (clips.empty())
      throw Error("'" + a->data + "': no clip of split '" + a->split + "' has an object name in " +
                  names_from);
    if (unnamed)
      std::fprintf(stderr, "episodic eval still: %zu clips without an object name left out\n", unnamed);
    std::vector<std::string> skipped;
    auto still = eval::read_early_clips(clips, static_cast<int>(ck.options.image_size()),
                                        global_options().threads, &skipped);
    for (const auto& s : skipped) std::fprintf(stderr, "episodic eval still: skipped %s\n", s.c_str());
    eval::StillRecallResult r = eval::evaluate_still_recall(ck.model, still, a->opt);
    r.description = list.format + " dataset '" + a->data + "', split " +
                    (a->split.empty() ? "all" : a->split) + ": " + std::to_string(r.clips) + " clips, " +
                    std::to_string(r.objects) + " objects (names from " + names_from + "); model " +
                    ck.options.name() + " (" + a->model + ")";
    const std::filesystem::path out = a->out.empty() ? std::filesystem::path("runs/eval")
                                                     : std::filesystem::path(a->out);
    eval::write_still_recall(r, a->opt, out);
    if (a->json) std::cout << read_file(out / "still.json");
    else std::cout << r.description << "\n\n" << eval::still_recall_markdown(r, a->opt);
    std::fprintf(stderr, "results in %s (still.md, still.csv, still.json, still.png)\n", out.c_str());
  });
}

}  // namespace

void add_watch_commands(CLI::App& app) {
  auto a = std::make_shared<WatchArgs>();
  auto* c = app.add_subcommand("watch",
                               "Memorise a long video, frame folder, camera or stream URL episode by "
                               "episode, and recall while it runs");
  c->add_option("SOURCE", a->source,
                "Video file, frame folder, /dev/videoN, or a URL FFmpeg reads (rtsp, http, tcp)")
      ->required();
  c->add_option("--model", a->model, "Model checkpoint")->required();
  c->add_option("--memory", a->memory, "Memory database (created when missing)")->required();
  c->add_option("--cut", a->opt.cut, "window (fixed windows) or surprise (peaks of the prediction error)")
      ->check(CLI::IsMember({"window", "surprise"}));
  c->add_option("--window", a->opt.window_s,
                "Window length in seconds (the probe length with --cut surprise)")
      ->check(CLI::PositiveNumber);
  c->add_option("--stride", a->opt.stride_s, "Seconds between windows (0 = half the window)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--probe-step", a->opt.probe_step_s, "--cut surprise: seconds between probes")
      ->check(CLI::PositiveNumber);
  c->add_option("--min-episode", a->opt.surprise.min_episode_s, "--cut surprise: shortest episode (s)")
      ->check(CLI::PositiveNumber);
  c->add_option("--max-episode", a->opt.surprise.max_episode_s, "--cut surprise: longest episode (s)")
      ->check(CLI::PositiveNumber);
  c->add_option("--merge", a->opt.surprise.merge_s, "--cut surprise: peaks closer than this are one cut (s)")
      ->check(CLI::NonNegativeNumber);
  c->add_option("--threshold", a->opt.surprise.threshold,
                "--cut surprise: robust z-score a peak needs over the last --baseline seconds");
  c->add_option("--baseline", a->opt.surprise.baseline_s,
                "--cut surprise: seconds of surprise a peak is compared with")
      ->check(CLI::PositiveNumber);
  c->add_flag("--recall", a->opt.recall, "Print each new episode's top matches from the memory as it comes");
  c->add_option("--top", a->opt.recall_options.top, "Matches per episode with --recall")
      ->check(CLI::PositiveNumber);
  c->add_option("--metric", a->metric, "cosine or euclidean")->check(CLI::IsMember({"cosine", "euclidean"}));
  c->add_flag("--json", a->json, "JSON lines for programs: one per episode, then a summary");
  c->add_option("--label", a->opt.label, "Label stored with every episode");
  c->add_option("--robot", a->opt.robot, "The robot or site recording the stream (provenance)");
  c->add_option("--batch", a->opt.batch, "Episodes (probes) encoded together")->check(CLI::PositiveNumber);
  c->add_option("--buffer", a->opt.stream.buffer_frames,
                "Live sources: ring buffer in frames (oldest dropped when full)")
      ->check(CLI::PositiveNumber);
  c->add_flag("--live", a->opt.stream.force_live,
              "Read a file as a live source (real time, ring buffer, reconnects)");
  c->add_option("--reconnect-timeout", a->opt.stream.reconnect_timeout_s,
                "Live sources: give up after this many seconds without a frame")
      ->check(CLI::PositiveNumber);
  c->add_option("--fps", a->opt.stream.folder_fps, "Frame rate of a frame folder")
      ->check(CLI::PositiveNumber);
  c->add_flag("--center-crop", a->opt.center_crop, "Crop the centred square before resizing");
  c->add_option("--key-frames", a->opt.key_frames.count, "Key frames stored per episode")
      ->check(CLI::NonNegativeNumber);
  c->callback([a] { run_watch(*a); });
  add_eval_watch(app);
  add_eval_early(app);
  add_eval_still(app);
}

}  // namespace episodic::cli
