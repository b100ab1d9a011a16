// episodic/data/synth.h — the synthetic action dataset (the built-in default data).
//
// Usage (one clip in memory, with the object path it shows):
//   episodic::SynthClipSpec spec;
//   spec.class_index = 0;                 // "Pushing something from left to right"
//   spec.seed = 42;
//   episodic::SynthClip s = episodic::render_synth_clip(spec);
//   s.video;                              // Clip [T, H, W, 3] RGB
//   s.objects[0][t].cx, s.objects[0][t].box  // ground truth of the moving object
//
// Usage (a whole dataset on disk, in the 20BN-something-something v2 layout):
//   episodic::SynthDatasetOptions opt;  opt.out = "data/synth";
//   episodic::write_synth_dataset(opt);   // then load_dataset("data/synth", {})
//
// Twelve motion classes in the spirit of 20BN (synth_classes()). In every clip
// one or two procedurally drawn objects move over a textured background, and
// sometimes a static distractor object sits in the scene; shape, size, colour,
// texture, background, start position, speed profile and clip length are drawn
// from the seed, so that only the motion defines the class. The validation
// split draws objects and backgrounds from families disjoint from training
// (other shapes, other hue bands, other textures, other background kinds).
// Rendering is deterministic: the same spec gives the same pixels. Thread-safe.
// No torch. The layout written to disk is described in docs/datasets.md.
//
// Realistic mode (SynthNuisances, `dataset synth --realistic` or one option
// per nuisance): backgrounds and object textures cropped from photographs
// (the nature photographs of the Debian package mate-backgrounds, three
// disjoint photo sets for the train, validation and held-out test splits:
// synth_photo_sets()), exposure and colour drift within a clip, sensor noise,
// hand-held camera shake and a slow pan, an arm and hand that passes over
// the scene or holds the moving object, several static clutter objects, and
// frames of any aspect (--realistic: 160x120, like 20BN v2). Every nuisance is
// drawn from its own random stream, so switching one on leaves the others'
// draws alone, and with all of them off the clips are the clean ones, pixel
// for pixel.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "video/clip.h"

