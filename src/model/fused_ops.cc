// Fast CPU paths: fused ConvLSTM gates (forward + backward loops), the
// stride-2 transposed convolution as convolution + pixel shuffle, and the
// 5×5 convolution by Winograd's F(4×4, 5×5).
//
// This file is compiled with -O3 -ffast-math (see CMakeLists.txt) so that the
// exp() in the gate loops vectorises through glibc's libmvec; the loops are
// cloned for AVX-512 / AVX2 / baseline and picked at load time.
#include "model/fused_ops.h"

#include <ATen/CPUGeneratorImpl.h>
#include <ATen/Parallel.h>
#include <oneapi/dnnl/dnnl.hpp>
#ifdef _OPENMP
#include <omp.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <mutex>
#include <optional>
#include <vector>

#include "util/error.h"

namespace episodic {
namespace {

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define EPISODIC_CLONES __attribute__((target_clones("avx512f", "arch=haswell", "default")))
#else
#define EPISODIC_CLONES
#endif

inline float sigmoidf(float x) { return 1.0f / (1.0f + std::exp(-x)); }
inline float tanhf_fast(float x) { return 2.0f / (1.0f + std::exp(-2.0f * x)) - 1.0f; }

// kBlock values of one gate segment: a points at gate block i of this sample
// + offset r (gates j, f, o follow at +chw, +2chw, +3chw); b likewise (if
// HB); cp, c, h at the state offset; g (saved activations, 4 blocks like a;
// if HG). The flags are template parameters so that the loop is branch-free;
// its fixed trip count makes it one or a few whole vectors (exp from libmvec).
// Not inlined (and cloned per CPU itself): one body per variant and CPU, so
// a value's bits never depend on where the block lies (inlined copies may
// contract multiply-adds differently).
constexpr int64_t kBlock = 16;

template <bool HB, bool HC, bool HG>
EPISODIC_CLONES __attribute__((noinline)) void gates_forward_block(
    const float* __restrict__ a, const float* __restrict__ b, const float* __restrict__ cp,
    float* __restrict__ c, float* __restrict__ h, float* __restrict__ g, int64_t chw, float fb) {
  for (int64_t k = 0; k < kBlock; ++k) {
    float zi = a[k], zj = a[k + chw], zf = a[k + 2 * chw], zo = a[k + 3 * chw];
    if (HB) {
      zi += b[k];
      zj += b[k + chw];
      zf += b[k + 2 * chw];
      zo += b[k + 3 * chw];
    }
    const float gi = sigmoidf(zi), gj = tanhf_fast(zj), gf = sigmoidf(zf + fb), go = sigmoidf(zo);
    const float cn = (HC ? cp[k] * gf : 0.0f) + gi * gj;
    const float tc = tanhf_fast(cn);
    c[k] = cn;
    h[k] = tc * go;
    if (HG) {
      g[k] = gi;
      g[k + chw] = gj;
      g[k + 2 * chw] = gf;
      g[k + 3 * chw] = go;
    }
  }
}

// n values: whole blocks in place, the rest through a zero-padded block on
// the stack. So every value goes through the same vector code whatever the
// segment's length, layout (NCHW runs, channels-last pixels) or whether the
// activations are saved: the same inputs give the same bits.
template <bool HB, bool HC, bool HG>
__attribute__((always_inline)) inline void gates_forward_loop(const float* a, const float* b, const float* cp,
                                                              float* c, float* h, float* g, int64_t n,
                                                              int64_t chw, float fb) {
  int64_t k = 0;
  for (; k + kBlock <= n; k += kBlock)
    gates_forward_block<HB, HC, HG>(a + k, HB ? b + k : b, HC ? cp + k : cp, c + k, h + k, HG ? g + k : g,
                                    chw, fb);
  const int64_t rest = n - k;
  if (rest == 0) return;
  float la[4 * kBlock] = {}, lb[4 * kBlock] = {}, lcp[kBlock] = {}, lc[kBlock], lh[kBlock], lg[4 * kBlock];
  for (int64_t q = 0; q < 4; ++q)
    for (int64_t i = 0; i < rest; ++i) {
      la[q * kBlock + i] = a[k + i + q * chw];
      if (HB) lb[q * kBlock + i] = b[k + i + q * chw];
    }
  if (HC)
    for (int64_t i = 0; i < rest; ++i) lcp[i] = cp[k + i];
  gates_forward_block<HB, HC, HG>(la, lb, lcp, lc, lh, lg, kBlock, fb);
  for (int64_t i = 0; i < rest; ++i) {
    c[k + i] = lc[i];
    h[k + i] = lh[i];
    if (HG)
      for (int64_t q = 0; q < 4; ++q) g[k + i + q * chw] = lg[q * kBlock + i];
  }
}

EPISODIC_CLONES
void gates_forward_segment(const float* a, const float* b, const float* cp, float* c, float* h, float* g,
                           int64_t n, int64_t chw, float fb) {
  switch ((b ? 4 : 0) | (cp ? 2 : 0) | (g ? 1 : 0)) {
    case 0: gates_forward_loop<false, false, false>(a, b, cp, c, h, g, n, chw, fb); break;
    case 1: gates_forward_loop<false, false, true>(a, b, cp, c, h, g, n, chw, fb); break;
    case 2: gates_forward_loop<false, true, false>(a, b, cp, c, h, g, n, chw, fb); break;
    case 3: gates_forward_loop<false, true, true>(a, b, cp, c, h, g, n, chw, fb); break;
    case 4: gates_forward_loop<true, false, false>(a, b, cp, c, h, g, n, chw, fb); break;
    case 5: gates_forward_loop<true, false, true>(a, b, cp, c, h, g, n, chw, fb); break;
    case 6: gates_forward_loop<true, true, false>(a, b, cp, c, h, g, n, chw, fb); break;
    default: gates_forward_loop<true, true, true>(a, b, cp, c, h, g, n, chw, fb); break;
  }
}

// Backward of one segment. g: saved activations; c: the new cell state (its
// tanh is recomputed); dz: 4 gate blocks out; cp and dcp: previous state and
// its gradient (both present iff HC).
template <bool HC>
__attribute__((always_inline)) inline void gates_backward_loop(
    const float* __restrict__ gc, const float* __restrict__ gh, const float* __restrict__ g,
    const float* __restrict__ c, const float* __restrict__ cp, float* __restrict__ dz,
    float* __restrict__ dcp, int64_t n, int64_t chw) {
  for (int64_t k = 0; k < n; ++k) {
    const float gi = g[k], gj = g[k + chw], gf = g[k + 2 * chw], go = g[k + 3 * chw];
    const float tc = tanhf_fast(c[k]);
    const float dh = gh[k];
    const float dc = gc[k] + dh * go * (1.0f - tc * tc);
    dz[k] = dc * gj * gi * (1.0f - gi);
    dz[k + chw] = dc * gi * (1.0f - gj * gj);
    dz[k + 2 * chw] = HC ? dc * cp[k] * gf * (1.0f - gf) : 0.0f;
    dz[k + 3 * chw] = dh * tc * go * (1.0f - go);
    if (HC) dcp[k] = dc * gf;
  }
}

EPISODIC_CLONES
void gates_backward_segment(const float* gc, const float* gh, const float* g, const float* c, const float* cp,
                            float* dz, float* dcp, int64_t n, int64_t chw) {
  if (cp != nullptr && dcp != nullptr) {
    gates_backward_loop<true>(gc, gh, g, c, cp, dz, dcp, n, chw);
  } else {
    gates_backward_loop<false>(gc, gh, g, c, cp, dz, dcp, n, chw);
  }
}

// Calls f(gate offset, state offset, length, gate stride) over every state
// value of `batch` samples of `chw` values (`channels` channels) in parallel.
// NCHW: runs of one sample's C·H·W values, gate blocks chw apart.
// Channels-last: one pixel at a time, its C values, gate blocks C apart.
template <class F>
void for_cells(bool channels_last, int64_t batch, int64_t chw, int64_t channels, const F& f) {
  if (channels_last) {
    const int64_t c = channels;
    at::parallel_for(0, batch * chw / c, std::max<int64_t>(1, 8192 / c), [&](int64_t begin, int64_t end) {
      for (int64_t p = begin; p < end; ++p) f(p * 4 * c, p * c, c, c);
    });
    return;
  }
  at::parallel_for(0, batch * chw, 8192, [&](int64_t begin, int64_t end) {
    while (begin < end) {
      const int64_t s = begin / chw, r = begin % chw;
      const int64_t len = std::min(end - begin, chw - r);
      f(s * 4 * chw + r, s * chw + r, len, chw);
      begin += len;
    }
  });
}

const float* ptr_or_null(const torch::Tensor& t) { return t.defined() ? t.data_ptr<float>() : nullptr; }

struct GateShapes {
  int64_t batch, chw;
  std::vector<int64_t> state_shape;
};

GateShapes gate_shapes(const torch::Tensor& z) {
  EPISODIC_CHECK(z.dim() >= 2 && z.size(1) % 4 == 0, "gate tensor must be [B, 4C, ...], got " << z.sizes());
  GateShapes s;
  s.batch = z.size(0);
  s.state_shape = z.sizes().vec();
  s.state_shape[1] /= 4;
  s.chw = z.numel() / std::max<int64_t>(1, s.batch) / 4;
  return s;
}

// Forward without autograd; fills g when defined.
std::pair<torch::Tensor, torch::Tensor> gates_forward(const torch::Tensor& a, const torch::Tensor& b,
                                                      const torch::Tensor& cp, double fb,
                                                      torch::Tensor* g_out) {
  const GateShapes s = gate_shapes(a);
  const bool cl = is_channels_last(a);
  const auto format = cl ? torch::MemoryFormat::ChannelsLast : torch::MemoryFormat::Contiguous;
  torch::Tensor c = torch::empty(s.state_shape, a.options().memory_format(format));
  torch::Tensor h = torch::empty(s.state_shape, a.options().memory_format(format));
  torch::Tensor g;
  if (g_out != nullptr) g = torch::empty_like(a, format);
  const float* pa = a.data_ptr<float>();
  const float* pb = ptr_or_null(b);
  const float* pc = ptr_or_null(cp);
  float* pC = c.data_ptr<float>();
  float* pH = h.data_ptr<float>();
  float* pG = g.defined() ? g.data_ptr<float>() : nullptr;
  for_cells(cl, s.batch, s.chw, s.state_shape[1], [&](int64_t zo, int64_t so, int64_t len, int64_t stride) {
    gates_forward_segment(pa + zo, pb ? pb + zo : nullptr, pc ? pc + so : nullptr, pC + so, pH + so,
                          pG ? pG + zo : nullptr, len, stride, static_cast<float>(fb));
  });
  if (g_out != nullptr) *g_out = g;
  return {c, h};
}

// Contiguous in `format` (undefined stays undefined).
torch::Tensor contiguous_or_undef(const torch::Tensor& t,
                                  torch::MemoryFormat format = torch::MemoryFormat::Contiguous) {
  return t.defined() ? t.contiguous(format) : t;
}

class LstmGatesFunction : public torch::autograd::Function<LstmGatesFunction> {
 public:
  static torch::autograd::variable_list forward(torch::autograd::AutogradContext* ctx, torch::Tensor a,
                                                torch::Tensor b, torch::Tensor cp, double fb) {
    if (b.numel() == 0) b = torch::Tensor();
    if (cp.numel() == 0) cp = torch::Tensor();
    torch::Tensor g;
    auto [c, h] = gates_forward(a, b, cp, fb, &g);
    ctx->save_for_backward({g, c, cp.defined() ? cp : c});
    ctx->saved_data["has_b"] = b.defined();
    ctx->saved_data["has_cp"] = cp.defined();
    return {c, h};
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    auto saved = ctx->get_saved_variables();
    const torch::Tensor& g = saved[0];
    const torch::Tensor& c = saved[1];
    const torch::Tensor& cp = saved[2];
    const bool has_b = ctx->saved_data["has_b"].toBool();
    const bool has_cp = ctx->saved_data["has_cp"].toBool();
    const bool cl = is_channels_last(g);
    const auto format = cl ? torch::MemoryFormat::ChannelsLast : torch::MemoryFormat::Contiguous;
    torch::Tensor gc = grads[0].defined() ? grads[0].contiguous(format) : torch::zeros_like(c, format);
    torch::Tensor gh = grads[1].defined() ? grads[1].contiguous(format) : torch::zeros_like(c, format);
    torch::Tensor dz = torch::empty_like(g, format);
    torch::Tensor dcp = has_cp ? torch::empty_like(c, format) : torch::Tensor();
    const GateShapes s = gate_shapes(g);
    const float* pgc = gc.data_ptr<float>();
    const float* pgh = gh.data_ptr<float>();
    const float* pg = g.data_ptr<float>();
    const float* pc = c.data_ptr<float>();
    const float* pcp = has_cp ? cp.data_ptr<float>() : nullptr;
    float* pdz = dz.data_ptr<float>();
    float* pdcp = has_cp ? dcp.data_ptr<float>() : nullptr;
    for_cells(cl, s.batch, s.chw, s.state_shape[1], [&](int64_t zo, int64_t so, int64_t len, int64_t stride) {
      gates_backward_segment(pgc + so, pgh + so, pg + zo, pc + so, pcp ? pcp + so : nullptr, pdz + zo,
                             pdcp ? pdcp + so : nullptr, len, stride);
    });
    return {dz, has_b ? dz : torch::Tensor(), dcp, torch::Tensor()};
  }
};

}  // namespace

bool is_channels_last(const torch::Tensor& t) {
  return t.dim() == 4 && t.is_contiguous(torch::MemoryFormat::ChannelsLast) && !t.is_contiguous();
}

std::pair<torch::Tensor, torch::Tensor> lstm_gates_reference(const torch::Tensor& zx, const torch::Tensor& zh,
                                                             const torch::Tensor& c_prev,
                                                             double forget_bias) {
  EPISODIC_CHECK(zx.defined() || zh.defined(), "lstm_gates needs zx or zh");
  torch::Tensor z = zx.defined() ? (zh.defined() ? zx + zh : zx) : zh;
  auto parts = z.chunk(4, 1);
  torch::Tensor i = torch::sigmoid(parts[0]);
  torch::Tensor j = torch::tanh(parts[1]);
  torch::Tensor f = torch::sigmoid(parts[2] + forget_bias);
  torch::Tensor o = torch::sigmoid(parts[3]);
  torch::Tensor c = c_prev.defined() ? c_prev * f + i * j : i * j;
  torch::Tensor h = torch::tanh(c) * o;
  return {c, h};
}

std::pair<torch::Tensor, torch::Tensor> lstm_gates(const torch::Tensor& zx, const torch::Tensor& zh,
                                                   const torch::Tensor& c_prev, double forget_bias) {
  EPISODIC_CHECK(zx.defined() || zh.defined(), "lstm_gates needs zx or zh");
  const torch::Tensor& first = zx.defined() ? zx : zh;
  const bool cpu_float = first.device().is_cpu() && first.scalar_type() == torch::kFloat &&
                         (!zh.defined() || zh.scalar_type() == torch::kFloat) &&
                         (!c_prev.defined() || c_prev.scalar_type() == torch::kFloat);
  if (!cpu_float) return lstm_gates_reference(zx, zh, c_prev, forget_bias);
  // a = the defined one of (zx, zh), b = the other (or undefined). A
  // channels-last a keeps every tensor in that format (one pass per pixel's
  // gates, no conversion); otherwise all are made NCHW-contiguous.
  const auto format = is_channels_last(first) ? torch::MemoryFormat::ChannelsLast
                                              : torch::MemoryFormat::Contiguous;
  torch::Tensor a = contiguous_or_undef(first, format);
  torch::Tensor b = zx.defined() ? contiguous_or_undef(zh, format) : torch::Tensor();
  torch::Tensor cp = contiguous_or_undef(c_prev, format);
  if (b.defined()) EPISODIC_CHECK(b.sizes() == a.sizes(), "zx " << a.sizes() << " vs zh " << b.sizes());
  const bool needs_grad = torch::GradMode::is_enabled() &&
                          (a.requires_grad() || (b.defined() && b.requires_grad()) ||
                           (cp.defined() && cp.requires_grad()));
  if (!needs_grad) return gates_forward(a, b, cp, forget_bias, nullptr);
  // Autograd functions take defined tensors only: absent ones travel as
  // empty placeholders.
  auto placeholder = [&](const torch::Tensor& t) { return t.defined() ? t : torch::empty({0}, a.options()); };
  auto out = LstmGatesFunction::apply(a, placeholder(b), placeholder(cp), forget_bias);
  return {out[0], out[1]};
}

torch::Tensor conv_transpose2d_stride2(const torch::Tensor& x, const torch::Tensor& weight,
                                       const torch::Tensor& bias) {
  EPISODIC_CHECK(weight.dim() == 4 && weight.size(2) == weight.size(3) && weight.size(2) % 2 == 1,
                 "transposed-conv weight must be [Cin, Cout, k, k] with odd k, got " << weight.sizes());
  const int64_t cin = weight.size(0), cout = weight.size(1), k = weight.size(2);
  const int64_t p = (k - 1) / 2;
  // Output row 2q+r receives x[q+d]·W[r+p-2d]; d runs over [dmin, dmax].
  const int64_t dmin = -(p / 2);  // ceil(-p/2)
  const int64_t dmax = (p + 1) / 2;
  const int64_t win = dmax - dmin + 1;
  std::vector<int64_t> idx;
  idx.reserve(4 * win * win);
  for (int64_t ry = 0; ry < 2; ++ry)
    for (int64_t rx = 0; rx < 2; ++rx)
      for (int64_t ty = 0; ty < win; ++ty)
        for (int64_t tx = 0; tx < win; ++tx) {
          const int64_t a = ry + p - 2 * (ty + dmin), b = rx + p - 2 * (tx + dmin);
          idx.push_back((a >= 0 && a < k && b >= 0 && b < k) ? a * k + b : k * k);
        }
  torch::Tensor index = torch::tensor(idx, torch::dtype(torch::kLong).device(weight.device()));
  torch::Tensor w = weight.permute({1, 0, 2, 3}).reshape({cout, cin, k * k});
  w = torch::cat({w, torch::zeros({cout, cin, 1}, w.options())}, 2);
  w = w.index_select(2, index)
          .view({cout, cin, 4, win, win})
          .permute({0, 2, 1, 3, 4})
          .reshape({cout * 4, cin, win, win});
  torch::Tensor b4 = bias.defined() ? bias.repeat_interleave(4) : torch::Tensor();
  const int64_t pad = std::max(-dmin, dmax);
  torch::Tensor y = torch::conv2d(x, w, b4, 1, pad);
  const int64_t off = pad + dmin;
  if (off != 0 || y.size(2) != x.size(2)) {
    y = y.narrow(2, off, x.size(2)).narrow(3, off, x.size(3));
  }
  return torch::pixel_shuffle(y, 2);
}

// ------------------------------------------------------------------ Winograd

namespace {

// F(4×4, 5×5): n = 8 interpolation points 0, ±1, ±2, ±1/2 and ∞.
// Y = Aᵀ[(G g Gᵀ) ⊙ (Bᵀ d B)]A per tile, with the fractions in G so that the
// input transform Bᵀ has small integer entries (tables made with exact
// rational arithmetic; the tests check them against the direct convolution).
constexpr int kWinoOut = 4;

struct Wino {
  static constexpr int K = 5, N = 8;
  static constexpr float BT[N][N] = {{4, 0, -21, 0, 21, 0, -4, 0},        {0, -4, -4, 17, 17, -4, -4, 0},
                                     {0, 4, -4, -17, 17, 4, -4, 0},       {0, 2, 1, -10, -5, 8, 4, 0},
                                     {0, -2, 1, 10, -5, -8, 4, 0},        {0, 64, 128, -80, -160, 16, 32, 0},
                                     {0, -64, 128, 80, -160, -16, 32, 0}, {0, -4, 0, 21, 0, -21, 0, 4}};
  static constexpr double G[N][5] = {{1.0 / 4, 0, 0, 0, 0},
                                     {1.0 / 18, 1.0 / 18, 1.0 / 18, 1.0 / 18, 1.0 / 18},
                                     {1.0 / 18, -1.0 / 18, 1.0 / 18, -1.0 / 18, 1.0 / 18},
                                     {1.0 / 360, 1.0 / 180, 1.0 / 90, 1.0 / 45, 2.0 / 45},
                                     {1.0 / 360, -1.0 / 180, 1.0 / 90, -1.0 / 45, 2.0 / 45},
                                     {1.0 / 45, 1.0 / 90, 1.0 / 180, 1.0 / 360, 1.0 / 720},
                                     {1.0 / 45, -1.0 / 90, 1.0 / 180, -1.0 / 360, 1.0 / 720},
                                     {0, 0, 0, 0, 1.0 / 4}};
  static constexpr float AT[kWinoOut][N] = {{1, 1, 1, 1, 1, 1, 1, 0},
                                            {0, 1, -1, 2, -2, 0.5f, -0.5f, 0},
                                            {0, 1, 1, 4, 4, 0.25f, 0.25f, 0},
                                            {0, 1, -1, 8, -8, 0.125f, -0.125f, 1}};
};

// The tile grid of one convolution: x is [B, H, W, C] in memory
// (channels-last), tiles t = (b·th + ty)·tw + tx.
struct WinoGrid {
  int64_t h, w, th, tw, tiles;
};

// out[i][e] = Σ_a A[i][a]·in[a][e] and out[i][j] = Σ_e A[j][e]·in[i][e],
// over vectors of kBlock floats: one pass of a tile transform, down the
// rows or across the columns. The vector loop is innermost so that it
// compiles to whole-register multiply-adds; zero entries of A are skipped.
template <int R, int S, int E>
__attribute__((always_inline)) inline void transform_rows(const float (&A)[R][S],
                                                          const float (&in)[S][E][kBlock],
                                                          float (&out)[R][E][kBlock]) {
  for (int i = 0; i < R; ++i)
    for (int e = 0; e < E; ++e) {
      float acc[kBlock] = {};
      for (int a = 0; a < S; ++a) {
        const float c = A[i][a];
        if (c == 0.0f) continue;
        for (int k = 0; k < kBlock; ++k) acc[k] += c * in[a][e][k];
      }
      for (int k = 0; k < kBlock; ++k) out[i][e][k] = acc[k];
    }
}

template <int R, int S, int I>
__attribute__((always_inline)) inline void transform_cols(const float (&A)[R][S],
                                                          const float (&in)[I][S][kBlock],
                                                          float (&out)[I][R][kBlock]) {
  for (int i = 0; i < I; ++i)
    for (int j = 0; j < R; ++j) {
      float acc[kBlock] = {};
      for (int e = 0; e < S; ++e) {
        const float c = A[j][e];
        if (c == 0.0f) continue;
        for (int k = 0; k < kBlock; ++k) acc[k] += c * in[i][e][k];
      }
      for (int k = 0; k < kBlock; ++k) out[i][j][k] = acc[k];
    }
}

// Input transform of tiles [t0, t1): V[p][t - t0][c] = (Bᵀ d B)[p] for the
// 8×8 input tile d at rows ty·4 - 2 ... (zeros outside the image), channels
// in blocks of kBlock (a short last block padded with zeros).
EPISODIC_CLONES void wino_input_tiles(const float* x, int64_t c, const WinoGrid& g, int64_t t0, int64_t t1,
                                      float* v, int64_t slab) {
  constexpr int N = Wino::N, P = Wino::K / 2;
  alignas(64) float d[N][N][kBlock], tmp[N][N][kBlock], out[N][N][kBlock];
  for (int64_t t = t0; t < t1; ++t) {
    const int64_t b = t / (g.th * g.tw), ty = (t / g.tw) % g.th, tx = t % g.tw;
    const float* xb = x + b * g.h * g.w * c;
    for (int64_t c0 = 0; c0 < c; c0 += kBlock) {
      const int64_t cn = std::min(kBlock, c - c0);
      for (int a = 0; a < N; ++a) {
        const int64_t y = ty * kWinoOut + a - P;
        for (int e = 0; e < N; ++e) {
          const int64_t xx = tx * kWinoOut + e - P;
          float* dst = d[a][e];
          if (y < 0 || y >= g.h || xx < 0 || xx >= g.w) {
            for (int k = 0; k < kBlock; ++k) dst[k] = 0.0f;
          } else if (cn == kBlock) {
            const float* src = xb + (y * g.w + xx) * c + c0;
            for (int k = 0; k < kBlock; ++k) dst[k] = src[k];
          } else {
            const float* src = xb + (y * g.w + xx) * c + c0;
            for (int k = 0; k < kBlock; ++k) dst[k] = k < cn ? src[k] : 0.0f;
          }
        }
      }
      transform_rows(Wino::BT, d, tmp);
      transform_cols(Wino::BT, tmp, out);
      for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
          float* dst = v + (i * N + j) * slab + (t - t0) * c + c0;
          if (cn == kBlock) {
            for (int k = 0; k < kBlock; ++k) dst[k] = out[i][j][k];
          } else {
            for (int64_t k = 0; k < cn; ++k) dst[k] = out[i][j][k];
          }
        }
    }
  }
}

// Output transform of tiles [t0, t1): the 4×4 tile Aᵀ M A (+ bias) of each,
// cropped to the image, into y [B, H, W, Cout].
EPISODIC_CLONES void wino_output_tiles(const float* m, int64_t slab, const float* bias, int64_t co,
                                       const WinoGrid& g, int64_t t0, int64_t t1, float* y) {
  constexpr int N = Wino::N;
  alignas(64) float mv[N][N][kBlock], tmp[kWinoOut][N][kBlock], out[kWinoOut][kWinoOut][kBlock];
  for (int64_t t = t0; t < t1; ++t) {
    const int64_t b = t / (g.th * g.tw), ty = (t / g.tw) % g.th, tx = t % g.tw;
    float* yb = y + b * g.h * g.w * co;
    for (int64_t c0 = 0; c0 < co; c0 += kBlock) {
      const int64_t cn = std::min(kBlock, co - c0);
      for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
          const float* src = m + (i * N + j) * slab + (t - t0) * co + c0;
          if (cn == kBlock) {
            for (int k = 0; k < kBlock; ++k) mv[i][j][k] = src[k];
          } else {
            for (int k = 0; k < kBlock; ++k) mv[i][j][k] = k < cn ? src[k] : 0.0f;
          }
        }
      transform_rows(Wino::AT, mv, tmp);
      transform_cols(Wino::AT, tmp, out);
      float bv[kBlock];
      for (int k = 0; k < kBlock; ++k) bv[k] = bias && k < cn ? bias[c0 + k] : 0.0f;
      for (int i = 0; i < kWinoOut; ++i) {
        const int64_t yy = ty * kWinoOut + i;
        if (yy >= g.h) break;
        for (int j = 0; j < kWinoOut; ++j) {
          const int64_t xx = tx * kWinoOut + j;
          if (xx >= g.w) break;
          float* dst = yb + (yy * g.w + xx) * co + c0;
          if (cn == kBlock) {
            for (int k = 0; k < kBlock; ++k) dst[k] = out[i][j][k] + bv[k];
          } else {
            for (int64_t k = 0; k < cn; ++k) dst[k] = out[i][j][k] + bv[k];
          }
        }
      }
    }
  }
}

