#include "train/train_options.h"

#include <cmath>
#include <cstdlib>
#include <functional>
#include <algorithm>
#include <map>
#include <optional>
#include <stdexcept>
#include <type_traits>
#include <variant>
#include <nlohmann/json.hpp>

#include "model/device.h"
#include "util/error.h"
#include "util/file_util.h"

namespace episodic {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;

// One table per struct: key → (reader, writer). Reading and writing share the
// table, so the two can never disagree about a field's name.
template <class S>
struct Field {
  std::function<void(const json&, S&)> read;
  std::function<json(const S&)> write;
  std::function<OptionRef(S&)> ref;
};
template <class S>
using Table = std::vector<std::pair<std::string, Field<S>>>;

template <class S, class T>
std::pair<std::string, Field<S>> field(const char* name, T S::*member) {
  Field<S> f;
  f.read = [member](const json& j, S& s) {
    if constexpr (std::is_same_v<T, fs::path>) {
      s.*member = fs::path(j.get<std::string>());
    } else if constexpr (std::is_same_v<T, bool>) {
      if (!j.is_boolean()) throw std::invalid_argument("expected true or false");
      s.*member = j.get<bool>();
    } else if constexpr (std::is_integral_v<T>) {
      if (!j.is_number_integer()) throw std::invalid_argument("expected an integer");
      if (std::is_unsigned_v<T> && !j.is_number_unsigned())
        throw std::invalid_argument("expected a non-negative integer");
      s.*member = j.get<T>();
    } else {
      s.*member = j.get<T>();
    }
  };
  f.write = [member](const S& s) -> json {
    if constexpr (std::is_same_v<T, fs::path>) return (s.*member).string();
    else return s.*member;
  };
  f.ref = [member](S& s) -> OptionRef { return &(s.*member); };
  return {name, f};
}

const Table<OptimOptions>& optim_table() {
  static const Table<OptimOptions> t = {
      field("lr", &OptimOptions::lr),       field("lr_decay", &OptimOptions::lr_decay),
      field("beta1", &OptimOptions::beta1), field("beta2", &OptimOptions::beta2),
      field("eps", &OptimOptions::eps),     field("weight_decay", &OptimOptions::weight_decay),
      field("eta", &OptimOptions::eta),     field("clip_grad_norm", &OptimOptions::clip_grad_norm)};
  return t;
}
const Table<DataOptions>& data_table() {
  static const Table<DataOptions> t = {field("dataset", &DataOptions::dataset),
                                       field("cache", &DataOptions::cache),
                                       field("dataset_format", &DataOptions::dataset_format),
                                       field("center_crop", &DataOptions::center_crop),
                                       field("val_fraction", &DataOptions::val_fraction),
                                       field("val_seed", &DataOptions::val_seed),
                                       field("val_max_clips", &DataOptions::val_max_clips),
                                       field("loader_threads", &DataOptions::loader_threads),
                                       field("prefetch_batches", &DataOptions::prefetch_batches)};
  return t;
}
const Table<ScheduleOptions>& schedule_table() {
  static const Table<ScheduleOptions> t = {field("steps", &ScheduleOptions::steps),
                                           field("epochs", &ScheduleOptions::epochs),
                                           field("minutes", &ScheduleOptions::minutes),
                                           field("log_every", &ScheduleOptions::log_every),
                                           field("val_every", &ScheduleOptions::val_every),
                                           field("checkpoint_every", &ScheduleOptions::checkpoint_every),
                                           field("keep_checkpoints", &ScheduleOptions::keep_checkpoints)};
  return t;
}
const Table<DistributedOptions>& distributed_table() {
  static const Table<DistributedOptions> t = {field("world_size", &DistributedOptions::world_size),
                                              field("rank", &DistributedOptions::rank),
                                              field("master_addr", &DistributedOptions::master_addr),
                                              field("master_port", &DistributedOptions::master_port),
                                              field("backend", &DistributedOptions::backend),
                                              field("timeout_s", &DistributedOptions::timeout_s)};
  return t;
}
const Table<TrainOptions>& train_table() {
  static const Table<TrainOptions> t = {
      field("preset", &TrainOptions::preset),       field("out", &TrainOptions::out),
      field("recipe", &TrainOptions::recipe),       field("batch", &TrainOptions::batch),
      field("seed", &TrainOptions::seed),           field("device", &TrainOptions::device),
      field("resume", &TrainOptions::resume),       field("no_dropout", &TrainOptions::no_dropout),
      field("init_from", &TrainOptions::init_from), field("freeze_encoder", &TrainOptions::freeze_encoder)};
  return t;
}

template <class S>
void read_object(const json& j, const Table<S>& table, const std::string& where, const std::string& context,
                 S& s, const std::map<std::string, std::function<void(const json&)>>& groups = {}) {
  if (!j.is_object()) throw Error(context + ": " + where + " must be a JSON object, found " + j.type_name());
  for (const auto& [key, value] : j.items()) {
    auto g = groups.find(key);
    if (g != groups.end()) {
      g->second(value);
      continue;
    }
    auto it = std::find_if(table.begin(), table.end(), [&](const auto& e) { return e.first == key; });
    if (it == table.end()) {
      std::string known;
      for (const auto& e : table) known += (known.empty() ? "" : ", ") + e.first;
      for (const auto& e : groups) known += ", " + e.first;
      throw Error(context + ": unknown key '" + where + key + "' (known keys of " +
                  (where.empty() ? std::string("the top level") : where) + ": " + known + ")");
    }
    try {
      it->second.read(value, s);
    } catch (const std::exception& e) {
      throw Error(context + ": key '" + where + key + "' has a wrong value " + value.dump() + " (" +
                  e.what() + ")");
    }
  }
}

template <class S>
json write_object(const Table<S>& table, const S& s) {
  json j = json::object();
  for (const auto& [key, f] : table) j[key] = f.write(s);
  return j;
}

std::optional<long long> env_int(const char* name) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return std::nullopt;
  char* end = nullptr;
  long long x = std::strtoll(v, &end, 10);
  if (end == v || *end != '\0')
    throw Error(std::string("environment variable ") + name + "='" + v + "' is not an integer");
  return x;
}