namespace episodic {

/// One motion class: the 20BN-style template (with "[something]") and the
/// class name (the template without brackets, as in the v2 labels file).
struct SynthClass {
  std::string template_text;  ///< "Pushing [something] from left to right"
  std::string name;           ///< "Pushing something from left to right"
  int moving_objects = 1;     ///< objects that move in this class (1 or 2)
};

/// The twelve classes, index = label index in the written dataset.
const std::vector<SynthClass>& synth_classes();

/// Axis-aligned box in pixels, x to the right, y down; [x0, x1) × [y0, y1).
struct BoxF {
  float x0 = 0, y0 = 0, x1 = 0, y1 = 0;
};

/// Ground truth of one object in one frame (pixels of the output size).
struct ObjectTruth {
  float cx = 0, cy = 0;  ///< centroid of the drawn object's pixels
  BoxF box;              ///< bounding box of the drawn object, clipped to the frame
  float scale = 1;       ///< object radius in pixels
  float angle_deg = 0;   ///< orientation; increasing = clockwise on screen
};

/// The nuisances of real video; all off (the default) = the clean dataset.
struct SynthNuisances {
  /// Backgrounds and object textures are crops of photographs of the split's
  /// photo set (synth_photo_sets()) instead of drawn patterns.
  bool photos = false;
  /// Exposure drift within a clip: the frame gain moves by up to ±lighting
  /// (a ramp plus a slow flicker) and the white balance by half that.
  double lighting = 0;
  /// Sensor noise: standard deviation in 8-bit levels (Gaussian, plus shot
  /// noise that grows with the intensity).
  double noise = 0;
  /// Hand-held camera shake: amplitude as a fraction of min(W, H).
  double shake = 0;
  /// Slow camera pan: the view moves by up to this fraction of the width
  /// over the clip, in a random direction.
  double pan = 0;
  /// Probability that an arm and hand is in the clip: it either passes over
  /// the scene or reaches for and holds the moving object, occluding it.
  double hand = 0;
  /// Static clutter: 1..clutter distractor objects (0 = the clean data's
  /// one distractor in half of the clips).
  int clutter = 0;
  bool any() const {
    return photos || lighting > 0 || noise > 0 || shake > 0 || pan > 0 || hand > 0 || clutter > 0;
  }
};

/// The nuisances of `--realistic`: photos, lighting 0.3, noise 6, shake
/// 0.012, pan 0.08, hand 0.5, clutter 3.
SynthNuisances realistic_nuisances();

/// The photographs of realistic mode, per split ("train", "validation",
/// "test"), as file names in synth_photo_dir(); the three sets are disjoint.
const std::vector<std::string>& synth_photo_set(const std::string& split);
/// /usr/share/backgrounds/mate/nature (Debian package mate-backgrounds).
std::filesystem::path synth_photo_dir();

struct SynthClipSpec {
  /// Class, index into synth_classes().
  int class_index = 0;
  /// Everything random about the clip follows from this seed.
  uint64_t seed = 0;
  /// "train", "validation" or "test" (the held-out families): which
  /// appearance families objects and backgrounds come from (disjoint between
  /// the three).
  std::string split = "train";
  /// Realistic nuisances (all off: the clean clips).
  SynthNuisances nuisances;
  /// Where the photographs are (photos mode); empty = synth_photo_dir(). A
  /// missing photograph is an Error naming the file and the package.
  std::filesystem::path photo_dir;
  /// Frame size in pixels.
  int width = 128;
  int height = 128;
  /// Clip length: drawn uniformly from [min_frames, max_frames] (12 fps:
  /// 2 to 4 seconds by default). Set both equal for a fixed length.
  int min_frames = 24;
  int max_frames = 48;
};

struct SynthClip {
  Clip video;  ///< [T, H, W, 3] RGB; source_frame_index = 0..T-1
  int class_index = 0;
  std::string class_name, template_text;
  /// Words put in place of each [something], e.g. "red striped triangle".
  std::vector<std::string> placeholders;
  /// The identity of each moving object, for scoring recall by object
  /// (`eval still`): two clips show the same object when these are equal.
  /// The placeholder words, except that a photo-textured object is its
  /// photograph and shape ("ladybird-textured arrow": its colour word is the
  /// crop's mean hue, which moves with the crop). In episodic-synth.json as
  /// "object_names".
  std::vector<std::string> object_names;
  /// [moving object][frame]: the path of each moving object.
  std::vector<std::vector<ObjectTruth>> objects;
  /// The static distractor, when there is one (its truth in frame 0).
  bool has_distractor = false;
  ObjectTruth distractor;
  /// Every static distractor (realistic clutter: several; truth in frame 0).
  std::vector<ObjectTruth> distractors;
  /// Realistic mode: whether an arm is in the clip, and in which frames it
  /// covers part of the view.
  bool has_hand = false;
  std::vector<bool> hand_visible;
};

/// Renders one clip in memory. Throws Error for a class index out of range,
/// a size under 16x16 or an invalid frame range.
SynthClip render_synth_clip(const SynthClipSpec& spec);

/// The generator's seed combiner: a clip's streams are seeded by it from the
/// clip's seed, and a dataset's clip seeds from the dataset's. Changing it
/// changes every synthetic clip.
uint64_t synth_mix(uint64_t a, uint64_t b);

struct SynthDatasetOptions {
  /// Output folder; must not exist or be empty (or hold a synthetic dataset
  /// made with the same options, which makes the call a no-op).
  std::filesystem::path out;
  /// Training clips per class (12 classes → 720 clips by default).
  int per_class = 60;
  /// Validation clips per class; -1 = per_class / 4 (at least 1).
  int val_per_class = -1;
  /// Master seed; the dataset is a pure function of the options.
  uint64_t seed = 1;
  /// Video size (the loader resizes to the model's input size).
  int width = 128;
  int height = 128;
  /// Clip length range in frames, and the frame rate stored in the files.
  int min_frames = 24;
  int max_frames = 48;
  double fps = 12.0;
  /// Realistic nuisances of every clip (recorded in episodic-synth.json).
  SynthNuisances nuisances;
  std::filesystem::path photo_dir;  ///< empty = synth_photo_dir()
  /// Families of the validation split: "validation" (for tuning) or "test"
  /// (the held-out families, for the numbers one reports; its clips also
  /// have seeds of their own). The training split is the same either way.
  std::string validation_families = "validation";
  /// Rendering/encoding threads; 0 = number of cores.
  int threads = 0;
};

struct SynthDatasetSummary {
  int train = 0, validation = 0;
  bool up_to_date = false;  ///< the folder already held this dataset
};

/// Writes the dataset in the 20BN-something-something v2 layout:
///   out/something-something-v2-labels.json, -train.json, -validation.json,
///   out/20bn-something-something-v2/<id>.webm (VP9),
///   out/episodic-synth.json (the options and every clip's per-frame truth).
/// Built under a temporary name and renamed, with a progress bar.
SynthDatasetSummary write_synth_dataset(const SynthDatasetOptions& opt);

}  // namespace episodic
