#include "testing/python.h"

#include <array>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace episodic::testing {

std::optional<std::string> find_python(const std::vector<std::string>& modules) {
  std::string imports;
  for (const auto& m : modules) imports += (imports.empty() ? "import " : ", ") + m;
  if (imports.empty()) imports = "import sys";
  for (const char* py : {"/usr/bin/python3", "python3"}) {
    const std::string cmd = std::string(py) + " -c '" + imports + "' >/dev/null 2>&1";
    if (std::system(cmd.c_str()) == 0) return std::string(py);
  }
  return std::nullopt;
}

std::string run_python(const std::string& python, const std::string& script,
                       const std::filesystem::path& dir) {
  const auto file = dir / "ref.py";
  std::ofstream(file) << script;
  const std::string cmd = "cd '" + dir.string() + "' && " + python + " ref.py";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) throw std::runtime_error("cannot run " + cmd);
  std::string out;
  std::array<char, 4096> buf{};
  for (size_t n; (n = fread(buf.data(), 1, buf.size(), p)) > 0;) out.append(buf.data(), n);
  const int rc = pclose(p);
  if (rc != 0) throw std::runtime_error("reference script failed (" + std::to_string(rc) + "): " + cmd);
  return out;
}

std::vector<double> parse_numbers(const std::string& text) {
  std::istringstream in(text);
  std::vector<double> v;
  for (double x; in >> x;) v.push_back(x);
  return v;
}

}  // namespace episodic::testing
