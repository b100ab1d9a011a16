// episodic/model/model_info.h — layer table, parameter counts and FLOPs of a
// network, computed from its hyper-parameters alone (no weights are built).
//
// Usage:
//   episodic::ModelInfo info = episodic::describe_model(episodic::preset("cpu-64"));
//   std::cout << episodic::format_model_info(info);      // the table
//   double gflop = info.flops_train_per_clip / 1e9;
//
// FLOPs count 2 per multiply-add of the convolutions, transposed convolutions,
// fully connected and LSTM gate products (each ConvLSTM step counted over the
// whole [x ; h] input, also at step 0 where h = 0); element-wise work (gates,
// layer norm, activations) is not counted. A training step is counted as 3×
// the forward (forward, gradient of the input, gradient of the weights).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "model/model_options.h"

namespace episodic {

struct LayerInfo {
  std::string net;                 ///< "encoder", "decoder_recon", "decoder_pred"
  std::string name;                ///< parameter prefix, e.g. "lstm0"
  std::string kind;                ///< e.g. "conv 5x5/2 + LN + ReLU + dropout"
  std::vector<int64_t> out_shape;  ///< per frame: {C, H, W}
  int64_t params = 0;
  int64_t steps = 0;          ///< how often it runs per clip
  double flops_per_step = 0;  ///< per sample
};

struct ModelInfo {
  ModelOptions options;
  std::vector<LayerInfo> layers;
  int64_t params_encoder = 0;
  int64_t params_decoder = 0;  ///< each of the two decoders
  int64_t params_total = 0;
  double flops_encode_per_clip = 0;   ///< encoder over frames_in frames
  double flops_forward_per_clip = 0;  ///< encoder + both decoders
  double flops_train_per_clip = 0;    ///< 3 × forward
};

ModelInfo describe_model(const ModelOptions& options);

/// Human-readable table (one line per layer, totals at the end).
std::string format_model_info(const ModelInfo& info);
/// The same as JSON (layers array + totals + options).
std::string model_info_json(const ModelInfo& info);

}  // namespace episodic
