// episodic/memory/testing/python_ref.h — run a NumPy reference script in a test.
//
// Usage (in a gtest):
//   auto py = episodic::testing::find_python_numpy();
//   if (!py) GTEST_SKIP() << "no Python with NumPy (/usr/bin/python3) on this machine";
//   std::string out = episodic::testing::run_python(*py, script, dir);
//
// Python is used only to compute reference values independently of the code
// under test; the product never runs it.
#pragma once

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

namespace episodic::testing {

/// /usr/bin/python3 (or python3 on PATH) when it imports numpy.
inline std::optional<std::string> find_python_numpy() {
  for (const char* py : {"/usr/bin/python3", "python3"}) {
    const std::string cmd = std::string(py) + " -c 'import numpy' >/dev/null 2>&1";
    if (std::system(cmd.c_str()) == 0) return std::string(py);
  }
  return std::nullopt;
}

/// Writes `script` to dir/ref.py, runs it with cwd = dir, returns its stdout.
/// Throws std::runtime_error with the exit status on failure.
inline std::string run_python(const std::string& python, const std::string& script,
                              const std::filesystem::path& dir) {
  const auto file = dir / "ref.py";
  std::ofstream(file) << script;
  const std::string cmd = "cd '" + dir.string() + "' && " + python + " ref.py";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) throw std::runtime_error("cannot run " + cmd);
  std::string out;
  std::array<char, 4096> buf{};
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  const int rc = pclose(p);
  if (rc != 0) throw std::runtime_error("reference script failed (" + std::to_string(rc) + "): " + cmd);
  return out;
}

/// Parses whitespace-separated numbers.
inline std::vector<double> parse_numbers(const std::string& text) {
  std::istringstream in(text);
  std::vector<double> v;
  for (double x; in >> x;) v.push_back(x);
  return v;
}

/// A fresh temporary folder, removed by the destructor.
struct TempDir {
  std::filesystem::path path;
  TempDir() {
    std::random_device rd;
    path = std::filesystem::temp_directory_path() /
           ("episodic-test-" + std::to_string(getpid()) + "-" + std::to_string(rd()));
    std::filesystem::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  std::filesystem::path operator/(const std::string& name) const { return path / name; }
};

}  // namespace episodic::testing
