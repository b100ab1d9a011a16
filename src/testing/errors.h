// episodic/testing/errors.h — the message of an expected episodic::Error.
//
// Usage (in a gtest):
//   const std::string why = episodic::testing::error_of([&] { load(bad_file); });
//   EXPECT_NE(why.find("bad_file"), std::string::npos) << why;
//
// Test-only (library episodic_testing, header-only).
#pragma once

#include <functional>
#include <string>

#include "util/error.h"

namespace episodic::testing {

/// What the episodic::Error thrown by `f` says; "" when `f` throws nothing
/// (any other exception passes through, and fails the test).
inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace episodic::testing
