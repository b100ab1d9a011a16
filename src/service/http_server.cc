#include "service/http_server.h"

#include <httplib.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <netinet/in.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <map>
#include <mutex>
#include <set>
#include <string_view>
#include <thread>

#include "service/fiber_task_queue.h"
#include "service/routes.h"
#include "util/error.h"
#include "util/stop_signal.h"

namespace episodic::service {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// ---- client-gone detection -------------------------------------------------

int port_of(const sockaddr_storage& s) {
  if (s.ss_family == AF_INET) return ntohs(reinterpret_cast<const sockaddr_in&>(s).sin_port);
  if (s.ss_family == AF_INET6) return ntohs(reinterpret_cast<const sockaddr_in6&>(s).sin6_port);
  return -1;
}

// The first of this process's open sockets whose local port is `local_port`
// and for which match(fd, has_peer, peer_port) holds; -1 when none.
template <class Match>
int find_socket_fd(int local_port, Match match) {
  std::error_code ec;
  for (const auto& f : fs::directory_iterator("/proc/self/fd", ec)) {
    int fd = -1;
    try {
      fd = std::stoi(f.path().filename().string());
    } catch (...) {
      continue;
    }
    sockaddr_storage a{}, b{};
    socklen_t la = sizeof a, lb = sizeof b;
    if (getsockname(fd, reinterpret_cast<sockaddr*>(&a), &la) != 0 || port_of(a) != local_port) continue;
    const bool has_peer = getpeername(fd, reinterpret_cast<sockaddr*>(&b), &lb) == 0;
    if (match(fd, has_peer, has_peer ? port_of(b) : -1)) return fd;
  }
  return -1;
}

// cpp-httplib 0.11 does not hand a handler its socket; the connection is the
// one whose local and peer ports are the request's (a TCP 4-tuple is unique).
int find_socket(const httplib::Request& req) {
  return find_socket_fd(req.local_port, [&](int, bool has_peer, int peer_port) {
    return has_peer && peer_port == req.remote_port;
  });
}

// The listening socket bound to `port` (a socket without a peer).
int find_listening_socket(int port) {
  return find_socket_fd(port, [](int fd, bool has_peer, int) {
    int listening = 0;
    socklen_t ll = sizeof listening;
    return !has_peer && getsockopt(fd, SOL_SOCKET, SO_ACCEPTCONN, &listening, &ll) == 0 && listening;
  });
}

// True once the peer has closed (or reset) the connection.
Cancelled client_gone(const httplib::Request& req, Metrics& metrics) {
  auto fd = std::make_shared<int>(-2);
  auto gone = std::make_shared<bool>(false);
  const httplib::Request* r = &req;
  return [fd, gone, r, &metrics]() {
    if (*gone) return true;
    if (*fd == -2) *fd = find_socket(*r);
    if (*fd < 0) return false;
    pollfd p{*fd, POLLRDHUP, 0};
    if (::poll(&p, 1, 0) > 0 && (p.revents & (POLLRDHUP | POLLHUP | POLLERR))) {
      *gone = true;
      metrics.cancelled();
    }
    return *gone;
  };
}

// A key that lets the request through, or the ServiceError that says why not.
void authorize(const ServeOptions& o, const httplib::Request& req, Access a) {
  if (a == Access::kOpen || o.api_key.empty()) return;
  std::string key = req.get_header_value("X-Api-Key");
  const std::string auth = req.get_header_value("Authorization");
  if (key.empty() && auth.rfind("Bearer ", 0) == 0) key = auth.substr(7);
  if (key.empty())
    throw ServiceError(401, "unauthorized",
                       "this endpoint needs a key (Authorization: Bearer KEY or X-Api-Key: KEY)");
  if (key == o.api_key) return;
  if (!o.read_key.empty() && key == o.read_key) {
    if (a == Access::kRead) return;
    throw ServiceError(403, "forbidden", "the read key cannot change the memory");
  }
  throw ServiceError(401, "unauthorized", "wrong key");
}

// The route's handler behind its key check, with the request's upload folder,
// its errors answered as JSON and its time recorded.
httplib::Server::Handler wrap(ServeContext& ctx, const Route& r, const fs::path& temp,
                              std::atomic<uint64_t>& request_no) {
  return [&ctx, &r, &temp, &request_no](const httplib::Request& req, httplib::Response& res) {
    const auto t0 = std::chrono::steady_clock::now();
    try {
      authorize(ctx.options, req, r.access);
      // The request's folder for uploads: made by the first upload, removed here.
      const fs::path tmp = temp / ("req-" + std::to_string(++request_no));
      struct Cleanup {
        const fs::path& p;
        ~Cleanup() {
          std::error_code ec;
          fs::remove_all(p, ec);
        }
      } cleanup{tmp};
      const Cancelled gone = client_gone(req, ctx.metrics);
      r.handler(ctx, RouteCall{req, res, gone, tmp});
    } catch (const ServiceError& e) {
      send_error(res, e.status, e.code, e.what());
    } catch (const nlohmann::json::exception& e) {
      send_error(res, 400, "malformed_json", std::string("bad JSON value: ") + e.what());
    } catch (const MemoryUnavailable& e) {
      res.set_header("Retry-After", "1");
      send_error(res, 503, "memory_unavailable", e.what());
    } catch (const Error& e) {
      send_error(res, 422, "unprocessable", e.what());
    } catch (const std::exception& e) {
      send_error(res, 500, "internal", e.what());
    }
    ctx.metrics.record(r.name, res.status,
                       std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  };
}

// Answers of the HTTP library itself (no route, too large, malformed) as JSON errors.
httplib::Server::HandlerResponse library_error(const httplib::Request& req, httplib::Response& res) {
  if (!res.body.empty()) return httplib::Server::HandlerResponse::Unhandled;
  std::string code = "error", msg = "error";
  if (res.status == 404) code = "not_found", msg = "no endpoint " + req.method + " " + req.path;
  if (res.status == 413)
    code = "too_large", msg = "the request body is over the upload limit (--max-upload-mb)";
  if (res.status == 400) code = "bad_request", msg = "malformed HTTP request";
  if (res.status == 405) code = "method_not_allowed", msg = "method " + req.method + " not allowed here";
  send_error(res, res.status, code, msg);
  return httplib::Server::HandlerResponse::Handled;
}

// Request files of a server that did not stop (killed, crashed) stay in
// its folder: each start removes the folders of servers that are gone,
// "episodic-serve-<pid>" in `root`, owned by this user, whose pid names no
// running process. A pid in use (another server, or a new process that got
// the number) keeps its folder.
void remove_stale_temp_dirs(const fs::path& root) {
  constexpr std::string_view kPrefix = "episodic-serve-";
  std::error_code ec;
  for (fs::directory_iterator it(root, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (name.size() <= kPrefix.size() || name.compare(0, kPrefix.size(), kPrefix) != 0) continue;
    const std::string digits = name.substr(kPrefix.size());
    if (digits.size() > 9 || digits.find_first_not_of("0123456789") != std::string::npos) continue;
    const pid_t pid = static_cast<pid_t>(std::stol(digits));
    struct stat st {};
    if (pid <= 0 || ::lstat(it->path().c_str(), &st) != 0 || !S_ISDIR(st.st_mode) || st.st_uid != ::geteuid())
      continue;
    if (::kill(pid, 0) == 0 || errno != ESRCH) continue;  // running (or not ours to ask about)
    std::error_code rm;
    fs::remove_all(it->path(), rm);
  }
}

}  // namespace

void serve(const ServeOptions& o, const std::function<void(int port)>& on_listening) {
  if (!o.read_key.empty() && o.api_key.empty())
    throw Error("--read-key needs --api-key (the key for writes)");
  if (o.threads < 1) throw Error("--threads must be >= 1");
  if (o.max_upload_mb < 1) throw Error("--max-upload-mb must be >= 1");

  // SIGINT / SIGTERM (or a failed load) stop the server, from one thread.
  StopSignal stop("\nstopping the server; signal again to quit now\n");
  signal(SIGPIPE, SIG_IGN);

  httplib::Server svr;
  ServeContext ctx(o);

  // Limits, all explicit.
  const auto threads = static_cast<size_t>(o.threads);
  if (o.fibers)
    svr.new_task_queue = [threads] {
      FiberTaskQueueOptions fo;
      fo.threads = threads;
      return new FiberTaskQueue(fo);
    };
  else svr.new_task_queue = [threads] { return new httplib::ThreadPool(threads); };
  svr.set_keep_alive_max_count(static_cast<size_t>(o.keep_alive_max));
  svr.set_keep_alive_timeout(o.keep_alive_timeout_s);
  svr.set_read_timeout(o.read_timeout_s, 0);
  svr.set_write_timeout(o.write_timeout_s, 0);
  svr.set_idle_interval(0, 100000);
  svr.set_payload_max_length(static_cast<size_t>(o.max_upload_mb) << 20);
  svr.set_tcp_nodelay(true);

  remove_stale_temp_dirs(fs::temp_directory_path());
  const fs::path temp = fs::temp_directory_path() / ("episodic-serve-" + std::to_string(::getpid()));
  std::atomic<uint64_t> request_no{0};
  for (const Route& r : routes()) {
    auto h = wrap(ctx, r, temp, request_no);
    if (r.method == "GET") svr.Get(r.pattern, h);
    else if (r.method == "POST") svr.Post(r.pattern, h);
    else if (r.method == "DELETE") svr.Delete(r.pattern, h);
    else throw Error("route " + r.name + ": unknown method " + r.method);
  }
  svr.set_error_handler(httplib::Server::HandlerWithResponse(library_error));
  svr.set_exception_handler([](const httplib::Request&, httplib::Response& res, std::exception_ptr ep) {
    std::string m = "internal error";
    try {
      if (ep) std::rethrow_exception(ep);
    } catch (const std::exception& e) {
      m = e.what();
    } catch (...) {
    }
    send_error(res, 500, "internal", m);
  });

  const int port = o.port == 0 ? svr.bind_to_any_port(o.host)
                               : (svr.bind_to_port(o.host, o.port) ? o.port : -1);
  if (port < 0)
    throw Error("cannot listen on " + o.host + ":" + std::to_string(o.port) +
                " (in use, or no such address)");
  // cpp-httplib 0.11 listens with a backlog of 5 and has no setting for it;
  // listen() again on the bound socket sets ours (Linux updates the backlog).
  if (const int lfd = find_listening_socket(port); lfd < 0 || ::listen(lfd, o.listen_backlog) != 0)
    throw Error("cannot set the listen backlog of port " + std::to_string(port));

  std::atomic<bool> failed{false};
  std::thread loader([&] {
    try {
      ServiceOptions so = o.service;
      so.temp_dir = temp / "service";
      ctx.set_loaded(std::shared_ptr<MemoryService>(MemoryService::open(so)));
    } catch (const std::exception& e) {
      ctx.set_load_error(e.what());
      failed = true;
      stop.request();
    }
  });
  // The event log's seq, followed by one thread for every stream (they wait
  // on ctx.event_seq, parked off the workers).
  std::atomic<bool> listen_returned{false};
  std::thread news([&] {
    int64_t last = 0;
    while (!listen_returned) {
      if (auto s = ctx.loaded()) {
        s->wait_events(last, 200, &last);
        ctx.event_seq.publish(last);
      } else {
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
    }
  });
  std::thread stopper([&] {
    stop.wait();
    while (!svr.is_running() && !listen_returned) std::this_thread::sleep_for(std::chrono::milliseconds(10));
    svr.stop();
    ctx.event_seq.close();  // every stream ends
  });
  on_listening(port);
  svr.listen_after_bind();
  listen_returned = true;
  stop.request();
  stopper.join();
  news.join();
  loader.join();
  std::error_code ec;
  fs::remove_all(temp, ec);
  if (failed) throw Error(ctx.load_error());
}

}  // namespace episodic::service
