#include "model/model_info.h"

#include <nlohmann/json.hpp>

#include <cstdio>
#include <sstream>

#include "model/checkpoint.h"

namespace episodic {
namespace {

std::string kxk(int64_t k) { return std::to_string(k) + "x" + std::to_string(k); }

}  // namespace

ModelInfo describe_model(const ModelOptions& o) {
  validate_options(o);
  ModelInfo info;
  info.options = o;
  const auto& ch = o.stage_channels();
  const auto& ks = o.stage_kernels();
  const int64_t S = static_cast<int64_t>(ch.size());
  const int64_t F = o.fc_units();
  const int64_t top = o.image_size() >> S;
  const int64_t Tin = o.frames_in();
  auto add = [&](const std::string& net, const std::string& name, const std::string& kind,
                 std::vector<int64_t> shape, int64_t params, int64_t steps, double flops) {
    info.layers.push_back({net, name, kind, std::move(shape), params, steps, flops});
  };
  auto ln = [](int64_t c) { return 2 * c; };
  // Encoder.
  int64_t size = o.image_size();
  for (int64_t s = 0; s < S; ++s) {
    const int64_t in = s == 0 ? o.encoder_channels() : ch[s - 1];
    const int64_t out = s == 0 ? ch[0] : ch[s - 1];
    const int64_t k = ks[s == 0 ? 0 : s - 1];
    size /= 2;
    add("encoder", "down" + std::to_string(s), "conv " + kxk(k) + "/2 + LN + ReLU + dropout",
        {out, size, size}, out * in * k * k + ln(out), Tin, 2.0 * size * size * out * in * k * k);
    const int64_t kl = ks[s];
    add("encoder", "lstm" + std::to_string(s), "ConvLSTM " + kxk(kl) + " + LN + dropout", {ch[s], size, size},
        4 * ch[s] * (out + ch[s]) * kl * kl + 4 * ch[s] + ln(ch[s]), Tin,
        2.0 * size * size * 4 * ch[s] * (out + ch[s]) * kl * kl);
  }
  add("encoder", "fc", "conv " + kxk(top) + " valid + ReLU + dropout", {F, 1, 1},
      F * ch.back() * top * top + F, Tin, 2.0 * F * ch.back() * top * top);
  const int64_t g = o.coarse_grid();
  const int64_t N = o.colour_units();
  if (g > 0) {
    const int64_t cells = o.coarse_channels() * g * g;
    const int64_t to = N > 0 ? N : F;
    add("encoder", "coarse", kxk(g) + " cell means, linear, " + (N > 0 ? "+ ReLU" : "added to fc"),
        {to, 1, 1}, cells * to + to, Tin, 2.0 * cells * to);
  }
  add("encoder", "fc_lstm", "fc-LSTM (latent = [c ; h])", {2 * F, 1, 1}, 4 * F * 2 * F + 4 * F, Tin,
      2.0 * 4 * F * 2 * F);
  if (N > 0)
    add("encoder", "colour_lstm", "LSTM on the cells (latent += w*[c ; h])", {2 * N, 1, 1},
        4 * N * 2 * N + 4 * N, Tin, 2.0 * 4 * N * 2 * N);
  // Decoders (identical shapes, separate weights).
  for (const char* net : {"decoder_recon", "decoder_pred"}) {
    const int64_t T = std::string(net) == "decoder_recon" ? o.frames_in() : o.frames_out();
    add(net, "fc_lstm", "fc-LSTM, no input, starts from V + dropout", {F, 1, 1}, 4 * F * F + 4 * F, T,
        2.0 * 4 * F * F);
    const int64_t ctop = ch.back();
    add(net, "fc", "transposed conv " + kxk(top) + " valid + ReLU + dropout", {ctop, top, top},
        F * ctop * top * top + ctop, T, 2.0 * F * ctop * top * top);
    int64_t sz = top;
    for (int64_t s = S - 1; s >= 0; --s) {
      const int64_t k = ks[s];
      int64_t in = ctop;
      if (s < S - 1) {
        in = ch[s + 1];
        add(net, "up" + std::to_string(s), "transposed conv " + kxk(k) + "/2 + LN + ReLU + dropout",
            {in, 2 * sz, 2 * sz}, in * in * k * k + ln(in), T, 2.0 * sz * sz * in * in * k * k);
        sz *= 2;
      }
      add(net, "lstm" + std::to_string(s), "ConvLSTM " + kxk(k) + " + LN + dropout", {ch[s], sz, sz},
          4 * ch[s] * (in + ch[s]) * k * k + 4 * ch[s] + ln(ch[s]), T,
          2.0 * sz * sz * 4 * ch[s] * (in + ch[s]) * k * k);
    }
    const int64_t k0 = ks[0];
    const int64_t cout = o.decoder_channels();
    const std::string act = o.decoder_reads_context() ? std::string("linear")
                            : cout == o.channels()    ? o.output_activation()
                                                      : o.output_activation() + ", diff linear";
    add(net, "out", "transposed conv " + kxk(k0) + "/2 + " + act, {cout, 2 * sz, 2 * sz},
        ch[0] * cout * k0 * k0 + cout, T, 2.0 * sz * sz * ch[0] * cout * k0 * k0);
    if (N > 0)
      add(net, "colour_lstm", "LSTM, no input, starts from V's colour part", {N, 1, 1}, 4 * N * N + 4 * N, T,
          2.0 * 4 * N * N);
    if (o.decoder_reads_context()) {
      const int64_t c = o.channels(), K = o.context_channels(), hw = 2 * sz;
      // The content path runs once per clip (steps 1), the head at every step.
      add(net, "content_in", "content: conv 3x3 of the last frame + ReLU", {K, hw, hw}, c * K * 9 + K, 1,
          2.0 * hw * hw * K * c * 9);
      add(net, "content_mid", "content: conv 3x3 + ReLU", {K, hw, hw}, K * K * 9 + K, 1,
          2.0 * hw * hw * K * K * 9);
      add(net, "head_hidden", "conv 3x3 of [out ; content] + ReLU", {K, hw, hw}, (cout + K) * K * 9 + K, T,
          2.0 * hw * hw * K * (cout + K) * 9);
      add(net, "head_out", "conv 1x1, + the last frame", {c, hw, hw}, K * c + c, T, 2.0 * hw * hw * c * K);
    }
    if (g > 0) {
      const int64_t from = N > 0 ? N : F;
      add(net, "coarse",
          std::string("linear from ") + (N > 0 ? "colour_lstm, " : "fc_lstm, ") + kxk(g) + " bilinear, + out",
          {cout, g, g}, from * cout * g * g + cout * g * g, T, 2.0 * from * cout * g * g);
    }
  }
  for (const auto& l : info.layers) {
    const double f = l.flops_per_step * static_cast<double>(l.steps);
    if (l.net == "encoder") {
      info.params_encoder += l.params;
      info.flops_encode_per_clip += f;
    } else if (l.net == "decoder_recon") {
      info.params_decoder += l.params;
    }
    info.flops_forward_per_clip += f;
  }
  info.params_total = info.params_encoder + 2 * info.params_decoder;
  info.flops_train_per_clip = 3.0 * info.flops_forward_per_clip;
  return info;
}

std::string format_model_info(const ModelInfo& info) {
  std::ostringstream os;
  const auto& o = info.options;
  os << "model " << o.name() << ": " << o.image_size() << "x" << o.image_size() << "x" << o.channels() << ", "
     << o.stage_channels().size() << " stages, fc " << o.fc_units() << ", latent " << o.latent_dim()
     << ", frames " << o.frames_in() << " in / " << o.frames_out() << " out\n";
  char line[256];
  std::snprintf(line, sizeof line, "%-14s %-11s %-48s %-15s %11s %6s %12s\n", "net", "layer", "kind",
                "out (C,H,W)", "params", "steps", "MFLOP/clip");
  os << line;
  for (const auto& l : info.layers) {
    std::string shape = std::to_string(l.out_shape[0]) + "x" + std::to_string(l.out_shape[1]) + "x" +
                        std::to_string(l.out_shape[2]);
    std::snprintf(line, sizeof line, "%-14s %-11s %-48s %-15s %11lld %6lld %12.1f\n", l.net.c_str(),
                  l.name.c_str(), l.kind.c_str(), shape.c_str(), static_cast<long long>(l.params),
                  static_cast<long long>(l.steps), l.flops_per_step * l.steps / 1e6);
    os << line;
  }
  std::snprintf(line, sizeof line,
                "parameters: encoder %lld, each decoder %lld, total %lld (%.2f M)\n"
                "GFLOP per clip: encode %.3f, forward %.3f, training step %.3f\n",
                static_cast<long long>(info.params_encoder), static_cast<long long>(info.params_decoder),
                static_cast<long long>(info.params_total), info.params_total / 1e6,
                info.flops_encode_per_clip / 1e9, info.flops_forward_per_clip / 1e9,
                info.flops_train_per_clip / 1e9);
  os << line;
  return os.str();
}

std::string model_info_json(const ModelInfo& info) {
  nlohmann::ordered_json j;
  j["options"] = nlohmann::json::parse(options_to_json(info.options));
  j["layers"] = nlohmann::json::array();
  for (const auto& l : info.layers) {
    j["layers"].push_back({{"net", l.net},
                           {"name", l.name},
                           {"kind", l.kind},
                           {"out_shape", l.out_shape},
                           {"params", l.params},
                           {"steps", l.steps},
                           {"flops_per_step", l.flops_per_step}});
  }
  j["params_encoder"] = info.params_encoder;
  j["params_decoder"] = info.params_decoder;
  j["params_total"] = info.params_total;
  j["flops_encode_per_clip"] = info.flops_encode_per_clip;
  j["flops_forward_per_clip"] = info.flops_forward_per_clip;
  j["flops_train_per_clip"] = info.flops_train_per_clip;
  return j.dump(2);
}

}  // namespace episodic
