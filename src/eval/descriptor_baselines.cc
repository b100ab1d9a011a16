#include "eval/descriptor_baselines.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <mutex>
#include <set>
#include <thread>

#include "util/parallel_for.h"
#include "util/error.h"
#include "util/progress.h"

namespace episodic::eval {

std::vector<std::string> descriptor_baseline_names() {
  return {"pixels", "mean-frame", "frame-diff", "frame-diff-norm", "sift-fv", "stip-fv"};
}

Method fisher_method_from_locals(std::string name, std::shared_ptr<const std::vector<cv::Mat>> locals,
                                 const FisherOptions& fopt, int threads, double setup_seconds,
                                 std::string note) {
  Method m;
  m.name = std::move(name);
  m.setup_seconds = setup_seconds;
  m.note = std::move(note);
  m.variants = {Variant::kRaw};
  // One vocabulary per fold, fitted on its memory split. EM is single-threaded,
  // so prepare() fits the folds' vocabularies side by side on `threads`
  // threads; describe() then only encodes (in parallel over clips).
  auto fit = [locals, fopt](const Fold& fold) {
    std::vector<cv::Mat> memory_locals;
    for (int64_t i : fold.memory) memory_locals.push_back((*locals)[static_cast<size_t>(i)]);
    return std::make_shared<const FisherEncoder>(FisherEncoder::fit(memory_locals, fopt));
  };
  auto fitted = std::make_shared<std::vector<std::shared_ptr<const FisherEncoder>>>();
  m.prepare = [fit, fitted, threads, label = m.name](const std::vector<Fold>& folds) {
    fitted->assign(folds.size(), nullptr);
    Progress bar("fit vocabularies " + label, static_cast<int64_t>(folds.size()), "folds");
    parallel_for(folds.size(), threads, [&](size_t f) {
      (*fitted)[f] = fit(folds[f]);
      bar.advance();
    });
    bar.finish();
  };
  m.describe = [locals, fit, fitted, threads](const Fold& fold, int f) {
    std::shared_ptr<const FisherEncoder> cached;
    if (f >= 0 && static_cast<size_t>(f) < fitted->size()) std::swap(cached, (*fitted)[f]);
    if (!cached) cached = fit(fold);  // describe() without prepare()
    const FisherEncoder& enc = *cached;
    cv::Mat out(static_cast<int>(locals->size()), enc.dim(), CV_32F);
    parallel_for(locals->size(), threads, [&](size_t i) {
      const std::vector<float> fv = enc.encode((*locals)[i]);
      std::copy(fv.begin(), fv.end(), out.ptr<float>(static_cast<int>(i)));
    });
    return out;
  };
  return m;
}

std::vector<Method> descriptor_baselines(const ClipSet& clips, const BaselineOptions& opt) {
  std::vector<std::string> names = opt.names.empty() ? descriptor_baseline_names() : opt.names;
  const auto known = descriptor_baseline_names();
  for (const auto& n : names)
    if (std::find(known.begin(), known.end(), n) == known.end()) {
      std::string list;
      for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
      throw Error("unknown baseline '" + n + "'; known: " + list + " (and lstm with a model build)");
    }
  const std::set<std::string> want(names.begin(), names.end());
  const size_t N = clips.size();
  constexpr int kKinds = 4;
  const PixelDescriptor kinds[kKinds] = {PixelDescriptor::kConcat, PixelDescriptor::kMeanFrame,
                                         PixelDescriptor::kDifferences, PixelDescriptor::kNormDifferences};
  const char* kind_names[kKinds] = {"pixels", "mean-frame", "frame-diff", "frame-diff-norm"};
  std::vector<std::vector<std::vector<float>>> pixel(kKinds, std::vector<std::vector<float>>(N));
  auto sift = std::make_shared<std::vector<cv::Mat>>(N);
  auto stip = std::make_shared<std::vector<cv::Mat>>(N);
  std::atomic<int64_t> ns_pixel[kKinds] = {0, 0, 0, 0};
  std::atomic<int64_t> ns_sift{0}, ns_stip{0};
  using clock = std::chrono::steady_clock;
  auto ns_since = [](clock::time_point t) {
    return std::chrono::duration_cast<std::chrono::nanoseconds>(clock::now() - t).count();
  };
  Progress bar("baseline features", static_cast<int64_t>(N), "clips");
  parallel_for(N, opt.threads, [&](size_t i) {
    const Clip clip = clips.read(i);
    for (int k = 0; k < kKinds; ++k) {
      if (!want.count(kind_names[k])) continue;
      auto t = clock::now();
      pixel[k][i] = pixel_descriptor(clip, kinds[k], opt.pixel);
      ns_pixel[k] += ns_since(t);
    }
    if (want.count("sift-fv")) {
      auto t = clock::now();
      (*sift)[i] = sift_descriptors(clip, opt.sift);
      ns_sift += ns_since(t);
    }
    if (want.count("stip-fv")) {
      auto t = clock::now();
      (*stip)[i] = stip_descriptors(clip, opt.stip);
      ns_stip += ns_since(t);
    }
    bar.advance(1);
  });
  bar.finish();
  {
    // Extraction speed of each baseline (one core; the pass ran on all cores).
    std::string rates;
    auto rate = [&](const char* what, int64_t ns) {
      if (ns > 0)
        rates += std::string(rates.empty() ? "" : ", ") + what + " " +
                 std::to_string(static_cast<int64_t>(N / (ns * 1e-9))) + " clips/s";
    };
    for (int k = 0; k < kKinds; ++k) rate(kind_names[k], ns_pixel[k].load());
    rate("sift", ns_sift.load());
    rate("stip", ns_stip.load());
    if (!rates.empty())
      std::fprintf(
          stderr, "baseline features: %zu clips in %.1f s on %d threads; per core: %s\n", N, bar.elapsed_s(),
          opt.threads > 0 ? opt.threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency())),
          rates.c_str());
  }

  std::vector<Method> out;
  for (const auto& name : names) {
    for (int k = 0; k < kKinds; ++k) {
      if (name != kind_names[k]) continue;
      const size_t d = N ? pixel[k][0].size() : 0;
      auto mat = std::make_shared<cv::Mat>(static_cast<int>(N), static_cast<int>(d), CV_32F);
      for (size_t i = 0; i < N; ++i)
        std::copy(pixel[k][i].begin(), pixel[k][i].end(), mat->ptr<float>(static_cast<int>(i)));
      Method m;
      m.name = pixel_descriptor_name(kinds[k], opt.pixel);
      m.variants = {Variant::kRaw, Variant::kPca};
      m.setup_seconds = ns_pixel[k] * 1e-9;
      m.describe = [mat](const Fold&, int) { return *mat; };
      out.push_back(std::move(m));
    }
    if (name == "sift-fv" || name == "stip-fv") {
      const bool is_sift = name == "sift-fv";
      auto& locals = is_sift ? sift : stip;
      int64_t total = 0;
      for (const auto& l : *locals) total += l.rows;
      const int64_t ns = is_sift ? ns_sift.load() : ns_stip.load();
      const std::string note = std::to_string(total / std::max<size_t>(1, N)) +
                               " local descriptors/clip, K=" + std::to_string(opt.fisher.components) +
                               ", extraction " +
                               std::to_string(ns > 0 ? static_cast<int64_t>(N / (ns * 1e-9)) : 0) +
                               " clips/s per core";
      out.push_back(fisher_method_from_locals(
          is_sift ? "SIFT Fisher vectors" : "STIP Fisher vectors (HOG/HOF)", locals, opt.fisher, opt.threads,
          (is_sift ? ns_sift.load() : ns_stip.load()) * 1e-9, note));
    }
  }
  return out;
}

}  // namespace episodic::eval