// U[p][ci][co] = (G g Gᵀ)[p] for every filter g = w[co][ci] (w contiguous).
void wino_weight_tiles(const float* w, int64_t co, int64_t ci, int64_t f0, int64_t f1, float* u) {
  constexpr int N = Wino::N, K = Wino::K;
  for (int64_t f = f0; f < f1; ++f) {  // f = o·ci + i
    const float* g = w + f * K * K;
    double tmp[N][K];
    for (int i = 0; i < N; ++i)
      for (int e = 0; e < K; ++e) {
        double s = 0.0;
        for (int a = 0; a < K; ++a) s += Wino::G[i][a] * g[a * K + e];
        tmp[i][e] = s;
      }
    const int64_t o = f / ci, in = f % ci;
    for (int i = 0; i < N; ++i)
      for (int j = 0; j < N; ++j) {
        double s = 0.0;
        for (int e = 0; e < K; ++e) s += tmp[i][e] * Wino::G[j][e];
        u[((i * N + j) * ci + in) * co + o] = static_cast<float>(s);
      }
  }
}

void check_winograd_weight(const torch::Tensor& weight) {
  EPISODIC_CHECK(
      weight.dim() == 4 && weight.size(2) == weight.size(3) && winograd_kernel_size(weight.size(2)),
      "Winograd convolution needs a [Cout, Cin, 5, 5] weight, got " << weight.sizes());
  EPISODIC_CHECK(weight.device().is_cpu() && weight.scalar_type() == torch::kFloat,
                 "Winograd convolution runs on float32 CPU tensors, got " << weight.options());
}

