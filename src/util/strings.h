// episodic/util/strings.h — the small string helpers, in one place.
//
// Usage:
//   episodic::to_lower(".WEBM")            // ".webm"
//   episodic::trim("  a,b \r\n")           // "a,b"
//   episodic::fixed(3.14159, 2)            // "3.14"
//   episodic::format("%5.1f%%", 42.0)      // " 42.0%"
#pragma once

#include <string>

namespace episodic {

/// `s` with ASCII letters in lower case (other bytes unchanged).
std::string to_lower(std::string s);

/// `s` without spaces, tabs, CR and LF at both ends, and without a UTF-8
/// byte-order mark at its start (the first line of a file saved on Windows).
std::string trim(const std::string& s);

/// `v` with `decimals` digits after the point, as printf's "%.*f".
std::string fixed(double v, int decimals);

/// printf-style formatting into a string, of any length.
std::string format(const char* fmt, ...) __attribute__((format(printf, 1, 2)));

}  // namespace episodic
