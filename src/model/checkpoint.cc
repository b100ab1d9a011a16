#include "model/checkpoint.h"


#include <sstream>

#include "util/error.h"
#include "util/file_util.h"

namespace episodic {
namespace {

const char* const kFormatName = "episodic-checkpoint";


// The weights mirror the module tree: one nested archive per submodule, the
// module's own parameters and buffers under their plain names (the layout of
// torch::nn::Module::save). Written from CPU copies so a file never depends on
// a device.
void write_module(torch::serialize::OutputArchive& ar, const torch::nn::Module& m) {
  torch::NoGradGuard ng;
  for (const auto& p : m.named_parameters(false)) ar.write(p.key(), p.value().detach().to(torch::kCPU));
  for (const auto& b : m.named_buffers(false))
    ar.write(b.key(), b.value().detach().to(torch::kCPU), /*is_buffer=*/true);
  for (const auto& c : m.named_children()) {
    torch::serialize::OutputArchive child;
    write_module(child, *c.value());
    ar.write(c.key(), child);
  }
}

// Reads into an existing module, checking every name and shape (the plain
// nn::Module::load would silently reshape a mismatching tensor).
void read_module(torch::serialize::InputArchive& ar, torch::nn::Module& m, const std::string& prefix,
                 const std::string& where, const std::string& options_name) {
  torch::NoGradGuard ng;
  auto load = [&](const std::string& key, torch::Tensor& dst, bool buffer) {
    torch::Tensor t;
    if (!ar.try_read(key, t, buffer))
      throw Error(where + ": weight '" + prefix + key + "' is missing (do the options '" + options_name +
                  "' match the weights?)");
    if (t.sizes() != dst.sizes()) {
      std::ostringstream os;
      os << where << ": weight '" << prefix << key << "' has shape " << t.sizes() << ", the options '"
         << options_name << "' expect " << dst.sizes();
      throw Error(os.str());
    }
    dst.copy_(t);
  };
  for (auto& p : m.named_parameters(false)) load(p.key(), p.value(), false);
  for (auto& b : m.named_buffers(false)) load(b.key(), b.value(), true);
  for (auto& c : m.named_children()) {
    torch::serialize::InputArchive child;
    if (!ar.try_read(c.key(), child))
      throw Error(where + ": module '" + prefix + c.key() + "' is missing (do the options '" + options_name +
                  "' match the weights?)");
    read_module(child, *c.value(), prefix + c.key() + ".", where, options_name);
  }
}

}  // namespace

void save_checkpoint(const std::filesystem::path& path, CompositeModel& model,
                     const torch::optim::Optimizer* optimizer, int64_t step,
                     const std::string& train_state_json) {
  torch::serialize::OutputArchive archive;
  archive.write("format", c10::IValue(std::string(kFormatName)));
  archive.write("version", c10::IValue(kCheckpointVersion));
  archive.write("options_json", c10::IValue(options_to_json(model->options())));
  archive.write("fingerprint", c10::IValue(model_fingerprint(model)));
  archive.write("step", c10::IValue(step));
  archive.write("train_state_json", c10::IValue(train_state_json));
  archive.write("has_optimizer", c10::IValue(optimizer != nullptr));
  torch::serialize::OutputArchive weights;
  write_module(weights, *model);
  archive.write("model", weights);
  if (optimizer != nullptr) {
    torch::serialize::OutputArchive opt;
    optimizer->save(opt);
    archive.write("optimizer", opt);
  }
  write_atomic_with(path, [&](const std::filesystem::path& tmp) { archive.save_to(tmp.string()); });
}

Checkpoint load_checkpoint(const std::filesystem::path& path, const torch::Device& device) {
  const std::string where = "checkpoint '" + path.string() + "'";
  if (!std::filesystem::exists(path)) throw Error(where + ": no such file");
  torch::serialize::InputArchive archive;
  try {
    archive.load_from(path.string());
  } catch (const std::exception& e) {
    std::string msg = e.what();
    const auto nl = msg.find('\n');
    if (nl != std::string::npos) msg = msg.substr(0, nl);
    throw Error(where + ": not a readable checkpoint (truncated or corrupt?): " + msg);
  }
  auto read_value = [&](const std::string& key) {
    c10::IValue v;
    if (!archive.try_read(key, v)) throw Error(where + ": entry '" + key + "' is missing");
    return v;
  };
  c10::IValue format = read_value("format");
  if (!format.isString() || format.toStringRef() != kFormatName)
    throw Error(where + ": not an episodic checkpoint (format entry is not '" + std::string(kFormatName) +
                "')");
  c10::IValue version = read_value("version");
  if (!version.isInt() || version.toInt() != kCheckpointVersion)
    throw Error(where + ": format version " + (version.isInt() ? std::to_string(version.toInt()) : "?") +
                ", this build reads version " + std::to_string(kCheckpointVersion));
  c10::IValue options_json = read_value("options_json");
  if (!options_json.isString()) throw Error(where + ": options_json is not a string");

  Checkpoint ck;
  ck.options = options_from_json(options_json.toStringRef(), where);
  ck.model = CompositeModel(ck.options);
  torch::serialize::InputArchive weights;
  if (!archive.try_read("model", weights)) throw Error(where + ": the weights ('model') are missing");
  read_module(weights, *ck.model, "", where, ck.options.name());
  ck.model->to(device);
  c10::IValue step = read_value("step");
  ck.step = step.isInt() ? step.toInt() : 0;
  c10::IValue ts = read_value("train_state_json");
  ck.train_state_json = ts.isString() ? ts.toStringRef() : std::string();
  c10::IValue has_opt = read_value("has_optimizer");
  if (has_opt.isBool() && has_opt.toBool()) {
    torch::serialize::InputArchive opt;
    if (!archive.try_read("optimizer", opt)) throw Error(where + ": optimizer state is missing");
    ck.optimizer.emplace(std::move(opt));
  }
  c10::IValue fp;
  if (archive.try_read("fingerprint", fp) && fp.isString() &&
      fp.toStringRef() != model_fingerprint(ck.model)) {
    throw Error(where + ": weights do not match the stored fingerprint " + fp.toStringRef() +
                " (corrupt file)");
  }
  return ck;
}

}  // namespace episodic