// M[p] = V[p]·U[p] for the 64 positions p, V[p] = [rows, Cin] at
// v + p·v_slab, U[p] = [Cin, Cout] dense, M[p] = [rows, Cout] at m + p·m_slab:
// oneDNN's batched matrix product, made once per shape (oneDNN caches it)
// and run by each thread on its own chunk of tiles. At these shapes
// (Cin = 32 or 64) it reaches about 350 GFLOP/s on two cores, where
// libtorch's BLAS reached 95 (one product per position split over the
// threads; called per thread inside the parallel region, it serialised).
class WinogradProducts {
 public:
  WinogradProducts(int64_t rows, int64_t ci, int64_t co, int64_t v_slab, int64_t m_slab)
      : a_({Wino::N * Wino::N, rows, ci}, dnnl::memory::data_type::f32, {v_slab, ci, 1}),
        b_({Wino::N * Wino::N, ci, co}, dnnl::memory::data_type::f32, {ci * co, co, 1}),
        c_({Wino::N * Wino::N, rows, co}, dnnl::memory::data_type::f32, {m_slab, co, 1}) {
    try {
#if DNNL_VERSION_MAJOR >= 3
      product_ = dnnl::matmul(dnnl::matmul::primitive_desc(engine(), a_, b_, c_));
#else
      product_ = dnnl::matmul(dnnl::matmul::primitive_desc(dnnl::matmul::desc(a_, b_, c_), engine()));
#endif
    } catch (const dnnl::error& e) {
      throw Error(std::string("Winograd convolution: oneDNN has no matrix product for it: ") + e.what());
    }
  }
  // On the calling thread (inside a parallel region oneDNN runs on one).
  void run(const float* v, const float* u, float* m) const {
    thread_local dnnl::stream stream(engine());
    product_.execute(stream, {{DNNL_ARG_SRC, dnnl::memory(a_, engine(), const_cast<float*>(v))},
                              {DNNL_ARG_WEIGHTS, dnnl::memory(b_, engine(), const_cast<float*>(u))},
                              {DNNL_ARG_DST, dnnl::memory(c_, engine(), m)}});
    stream.wait();
  }

