// episodic/service/service_error.h — the service's one error type: a message
// with the HTTP status and code that say what is wrong.
//
// Usage:
//   throw episodic::service::ServiceError(400, "bad_parameter", "top 0: expected 1..1000");
//
// The HTTP layer (http_server.h) answers it as
// {"error": {"status": 400, "code": "bad_parameter", "message": "..."}}.
// Header-only; thread-safety: a value.
#pragma once

#include <stdexcept>
#include <string>

namespace episodic::service {

/// An error with the HTTP status that says what is wrong (400 bad parameter,
/// 404 unknown id, 413 too large, 415 not a video or image, 422 unreadable
/// upload, 409 conflict, 499 client gone, 500 internal, 503 not ready or
/// the memory's database unreachable — the last as MemoryUnavailable, which
/// the HTTP layer answers as 503 `memory_unavailable`).
struct ServiceError : std::runtime_error {
  ServiceError(int status, std::string code, const std::string& message)
      : std::runtime_error(message), status(status), code(std::move(code)) {}
  int status;
  std::string code;  ///< short machine-readable name, e.g. "bad_parameter"
};

}  // namespace episodic::service
