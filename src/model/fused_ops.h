// episodic/model/fused_ops.h — the fast CPU paths of the network.
//
// Usage:
//   auto [c, h] = episodic::lstm_gates(zx, zh, c_prev);       // one pass, own backward
//   auto y = episodic::conv_transpose2d_stride2(x, w, b, k);   // oneDNN conv + pixel shuffle
//   auto z = episodic::conv2d_winograd(x, w, b);               // 5×5 conv, 6.25× fewer products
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

/// Kernel sizes conv2d_winograd handles: 5 (the paper's two large
/// ConvLSTMs). The 3×3 layers work on 16×16 maps and smaller, where the
/// direct convolution costs little.
bool winograd_kernel_size(int64_t k);

/// A stride-1 convolution weight [Cout, Cin, 5, 5] carried into the Winograd
/// domain of F(4×4, 5×5): [64, Cin, Cout], computed in double. Made once for
/// the many inputs of one weight.
torch::Tensor winograd_weight(const torch::Tensor& weight);

/// conv2d(x, weight, bias, stride 1, padding 2) by Winograd's minimal
/// filtering F(4×4, 5×5) (Lavin & Gray 2016): each 4×4 output tile from an
/// 8×8 input tile with 64 multiplications per channel pair instead of 400
/// (6.25× fewer), as 64 matrix products [tiles, Cin]·[Cin, Cout] between an
/// input and an output transform.
/// x: float32 CPU [N, Cin, H, W] (any H, W; any layout, read channels-last);
/// weight: [Cout, Cin, 5, 5]; u: winograd_weight(weight) or undefined (then
/// made here); bias: [Cout] or undefined. Returns channels-last
/// [N, Cout, H, W]. The values are those of the direct convolution to float
/// rounding: about 1e-5 of the output's largest magnitude at the paper's
/// sizes, against about 1e-6 for the direct one (the transforms'
/// interpolation points are 0, ±1, ±2, ±1/2, ∞). Differentiable in x, weight
/// and bias: the backward pass is the direct convolution's.
torch::Tensor conv2d_winograd(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                              const torch::Tensor& u = {});

/// Transposed convolution, stride 2, kernel k (odd), padding (k-1)/2,
/// output padding 1: [N, Cin, H, W] → [N, Cout, 2H, 2W], i.e. exactly
/// at::conv_transpose2d(x, weight, bias, 2, (k-1)/2, 1).
/// weight: [Cin, Cout, k, k] (transposed-conv layout); bias: [Cout] or undefined.
/// Computed as one ordinary convolution with a (k+1)/2 window producing the
/// four output phases as 4·Cout channels, then a pixel shuffle; the phase
/// kernel is gathered from `weight` differentiably.
torch::Tensor conv_transpose2d_stride2(const torch::Tensor& x, const torch::Tensor& weight,
                                       const torch::Tensor& bias);

/// The CPU generator the network's own random draws use on this thread
/// (dropout masks, latent noise): libtorch's default CPU generator, unless a
/// ScopedThreadGenerator is alive on this thread, then that one's.
at::Generator model_generator();

/// For its lifetime, this thread's model_generator() is a CPU generator of its
/// own, seeded with `seed`: threads that each run a part of one batch then
/// draw reproducibly, whatever order they run in. Nests; not copyable.
class ScopedThreadGenerator {
 public:
  explicit ScopedThreadGenerator(uint64_t seed);
  ~ScopedThreadGenerator();
  ScopedThreadGenerator(const ScopedThreadGenerator&) = delete;
  ScopedThreadGenerator& operator=(const ScopedThreadGenerator&) = delete;

 private:
  at::Generator gen_;
  const at::Generator* previous_;
};

/// For its lifetime, this thread's intra-op parallel regions (ATen's and
/// oneDNN's, both on OpenMP) use `threads` threads; other threads keep
/// theirs (OpenMP's setting is per thread). Nests; not copyable. A build of
/// libtorch without OpenMP: no effect.
class ScopedIntraOpThreads {
 public:
  explicit ScopedIntraOpThreads(int threads);
  ~ScopedIntraOpThreads();
  ScopedIntraOpThreads(const ScopedIntraOpThreads&) = delete;
  ScopedIntraOpThreads& operator=(const ScopedIntraOpThreads&) = delete;

 private:
  int previous_ = 0;
};

/// Inverted dropout in training, as torch::dropout(x, p, true): each element
/// kept with probability 1 - p and scaled by 1 / (1 - p), else 0. On a CPU
/// float tensor the mask is drawn in parallel from a counter-based hash
/// (SplitMix64 of one 64-bit seed and the element's index, two elements per
/// hash, compared with p in 32 bits), where libtorch draws it serially, one
/// Mersenne-Twister number per element. The seed is taken from
/// model_generator(), so torch::manual_seed repeats a run and every call
/// draws a new mask. Differentiable in x (its gradient is the mask). Other
/// devices and types: torch::dropout. p in [0, 1).
torch::Tensor dropout(const torch::Tensor& x, double p);

}  // namespace episodic