 private:
  static const dnnl::engine& engine() {
    static const dnnl::engine e(dnnl::engine::kind::cpu, 0);
    return e;
  }
  dnnl::memory::desc a_, b_, c_;
  dnnl::matmul product_;
};

torch::Tensor winograd_forward(const torch::Tensor& x_in, const torch::Tensor& weight,
                               const torch::Tensor& bias_in, const torch::Tensor& u_in) {
  check_winograd_weight(weight);
  EPISODIC_CHECK(x_in.dim() == 4 && x_in.size(1) == weight.size(1) && x_in.device().is_cpu() &&
                     x_in.scalar_type() == torch::kFloat,
                 "Winograd convolution input must be float32 CPU [N, "
                     << weight.size(1) << ", H, W], got " << x_in.sizes() << " " << x_in.options());
  constexpr int64_t n = Wino::N;
  const int64_t co = weight.size(0), ci = weight.size(1);
  torch::Tensor u = u_in.defined() ? u_in : winograd_weight(weight);
  EPISODIC_CHECK(
      u.dim() == 3 && u.size(0) == n * n && u.size(1) == ci && u.size(2) == co && u.is_contiguous(),
      "Winograd weight must be contiguous [" << n * n << ", " << ci << ", " << co << "], got " << u.sizes());
  const torch::Tensor x = x_in.contiguous(torch::MemoryFormat::ChannelsLast);
  const torch::Tensor bias = bias_in.defined() ? bias_in.contiguous() : bias_in;
  if (bias.defined())
    EPISODIC_CHECK(bias.numel() == co, "bias has " << bias.numel() << " values, not " << co);
  WinoGrid g;
  g.h = x.size(2);
  g.w = x.size(3);
  g.th = (g.h + kWinoOut - 1) / kWinoOut;
  g.tw = (g.w + kWinoOut - 1) / kWinoOut;
  g.tiles = x.size(0) * g.th * g.tw;
  torch::Tensor y = torch::empty({x.size(0), co, g.h, g.w},
                                 x.options().memory_format(torch::MemoryFormat::ChannelsLast));
  // Each thread takes chunks of up to kChunk tiles through the input
  // transform, the 64 products and the output transform, in its own scratch
  // (reused between calls: fresh buffers of the whole convolution's size
  // cost more in page faults than the products themselves). Per position a
  // slab [chunk, C], one cache line longer than its matrix: at power-of-two
  // sizes the 64 slabs of one tile, written and read together, would
  // otherwise share cache sets.
  constexpr int64_t kChunk = 128;
  const int64_t threads = at::get_num_threads();
  const int64_t chunk = std::min(kChunk, std::max<int64_t>(16, (g.tiles + threads - 1) / threads));
  const int64_t chunks = (g.tiles + chunk - 1) / chunk, rest = g.tiles - (chunks - 1) * chunk;
  const int64_t v_slab = chunk * ci + 16, m_slab = chunk * co + 16;
  const WinogradProducts full(chunk, ci, co, v_slab, m_slab);
  std::optional<WinogradProducts> last;
  if (rest != chunk) last.emplace(rest, ci, co, v_slab, m_slab);
  const float* xp = x.data_ptr<float>();
  const float* up = u.data_ptr<float>();
  const float* bp = bias.defined() ? bias.data_ptr<float>() : nullptr;
  float* yp = y.data_ptr<float>();
  at::parallel_for(0, chunks, 1, [&](int64_t q0, int64_t q1) {
    thread_local std::vector<float> scratch;
    const size_t need = static_cast<size_t>(n * n * (v_slab + m_slab));
    if (scratch.size() < need) scratch.resize(need);
    float* vp = scratch.data();
    float* mp = vp + n * n * v_slab;
    for (int64_t q = q0; q < q1; ++q) {
      const int64_t t0 = q * chunk, t1 = std::min(g.tiles, t0 + chunk);
      wino_input_tiles(xp, ci, g, t0, t1, vp, v_slab);
      (t1 - t0 == chunk ? full : *last).run(vp, up, mp);
      wino_output_tiles(mp, m_slab, bp, co, g, t0, t1, yp);
    }
  });
  return y;
}

