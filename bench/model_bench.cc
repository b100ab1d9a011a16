// Benchmark of the composite network: C++ (fused and plain kernels) beside
// the Python PyTorch reference (bench/model_bench.py), in one run on one
// machine. Prints training and encoding clips/s per preset and the achieved
// fraction of the machine's measured sgemm FLOP/s.
//
//   model_bench [--presets paper-128,cpu-64] [--batch 8] [--threads 2]
//               [--train-steps 3] [--encode-reps 5] [--rounds 3]
//               [--python /usr/bin/python3]
//   model_bench --profile N [--train-steps 3]   # where the time goes: ops, kinds, phases
#include <ATen/Parallel.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <ATen/record_function.h>
#include <torch/csrc/autograd/profiler_legacy.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <map>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "model/checkpoint.h"
#include "model/composite_loss.h"
#include "model/composite_model.h"
#include "model/fused_ops.h"
#include "model/model_info.h"
#include "train/recipe.h"
#include "util/file_util.h"
#include "util/memory_tuning.h"

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

struct Rates {
  double train = 0, encode = 0;
};

double sgemm_gflops() {
  const int64_t n = 1024;
  torch::Tensor a = torch::randn({n, n}), b = torch::randn({n, n}), c = torch::empty({n, n});
  torch::mm_out(c, a, b);
  double best = 0;
  for (int rep = 0; rep < 3; ++rep) {
    auto t0 = Clock::now();
    const int iters = 10;
    for (int i = 0; i < iters; ++i) torch::mm_out(c, a, b);
    best = std::max(best, 2.0 * n * n * n * iters / seconds_since(t0) / 1e9);
  }
  return best;
}

// The machine's dense-convolution peak as libtorch reaches it (oneDNN, which
// does not go through BLAS): a 1×1 convolution of 512 → 512 channels.
// The better of NCHW and channels-last memory.
double conv_gflops() {
  torch::NoGradGuard ng;
  double best = 0;
  for (auto format : {torch::MemoryFormat::Contiguous, torch::MemoryFormat::ChannelsLast}) {
    torch::Tensor x = torch::randn({8, 512, 32, 32}).contiguous(format);
    torch::Tensor w = torch::randn({512, 512, 1, 1}).contiguous(format);
    torch::conv2d(x, w);
    for (int rep = 0; rep < 5; ++rep) {
      auto t0 = Clock::now();
      torch::conv2d(x, w);
      best = std::max(best, 2.0 * 8 * 1024 * 512 * 512 / seconds_since(t0) / 1e9);
    }
  }
  return best;
}

// The kind of work an op (a profiler range) does, by its name.
std::string op_kind(const std::string& n) {
  const auto has = [&](const char* w) { return n.find(w) != std::string::npos; };
  if (has("autograd::engine") || has("AccumulateGrad")) return "autograd bookkeeping";
  if (has("LstmGates") || has("sigmoid") || has("tanh")) return "LSTM gates";
  if (has("conv") || has("Conv") || has("winograd") || has("Winograd")) return "convolution";
  if (has("norm")) return "normalisation";
  if (has("aten::mm") || has("addmm") || has("bmm") || has("matmul") || has("linear"))
    return "matrix products";
  if (has("bernoulli") || has("dropout") || has("rand") || has("normal_") || has("uniform_"))
    return "dropout and noise";
  static const char* const layout[] = {
      "copy",      "aten::to",   "contiguous", "clone",  "cat",  "slice",     "narrow",  "reshape", "view",
      "transpose", "as_strided", "empty",      "fill_",  "zero", "shuffle",   "index",   "permute", "expand",
      "stack",     "split",      "chunk",      "select", "flip", "unsqueeze", "squeeze", "pad"};
  for (const char* w : layout)
    if (has(w)) return "copies, layout, fills";
  if (has("aten::")) return "elementwise and reductions";
  return "other";
}

