// `episodic dataset synth|inspect|preview|cache` — make, look at and cache datasets.
#include <algorithm>
#include <cstdio>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "apps/episodic/commands.h"
#include "data/clip_cache.h"
#include "data/clip_list.h"
#include "data/preview.h"
#include "data/synth.h"
#include "data/synth_long.h"
#include "util/error.h"

namespace episodic::cli {
namespace {

struct SourceArgs {
  std::string path;
  std::string format = "auto";
  std::string level = "leaf";
};

void add_source_args(CLI::App* cmd, SourceArgs& a) {
  cmd->add_option("PATH", a.path, "Dataset folder, ActivityNet .json, .csv manifest, video or frame folder")
      ->required();
  std::string formats;
  for (const auto& f : dataset_formats()) formats += (formats.empty() ? "" : ", ") + f;
  cmd->add_option("--format", a.format, "Dataset layout: " + formats)
      ->check(CLI::IsMember(dataset_formats()));
  cmd->add_option("--level", a.level, "ActivityNet labels: leaf class or parent category")
      ->check(CLI::IsMember({"leaf", "category"}));
}

DatasetOptions dataset_options(const SourceArgs& a) {
  DatasetOptions o;
  o.format = a.format;
  o.activitynet_level = a.level;
  o.threads = global_options().threads;
  return o;
}

std::pair<int, int> parse_size(const std::string& s) {
  int w = 0, h = 0;
  char x = 0, extra = 0;
  if (std::sscanf(s.c_str(), "%d%c%d%c", &w, &x, &h, &extra) == 3 && (x == 'x' || x == 'X') && w > 0 && h > 0)
    return {w, h};
  if (std::sscanf(s.c_str(), "%d%c", &w, &extra) == 1 && w > 0) return {w, w};
  throw Error("--size must be WxH or N (pixels), got '" + s + "'");
}

// ------------------------------------------------------------------ inspect

void print_inspect(const ClipList& l, bool as_json) {
  std::vector<std::string> splits;
  for (const auto& c : l.clips)
    if (std::find(splits.begin(), splits.end(), c.split) == splits.end()) splits.push_back(c.split);
  std::map<std::string, int> per_split;
  std::map<int, std::map<std::string, int>> per_class;  // label index (-1 unlabelled) → split → n
  for (const auto& c : l.clips) ++per_split[c.split], ++per_class[c.label_index][c.split];
  auto split_name = [](const std::string& s) { return s.empty() ? std::string("(none)") : s; };

  if (as_json) {
    nlohmann::json j;
    j["format"] = l.format;
    j["root"] = l.root.string();
    j["classes"] = l.classes;
    j["usable"] = l.clips.size();
    j["splits"] = nlohmann::json::object();
    for (const auto& [s, n] : per_split) j["splits"][split_name(s)] = n;
    j["per_class"] = nlohmann::json::array();
    for (size_t k = 0; k < l.classes.size(); ++k) {
      nlohmann::json row = {{"index", k}, {"name", l.classes[k]}, {"clips", nlohmann::json::object()}};
      for (const auto& s : splits) row["clips"][split_name(s)] = per_class[static_cast<int>(k)][s];
      j["per_class"].push_back(row);
    }
    if (per_class.count(-1)) {
      nlohmann::json row = {{"index", -1}, {"name", "(unlabelled)"}, {"clips", nlohmann::json::object()}};
      for (const auto& s : splits) row["clips"][split_name(s)] = per_class[-1][s];
      j["per_class"].push_back(row);
    }
    j["unusable"] = nlohmann::json::array();
    for (const auto& u : l.unusable)
      j["unusable"].push_back({{"id", u.id}, {"source", u.source.string()}, {"reason", u.reason}});
    std::cout << j.dump(2) << "\n";
    return;
  }
  std::printf("dataset   %s\nformat    %s\nclasses   %zu\nusable    %zu clips\nunusable  %zu clips\n\n",
              l.root.string().c_str(), l.format.c_str(), l.classes.size(), l.clips.size(), l.unusable.size());
  size_t name_w = 12;
  for (const auto& c : l.classes) name_w = std::max(name_w, c.size());
  name_w = std::min<size_t>(name_w, 60);
  std::printf("%5s  %-*s", "index", static_cast<int>(name_w), "class");
  for (const auto& s : splits) std::printf("  %10s", split_name(s).c_str());
  std::printf("\n");
  auto row = [&](int k, const std::string& name) {
    std::printf("%5d  %-*s", k, static_cast<int>(name_w), name.substr(0, name_w).c_str());
    for (const auto& s : splits) std::printf("  %10d", per_class[k][s]);
    std::printf("\n");
  };
  for (size_t k = 0; k < l.classes.size(); ++k) row(static_cast<int>(k), l.classes[k]);
  if (per_class.count(-1)) row(-1, "(unlabelled)");
  std::printf("%5s  %-*s", "", static_cast<int>(name_w), "total");
  for (const auto& s : splits) std::printf("  %10d", per_split[s]);
  std::printf("\n");
  if (!l.unusable.empty()) {
    std::printf("\nunusable clips (skipped; no other clip's label moves):\n");
    for (const auto& u : l.unusable)
      std::printf("  %s  %s: %s\n", u.id.c_str(), u.source.string().c_str(), u.reason.c_str());
  }
}

}  // namespace

void add_dataset_commands(CLI::App& app) {
  auto* ds = app.add_subcommand("dataset", "Make, inspect, preview and cache datasets");
  ds->require_subcommand(1);

  // synth
  {
    auto* cmd = ds->add_subcommand("synth", "Write the synthetic action dataset (20BN v2 layout, WebM)");
    auto opt = std::make_shared<SynthDatasetOptions>();
    auto out = std::make_shared<std::string>();
    auto size = std::make_shared<std::string>("128x128");
    cmd->add_option("--out", *out, "Output folder (must not exist, or be empty)")->required();
    cmd->add_option("--per-class", opt->per_class, "Training clips per class (12 classes)")
        ->check(CLI::PositiveNumber);
    cmd->add_option("--val-per-class", opt->val_per_class, "Validation clips per class (-1 = per-class/4)");
    cmd->add_option("--seed", opt->seed, "Master seed (the dataset is a pure function of the options)");
    cmd->add_option("--size", *size, "Video size WxH");
    cmd->add_option("--min-frames", opt->min_frames, "Shortest clip in frames (12 fps)");
    cmd->add_option("--max-frames", opt->max_frames, "Longest clip in frames");
    // Realistic nuisances (docs/datasets.md): --realistic turns them all on;
    // each option alone sets (or, after --realistic, overrides) one of them.
    auto realistic = std::make_shared<bool>(false);
    auto nz = std::make_shared<SynthNuisances>();
    auto photo_dir = std::make_shared<std::string>();
    auto held_out = std::make_shared<bool>(false);
    cmd->add_flag("--realistic", *realistic,
                  "Every nuisance of real video on (photos, lighting, noise, shake, pan, hand, clutter) and "
                  "160x120 frames unless --size is given");
    cmd->add_flag("--photos", nz->photos,
                  "Backgrounds and object textures from photographs (mate-backgrounds)");
    cmd->add_option("--lighting", nz->lighting,
                    "Exposure drift within a clip: gain moves by up to +-X (0..0.9)");
    cmd->add_option("--noise", nz->noise, "Sensor noise, standard deviation in 8-bit levels (0..64)");
    cmd->add_option("--shake", nz->shake, "Camera shake amplitude, fraction of the frame (0..0.1)");
    cmd->add_option("--pan", nz->pan, "Slow camera pan over a clip, fraction of the width (0..0.5)");
    cmd->add_option("--hand", nz->hand, "Probability of an arm and hand in a clip (0..1)");
    cmd->add_option("--clutter", nz->clutter, "Static clutter: 1..N distractor objects (0..12)");
    cmd->add_option("--photo-dir", *photo_dir,
                    "Folder of the photographs (default: mate-backgrounds' nature folder)");
    cmd->add_flag("--held-out", *held_out,
                  "Validation split from the held-out test families (photos, shapes, textures) and seeds: "
                  "for the numbers one reports, apart from those one tunes on");
    auto long_clips = std::make_shared<int>(0);
    auto long_videos = std::make_shared<int>(1);
    cmd->add_option(
           "--long", *long_clips,
           "Write long videos of this many clips back to back (validation appearances) with their true "
           "boundaries in a CSV beside each, instead of the dataset")
        ->check(CLI::NonNegativeNumber);
    cmd->add_option("--long-videos", *long_videos, "With --long: how many long videos")
        ->check(CLI::PositiveNumber);
    cmd->callback([=] {
      if (*long_clips > 0) {
        SynthLongOptions l;
        l.out = *out;
        l.clips = *long_clips;
        l.videos = *long_videos;
        l.seed = opt->seed;
        std::tie(l.width, l.height) = parse_size(*size);
        l.min_frames = opt->min_frames;
        l.max_frames = opt->max_frames;
        l.fps = opt->fps;
        const auto s = write_synth_long(l);
        std::printf("wrote %s: %zu long videos of %d clips (%.1f s in all) with boundary CSVs\n",
                    out->c_str(), s.videos.size(), l.clips, s.seconds);
        return;
      }
      SynthDatasetOptions o = *opt;
      o.out = *out;
      std::string sz = *size;
      if (*realistic) {
        o.nuisances = realistic_nuisances();
        if (cmd->count("--photos")) o.nuisances.photos = true;
        if (cmd->count("--lighting")) o.nuisances.lighting = nz->lighting;
        if (cmd->count("--noise")) o.nuisances.noise = nz->noise;
        if (cmd->count("--shake")) o.nuisances.shake = nz->shake;
        if (cmd->count("--pan")) o.nuisances.pan = nz->pan;
        if (cmd->count("--hand")) o.nuisances.hand = nz->hand;
        if (cmd->count("--clutter")) o.nuisances.clutter = nz->clutter;
        if (!cmd->count("--size")) sz = "160x120";
      } else {
        o.nuisances = *nz;
      }
      o.photo_dir = *photo_dir;
      o.validation_families = *held_out ? "test" : "validation";
      std::tie(o.width, o.height) = parse_size(sz);
      o.threads = global_options().threads;
      auto s = write_synth_dataset(o);
      std::printf("%s %s: %d classes, %d training + %d validation%s clips, %dx%d WebM%s\n",
                  s.up_to_date ? "up to date" : "wrote", out->c_str(),
                  static_cast<int>(synth_classes().size()), s.train, s.validation,
                  *held_out ? " (held-out families)" : "", o.width, o.height,
                  o.nuisances.any() ? ", realistic nuisances" : "");
    });
  }
  // inspect
  {
    auto* cmd = ds->add_subcommand("inspect",
                                   "Counts per split and class, and every unusable clip with the reason");
    auto a = std::make_shared<SourceArgs>();
    auto json_out = std::make_shared<bool>(false);
    auto quick = std::make_shared<bool>(false);
    auto frames = std::make_shared<int>(10);
    add_source_args(cmd, *a);
    cmd->add_flag("--json", *json_out, "Print JSON instead of tables");
    cmd->add_flag("--quick", *quick, "Check index files and file presence only (do not decode)");
    cmd->add_option("--frames", *frames, "Frames a clip needs to be usable")->check(CLI::PositiveNumber);
    cmd->callback([=] {
      DatasetOptions o = dataset_options(*a);
      o.probe_sources = !*quick;
      o.min_frames = *frames;
      print_inspect(load_dataset(a->path, o), *json_out);
    });
  }
  // preview
  {
    auto* cmd = ds->add_subcommand("preview", "Contact sheet PNG: a few clips per class with their labels");
    auto a = std::make_shared<SourceArgs>();
    auto out = std::make_shared<std::string>();
    auto po = std::make_shared<PreviewOptions>();
    add_source_args(cmd, *a);
    cmd->add_option("--out", *out, "PNG to write")->required();
    cmd->add_option("--per-class", po->clips_per_class, "Clips per class")->check(CLI::PositiveNumber);
    cmd->add_option("--frames", po->frames, "Frames per clip")->check(CLI::PositiveNumber);
    cmd->add_option("--thumb", po->thumb, "Thumbnail size in pixels")->check(CLI::Range(8, 512));
    cmd->callback([=] {
      PreviewOptions p = *po;
      p.threads = global_options().threads;
      ClipList l = load_dataset(a->path, dataset_options(*a));
      int n = write_preview(l, *out, p);
      std::printf("wrote %s: %d clips of %zu classes\n", out->c_str(), n, l.classes.size());
    });
  }
  // cache
  {
    auto* cmd = ds->add_subcommand("cache", "Decode and sample every usable clip once into a clip cache");
    auto a = std::make_shared<SourceArgs>();
    auto out = std::make_shared<std::string>();
    auto co = std::make_shared<CacheOptions>();
    auto size = std::make_shared<std::string>("128");
    add_source_args(cmd, *a);
    cmd->add_option("--out", *out, "Cache folder")->required();
    cmd->add_option("--frames", co->frames, "Frames sampled per clip")->check(CLI::PositiveNumber);
    cmd->add_option("--size", *size, "Frame size N or WxH");
    cmd->add_flag("--center-crop", co->center_crop, "Crop the centred square before resizing");
    cmd->callback([=] {
      CacheOptions c = *co;
      std::tie(c.width, c.height) = parse_size(*size);
      c.threads = global_options().threads;
      ClipList l = load_dataset(a->path, dataset_options(*a));
      const int64_t n = build_cache(l, *out, c);
      ClipCache cache = ClipCache::open(*out);
      std::printf("%s: %lld clips of %dx%d, %d frames; %zu unusable clips recorded in its index\n",
                  out->c_str(), static_cast<long long>(n), c.width, c.height, c.frames,
                  cache.unusable().size());
    });
  }
}

}  // namespace episodic::cli
