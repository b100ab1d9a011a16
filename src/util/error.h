// episodic/util/error.h — the project's one error policy.
//
// Usage:
//   if (!file) throw episodic::Error("cannot open '" + path + "': " + why);
//   EPISODIC_CHECK(x.size() == n, "expected " << n << " values, got " << x.size());
//
// * Bad input (a corrupt file, a wrong flag, a model that does not match a
//   memory) throws episodic::Error. The message names the file or record and
//   says what was found and what was expected. The CLI prints it as one line
//   `episodic <cmd>: error: <message>` and exits non-zero.
// * Invariants of the code itself use EPISODIC_CHECK, which is always on (also
//   in Release) and also throws episodic::Error, so a broken invariant never
//   silently corrupts a user's files. Never use assert() on I/O.
// * An expected absence is std::optional, never an exception.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace episodic {

/// The exception type for every user-facing error. Thread-safe to throw from
/// worker threads; the catcher rethrows or reports it.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

namespace detail {
/// The file name of a __FILE__ path without its folders: a failed check names
/// the source file and line, never the build machine's paths.
constexpr const char* source_file_name(const char* path) {
  const char* name = path;
  for (const char* p = path; *p != '\0'; ++p)
    if (*p == '/' || *p == '\\') name = p + 1;
  return name;
}
}  // namespace detail

}  // namespace episodic

/// Always-on check: throws episodic::Error("<file>:<line>: check failed: <cond>: <msg>"),
/// <file> without its folders (e.g. "clip_tensor.cc").
/// `msg` is a stream expression: EPISODIC_CHECK(a == b, "a=" << a << " b=" << b).
#define EPISODIC_CHECK(cond, msg)                                                             \
  do {                                                                                        \
    if (!(cond)) {                                                                            \
      std::ostringstream episodic_check_os_;                                                  \
      episodic_check_os_ << ::episodic::detail::source_file_name(__FILE__) << ":" << __LINE__ \
                         << ": check failed: " #cond ": " << msg;                             \
      throw ::episodic::Error(episodic_check_os_.str());                                      \
    }                                                                                         \
  } while (0)
