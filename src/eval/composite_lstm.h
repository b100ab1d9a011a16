// episodic/eval/composite_lstm.h — the Srivastava et al. (2015) composite LSTM baseline.
//
// Usage:
//   episodic::eval::CompositeLstmOptions opt;  opt.hidden(256).epochs(30);
//   episodic::eval::CompositeLstm net(feature_dim, opt);
//   episodic::eval::train_composite_lstm(net, train_sequences, opt);   // [N][T][D]
//   cv::Mat desc = episodic::eval::lstm_descriptors(net, eval_sequences, opt);  // [N, 2·hidden]
//
// "Unsupervised Learning of Video Representations using LSTMs": an encoder
// LSTM reads the per-frame feature vectors of the input frames; from its
// final state a reconstruction LSTM emits the input features in reverse
// order and a future LSTM emits the features of the following frames
// (unconditioned decoders: zero inputs; a linear layer maps each hidden
// state to a feature vector). Trained with the mean squared error of both
// decoders on the training split. The descriptor of a clip is the encoder's
// final state [h ; c] (2·hidden values).
// Per-frame features are the caller's: downsampled pixels by default
// (eval/pixel_baselines.h) or a user's CNN features (eval/npy_reader.h).
// libtorch (torch::nn::LSTM), CPU or CUDA.
#pragma once

#include <torch/torch.h>

#include <opencv2/core.hpp>

#include <vector>

namespace episodic::eval {

struct CompositeLstmOptions {
  TORCH_ARG(int64_t, hidden) = 256;    ///< units per LSTM (the paper: 2048)
  TORCH_ARG(int64_t, frames_in) = 5;   ///< frames read by the encoder
  TORCH_ARG(int64_t, frames_out) = 5;  ///< future frames predicted
  TORCH_ARG(int64_t, epochs) = 30;     ///< passes over the training sequences
  TORCH_ARG(int64_t, batch_size) = 32;
  TORCH_ARG(double, learning_rate) = 1e-3;  ///< Adam
  TORCH_ARG(uint64_t, seed) = 1;            ///< initialisation and batch order
  TORCH_ARG(torch::Device, device) = torch::kCPU;
};

/// Sequences of per-frame feature vectors: [clip][frame] → D floats.
using FeatureSequences = std::vector<cv::Mat>;  ///< each [T, D] CV_32F

class CompositeLstmImpl : public torch::nn::Module {
 public:
  CompositeLstmImpl(int64_t feature_dim, const CompositeLstmOptions& opt);

  /// x: [B, frames_in, D] → (h, c) of the encoder's last step, each [B, hidden].
  std::pair<torch::Tensor, torch::Tensor> encode(const torch::Tensor& x);
  /// x: [B, frames_in, D] → (reconstruction [B, frames_in, D] in reverse
  /// frame order, prediction [B, frames_out, D]).
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& x);

  int64_t feature_dim() const { return feature_dim_; }

 private:
  torch::Tensor unroll(torch::nn::LSTM& lstm, torch::nn::Linear& head, const torch::Tensor& h,
                       const torch::Tensor& c, int64_t steps);
  int64_t feature_dim_;
  CompositeLstmOptions opt_;
  torch::nn::LSTM encoder_{nullptr}, recon_{nullptr}, future_{nullptr};
  torch::nn::Linear recon_head_{nullptr}, future_head_{nullptr};
};
TORCH_MODULE(CompositeLstm);

/// Trains on the sequences of at least frames_in + frames_out frames (shorter
/// ones are skipped). Shows a progress bar.
/// Returns the final epoch's mean loss. Throws episodic::Error when no
/// sequence is long enough.
double train_composite_lstm(CompositeLstm& net, const FeatureSequences& train,
                            const CompositeLstmOptions& opt);

/// Encoder states [h ; c] of each sequence's first frames_in frames:
/// [N, 2·hidden] CV_32F. Throws episodic::Error for a sequence that is
/// too short or of another feature size.
cv::Mat lstm_descriptors(CompositeLstm& net, const FeatureSequences& seqs, const CompositeLstmOptions& opt);

}  // namespace episodic::eval
