// episodic/service/routes.h — the endpoints of `episodic serve` as a table:
// each a method, a path, a name (for /metrics), who may call it, and a named
// handler (routes.cc).
//
// Usage (http_server.cc, the only caller besides the tests):
//   episodic::service::ServeContext ctx(options);
//   for (const episodic::service::Route& r : episodic::service::routes())
//     ... register r.pattern for r.method, calling r.handler(ctx, request) ...
//
// The table is the one list of endpoints in code; routes_test checks it
// against /v1/openapi.json (openapi.cc) and docs/api.md, both ways, so an
// endpoint cannot be added, renamed or dropped in one of the three only.
// Thread-safety: routes() is an immutable table; handlers run concurrently,
// one request each, sharing the ServeContext (whose members say how).
#pragma once

#include <atomic>
#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "service/fiber_task_queue.h"
#include "service/http_server.h"
#include "service/memory_service.h"
#include "service/metrics.h"

namespace httplib {
struct Request;
struct Response;
}  // namespace httplib

namespace episodic::service {

/// What the server shares with every handler.
struct ServeContext {
  explicit ServeContext(const ServeOptions& o) : options(o) {}
  const ServeOptions& options;
  Metrics metrics;
  /// Open /v1/events streams.
  std::atomic<int> event_streams{0};
  /// The event log's last seq, published by the server as the log grows
  /// (streams wait on it); closed when the server stops.
  SeqNotifier event_seq;

  /// The loaded service; ServiceError 503 `not_ready` while it loads.
  std::shared_ptr<MemoryService> service() const;
  /// The loaded service, or nullptr while it loads (/ready, /metrics).
  std::shared_ptr<MemoryService> loaded() const;
  /// Why loading failed ("" while loading or loaded).
  std::string load_error() const;
  /// Set once by the loader thread: the service, or why it could not load.
  void set_loaded(std::shared_ptr<MemoryService> s);
  void set_load_error(const std::string& e);

 private:
  mutable std::mutex mu_;
  std::shared_ptr<MemoryService> service_;
  std::string load_error_;
};

/// One request as a handler sees it.
struct RouteCall {
  const httplib::Request& req;
  httplib::Response& res;
  /// True once the client has gone away (checked between long steps).
  const Cancelled& gone;
  /// The request's own folder for uploads (made by the first upload,
  /// removed after the answer).
  const std::filesystem::path& tmp;
};

enum class Access { kOpen, kRead, kWrite };

struct Route {
  std::string method;   ///< "GET", "POST", "DELETE"
  std::string path;     ///< as documented: "/v1/episodes/{id}"
  std::string pattern;  ///< as matched (cpp-httplib regex): "/v1/episodes/(\\d+)"
  std::string name;     ///< the endpoint label in /metrics
  Access access;        ///< kOpen: no key; kRead: read or write key; kWrite: write key
  void (*handler)(ServeContext& ctx, const RouteCall& call);
};

/// Every endpoint, in the order they are registered.
const std::vector<Route>& routes();

/// Answers `j` with `status` as application/json.
void send_json(httplib::Response& res, int status, const nlohmann::json& j);
/// Answers {"error": {"status": status, "code": code, "message": message}}.
void send_error(httplib::Response& res, int status, const std::string& code, const std::string& message);

}  // namespace episodic::service
