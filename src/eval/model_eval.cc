#include "eval/model_eval.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>

#include "model/clip_tensor.h"
#include "util/error.h"
#include "util/progress.h"

namespace episodic::eval {
namespace {

// frames [first, first+count) of a clip as [count, 3, S, S] float in [0,1],
// resized (area filter) when the clip is not S×S.
torch::Tensor clip_frames(const Clip& clip, int first, int count, int size, bool* resized) {
  *resized = clip.height != size || clip.width != size;
  if (!*resized) return clip_to_tensor(clip, first, count);
  Clip small;
  small.frames = count;
  small.height = small.width = size;
  small.rgb.resize(small.frame_bytes() * static_cast<size_t>(count));
  for (int f = 0; f < count; ++f) {
    const cv::Mat rgb(clip.height, clip.width, CV_8UC3, const_cast<uint8_t*>(clip.frame(first + f)));
    cv::Mat dst(size, size, CV_8UC3, small.frame(f));
    cv::resize(rgb, dst, {size, size}, 0, 0, cv::INTER_AREA);
  }
  return clip_to_tensor(small);
}

void check_frames(const ClipSet& clips, size_t i, const Clip& c, int need) {
  if (c.frames < need)
    throw Error("clip '" + clips.id(i) + "' has " + std::to_string(c.frames) + " frames; the model needs " +
                std::to_string(need));
}

// Clips [b0, b1) of the set, their first `frames` frames at size × size:
// [b1 - b0, frames, 3, S, S]; counts the clips that had to be resized.
torch::Tensor read_batch(const ClipSet& clips, size_t b0, size_t b1, int frames, int size, int64_t& resized) {
  std::vector<torch::Tensor> batch;
  for (size_t i = b0; i < b1; ++i) {
    const Clip c = clips.read(i);
    check_frames(clips, i, c, frames);
    bool r = false;
    batch.push_back(clip_frames(c, 0, frames, size, &r));
    resized += r;
  }
  return torch::stack(batch);
}

}  // namespace

cv::Mat encode_latents(CompositeModel& model, const ClipSet& clips, const ModelEvalOptions& opt,
                       int64_t* resized) {
  torch::NoGradGuard no_grad;
  model->eval();
  model->to(opt.device);
  const auto& mo = model->options();
  const int fin = static_cast<int>(mo.frames_in()), size = static_cast<int>(mo.image_size());
  cv::Mat out(static_cast<int>(clips.size()), static_cast<int>(mo.latent_dim()), CV_32F);
  int64_t n_resized = 0;
  Progress bar("encode", static_cast<int64_t>(clips.size()), "clips");
  const size_t bs = static_cast<size_t>(std::max(1, opt.batch_size));
  for (size_t b0 = 0; b0 < clips.size(); b0 += bs) {
    const size_t b1 = std::min(clips.size(), b0 + bs);
    const torch::Tensor batch = read_batch(clips, b0, b1, fin, size, n_resized);
    torch::Tensor z = model->encode(batch.to(opt.device)).to(torch::kCPU).contiguous();
    EPISODIC_CHECK(z.size(1) == mo.latent_dim(), "latent of size " << z.size(1));
    std::memcpy(out.ptr<float>(static_cast<int>(b0)), z.data_ptr<float>(), z.numel() * sizeof(float));
    bar.advance(static_cast<int64_t>(b1 - b0));
  }
  bar.finish();
  if (resized) *resized = n_resized;
  return out;
}

PsnrResult evaluate_psnr(CompositeModel& model, const ClipSet& clips, const ModelEvalOptions& opt) {
  torch::NoGradGuard no_grad;
  model->eval();
  model->to(opt.device);
  const auto& mo = model->options();
  const int fin = static_cast<int>(mo.frames_in()), fout = static_cast<int>(mo.frames_out());
  const int size = static_cast<int>(mo.image_size());
  PsnrResult res;
  res.frames_in = fin;
  res.frames_out = fout;
  PsnrTable model_t(fin + fout), base_t(fin + fout), copy_t(fout);
  const size_t px = static_cast<size_t>(size) * size * 3;
  Progress bar("psnr", static_cast<int64_t>(clips.size()), "clips");
  const size_t bs = static_cast<size_t>(std::max(1, opt.batch_size));
  for (size_t b0 = 0; b0 < clips.size(); b0 += bs) {
    const size_t b1 = std::min(clips.size(), b0 + bs);
    torch::Tensor truth = read_batch(clips, b0, b1, fin + fout, size, res.resized);  // [B, fin+fout, 3, S, S]
    torch::Tensor in = truth.narrow(1, 0, fin).to(opt.device);
    torch::Tensor z = model->encode(in);
    const torch::Tensor ctx = model->context_frame(in);
    torch::Tensor out = torch::cat({model->decode_reconstruction(z, ctx), model->decode_prediction(z, ctx)},
                                   1)
                            .to(torch::kCPU)
                            .clamp(0, 1);
    // PSNR on channel-last frames, all channels.
    torch::Tensor truth_hwc = truth.permute({0, 1, 3, 4, 2}).contiguous();
    torch::Tensor out_hwc = out.permute({0, 1, 3, 4, 2}).contiguous();
    for (int64_t b = 0; b < truth.size(0); ++b) {
      std::vector<const float*> inputs;
      for (int f = 0; f < fin; ++f) inputs.push_back(truth_hwc[b][f].data_ptr<float>());
      const std::vector<float> mean = mean_colour_frame(inputs, size, size);
      for (int f = 0; f < fin + fout; ++f) {
        const float* t = truth_hwc[b][f].data_ptr<float>();
        model_t.add(f, psnr(out_hwc[b][f].data_ptr<float>(), t, px));
        base_t.add(f, psnr(mean.data(), t, px));
        if (f >= fin) copy_t.add(f - fin, psnr(inputs.back(), t, px));
      }
      if (static_cast<int>(res.examples.size()) < opt.examples) {
        const size_t i = b0 + static_cast<size_t>(b);
        res.examples.push_back({clips.id(i), tensor_to_clip(truth[b]), tensor_to_clip(out[b])});
      }
    }
    res.clips += truth.size(0);
    bar.advance(static_cast<int64_t>(b1 - b0));
  }
  bar.finish();
  res.model = model_t.summary();
  res.baseline = base_t.summary();
  res.copy_last = copy_t.summary();
  return res;
}

}  // namespace episodic::eval
