// episodic/train/metrics_log.h — RUN_DIR/metrics.jsonl: one JSON object a line.
//
// Usage:
//   episodic::MetricsLog log("runs/x/metrics.jsonl");
//   log.append({{"kind", "train"}, {"step", 100}, {"loss", 0.012}});
//   auto records = episodic::read_metrics("runs/x/metrics.jsonl");
//
// Every record has "kind" ("train" or "val") and "step"; the fields of each
// kind are listed in docs/training.md. Lines are appended and flushed one at a
// time, so a crash loses at most the line being written; read_metrics()
// ignores a torn last line and reports any other malformed line as an Error
// naming the file and line number.
#pragma once

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <vector>

namespace episodic {

class MetricsLog {
 public:
  /// Opens (creating parent folders) `path` for appending.
  explicit MetricsLog(std::filesystem::path path);
  void append(const nlohmann::json& record);
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  std::ofstream out_;
};

/// All records of a metrics file, in file order (empty when it does not exist).
std::vector<nlohmann::json> read_metrics(const std::filesystem::path& path);

/// Rewrites the file atomically without the records whose step is > `step`
/// (what a run that resumes from a checkpoint at `step` logged after it).
/// Returns the number of records dropped.
size_t drop_metrics_after(const std::filesystem::path& path, int64_t step);

}  // namespace episodic
