// episodic/model/fused_ops.h — the fast CPU paths of the network.
//
// Usage:
//   auto [c, h] = episodic::lstm_gates(zx, zh, c_prev);       // one pass, own backward
//   auto y = episodic::conv_transpose2d_stride2(x, w, b, k);   // oneDNN conv + pixel shuffle
//
// Each function has a plain counterpart built from textbook tensor ops
// (lstm_gates_reference, at::conv_transpose2d); the golden tests check that
// both give the same values and gradients as the Python reference.
#pragma once

#include <torch/torch.h>

#include <utility>

namespace episodic {

/// ConvLSTM gate math and state update in one pass:
///   z = zx + zh, (i, j, f, o) = split(z, 4 along dim 1),
///   c = c_prev·σ(f + forget_bias) + σ(i)·tanh(j),   h = tanh(c)·σ(o).
/// zx, zh: [B, 4C, ...] (either may be undefined = 0, not both);
/// c_prev: [B, C, ...] or undefined (zero state). Returns (c, h), [B, C, ...].
/// Differentiable in zx, zh and c_prev (hand-written backward, no temporaries
/// beyond the saved gate activations). float32 CPU; other devices / dtypes
/// fall back to lstm_gates_reference. A channels-last [B, 4C, H, W] zx (or
/// zh) keeps that format: the others are read (made) channels-last, c and h
/// come out channels-last, each pixel's 4C gates handled in one pass; the
/// function is the same as on NCHW inputs. Otherwise c, h are NCHW.
std::pair<torch::Tensor, torch::Tensor> lstm_gates(const torch::Tensor& zx, const torch::Tensor& zh,
                                                   const torch::Tensor& c_prev, double forget_bias = 1.0);

/// Whether t is a 4-d tensor laid out channels-last (NHWC) and not also
/// NCHW-contiguous (as a 1×1 map or a single channel would be).
bool is_channels_last(const torch::Tensor& t);

/// The same with plain tensor ops (autograd through ATen).
std::pair<torch::Tensor, torch::Tensor> lstm_gates_reference(const torch::Tensor& zx, const torch::Tensor& zh,
                                                             const torch::Tensor& c_prev,
                                                             double forget_bias = 1.0);

/// Transposed convolution, stride 2, kernel k (odd), padding (k-1)/2,
/// output padding 1: [N, Cin, H, W] → [N, Cout, 2H, 2W], i.e. exactly
/// at::conv_transpose2d(x, weight, bias, 2, (k-1)/2, 1).
/// weight: [Cin, Cout, k, k] (transposed-conv layout); bias: [Cout] or undefined.
/// Computed as one ordinary convolution with a (k+1)/2 window producing the
/// four output phases as 4·Cout channels, then a pixel shuffle; the phase
/// kernel is gathered from `weight` differentiably.
torch::Tensor conv_transpose2d_stride2(const torch::Tensor& x, const torch::Tensor& weight,
                                       const torch::Tensor& bias);

}  // namespace episodic
