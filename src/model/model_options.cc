#include "model/model_options.h"

#include <nlohmann/json.hpp>

#include <cmath>
#include <map>
#include <set>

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

namespace {

const std::vector<std::string>& option_fields() {
  static const std::vector<std::string> f = {
      "name",           "channels",       "image_size",       "frames_in",       "frames_out",
      "stage_channels", "stage_kernels",  "fc_units",         "encoder_dropout", "decoder_dropout",
      "latent_noise",   "layer_norm_eps", "output_activation"};
  return f;
}

}  // namespace

std::string options_to_json(const ModelOptions& o) {
  nlohmann::ordered_json j;
  j["name"] = o.name();
  j["channels"] = o.channels();
  j["image_size"] = o.image_size();
  j["frames_in"] = o.frames_in();
  j["frames_out"] = o.frames_out();
  j["stage_channels"] = o.stage_channels();
  j["stage_kernels"] = o.stage_kernels();
  j["fc_units"] = o.fc_units();
  j["encoder_dropout"] = o.encoder_dropout();
  j["decoder_dropout"] = o.decoder_dropout();
  j["latent_noise"] = o.latent_noise();
  j["layer_norm_eps"] = o.layer_norm_eps();
  j["output_activation"] = o.output_activation();
  // Written only when not the default, so the options text (and with it the
  // fingerprint of every model trained before the field existed) is unchanged.
  if (o.encoder_input() != "frames") j["encoder_input"] = o.encoder_input();
  if (o.input_norm() != "none") j["input_norm"] = o.input_norm();
  if (o.decoder_input_norm() != "none") j["decoder_input_norm"] = o.decoder_input_norm();
  if (o.decoder_output() != "frames") j["decoder_output"] = o.decoder_output();
  if (o.diff_scale() != 1.0) j["diff_scale"] = o.diff_scale();
  if (o.coarse_grid() != 0) j["coarse_grid"] = o.coarse_grid();
  if (o.colour_units() != 0) {
    j["colour_units"] = o.colour_units();
    j["colour_weight"] = o.colour_weight();
  }
  if (o.decoder_reads_context()) {
    j["decoder_context"] = o.decoder_context();
    j["context_channels"] = o.context_channels();
  }
  return j.dump();
}

ModelOptions options_from_json(const std::string& text, const std::string& context) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const std::exception& e) {
    throw Error(context + ": model options are not valid JSON: " + e.what());
  }
  if (!j.is_object()) throw Error(context + ": model options must be a JSON object");
  const auto& fields = option_fields();
  std::set<std::string> known(fields.begin(), fields.end());
  known.insert("encoder_input");       // optional, default "frames"
  known.insert("input_norm");          // optional, default "none"
  known.insert("decoder_input_norm");  // optional, default "none"
  known.insert("decoder_output");      // optional, default "frames"
  known.insert("diff_scale");          // optional, default 1
  known.insert("coarse_grid");         // optional, default 0
  known.insert("colour_units");        // optional, default 0
  known.insert("colour_weight");       // optional, default 1
  known.insert("decoder_context");     // optional, default "none"
  known.insert("context_channels");    // optional, default 16
  for (auto it = j.begin(); it != j.end(); ++it) {
    if (!known.count(it.key())) throw Error(context + ": unknown model option '" + it.key() + "'");
  }
  for (const auto& f : fields) {
    if (!j.contains(f)) throw Error(context + ": model option '" + f + "' is missing");
  }
  ModelOptions o;
  try {
    o.name(j.at("name").get<std::string>())
        .channels(j.at("channels").get<int64_t>())
        .image_size(j.at("image_size").get<int64_t>())
        .frames_in(j.at("frames_in").get<int64_t>())
        .frames_out(j.at("frames_out").get<int64_t>())
        .stage_channels(j.at("stage_channels").get<std::vector<int64_t>>())
        .stage_kernels(j.at("stage_kernels").get<std::vector<int64_t>>())
        .fc_units(j.at("fc_units").get<int64_t>())
        .encoder_dropout(j.at("encoder_dropout").get<double>())
        .decoder_dropout(j.at("decoder_dropout").get<double>())
        .latent_noise(j.at("latent_noise").get<double>())
        .layer_norm_eps(j.at("layer_norm_eps").get<double>())
        .output_activation(j.at("output_activation").get<std::string>())
        .encoder_input(j.value("encoder_input", std::string("frames")))
        .input_norm(j.value("input_norm", std::string("none")))
        .decoder_input_norm(j.value("decoder_input_norm", std::string("none")))
        .decoder_output(j.value("decoder_output", std::string("frames")))
        .diff_scale(j.value("diff_scale", 1.0))
        .coarse_grid(j.value("coarse_grid", int64_t{0}))
        .colour_units(j.value("colour_units", int64_t{0}))
        .colour_weight(j.value("colour_weight", 1.0))
        .decoder_context(j.value("decoder_context", std::string("none")))
        .context_channels(j.value("context_channels", int64_t{16}));
  } catch (const nlohmann::json::exception& e) {
    throw Error(context + ": model option of the wrong type: " + e.what());
  }
  try {
    validate_options(o);
  } catch (const Error& e) {
    throw Error(context + ": " + e.what());
  }
  return o;
}

}  // namespace episodic
