// Writing the synthetic action dataset to disk (write_synth_dataset); the
// clips themselves are rendered by synth.cc.
#include <unistd.h>

#include <nlohmann/json.hpp>
#include <sstream>

#include "data/synth.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/parallel_for.h"
#include "util/progress.h"
#include "video/video_writer.h"

namespace episodic {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

json options_json(const SynthDatasetOptions& o, int val_per_class) {
  json j = {{"generator", "episodic synthetic actions"},
            {"version", 1},
            {"per_class", o.per_class},
            {"val_per_class", val_per_class},
            {"seed", o.seed},
            {"width", o.width},
            {"height", o.height},
            {"min_frames", o.min_frames},
            {"max_frames", o.max_frames},
            {"fps", o.fps}};
  // Only what differs from the clean data, so that clean folders made before stay up to date.
  const SynthNuisances& n = o.nuisances;
  if (n.any())
    j["nuisances"] = {{"photos", n.photos},  {"lighting", n.lighting}, {"noise", n.noise},
                      {"shake", n.shake},    {"pan", n.pan},           {"hand", n.hand},
                      {"clutter", n.clutter}};
  if (n.photos) {
    json files = json::object();
    for (const char* split : {"train", "validation", "test"}) files[split] = synth_photo_set(split);
    j["photos"] = {{"package", "mate-backgrounds"}, {"files", files}};
  }
  if (o.validation_families != "validation") j["validation_families"] = o.validation_families;
  return j;
}

json truth_json(const ObjectTruth& t) {
  auto r2 = [](float v) { return std::round(v * 100) / 100; };
  return json::array({r2(t.cx), r2(t.cy), r2(t.box.x0), r2(t.box.y0), r2(t.box.x1), r2(t.box.y1), r2(t.scale),
                      r2(t.angle_deg)});
}

}  // namespace

