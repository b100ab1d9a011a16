#include "train/resume.h"

#include "util/error.h"

namespace episodic {
using json = nlohmann::json;

std::string first_difference(const json& a, const json& b) {
  for (const auto& [k, v] : a.items())
    if (!b.contains(k) || b.at(k) != v) return k;
  for (const auto& [k, v] : b.items())
    if (!a.contains(k)) return k;
  return "";
}

void check_run_dir(const TrainOptions& opt, const std::optional<CheckpointFile>& latest, bool has_metrics) {
  if (!opt.resume && (latest || has_metrics))
    throw Error("'" + opt.out.string() + "' already holds a training run (" +
                (latest ? "checkpoint " + latest->path.filename().string() : std::string("metrics.jsonl")) +
                "); pass --resume to continue it, or choose another --out");
  if (opt.resume && !latest) throw Error("--resume: no checkpoint (ckpt-*.pt) in '" + opt.out.string() + "'");
}

void check_resumable_model(const std::string& path, const std::string& have_options_json,
                           const std::string& want_options_json) {
  const json want = json::parse(want_options_json);
  const json have = json::parse(have_options_json);
  if (have.value("name", "") != want.value("name", ""))
    throw Error("checkpoint '" + path + "' was trained with preset '" + have.value("name", "?") + "', not '" +
                want.value("name", "?") + "'");
  if (const std::string k = first_difference(have, want); !k.empty())
    throw Error("checkpoint '" + path + "': hyper-parameter '" + k + "' is " +
                (have.contains(k) ? have[k].dump() : "absent") + ", this run asks for " +
                (want.contains(k) ? want[k].dump() : "absent"));
}

void check_resumable(const std::string& path, const std::string& state_text, const TrainOptions& opt,
                     const json& data_desc) {
  json st;
  try {
    st = json::parse(state_text);
  } catch (const json::exception& e) {
    throw Error("checkpoint '" + path + "': the training state is not valid JSON (" + e.what() + ")");
  }
  if (!st.is_object() || !st.contains("train_state_version"))
    throw Error("checkpoint '" + path + "': the training state has no train_state_version");
  const auto version = st["train_state_version"].get<int64_t>();
  if (version != kTrainStateVersion)
    throw Error("checkpoint '" + path + "': training state version " + std::to_string(version) +
                ", this episodic reads version " + std::to_string(kTrainStateVersion));
  auto differs = [&](const std::string& what, const json& have, const json& want) {
    if (have != want)
      throw Error("checkpoint '" + path + "' was trained with " + what + " " + have.dump() +
                  ", this run asks for " + want.dump() + "; resume with the same " + what +
                  " or start a new run in another --out");
  };
  differs("recipe", st.value("recipe", json()), json(opt.recipe));
  differs("seed", st.value("seed", json()), json(opt.seed));
  differs("freeze_encoder", st.value("freeze_encoder", json(false)), json(opt.freeze_encoder));
  differs("global batch (batch x world size)", st.value("global_batch", json()),
          json(opt.batch * opt.distributed.world_size));
  const json have_data = st.value("data", json::object());
  for (const char* k : {"train_clips", "train_fingerprint", "frames", "height", "width"})
    differs(std::string("training data (") + k + ")", have_data.value(k, json()), data_desc.value(k, json()));
}

void check_checkpoint_step(const std::string& path, int64_t stored_step, int64_t named_step) {
  if (stored_step != named_step)
    throw Error("checkpoint '" + path + "' holds step " + std::to_string(stored_step) +
                " but its name says " + std::to_string(named_step));
}

}  // namespace episodic
