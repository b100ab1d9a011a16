#include "train/metrics_log.h"

#include <cerrno>
#include <cstring>
#include <sstream>

#include "util/error.h"
#include "util/file_util.h"

namespace episodic {
namespace fs = std::filesystem;

MetricsLog::MetricsLog(fs::path path) : path_(std::move(path)) {
  if (path_.has_parent_path()) fs::create_directories(path_.parent_path());
  out_.open(path_, std::ios::app | std::ios::binary);
  if (!out_) throw Error("cannot append to '" + path_.string() + "': " + std::strerror(errno));
}

void MetricsLog::append(const nlohmann::json& record) {
  out_ << record.dump() << '\n';
  out_.flush();
  if (!out_) throw Error("cannot append to '" + path_.string() + "': I/O error (disk full?)");
}

std::vector<nlohmann::json> read_metrics(const fs::path& path) {
  std::vector<nlohmann::json> out;
  if (!fs::exists(path)) return out;
  const std::string text = read_file(path);
  std::istringstream in(text);
  std::string line;
  size_t lineno = 0;
  const bool ends_with_newline = !text.empty() && text.back() == '\n';
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty()) continue;
    try {
      auto j = nlohmann::json::parse(line);
      if (!j.is_object() || !j.contains("kind") || !j.contains("step"))
        throw Error(path.string() + ":" + std::to_string(lineno) + ": a record needs \"kind\" and \"step\"");
      out.push_back(std::move(j));
    } catch (const nlohmann::json::parse_error& e) {
      // A torn last line is what a crash mid-append leaves; anything else is damage.
      if (in.peek() == EOF && !ends_with_newline) break;
      throw Error(path.string() + ":" + std::to_string(lineno) + ": not a JSON record: " + e.what());
    }
  }
  return out;
}

size_t drop_metrics_after(const fs::path& path, int64_t step) {
  auto records = read_metrics(path);
  std::string kept;
  size_t dropped = 0;
  for (const auto& r : records) {
    if (r["step"].get<int64_t>() > step) {
      ++dropped;
      continue;
    }
    kept += r.dump() + "\n";
  }
  if (dropped > 0 || fs::exists(path)) write_file_atomic(path, kept);
  return dropped;
}

}  // namespace episodic