// Forward by Winograd, backward by the direct convolution's gradients.
class WinogradConvFunction : public torch::autograd::Function<WinogradConvFunction> {
 public:
  static torch::autograd::variable_list forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x,
                                                const torch::Tensor& weight, const torch::Tensor& bias,
                                                const torch::Tensor& u) {
    ctx->save_for_backward({x, weight});
    ctx->saved_data["has_bias"] = bias.numel() > 0;
    return {winograd_forward(x, weight, bias.numel() > 0 ? bias : torch::Tensor(), u)};
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    auto saved = ctx->get_saved_variables();
    const torch::Tensor &x = saved[0], &weight = saved[1];
    const bool has_bias = ctx->saved_data["has_bias"].toBool();
    const int64_t pad = weight.size(2) / 2;
    const std::vector<int64_t> bias_sizes = {weight.size(0)};
    auto [gx, gw, gb] = at::convolution_backward(
        grads[0], x, weight, has_bias ? at::OptionalIntArrayRef(bias_sizes) : at::OptionalIntArrayRef(),
        {1, 1}, {pad, pad}, {1, 1}, false, {0, 0}, 1,
        {ctx->needs_input_grad(0), ctx->needs_input_grad(1), has_bias && ctx->needs_input_grad(2)});
    return {gx, gw, has_bias ? gb : torch::Tensor(), torch::Tensor()};
  }
};

}  // namespace

