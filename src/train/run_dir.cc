#include "train/run_dir.h"

#include <algorithm>
#include <cstdio>
#include <regex>

#include "util/error.h"

namespace episodic {
namespace fs = std::filesystem;

fs::path RunDir::checkpoint_path(int64_t step) const {
  char name[64];
  std::snprintf(name, sizeof name, "ckpt-%08lld.pt", static_cast<long long>(step));
  return dir_ / name;
}

std::vector<CheckpointFile> RunDir::checkpoints() const {
  std::vector<CheckpointFile> out;
  std::error_code ec;
  if (!fs::is_directory(dir_, ec)) return out;
  static const std::regex re(R"(ckpt-(\d{8,})\.pt)");
  for (const auto& e : fs::directory_iterator(dir_)) {
    std::smatch m;
    const std::string name = e.path().filename().string();
    if (e.is_regular_file() && std::regex_match(name, m, re))
      out.push_back({std::stoll(m[1].str()), e.path()});
  }
  std::sort(out.begin(), out.end(),
            [](const CheckpointFile& a, const CheckpointFile& b) { return a.step < b.step; });
  return out;
}

std::optional<CheckpointFile> RunDir::latest_checkpoint() const {
  auto all = checkpoints();
  if (all.empty()) return std::nullopt;
  return all.back();
}

void RunDir::prune_checkpoints(int keep) const {
  EPISODIC_CHECK(keep >= 1, "keep " << keep);
  auto all = checkpoints();
  for (size_t i = 0; i + static_cast<size_t>(keep) < all.size(); ++i) {
    std::error_code ec;
    fs::remove(all[i].path, ec);
    if (ec) throw Error("cannot remove old checkpoint '" + all[i].path.string() + "': " + ec.message());
  }
}

}  // namespace episodic