// Self CPU time of what f runs, through libtorch's autograd profiler: the
// `top` heaviest ops, then the same time by kind of work (op_kind) and by
// phase of the step (the outermost "phase: ..." range f records; ops outside
// one, or on another thread, are "(no phase)").
template <class F>
void print_profile(const char* title, int top, const F& f) {
  namespace prof = torch::autograd::profiler;
  prof::enableProfilerLegacy(
      torch::profiler::impl::ProfilerConfig(torch::profiler::impl::ProfilerState::CPU));
  auto t0 = Clock::now();
  f();
  const double wall = seconds_since(t0);
  auto lists = prof::disableProfilerLegacy();
  struct Agg {
    double self_ms = 0;
    int calls = 0;
  };
  std::map<std::string, Agg> agg, by_kind, by_phase;
  double total = 0;
  // "forward" for a range named "phase: forward", "" for an op.
  const auto phase_of = [](const std::string& range) {
    static const std::string prefix = "phase: ";
    return range.rfind(prefix, 0) == 0 ? range.substr(prefix.size()) : std::string();
  };
  for (auto& list : lists) {
    // Push / pop ranges nest per thread: self = elapsed - children.
    std::vector<std::pair<const prof::LegacyEvent*, double>> stack;
    for (auto& e : list) {
      if (e.kind() == prof::EventKind::PushRange) {
        stack.emplace_back(&e, 0.0);
      } else if (e.kind() == prof::EventKind::PopRange && !stack.empty()) {
        auto [start, child] = stack.back();
        stack.pop_back();
        const double ms = start->cpuElapsedUs(e) / 1000.0;
        const std::string name = start->name();
        const double self = ms - child;
        if (!stack.empty()) stack.back().second += ms;
        const std::string own = phase_of(name);
        std::string phase = own;
        for (size_t i = 0; phase.empty() && i < stack.size(); ++i) phase = phase_of(stack[i].first->name());
        if (phase.empty()) phase = "(no phase)";
        by_phase[phase].self_ms += self;
        if (!own.empty()) {  // the phase's own time outside ops
          total += self;
          continue;
        }
        Agg& a = agg[name + " [" + phase + "]"];
        a.self_ms += self;
        a.calls += 1;
        Agg& k = by_kind[phase == "optimiser" ? "optimiser" : op_kind(name)];
        k.self_ms += self;
        k.calls += 1;
        total += self;
      }
    }
  }
  const auto sorted = [](const std::map<std::string, Agg>& m) {
    std::vector<std::pair<std::string, Agg>> rows(m.begin(), m.end());
    std::sort(rows.begin(), rows.end(), [](auto& a, auto& b) { return a.second.self_ms > b.second.self_ms; });
    return rows;
  };
  std::printf("\n%s: %.2f s wall, %.2f s self CPU in ops\n%-44s %10s %7s %7s\n", title, wall, total / 1000.0,
              "op [phase]", "self ms", "%", "calls");
  const auto rows = sorted(agg);
  for (int i = 0; i < top && i < static_cast<int>(rows.size()); ++i)
    std::printf("%-44s %10.1f %6.1f%% %7d\n", rows[i].first.c_str(), rows[i].second.self_ms,
                100.0 * rows[i].second.self_ms / std::max(total, 1e-9), rows[i].second.calls);
  std::printf("\n%s by kind of work:\n| kind | self ms | %% | ops |\n|---|--:|--:|--:|\n", title);
  for (const auto& [k, a] : sorted(by_kind))
    std::printf("| %s | %.1f | %.1f | %d |\n", k.c_str(), a.self_ms,
                100.0 * a.self_ms / std::max(total, 1e-9), a.calls);
  if (by_phase.size() > 1 || !by_phase.count("(no phase)")) {
    std::printf("\n%s by phase:\n| phase | self ms | %% |\n|---|--:|--:|\n", title);
    for (const auto& [k, a] : sorted(by_phase))
      std::printf("| %s | %.1f | %.1f |\n", k.c_str(), a.self_ms, 100.0 * a.self_ms / std::max(total, 1e-9));
  }
}