SynthDatasetSummary write_synth_dataset(const SynthDatasetOptions& opt) {
  if (opt.out.empty()) throw Error("synthetic dataset needs an output folder");
  if (opt.per_class < 1) throw Error("--per-class must be at least 1, got " + std::to_string(opt.per_class));
  if (opt.validation_families != "validation" && opt.validation_families != "test")
    throw Error("validation families must be 'validation' or 'test' (held out), got '" +
                opt.validation_families + "'");
  const int val_per_class = opt.val_per_class >= 0 ? opt.val_per_class : std::max(1, opt.per_class / 4);
  const auto& classes = synth_classes();
  const int n_classes = static_cast<int>(classes.size());
  const json options = options_json(opt, val_per_class);
  SynthDatasetSummary sum;
  sum.train = opt.per_class * n_classes;
  sum.validation = val_per_class * n_classes;

  std::error_code ec;
  const fs::path marker = opt.out / "episodic-synth.json";
  if (fs::exists(marker, ec)) {
    json old;
    try {
      old = json::parse(read_file(marker));
    } catch (const json::exception& e) {
      throw Error("'" + marker.string() + "' is corrupt: " + e.what());
    }
    if (old.value("options", json()) == options) {
      sum.up_to_date = true;
      return sum;
    }
    throw Error("'" + opt.out.string() + "' already holds a synthetic dataset made with other settings (" +
                old.value("options", json()).dump() + "); use another --out folder or delete it");
  }
  if (fs::exists(opt.out, ec) && !(fs::is_directory(opt.out, ec) && fs::is_empty(opt.out, ec)))
    throw Error("'" + opt.out.string() + "' exists and is not empty; refusing to write a dataset over it");
  // Validate the clip options once before any work.
  {
    SynthClipSpec probe;
    probe.width = opt.width, probe.height = opt.height;
    probe.min_frames = opt.min_frames, probe.max_frames = opt.max_frames;
    probe.nuisances = opt.nuisances;
    probe.photo_dir = opt.photo_dir;
    if (probe.min_frames < 2 || probe.max_frames < probe.min_frames)
      throw Error("synthetic clip length range [" + std::to_string(opt.min_frames) + ", " +
                  std::to_string(opt.max_frames) + "] is invalid (need 2 <= min <= max)");
    probe.max_frames = probe.min_frames;  // the shortest clip is enough to check the size
    for (const char* split :
         {"train", opt.validation_families.c_str()}) {  // and that every photograph is there
      probe.split = split;
      render_synth_clip(probe);
    }
  }

  struct Item {
    std::string id, split;
    int cls;
    uint64_t seed;
  };
  std::vector<Item> items;
  int next_id = 1;
  // The held-out validation clips have seeds of their own as well as families.
  const uint64_t split_stream = opt.validation_families == "test" ? 3 : 2;
  for (const auto& [split, count] :
       {std::pair<std::string, int>{"train", opt.per_class}, {"validation", val_per_class}})
    for (int k = 0; k < count; ++k)
      for (int c = 0; c < n_classes; ++c)  // classes interleaved, like the real id order
        items.push_back({std::to_string(next_id++), split, c,
                         synth_mix(synth_mix(opt.seed, split == "train" ? 1 : split_stream),
                                   static_cast<uint64_t>(c) * 100003 + k)});

  fs::path tmp = opt.out;
  tmp += ".tmp-" + std::to_string(::getpid());
  fs::remove_all(tmp, ec);
  fs::create_directories(tmp / "20bn-something-something-v2");
  try {
    std::vector<json> records(items.size()), truths(items.size());
    Progress bar("synth", static_cast<int64_t>(items.size()), "clips");
    parallel_for(items.size(), opt.threads, [&](size_t i) {
      const Item& it = items[i];
      SynthClipSpec spec;
      spec.class_index = it.cls;
      spec.seed = it.seed;
      spec.split = it.split == "train" ? "train" : opt.validation_families;
      spec.nuisances = opt.nuisances;
      spec.photo_dir = opt.photo_dir;
      spec.width = opt.width, spec.height = opt.height;
      spec.min_frames = opt.min_frames, spec.max_frames = opt.max_frames;
      SynthClip clip = render_synth_clip(spec);
      VideoWriteOptions wo;
      wo.fps = opt.fps;
      wo.crf = 24;
      write_video(tmp / "20bn-something-something-v2" / (it.id + ".webm"), clip.video, wo);
      // The label is the template filled with the placeholder words, lower case.
      std::string label = classes[it.cls].template_text;
      for (const auto& w : clip.placeholders) {
        auto p = label.find("[something]");
        if (p != std::string::npos) label.replace(p, 11, w);
      }
      label[0] = static_cast<char>(std::tolower(static_cast<unsigned char>(label[0])));
      records[i] = {{"id", it.id},
                    {"label", label},
                    {"template", classes[it.cls].template_text},
                    {"placeholders", clip.placeholders}};
      json objs = json::array();
      for (const auto& path : clip.objects) {
        json frames = json::array();
        for (const auto& t : path) frames.push_back(truth_json(t));
        objs.push_back(frames);
      }
      truths[i] = {{"id", it.id},
                   {"class_index", it.cls},
                   {"frames", clip.video.frames},
                   {"object_names", clip.object_names},
                   {"objects", objs},
                   {"distractor", clip.has_distractor ? truth_json(clip.distractor) : json()}};
      if (opt.nuisances.any()) {
        json ds = json::array();
        for (const auto& d : clip.distractors) ds.push_back(truth_json(d));
        truths[i]["distractors"] = ds;
        json hand = json::array();
        for (bool v : clip.hand_visible) hand.push_back(v ? 1 : 0);
        truths[i]["hand_visible"] = hand;
      }
      bar.advance(1);
    });
    bar.finish();
    json labels = json::object();
    for (int c = 0; c < n_classes; ++c) labels[classes[c].name] = std::to_string(c);
    json train = json::array(), validation = json::array();
    for (size_t i = 0; i < items.size(); ++i)
      (items[i].split == "train" ? train : validation).push_back(records[i]);
    write_file_atomic(tmp / "something-something-v2-labels.json", labels.dump(1));
    write_file_atomic(tmp / "something-something-v2-train.json", train.dump(1));
    write_file_atomic(tmp / "something-something-v2-validation.json", validation.dump(1));
    json meta = {{"options", options},
                 {"truth_format",
                  "objects[object][frame] = [cx, cy, x0, y0, x1, y1, radius, angle_deg]: pixels, "
                  "degrees clockwise on screen"},
                 {"clips", truths}};
    write_file_atomic(tmp / "episodic-synth.json", meta.dump());
    if (fs::exists(opt.out, ec)) fs::remove(opt.out);  // an empty folder
    if (opt.out.has_parent_path()) fs::create_directories(opt.out.parent_path());
    fs::rename(tmp, opt.out);
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }
  return sum;
}

}  // namespace episodic