// Calls fn(key, field, struct) for every option: the top-level fields and
// then those of each group, keys prefixed with the group's name.
template <class Fn>
void for_each_field(TrainOptions& o, Fn&& fn) {
  for (const auto& [k, f] : train_table()) fn(k, f.ref(o));
  for (const auto& [k, f] : optim_table()) fn("optim." + k, f.ref(o.optim));
  for (const auto& [k, f] : data_table()) fn("data." + k, f.ref(o.data));
  for (const auto& [k, f] : schedule_table()) fn("schedule." + k, f.ref(o.schedule));
  for (const auto& [k, f] : distributed_table()) fn("distributed." + k, f.ref(o.distributed));
}

}  // namespace

std::vector<std::string> option_keys() {
  std::vector<std::string> keys;
  TrainOptions o;
  for_each_field(o, [&](const std::string& k, OptionRef) { keys.push_back(k); });
  return keys;
}

OptionRef option_ref(TrainOptions& opt, const std::string& key) {
  std::optional<OptionRef> found;
  for_each_field(opt, [&](const std::string& k, OptionRef r) {
    if (k == key) found = r;
  });
  if (!found) throw Error("unknown training option '" + key + "'");
  return *found;
}

void copy_option(const std::string& key, const TrainOptions& from, TrainOptions& to) {
  OptionRef src = option_ref(const_cast<TrainOptions&>(from), key);
  OptionRef dst = option_ref(to, key);
  std::visit([&](auto* s) { *std::get<decltype(s)>(dst) = *s; }, src);
}

void apply_config_json(const std::string& text, const std::string& context, TrainOptions& opt) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::parse_error& e) {
    throw Error(context + ": not valid JSON: " + e.what());
  }
  read_object(j, train_table(), "", context, opt,
              {{"optim", [&](const json& v) { read_object(v, optim_table(), "optim.", context, opt.optim); }},
               {"data", [&](const json& v) { read_object(v, data_table(), "data.", context, opt.data); }},
               {"schedule",
                [&](const json& v) { read_object(v, schedule_table(), "schedule.", context, opt.schedule); }},
               {"distributed", [&](const json& v) {
                  read_object(v, distributed_table(), "distributed.", context, opt.distributed);
                }}});
}

void apply_config_file(const fs::path& path, TrainOptions& opt) {
  apply_config_json(read_file(path), "config '" + path.string() + "'", opt);
}

std::string train_options_to_json(const TrainOptions& opt, int indent) {
  json j = write_object(train_table(), opt);
  j["optim"] = write_object(optim_table(), opt.optim);
  j["data"] = write_object(data_table(), opt.data);
  j["schedule"] = write_object(schedule_table(), opt.schedule);
  j["distributed"] = write_object(distributed_table(), opt.distributed);
  return j.dump(indent);
}