// The seeded model, its optimiser and one random clip, shared by the timed
// and the profiled runs; step() is one training step.
struct BenchModel {
  episodic::CompositeModel m;
  torch::optim::Adam opt;
  torch::Tensor clip, tin, tfut;
  std::unique_ptr<episodic::Recipe> recipe = episodic::make_recipe("paper", episodic::OptimOptions());
  int64_t parts = 1;  ///< > 1: the batch in parts on threads, as the trainer does (recipe.h)

  static episodic::CompositeModel seeded(const episodic::ModelOptions& o) {
    torch::manual_seed(0);
    return episodic::CompositeModel(o);
  }
  BenchModel(const episodic::ModelOptions& o, const episodic::KernelOptions& k, int batch)
      : m(seeded(o)), opt(m->parameters(), torch::optim::AdamOptions(1e-4)) {
    m->set_kernels(k);
    clip = torch::rand({batch, o.frames_in() + o.frames_out(), o.channels(), o.image_size(), o.image_size()});
    tin = clip.narrow(1, 0, o.frames_in()).contiguous();
    tfut = clip.narrow(1, o.frames_in(), o.frames_out()).contiguous();
  }
  void step() {
    if (parts > 1) {  // the trainer's step for this batch (Trainer::train_step)
      episodic::ScopedIntraOpThreads one_thread(1);
      opt.zero_grad();
      recipe->run_in_parts(m, clip, torch::Tensor(), parts);
      opt.step();
      return;
    }
    {
      RECORD_FUNCTION("phase: optimiser", std::vector<c10::IValue>());
      opt.zero_grad();
    }
    episodic::ModelOutput out;
    {
      RECORD_FUNCTION("phase: forward", std::vector<c10::IValue>());
      out = m->forward(tin);
    }
    episodic::LossParts l;
    {
      RECORD_FUNCTION("phase: loss", std::vector<c10::IValue>());
      l = episodic::composite_loss(out, tin, tfut, {});
    }
    {
      RECORD_FUNCTION("phase: backward", std::vector<c10::IValue>());
      l.total.backward();
    }
    {
      RECORD_FUNCTION("phase: optimiser", std::vector<c10::IValue>());
      opt.step();
    }
  }
};

// `steps` profiled training steps and one profiled encode (each after a warm-up).
void profile_cpp(const episodic::ModelOptions& o, const episodic::KernelOptions& k, int batch, int top,
                 int steps) {
  BenchModel b(o, k, batch);
  b.m->train();
  b.step();
  print_profile((o.name() + " training, " + std::to_string(steps) + " steps").c_str(), top, [&] {
    for (int i = 0; i < steps; ++i) b.step();
  });
  b.m->eval();
  torch::NoGradGuard ng;
  b.m->encode(b.tin);
  print_profile((o.name() + " encode").c_str(), top, [&] { b.m->encode(b.tin); });
}

// parts: the batch in that many parts (recipe.h: batch_parts), 1 = whole.
Rates bench_cpp(const episodic::ModelOptions& o, const episodic::KernelOptions& k, int batch, int steps,
                int reps, int64_t parts = 1) {
  BenchModel b(o, k, batch);
  b.parts = parts;
  Rates r;
  auto t0 = Clock::now();
  if (steps > 0) {  // 0: encoding only
    b.m->train();
    b.step();
    t0 = Clock::now();
    for (int i = 0; i < steps; ++i) b.step();
    r.train = batch * steps / seconds_since(t0);
  }
  b.m->eval();
  torch::NoGradGuard ng;
  b.m->encode(b.tin);
  t0 = Clock::now();
  for (int i = 0; i < reps; ++i) b.m->encode(b.tin);
  r.encode = batch * reps / seconds_since(t0);
  return r;
}

