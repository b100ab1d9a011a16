#include "model/model_options.h"

#include <cmath>
#include <map>

#include "util/error.h"

namespace episodic {
namespace {

// Presets are data: only the hyper-parameters differ, never the code.
std::map<std::string, ModelOptions> make_presets() {
  std::map<std::string, ModelOptions> p;
  // The paper network (defaults of ModelOptions): 128×128×3, 5 stages, fc 1000.
  p["paper-128"] = ModelOptions();
  // Main CPU preset: 64×64, 4 stages, narrower channels and fc.
  p["cpu-64"] = ModelOptions()
                    .name("cpu-64")
                    .image_size(64)
                    .stage_channels({16, 16, 32, 32})
                    .stage_kernels({5, 5, 3, 3})
                    .fc_units(256);
  // A mid-size network for tests of the full kernel mix (5×5 and 3×3).
  p["small-32"] = ModelOptions()
                      .name("small-32")
                      .image_size(32)
                      .stage_channels({8, 8, 16})
                      .stage_kernels({5, 3, 3})
                      .fc_units(64);
  // A few thousand parameters: unit tests.
  p["tiny"] =
      ModelOptions().name("tiny").image_size(16).stage_channels({3, 4}).stage_kernels({3, 3}).fc_units(6);
  return p;
}

const std::map<std::string, ModelOptions>& presets() {
  static const std::map<std::string, ModelOptions> p = make_presets();
  return p;
}

}  // namespace

ModelOptions preset(const std::string& name) {
  auto it = presets().find(name);
  if (it == presets().end()) {
    std::string known;
    for (const auto& n : preset_names()) known += (known.empty() ? "" : ", ") + n;
    throw Error("unknown model preset '" + name + "' (known: " + known + ")");
  }
  return it->second;
}

std::vector<std::string> preset_names() { return {"paper-128", "cpu-64", "small-32", "tiny"}; }

void validate_options(const ModelOptions& o) {
  auto fail = [&](const std::string& what) { throw Error("model options '" + o.name() + "': " + what); };
  if (o.channels() < 1) fail("channels must be >= 1, got " + std::to_string(o.channels()));
  if (o.frames_in() < 1 || o.frames_out() < 1)
    fail("frames_in and frames_out must be >= 1, got " + std::to_string(o.frames_in()) + " and " +
         std::to_string(o.frames_out()));
  const auto& ch = o.stage_channels();
  const auto& ks = o.stage_kernels();
  if (ch.empty()) fail("stage_channels must name at least one stage");
  if (ks.size() != ch.size())
    fail("stage_kernels has " + std::to_string(ks.size()) + " entries, stage_channels " +
         std::to_string(ch.size()) + " (one kernel per stage expected)");
  for (size_t s = 0; s < ch.size(); ++s) {
    if (ch[s] < 1) fail("stage_channels[" + std::to_string(s) + "] must be >= 1");
    if (ks[s] < 1 || ks[s] % 2 == 0)
      fail("stage_kernels[" + std::to_string(s) + "] must be odd and >= 1, got " + std::to_string(ks[s]));
  }
  const int64_t div = int64_t{1} << ch.size();
  if (o.image_size() < div || o.image_size() % div != 0)
    fail("image_size " + std::to_string(o.image_size()) +
         " must be a multiple of 2^stages = " + std::to_string(div));
  if (o.fc_units() < 1) fail("fc_units must be >= 1");
  for (double p : {o.encoder_dropout(), o.decoder_dropout()})
    if (!(p >= 0.0 && p < 1.0)) fail("dropout must be in [0, 1), got " + std::to_string(p));
  if (!(o.latent_noise() >= 0.0)) fail("latent_noise must be >= 0");
  if (!(o.layer_norm_eps() > 0.0)) fail("layer_norm_eps must be > 0");
  if (o.output_activation() != "sigmoid" && o.output_activation() != "relu")
    fail("output_activation must be 'sigmoid' or 'relu', got '" + o.output_activation() + "'");
  if (o.decoder_input_norm() != "none" && o.decoder_input_norm() != "batch")
    fail("decoder_input_norm must be 'none' or 'batch', got '" + o.decoder_input_norm() + "'");
  if (o.input_norm() != "none" && o.input_norm() != "frame")
    fail("input_norm must be 'none' or 'frame', got '" + o.input_norm() + "'");
  if (o.encoder_input() != "frames" && o.encoder_input() != "frames+diff" && o.encoder_input() != "diff")
    fail("encoder_input must be 'frames', 'frames+diff' or 'diff', got '" + o.encoder_input() + "'");
  if (o.decoder_output() != "frames" && o.decoder_output() != "frames+diff")
    fail("decoder_output must be 'frames' or 'frames+diff', got '" + o.decoder_output() + "'");
  if (!(o.diff_scale() > 0.0) || !std::isfinite(o.diff_scale()))
    fail("diff_scale must be a positive number, got " + std::to_string(o.diff_scale()));
  if (o.coarse_grid() < 0 || (o.coarse_grid() > 0 && o.image_size() % o.coarse_grid() != 0))
    fail("coarse_grid must be 0 (none) or a positive divisor of image_size " +
         std::to_string(o.image_size()) + ", got " + std::to_string(o.coarse_grid()));
  if (o.colour_units() < 0) fail("colour_units must be >= 0, got " + std::to_string(o.colour_units()));
  if (o.colour_units() > 0 && o.coarse_grid() == 0)
    fail("colour_units " + std::to_string(o.colour_units()) +
         " needs the coarse colour path (coarse_grid > 0)");
  if (!(o.colour_weight() > 0.0) || !std::isfinite(o.colour_weight()))
    fail("colour_weight must be a positive number, got " + std::to_string(o.colour_weight()));
  if (o.decoder_context() != "none" && o.decoder_context() != "last-frame")
    fail("decoder_context must be 'none' or 'last-frame', got '" + o.decoder_context() + "'");
  if (o.decoder_reads_context()) {
    if (o.context_channels() < 1)
      fail("context_channels must be >= 1, got " + std::to_string(o.context_channels()));
    if (o.decoder_output() != "frames")
      fail("decoder_context 'last-frame' needs decoder_output 'frames', got '" + o.decoder_output() + "'");
    if (o.coarse_grid() != 0)
      fail("decoder_context 'last-frame' needs coarse_grid 0 (the colours come from the last frame), got " +
           std::to_string(o.coarse_grid()));
  }
}

}  // namespace episodic
