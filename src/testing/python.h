// episodic/testing/python.h — the Python that computes reference values in
// tests (NumPy, PyTorch), independently of the code under test.
//
// Usage (in a gtest):
//   auto py = episodic::testing::find_python({"numpy"});
//   ASSERT_TRUE(py) << "no Python with NumPy; scripts/setup.sh installs python3-numpy";
//   std::string out = episodic::testing::run_python(*py, script, dir);
//   std::vector<double> v = episodic::testing::parse_numbers(out);
//
// The product never runs Python. scripts/setup.sh installs python3-numpy and
// python3-torch (scripts/packages.txt), so a test that needs them fails, not
// skips, where they are missing: a missing tool is a broken machine, not a
// pass. Test-only (library episodic_testing).
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace episodic::testing {

/// /usr/bin/python3 (the interpreter Debian's python3-* packages serve),
/// else python3 on PATH, the first that imports every module in `modules`.
std::optional<std::string> find_python(const std::vector<std::string>& modules);

/// Writes `script` to dir/ref.py, runs it with cwd = dir, returns its stdout.
/// Throws std::runtime_error with the exit status on failure.
std::string run_python(const std::string& python, const std::string& script,
                       const std::filesystem::path& dir);

/// Parses whitespace-separated numbers.
std::vector<double> parse_numbers(const std::string& text);

}  // namespace episodic::testing
