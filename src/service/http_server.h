// episodic/service/http_server.h — `episodic serve`: the memory over HTTP/JSON.
//
// Usage:
//   episodic::service::ServeOptions o;  o.service.memory = "robot.db";  o.port = 8750;
//   episodic::service::serve(o, [](int port) { std::printf("listening on %d\n", port); });
//   // blocks until SIGINT/SIGTERM (or stop_serving()), then returns
//
// The endpoints are one table of named handlers (service/routes.h),
// documented in docs/api.md and described at /v1/openapi.json
// (service/openapi.cc); routes_test keeps the three in step. The web page is
// at /. Every limit of the HTTP library
// (cpp-httplib) is set here from ServeOptions, never left to its defaults.
//
// Keys: with `api_key`, every /v1 endpoint and /metrics need a key
// (`Authorization: Bearer K` or `X-Api-Key: K`); `read_key` is accepted for
// reads and recalls only. A missing or wrong key is 401, the read key on a
// write is 403. /, /health and /ready need none.
// Errors are JSON: {"error": {"status": 400, "code": "bad_parameter", "message": "..."}}.
#pragma once

#include <cstdint>
#include <functional>
#include <string>

#include "service/memory_service.h"

namespace episodic::service {

struct ServeOptions {
  ServiceOptions service;
  /// Address to bind; 127.0.0.1 keeps the service on this machine.
  std::string host = "127.0.0.1";
  /// TCP port; 0 picks a free one (reported to on_listening).
  int port = 8750;
  /// Key for writes (and reads); empty = no key needed.
  std::string api_key;
  /// Key for reads and recalls only; needs api_key.
  std::string read_key;
  /// Largest request body (uploads) in MiB; larger is 413.
  int max_upload_mb = 64;
  /// Worker threads answering requests. Each connection is a task on its
  /// own stack (service/fiber_task_queue.h) that runs on one worker until it
  /// ends, except that an event stream waiting for news holds none.
  int threads = 8;
  /// false: each connection holds a worker thread to its end, event streams
  /// included (cpp-httplib's own pool; the peer in bench/serve_bench).
  bool fibers = true;
  /// Requests served on one keep-alive connection, and its idle timeout.
  int keep_alive_max = 100;
  int keep_alive_timeout_s = 5;
  /// Socket read / write timeouts (a stalled client is dropped after these).
  int read_timeout_s = 30;
  int write_timeout_s = 30;
  /// Queries in one /v1/recall/batch, and episodes in one POST /v1/episodes.
  int max_batch = 256;
  /// Open /v1/events streams; more are 503 `too_many_streams`. Each holds its
  /// connection and its task's stack (the pages it touched), no worker.
  int max_event_streams = 256;
  /// Connections the kernel queues before they are accepted.
  int listen_backlog = 256;
};

/// Runs the server until SIGINT or SIGTERM. `on_listening` is called with the
/// bound port once the socket listens. Throws episodic::Error when the memory
/// or model cannot be opened or the address cannot be bound.
void serve(const ServeOptions& options, const std::function<void(int port)>& on_listening);

/// The embedded web page (service/web_page.cc).
const std::string& web_page_html();
/// The OpenAPI 3 description of the endpoints (service/openapi.cc).
const std::string& openapi_json();

}  // namespace episodic::service