void distributed_from_env(DistributedOptions& d, bool world_size_given, bool rank_given, bool addr_given,
                          bool port_given) {
  // A flag and a variable that disagree are a launch mistake (e.g. one
  // command line copied to every rank under torchrun): refuse it.
  auto conflict = [](const char* flag, const std::string& flag_value, const char* var,
                     const std::string& env_value) {
    throw Error(std::string(flag) + " " + flag_value + " disagrees with " + var + "=" + env_value +
                " in the environment (torchrun sets it): give only one of them, or the same value");
  };
  auto take_int = [&](const char* var, bool given, const char* flag, int& field) {
    const auto v = env_int(var);
    if (!v) return;
    if (!given) field = static_cast<int>(*v);
    else if (*v != field) conflict(flag, std::to_string(field), var, std::to_string(*v));
  };
  take_int("WORLD_SIZE", world_size_given, "--world-size", d.world_size);
  take_int("RANK", rank_given, "--rank", d.rank);
  take_int("MASTER_PORT", port_given, "--master-port", d.master_port);
  if (const char* v = std::getenv("MASTER_ADDR"); v != nullptr && *v != '\0') {
    if (!addr_given) d.master_addr = v;
    else if (d.master_addr != v) conflict("--master-addr", d.master_addr, "MASTER_ADDR", v);
  }
}

std::string device_for_local_rank(const std::string& device) {
  if (device != "cuda") return device;
  const auto v = env_int("LOCAL_RANK");
  if (!v) return device;
  if (*v < 0) throw Error("environment variable LOCAL_RANK=" + std::to_string(*v) + " is negative");
  return "cuda:" + std::to_string(*v);
}

void validate(const TrainOptions& o) {
  if (o.out.empty()) throw Error("no output folder: give --out RUN_DIR");
  if (o.schedule.steps <= 0 && o.schedule.epochs <= 0 && o.schedule.minutes <= 0)
    throw Error("no stop condition: give --steps N, --epochs E or --minutes M");
  if (o.schedule.steps < 0 || o.schedule.epochs < 0 || o.schedule.minutes < 0)
    throw Error("--steps, --epochs and --minutes must not be negative");
  if (o.batch < 1) throw Error("--batch must be at least 1, got " + std::to_string(o.batch));
  if (o.schedule.log_every < 1 || o.schedule.val_every < 1 || o.schedule.checkpoint_every < 1)
    throw Error("log_every, val_every and checkpoint_every must be at least 1");
  if (o.schedule.keep_checkpoints < 1)
    throw Error("keep_checkpoints must be at least 1, got " + std::to_string(o.schedule.keep_checkpoints));
  if (!(o.optim.lr > 0) || !std::isfinite(o.optim.lr))
    throw Error("the learning rate must be positive, got " + std::to_string(o.optim.lr));
  if (o.optim.lr_decay < 0) throw Error("lr_decay must not be negative");
  if (!(o.optim.beta1 >= 0 && o.optim.beta1 < 1 && o.optim.beta2 >= 0 && o.optim.beta2 < 1))
    throw Error("Adam betas must lie in [0, 1)");
  if (!(o.optim.eps > 0)) throw Error("Adam eps must be positive");
  if (o.optim.eta < 0 || o.optim.eta > 1)
    throw Error("eta must lie in [0, 1], got " + std::to_string(o.optim.eta));
  if (!(o.optim.clip_grad_norm >= 0) || !std::isfinite(o.optim.clip_grad_norm))
    throw Error("clip_grad_norm must be 0 (off) or positive, got " + std::to_string(o.optim.clip_grad_norm));
  if (!(o.data.val_fraction >= 0 && o.data.val_fraction < 1))
    throw Error("val_fraction must lie in [0, 1), got " + std::to_string(o.data.val_fraction));
  if (o.freeze_encoder && o.init_from.empty())
    throw Error(
        "--freeze-encoder keeps the encoder's weights as they start: give the model to start from "
        "with --init-from MODEL");
  if (o.data.loader_threads < 1 || o.data.prefetch_batches < 1)
    throw Error("loader_threads and prefetch_batches must be at least 1");
  const auto& d = o.distributed;
  if (d.world_size < 1) throw Error("--world-size must be at least 1");
  if (d.rank < 0 || d.rank >= d.world_size)
    throw Error("--rank " + std::to_string(d.rank) + " is outside 0.." + std::to_string(d.world_size - 1) +
                " for world size " + std::to_string(d.world_size));
  if (d.master_port < 1 || d.master_port > 65535)
    throw Error("--master-port must be in 1..65535, got " + std::to_string(d.master_port));
  if (d.backend != "auto" && d.backend != "gloo" && d.backend != "nccl")
    throw Error("backend '" + d.backend + "' is unknown (known: auto, gloo, nccl)");
  check_device_name(o.device);
}

double learning_rate(const OptimOptions& o, int64_t step) {
  return o.lr * std::exp(-o.lr_decay * static_cast<double>(step));
}

}  // namespace episodic