bool winograd_kernel_size(int64_t k) { return k == Wino::K; }

torch::Tensor winograd_weight(const torch::Tensor& weight) {
  check_winograd_weight(weight);
  torch::NoGradGuard ng;
  const torch::Tensor w = weight.contiguous();
  constexpr int64_t n = Wino::N;
  const int64_t co = w.size(0), ci = w.size(1);
  torch::Tensor u = torch::empty({n * n, ci, co}, w.options());
  const float* wp = w.data_ptr<float>();
  float* up = u.data_ptr<float>();
  at::parallel_for(0, co * ci, 64,
                   [&](int64_t f0, int64_t f1) { wino_weight_tiles(wp, co, ci, f0, f1, up); });
  return u;
}

torch::Tensor conv2d_winograd(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                              const torch::Tensor& u) {
  const bool needs_grad = torch::GradMode::is_enabled() && (x.requires_grad() || weight.requires_grad() ||
                                                            (bias.defined() && bias.requires_grad()));
  if (!needs_grad) return winograd_forward(x, weight, bias, u);
  torch::Tensor b = bias.defined() ? bias : torch::empty({0}, weight.options());
  return WinogradConvFunction::apply(x, weight, b, u.defined() ? u.detach() : winograd_weight(weight))[0];
}

namespace {
thread_local const at::Generator* g_thread_generator = nullptr;
}  // namespace