Rates bench_python(const std::string& py, const std::filesystem::path& options_json, int batch, int steps,
                   int reps, int threads) {
  const std::string script = std::string(EPISODIC_SOURCE_DIR) + "/bench/model_bench.py";
  std::ostringstream cmd;
  cmd << py << " " << script << " --options " << options_json.string() << " --batch " << batch
      << " --train-steps " << steps << " --encode-reps " << reps << " --threads " << threads;
  std::unique_ptr<FILE, int (*)(FILE*)> pipe(popen(cmd.str().c_str(), "r"), pclose);
  if (!pipe) return {};
  std::string out;
  char buf[512];
  while (fgets(buf, sizeof buf, pipe.get())) out += buf;
  try {
    auto j = nlohmann::json::parse(out.substr(out.rfind('{')));
    return {j.at("train_clips_s").get<double>(), j.at("encode_clips_s").get<double>()};
  } catch (const std::exception&) {
    std::fprintf(stderr, "python peer failed: %s\n%s\n", cmd.str().c_str(), out.c_str());
    return {};
  }
}

}  // namespace

int main(int argc, char** argv) {
  episodic::keep_freed_memory_for_reuse();  // as the episodic tool runs (util/memory_tuning.h)
  CLI::App app{"Composite ConvLSTM network: C++ vs the Python PyTorch reference"};
  std::string presets = "paper-128,cpu-64", python = "/usr/bin/python3";
  int batch = 8, threads = 2, steps = 3, reps = 5;
  bool plain = true;
  int profile = 0;
  app.add_option("--presets", presets, "Comma-separated presets")->capture_default_str();
  app.add_option("--batch", batch, "Clips per batch")->capture_default_str();
  app.add_option("--threads", threads, "Threads for both implementations")->capture_default_str();
  app.add_option("--train-steps", steps, "Timed training steps (after one warm-up; 0 = time encoding only)")
      ->capture_default_str();
  app.add_option("--encode-reps", reps, "Timed encoder batches (after one warm-up)")->capture_default_str();
  app.add_option("--python", python, "Python with torch for the peer ('' = skip)")->capture_default_str();
  app.add_option("--plain", plain, "Also time the C++ plain-op path")->capture_default_str();
  bool nchw = true;
  int rounds = 3;
  app.add_option("--rounds", rounds, "Interleaved rounds of every implementation; the best of each is shown")
      ->capture_default_str();
  bool whole = true;
  app.add_option("--whole-batch", whole,
                 "Also time the fused path with the whole batch on the intra-op threads, where the trainer "
                 "would run it in parts on threads (recipe.h: batch_parts)")
      ->capture_default_str();
  bool direct = true;
  app.add_option("--direct", direct,
                 "Also time the fused path with the gate convolutions direct (not Winograd)")
      ->capture_default_str();
  app.add_option("--nchw", nchw, "Also time the fused path with encoding in NCHW memory (not channels-last)")
      ->capture_default_str();
  app.add_option("--profile", profile,
                 "Instead of timing: profile --train-steps training steps and one encode of each preset "
                 "(fused, then plain with --plain), printing this many heaviest ops, then the time by "
                 "kind of work and by phase of the step")
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  at::set_num_threads(threads);
  if (profile > 0) {
    std::stringstream ps(presets);
    std::string name;
    while (std::getline(ps, name, ',')) {
      std::printf("== %s, c++ fused, batch %d, threads %d\n", name.c_str(), batch, threads);
      profile_cpp(episodic::preset(name), episodic::KernelOptions(), batch, profile, std::max(1, steps));
      if (plain) {
        std::printf("\n== %s, c++ plain ops\n", name.c_str());
        profile_cpp(episodic::preset(name), episodic::KernelOptions::plain(), batch, profile,
                    std::max(1, steps));
      }
    }
    return 0;
  }
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  const double gemm = sgemm_gflops();
  const double conv = conv_gflops();
  std::printf(
      "threads %d, batch %d, sgemm (torch::mm 1024^3, the linked BLAS) %.1f GFLOP/s, "
      "oneDNN 1x1 conv 512->512 (best of NCHW, channels-last) %.1f GFLOP/s\n",
      threads, batch, gemm, conv);
  std::printf(
      "%% sgemm, %% conv = achieved training (encoding) FLOP/s / the sgemm (conv) figure; best of %d "
      "interleaved rounds\n\n",
      rounds);
  std::printf("%-10s %-16s %12s %12s %10s %9s %9s %10s %9s %9s %9s\n", "preset", "implementation",
              "train clip/s", "encode clip/s", "train GF/s", "% sgemm", "% conv", "encode GF/s", "% conv",
              "train x", "encode x");
  std::stringstream ss(presets);
  std::string name;
  const auto tmp = std::filesystem::temp_directory_path() / ("episodic_bench_" + std::to_string(::getpid()));
  std::filesystem::create_directories(tmp);
  while (std::getline(ss, name, ',')) {
    episodic::ModelOptions o = episodic::preset(name);
    const episodic::ModelInfo info = episodic::describe_model(o);
    // Every implementation once per round, interleaved, and the best rate
    // of each over the rounds: on a shared or frequency-scaling machine one
    // round alone can be off by a third either way.
    struct Impl {
      const char* name;
      std::function<Rates()> run;
      Rates best{};
    };
    std::vector<Impl> impls;
    if (!python.empty()) {
      const auto opt_path = tmp / (name + ".json");
      episodic::write_file_atomic(opt_path, episodic::options_to_json(o));
      impls.push_back({"python eager", [&, opt_path] {
                         return bench_python(python, opt_path, batch, steps, reps, threads);
                       }});
    }
    // The trainer's way: in parts where it would part this batch.
    const int64_t parts = episodic::batch_parts(*episodic::make_recipe("paper", episodic::OptimOptions()),
                                                episodic::CompositeModel(o), batch, at::get_num_threads());
    impls.push_back(
        {"c++ fused", [&] { return bench_cpp(o, episodic::KernelOptions(), batch, steps, reps, parts); }});
    if (whole && parts > 1)
      impls.push_back({"c++ fused whole batch",
                       [&] { return bench_cpp(o, episodic::KernelOptions(), batch, steps, reps, 1); }});
    if (direct)
      impls.push_back({"c++ fused direct", [&] {
                         return bench_cpp(o, episodic::KernelOptions().winograd(false), batch, steps, reps);
                       }});
    if (nchw)
      impls.push_back(
          {"c++ fused nchw",
           [&] { return bench_cpp(o, episodic::KernelOptions().channels_last(false), batch, steps, reps); }});
    if (plain)
      impls.push_back({"c++ plain ops",
                       [&] { return bench_cpp(o, episodic::KernelOptions::plain(), batch, steps, reps); }});
    for (int round = 0; round < rounds; ++round)
      for (Impl& impl : impls) {
        const Rates r = impl.run();
        impl.best.train = std::max(impl.best.train, r.train);
        impl.best.encode = std::max(impl.best.encode, r.encode);
      }
    const Rates py = python.empty() ? Rates{} : impls.front().best;
    auto row = [&](const char* impl, const Rates& r) {
      const double gf = r.train * info.flops_train_per_clip / 1e9;
      const double ge = r.encode * info.flops_encode_per_clip / 1e9;
      std::printf("%-10s %-16s %12.2f %12.2f %10.1f %8.1f%% %8.1f%% %10.1f %8.1f%% %9s %9s\n", name.c_str(),
                  impl, r.train, r.encode, gf, 100.0 * gf / gemm, 100.0 * gf / conv, ge, 100.0 * ge / conv,
                  py.train > 0 ? (std::to_string(r.train / py.train).substr(0, 4) + "x").c_str() : "-",
                  py.encode > 0 ? (std::to_string(r.encode / py.encode).substr(0, 4) + "x").c_str() : "-");
      std::fflush(stdout);
    };
    for (const Impl& impl : impls) row(impl.name, impl.best);
  }
  std::filesystem::remove_all(tmp);
  std::printf(
      "\ntrain GF/s counts 3 x forward multiply-adds (model info), encode GF/s the forward ones, both as "
      "direct convolutions: a Winograd convolution does fewer, so its encode figure can exceed the conv "
      "figure; x = speed relative to python eager in this run.\n");
  return 0;
}
