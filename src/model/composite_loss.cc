#include "model/composite_loss.h"

#include <vector>

#include "util/error.h"

namespace episodic {

namespace {

// y.narrow(dim, 1, n - 1) - y.narrow(dim, 0, n - 1), as one autograd node.
// The two narrows' backward would each fill a zero tensor of y's size, copy
// the gradient into it, and add the two (three passes over a loss-sized
// tensor per direction, a fifth of a small-32 training step); this one
// writes y's gradient once: -g_0, g_{i-1} - g_i, g_{n-2}.
class ForwardDifference : public torch::autograd::Function<ForwardDifference> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& y, int64_t dim) {
    const int64_t n = y.size(dim);
    ctx->saved_data["dim"] = dim;
    ctx->saved_data["n"] = n;
    return y.narrow(dim, 1, n - 1) - y.narrow(dim, 0, n - 1);
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const int64_t dim = ctx->saved_data["dim"].toInt(), n = ctx->saved_data["n"].toInt();
    const torch::Tensor& g = grads[0];
    std::vector<int64_t> sizes = g.sizes().vec();
    sizes[static_cast<size_t>(dim)] = n;
    torch::Tensor gy = torch::empty(sizes, g.options());
    torch::Tensor first = gy.narrow(dim, 0, 1);
    torch::neg_out(first, g.narrow(dim, 0, 1));
    if (n > 2) {
      torch::Tensor middle = gy.narrow(dim, 1, n - 2);
      torch::sub_out(middle, g.narrow(dim, 0, n - 2), g.narrow(dim, 1, n - 2));
    }
    gy.narrow(dim, n - 1, 1).copy_(g.narrow(dim, n - 2, 1));
    return {gy, torch::Tensor()};
  }
};

torch::Tensor forward_difference(const torch::Tensor& y, int64_t dim) {
  return ForwardDifference::apply(y, dim);
}

// Per-frame loss [T] of y against x (both [B, T, C, H, W]); w optional weights.
torch::Tensor frame_losses(const torch::Tensor& y, const torch::Tensor& x, const torch::Tensor& w,
                           const LossOptions& opt) {
  const std::vector<int64_t> dims = {0, 2, 3, 4};
  auto weighted = [&](torch::Tensor e, int64_t dv, int64_t dh) {
    if (!w.defined()) return e;
    torch::Tensor wc = w;
    if (dv && wc.size(3) > 1) wc = wc.narrow(3, 1, wc.size(3) - 1);
    if (dh && wc.size(4) > 1) wc = wc.narrow(4, 1, wc.size(4) - 1);
    return e * wc;
  };
  torch::Tensor mse = weighted((x - y).pow(2), 0, 0).mean(dims);
  const int64_t h = x.size(3), wd = x.size(4);
  auto gdl_term = [&](const torch::Tensor& gx, const torch::Tensor& gy, int64_t dv, int64_t dh) {
    torch::Tensor d = gx.abs() - gy.abs();
    torch::Tensor e = opt.gdl_alpha() == 2.0 ? d.pow(2) : d.abs().pow(opt.gdl_alpha());
    return weighted(e, dv, dh).mean(dims);
  };
  torch::Tensor gdl = torch::zeros_like(mse);
  if (h > 1) {
    torch::Tensor dxv = forward_difference(x, 3);
    torch::Tensor dyv = forward_difference(y, 3);
    gdl = gdl + gdl_term(dxv, dyv, 1, 0);
  }
  if (wd > 1) {
    torch::Tensor dxh = forward_difference(x, 4);
    torch::Tensor dyh = forward_difference(y, 4);
    gdl = gdl + gdl_term(dxh, dyh, 0, 1);
  }
  return (1.0 - opt.eta()) * mse + opt.eta() * 0.5 * gdl;
}

}  // namespace

LossParts composite_loss(const ModelOutput& out, const torch::Tensor& target_in,
                         const torch::Tensor& target_future, const LossOptions& opt) {
  EPISODIC_CHECK(out.recon.sizes() == target_in.sizes(),
                 "reconstruction " << out.recon.sizes() << " vs target " << target_in.sizes());
  EPISODIC_CHECK(out.pred.sizes() == target_future.sizes(),
                 "prediction " << out.pred.sizes() << " vs target " << target_future.sizes());
  LossParts parts;
  auto reduce = [&](const torch::Tensor& l) { return opt.sum_frames() ? l.sum() : l.mean(); };
  parts.recon = reduce(frame_losses(out.recon, target_in, opt.weight_recon(), opt));
  parts.pred = reduce(frame_losses(out.pred, target_future, opt.weight_pred(), opt));
  EPISODIC_CHECK(out.recon_diff.defined() == out.pred_diff.defined(),
                 "model output has differences from one decoder only");
  if (out.recon_diff.defined()) {
    EPISODIC_CHECK(
        out.recon_diff.sizes() == target_in.sizes() && out.pred_diff.sizes() == target_future.sizes(),
        "differences " << out.recon_diff.sizes() << " / " << out.pred_diff.sizes() << " vs targets "
                       << target_in.sizes() << " / " << target_future.sizes());
    torch::Tensor din, dfu;
    {
      torch::NoGradGuard ng;
      din = temporal_differences(target_in, {}, out.diff_scale);
      dfu = temporal_differences(target_future, target_in.select(1, target_in.size(1) - 1), out.diff_scale);
    }
    parts.recon_diff = reduce(frame_losses(out.recon_diff, din, {}, opt));
    parts.pred_diff = reduce(frame_losses(out.pred_diff, dfu, {}, opt));
    parts.recon = parts.recon + opt.diff_weight() * parts.recon_diff;
    parts.pred = parts.pred + opt.diff_weight() * parts.pred_diff;
  }
  parts.total = parts.recon + parts.pred;
  return parts;
}

}  // namespace episodic