at::Generator model_generator() {
  return g_thread_generator ? *g_thread_generator : at::detail::getDefaultCPUGenerator();
}

ScopedThreadGenerator::ScopedThreadGenerator(uint64_t seed)
    : gen_(at::detail::createCPUGenerator(seed)), previous_(g_thread_generator) {
  g_thread_generator = &gen_;
}
ScopedThreadGenerator::~ScopedThreadGenerator() { g_thread_generator = previous_; }

ScopedIntraOpThreads::ScopedIntraOpThreads(int threads) {
#ifdef _OPENMP
  // ATen sets a thread's OpenMP count at its first parallel op there: that
  // happens now, so that it does not undo this one later.
  at::get_num_threads();
  previous_ = omp_get_max_threads();
  omp_set_num_threads(std::max(1, threads));
#else
  (void)threads;
#endif
}
ScopedIntraOpThreads::~ScopedIntraOpThreads() {
#ifdef _OPENMP
  omp_set_num_threads(previous_);
#endif
}

torch::Tensor dropout(const torch::Tensor& x, double p) {
  EPISODIC_CHECK(p >= 0.0 && p < 1.0, "dropout probability " << p);
  if (p == 0.0) return x;
  if (!x.device().is_cpu() || x.scalar_type() != torch::kFloat) return torch::dropout(x, p, true);
  uint64_t seed = 0;
  {
    at::Generator gen = model_generator();
    std::lock_guard<std::mutex> lock(gen.mutex());
    seed = gen.get<at::CPUGeneratorImpl>()->random64();
  }
  // Dense, in x's layout (channels-last stays channels-last): the mask is
  // written over its storage in order.
  torch::Tensor mask = torch::empty_like(x);
  float* m = mask.data_ptr<float>();
  const int64_t n = mask.numel();
  const auto threshold = static_cast<uint32_t>(std::min(4294967295.0, std::ldexp(p, 32)));
  const auto scale = static_cast<float>(1.0 / (1.0 - p));
  at::parallel_for(0, (n + 1) / 2, 4096, [&](int64_t b, int64_t e) {
    for (int64_t i = b; i < e; ++i) {
      uint64_t z = seed + static_cast<uint64_t>(i) * 0x9E3779B97F4A7C15ull;
      z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
      z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
      z ^= z >> 31;
      m[2 * i] = static_cast<uint32_t>(z) >= threshold ? scale : 0.0f;
      if (2 * i + 1 < n) m[2 * i + 1] = static_cast<uint32_t>(z >> 32) >= threshold ? scale : 0.0f;
    }
  });
  return x * mask;
}

}  // namespace episodic
