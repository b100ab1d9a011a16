#include "service/http_server.h"

#include <httplib.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <sys/socket.h>
#include <netinet/in.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <mutex>
#include <set>
#include <thread>

#include "memory/episode_json.h"
#include "util/error.h"

namespace episodic::service {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// ---- metrics ---------------------------------------------------------------

constexpr std::array<double, 12> kBuckets = {0.001, 0.0025, 0.005, 0.01, 0.025, 0.05,
                                             0.1,   0.25,   0.5,   1.0,  2.5,   10.0};

struct EndpointStats {
  std::map<int, int64_t> by_status;
  std::array<int64_t, kBuckets.size()> buckets{};
  int64_t count = 0;
  double sum = 0;
};

class Metrics {
 public:
  void record(const std::string& endpoint, int status, double seconds) {
    std::lock_guard<std::mutex> lk(mu_);
    EndpointStats& s = stats_[endpoint];
    ++s.by_status[status];
    ++s.count;
    s.sum += seconds;
    for (size_t i = 0; i < kBuckets.size(); ++i)
      if (seconds <= kBuckets[i]) ++s.buckets[i];
  }
  void cancelled() { ++cancelled_; }
  std::string text(const MemoryService* svc) const {
    std::string o;
    auto line = [&](const std::string& s) { o += s + "\n"; };
    line("# HELP episodic_http_requests_total Requests answered, by endpoint and status.");
    line("# TYPE episodic_http_requests_total counter");
    std::lock_guard<std::mutex> lk(mu_);
    for (const auto& [ep, s] : stats_)
      for (const auto& [st, n] : s.by_status)
        line("episodic_http_requests_total{endpoint=\"" + ep + "\",status=\"" + std::to_string(st) + "\"} " +
             std::to_string(n));
    line("# HELP episodic_http_request_duration_seconds Time from routing to the answer, by endpoint.");
    line("# TYPE episodic_http_request_duration_seconds histogram");
    for (const auto& [ep, s] : stats_) {
      for (size_t i = 0; i < kBuckets.size(); ++i) {
        char le[32];
        std::snprintf(le, sizeof le, "%g", kBuckets[i]);
        line("episodic_http_request_duration_seconds_bucket{endpoint=\"" + ep + "\",le=\"" + le + "\"} " +
             std::to_string(s.buckets[i]));
      }
      line("episodic_http_request_duration_seconds_bucket{endpoint=\"" + ep + "\",le=\"+Inf\"} " +
           std::to_string(s.count));
      char sum[64];
      std::snprintf(sum, sizeof sum, "%.6f", s.sum);
      line("episodic_http_request_duration_seconds_sum{endpoint=\"" + ep + "\"} " + sum);
      line("episodic_http_request_duration_seconds_count{endpoint=\"" + ep + "\"} " +
           std::to_string(s.count));
    }
    line("# HELP episodic_http_cancelled_total Requests stopped because their client went away.");
    line("# TYPE episodic_http_cancelled_total counter");
    line("episodic_http_cancelled_total " + std::to_string(cancelled_.load()));
    if (svc) {
      const MemoryHeader& h = svc->header();
      line("# HELP episodic_memory_episodes Episodes in the served memory.");
      line("# TYPE episodic_memory_episodes gauge");
      line("episodic_memory_episodes " + std::to_string(svc->episodes()));
      line("# HELP episodic_index_bytes Bytes of latents and indexes held in memory.");
      line("# TYPE episodic_index_bytes gauge");
      line("episodic_index_bytes " + std::to_string(svc->index_bytes()));
      line("# HELP episodic_model_info The model the memory was built with.");
      line("# TYPE episodic_model_info gauge");
      line("episodic_model_info{name=\"" + h.model_name + "\",fingerprint=\"" + h.model_fingerprint +
           "\",latent_dim=\"" + std::to_string(h.latent_dim) + "\"} 1");
    }
    return o;
  }

 private:
  mutable std::mutex mu_;
  std::map<std::string, EndpointStats> stats_;
  std::atomic<int64_t> cancelled_{0};
};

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

// ---- request parameters ----------------------------------------------------

ServiceError bad(const std::string& m) { return ServiceError(400, "bad_parameter", m); }

// The options of one request, from the query string, multipart fields and a
// JSON body's keys; names outside `allowed` are a 400.
class Params {
 public:
  Params(const httplib::Request& req, const std::set<std::string>& allowed, const json* body)
      : allowed_(allowed) {
    for (const auto& [k, v] : req.params) add(k, v);
    for (const auto& [k, f] : req.files)
      if (f.filename.empty() && k != "file") add(k, f.content);
    if (body)
      for (const auto& [k, v] : body->items()) {
        if (k == "latent" || k == "queries") continue;
        if (v.is_array()) {
          for (const auto& x : v) add(k, x.is_string() ? x.get<std::string>() : x.dump());
        } else {
          add(k, v.is_string() ? v.get<std::string>() : v.dump());
        }
      }
  }
  std::optional<std::string> one(const std::string& k) const {
    auto it = values_.find(k);
    if (it == values_.end()) return std::nullopt;
    if (it->second.size() > 1) throw bad("parameter '" + k + "' given more than once");
    return it->second[0];
  }
  std::vector<std::string> all(const std::string& k) const {
    auto it = values_.find(k);
    return it == values_.end() ? std::vector<std::string>{} : it->second;
  }
  int64_t integer(const std::string& k, int64_t def, int64_t lo, int64_t hi) const {
    auto v = one(k);
    if (!v) return def;
    size_t used = 0;
    long long x = 0;
    try {
      x = std::stoll(*v, &used);
    } catch (...) {
      used = 0;
    }
    if (used == 0 || used != v->size() || x < lo || x > hi)
      throw bad("parameter '" + k + "' = '" + v->substr(0, 64) + "': expected an integer in " +
                std::to_string(lo) + ".." + std::to_string(hi));
    return x;
  }
  std::optional<double> number(const std::string& k) const {
    auto v = one(k);
    if (!v) return std::nullopt;
    size_t used = 0;
    double x = 0;
    try {
      x = std::stod(*v, &used);
    } catch (...) {
      used = 0;
    }
    if (used == 0 || used != v->size() || !std::isfinite(x))
      throw bad("parameter '" + k + "' = '" + v->substr(0, 64) + "': expected a number");
    return x;
  }
  std::vector<double> numbers(const std::string& k, size_t n) const {
    auto v = one(k);
    if (!v) return {};
    std::string s = *v;
    if (!s.empty() && s.front() == '[' && s.back() == ']') s = s.substr(1, s.size() - 2);
    std::vector<double> out;
    size_t at = 0;
    while (at <= s.size()) {
      const size_t c = std::min(s.find(',', at), s.size());
      const std::string item = s.substr(at, c - at);
      size_t used = 0;
      double x = 0;
      try {
        x = std::stod(item, &used);
      } catch (...) {
        used = 0;
      }
      if (used == 0 || used != item.size() || !std::isfinite(x))
        throw bad("parameter '" + k + "' = '" + v->substr(0, 64) + "': expected " + std::to_string(n) +
                  " comma-separated numbers");
      out.push_back(x);
      at = c + 1;
    }
    if (out.size() != n)
      throw bad("parameter '" + k + "': expected " + std::to_string(n) + " numbers, got " +
                std::to_string(out.size()));
    return out;
  }

 private:
  void add(const std::string& k, const std::string& v) {
    if (!allowed_.count(k)) {
      std::string names;
      for (const auto& a : allowed_) names += (names.empty() ? "" : ", ") + a;
      throw bad("unknown parameter '" + k.substr(0, 64) + "'" +
                (names.empty() ? std::string(": this endpoint takes none") : "; expected one of " + names));
    }
    values_[k].push_back(v);
  }
  std::set<std::string> allowed_;
  std::map<std::string, std::vector<std::string>> values_;
};

const std::set<std::string> kRecallParams = {"top",    "metric", "pca",    "score_threshold",
                                             "offset", "label",  "source", "robot",
                                             "since",  "until",  "group_by", "index"};
const std::set<std::string> kListParams = {"offset", "limit", "label", "source", "robot", "since", "until"};

RecallParams recall_params(const Params& q) {
  RecallParams p;
  p.top = q.integer("top", 3, 1, 1000);
  p.offset = q.integer("offset", 0, 0, 1000000);
  if (auto m = q.one("metric")) {
    if (*m != "cosine" && *m != "euclidean")
      throw bad("metric '" + m->substr(0, 64) + "': expected cosine or euclidean");
    p.metric = *m;
  }
  if (auto v = q.one("pca")) p.pca = *v;
  if (auto v = q.one("index")) {
    if (*v != "exact" && *v != "ivf" && *v != "hnsw" && *v != "auto")
      throw bad("index '" + v->substr(0, 64) + "': expected exact, ivf, hnsw or auto");
    p.index = *v;
  }
  p.score_threshold = q.number("score_threshold");
  p.label = q.all("label");
  if (auto v = q.one("source")) p.source_prefix = *v;
  if (auto v = q.one("robot")) p.robot = *v;
  if (auto v = q.one("since")) p.since = *v;
  if (auto v = q.one("until")) p.until = *v;
  if (auto g = q.one("group_by")) {
    if (*g != "source" && *g != "none")
      throw bad("group_by '" + g->substr(0, 64) + "': expected source or none");
    p.group_by_source = *g == "source";
  }
  return p;
}

// An episode as memory/episode_json.h writes it, with its URL and key frames'.
json episode_json(const Episode& e, int key_frames) {
  const std::string base = "/v1/episodes/" + std::to_string(e.id);
  json k = json::array();
  for (int i = 0; i < key_frames; ++i) k.push_back(base + "/frames/" + std::to_string(i) + ".png");
  json j = episodic::episode_json(e);
  j["url"] = base;
  j["key_frames"] = k;
  return j;
}

json match_json(const RecallMatch& m) {
  json j = episode_json(m.episode, m.key_frames);
  j["rank"] = m.rank;
  j["score"] = m.score;
  return j;
}

json result_json(const RecallResult& r, const RecallParams& p) {
  json a = json::array();
  for (const auto& m : r.matches) a.push_back(match_json(m));
  return {{"matches", a}, {"searched", r.searched}, {"metric", p.metric}, {"pca", p.pca}};
}

std::string base64(const std::string& in) {
  static const char* t = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    const uint32_t v = (uint8_t(in[i]) << 16) | (uint8_t(in[i + 1]) << 8) | uint8_t(in[i + 2]);
    out += t[v >> 18], out += t[(v >> 12) & 63], out += t[(v >> 6) & 63], out += t[v & 63];
  }
  if (i + 1 == in.size()) {
    const uint32_t v = uint8_t(in[i]) << 16;
    out += t[v >> 18], out += t[(v >> 12) & 63], out += "==";
  } else if (i + 2 == in.size()) {
    const uint32_t v = (uint8_t(in[i]) << 16) | (uint8_t(in[i + 1]) << 8);
    out += t[v >> 18], out += t[(v >> 12) & 63], out += t[(v >> 6) & 63], out += '=';
  }
  return out;
}

void send_json(httplib::Response& res, int status, const json& j) {
  res.status = status;
  res.set_content(j.dump(-1, ' ', false, json::error_handler_t::replace) + "\n", "application/json");
}

void send_error(httplib::Response& res, int status, const std::string& code, const std::string& msg) {
  send_json(res, status, {{"error", {{"status", status}, {"code", code}, {"message", msg}}}});
}

bool is_json(const httplib::Request& req) {
  return req.get_header_value("Content-Type").rfind("application/json", 0) == 0;
}

json parse_body(const httplib::Request& req) {
  json j = json::parse(req.body, nullptr, false);
  if (j.is_discarded()) throw ServiceError(400, "malformed_json", "the request body is not valid JSON");
  if (!j.is_object()) throw ServiceError(400, "malformed_json", "the request body must be a JSON object");
  return j;
}

std::vector<float> latent_from(const json& v) {
  if (!v.is_array()) throw ServiceError(400, "bad_latent", "'latent' must be an array of numbers");
  std::vector<float> out;
  out.reserve(v.size());
  for (const auto& x : v) {
    if (!x.is_number()) throw ServiceError(400, "bad_latent", "'latent' must be an array of numbers");
    out.push_back(x.get<float>());
  }
  return out;
}

enum class Access { kOpen, kRead, kWrite };

struct Route {
  std::string name;
  Access access;
};

}  // namespace

void serve(const ServeOptions& o, const std::function<void(int port)>& on_listening) {
  if (!o.read_key.empty() && o.api_key.empty())
    throw Error("--read-key needs --api-key (the key for writes)");
  if (o.threads < 1) throw Error("--threads must be >= 1");
  if (o.max_upload_mb < 1) throw Error("--max-upload-mb must be >= 1");

  // SIGINT / SIGTERM are taken by one thread that stops the server.
  sigset_t sigs;
  sigemptyset(&sigs);
  sigaddset(&sigs, SIGINT);
  sigaddset(&sigs, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &sigs, nullptr);
  signal(SIGPIPE, SIG_IGN);

  httplib::Server svr;
  Metrics metrics;
  std::shared_ptr<MemoryService> service;  // set once loaded
  std::mutex service_mu;
  std::string load_error;
  std::atomic<int> event_streams{0};
  auto svc = [&]() -> std::shared_ptr<MemoryService> {
    std::lock_guard<std::mutex> lk(service_mu);
    if (!service) throw ServiceError(503, "not_ready", "the memory and model are still loading");
    return service;
  };

  // Limits, all explicit.
  const int threads = o.threads;
  svr.new_task_queue = [threads] { return new httplib::ThreadPool(static_cast<size_t>(threads)); };
  svr.set_keep_alive_max_count(static_cast<size_t>(o.keep_alive_max));
  svr.set_keep_alive_timeout(o.keep_alive_timeout_s);
  svr.set_read_timeout(o.read_timeout_s, 0);
  svr.set_write_timeout(o.write_timeout_s, 0);
  svr.set_idle_interval(0, 100000);
  svr.set_payload_max_length(static_cast<size_t>(o.max_upload_mb) << 20);
  svr.set_tcp_nodelay(true);

  const fs::path temp = fs::temp_directory_path() / ("episodic-serve-" + std::to_string(::getpid()));
  std::atomic<uint64_t> request_no{0};

  auto authorize = [&](const httplib::Request& req, Access a) {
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
  };

  using Handler =
      std::function<void(const httplib::Request&, httplib::Response&, const Cancelled&, const fs::path& tmp)>;
  auto wrap = [&](Route r, Handler h) {
    return [&, r, h](const httplib::Request& req, httplib::Response& res) {
      const auto t0 = std::chrono::steady_clock::now();
      try {
        authorize(req, r.access);
        // The request's folder for uploads: made by the first upload, removed here.
        const fs::path tmp = temp / ("req-" + std::to_string(++request_no));
        struct Cleanup {
          const fs::path& p;
          ~Cleanup() {
            std::error_code ec;
            fs::remove_all(p, ec);
          }
        } cleanup{tmp};
        h(req, res, client_gone(req, metrics), tmp);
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
      metrics.record(r.name, res.status,
                     std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    };
  };

  // The one upload of a request: the multipart part "file", or the raw body.
  auto one_upload = [&](const httplib::Request& req, const fs::path& tmp) -> Upload {
    fs::create_directories(tmp);
    if (req.is_multipart_form_data()) {
      const size_t n = req.files.count("file");
      if (n != 1) throw bad("expected one multipart part 'file', got " + std::to_string(n));
      const auto& f = req.files.find("file")->second;
      return Upload::from_bytes(f.content, f.filename, tmp);
    }
    if (req.body.empty()) throw bad("no upload: send a file (multipart part 'file' or the raw body)");
    return Upload::from_bytes(req.body, "", tmp);
  };

  // ---- routes ----
  svr.Get("/", wrap({"page", Access::kOpen}, [&](auto&, auto& res, auto&, auto&) {
            res.set_content(web_page_html(), "text/html; charset=utf-8");
          }));
  svr.Get("/health", wrap({"health", Access::kOpen}, [&](auto&, auto& res, auto&, auto&) {
            send_json(res, 200, {{"status", "ok"}});
          }));
  svr.Get("/ready", wrap({"ready", Access::kOpen}, [&](auto&, auto& res, auto&, auto&) {
            std::lock_guard<std::mutex> lk(service_mu);
            if (!service) {
              send_json(res, 503, {{"ready", false}, {"error", load_error}});
              return;
            }
            send_json(res, 200, {{"ready", true}, {"episodes", service->episodes()}});
          }));
  svr.Get("/metrics", wrap({"metrics", Access::kRead}, [&](auto&, auto& res, auto&, auto&) {
            std::shared_ptr<MemoryService> s;
            {
              std::lock_guard<std::mutex> lk(service_mu);
              s = service;
            }
            res.set_content(metrics.text(s.get()), "text/plain; version=0.0.4");
          }));
  svr.Get("/v1/openapi.json", wrap({"openapi", Access::kOpen}, [&](auto&, auto& res, auto&, auto&) {
            res.set_content(openapi_json(), "application/json");
          }));
  svr.Get("/v1/memory", wrap({"memory", Access::kRead}, [&](auto& req, auto& res, auto&, auto&) {
            Params q(req, {}, nullptr);
            auto s = svc();
            const MemoryHeader& h = s->header();
            send_json(res, 200,
                      {{"episodes", s->episodes()},
                       {"latent_dim", h.latent_dim},
                       {"model",
                        {{"name", h.model_name},
                         {"fingerprint", h.model_fingerprint},
                         {"checkpoint", s->model_checkpoint()}}},
                       {"frames_in", h.frames_in},
                       {"frames_out", h.frames_out},
                       {"image_size", h.image_size},
                       {"index_bytes", s->index_bytes()},
                       {"max_upload_mb", o.max_upload_mb},
                       {"max_batch", o.max_batch}});
          }));

  svr.Post("/v1/recall", wrap({"recall", Access::kRead}, [&](auto& req, auto& res, auto& gone, auto& tmp) {
             auto s = svc();
             if (is_json(req)) {
               const json body = parse_body(req);
               const RecallParams p = recall_params(Params(req, kRecallParams, &body));
               if (!body.contains("latent")) throw bad("a JSON recall needs 'latent' (or upload a file)");
               send_json(res, 200, result_json(s->recall_latent(latent_from(body["latent"]), p, gone), p));
               return;
             }
             const RecallParams p = recall_params(Params(req, kRecallParams, nullptr));
             const Upload u = one_upload(req, tmp);
             json j = result_json(s->recall_upload(u, p, gone), p);
             j["query"] = {{"kind", u.kind_name()}, {"bytes", u.bytes}};
             send_json(res, 200, j);
           }));

  svr.Post("/v1/recall/batch",
           wrap({"recall_batch", Access::kRead}, [&](auto& req, auto& res, auto& gone, auto& tmp) {
             auto s = svc();
             std::vector<std::vector<float>> latents;
             RecallParams p;
             if (is_json(req)) {
               const json body = parse_body(req);
               p = recall_params(Params(req, kRecallParams, &body));
               if (!body.contains("queries") || !body["queries"].is_array())
                 throw bad("a JSON batch needs 'queries': [{\"latent\": [...]}, ...]");
               for (const auto& q : body["queries"]) {
                 if (!q.is_object() || !q.contains("latent") || q.size() != 1)
                   throw bad("each query is {\"latent\": [...]}");
                 latents.push_back(latent_from(q["latent"]));
               }
             } else {
               p = recall_params(Params(req, kRecallParams, nullptr));
               if (!req.is_multipart_form_data()) throw bad("send JSON latents or multipart 'file' parts");
               auto [a, b] = req.files.equal_range("file");
               int i = 0;
               for (auto it = a; it != b; ++it) {
                 const fs::path d = tmp / std::to_string(i++);
                 fs::create_directories(d);
                 latents.push_back(
                     s->encode_upload(Upload::from_bytes(it->second.content, it->second.filename, d), gone));
               }
             }
             if (latents.empty()) throw bad("the batch holds no query");
             if (static_cast<int>(latents.size()) > o.max_batch)
               throw ServiceError(413, "too_large",
                                  "the batch holds " + std::to_string(latents.size()) + " queries; at most " +
                                      std::to_string(o.max_batch));
             json out = json::array();
             for (const auto& r : s->recall_batch(latents, p, gone)) out.push_back(result_json(r, p));
             send_json(res, 200, {{"results", out}});
           }));

  svr.Get("/v1/episodes", wrap({"episodes_list", Access::kRead}, [&](auto& req, auto& res, auto&, auto&) {
            Params q(req, kListParams, nullptr);
            ListParams p;
            p.offset = q.integer("offset", 0, 0, int64_t{1} << 40);
            p.limit = q.integer("limit", 50, 1, 1000);
            p.label = q.all("label");
            if (auto v = q.one("source")) p.source_prefix = *v;
            if (auto v = q.one("robot")) p.robot = *v;
            if (auto v = q.one("since")) p.since = *v;
            if (auto v = q.one("until")) p.until = *v;
            const EpisodePage page = svc()->list(p);
            json a = json::array();
            for (const auto& m : page.episodes) a.push_back(episode_json(m.episode, m.key_frames));
            send_json(res, 200,
                      {{"total", page.total}, {"offset", p.offset}, {"limit", p.limit}, {"episodes", a}});
          }));

  auto id_of = [](const httplib::Request& req) -> int64_t {
    try {
      return std::stoll(req.matches[1].str());
    } catch (...) {
      throw ServiceError(404, "unknown_episode", "no such episode");
    }
  };
  auto unknown = [](int64_t id) {
    return ServiceError(404, "unknown_episode", "no episode " + std::to_string(id) + " in this memory");
  };

  svr.Get(R"(/v1/episodes/(\d+))", wrap({"episode", Access::kRead}, [&](auto& req, auto& res, auto&, auto&) {
            Params q(req, {"latent"}, nullptr);
            const bool with_latent = q.one("latent").value_or("false") == "true";
            const int64_t id = id_of(req);
            auto s = svc();
            auto e = s->get(id, with_latent, true);
            if (!e) throw unknown(id);
            json j = episode_json(*e, static_cast<int>(e->key_frames.size()));
            j["model_fingerprint"] = e->model_fingerprint;
            j["metadata"] = nullptr;
            const json m = s->metadata(id);
            if (m.is_object() && m.contains("metadata")) j["metadata"] = m["metadata"];
            if (with_latent) j["latent"] = e->latent;
            send_json(res, 200, j);
          }));

  svr.Get(R"(/v1/episodes/(\d+)/frames/(\d+)\.png)",
          wrap({"episode_frame", Access::kRead}, [&](auto& req, auto& res, auto&, auto&) {
            Params q(req, {}, nullptr);
            const int64_t id = id_of(req);
            int k = -1;
            try {
              k = std::stoi(req.matches[2].str());
            } catch (...) {
            }
            auto png = svc()->key_frame_png(id, k);
            if (!png)
              throw ServiceError(
                  404, "unknown_frame",
                  "episode " + std::to_string(id) + " has no key frame " + req.matches[2].str());
            res.set_header("Cache-Control", "max-age=3600");
            res.set_content(*png, "image/png");
          }));

  svr.Delete(R"(/v1/episodes/(\d+))",
             wrap({"episode_delete", Access::kWrite}, [&](auto& req, auto& res, auto&, auto&) {
               Params q(req, {}, nullptr);
               const int64_t id = id_of(req);
               if (!svc()->remove(id)) throw unknown(id);
               send_json(res, 200, {{"removed", id}});
             }));

  svr.Post("/v1/episodes",
           wrap({"memorize", Access::kWrite}, [&](auto& req, auto& res, auto& gone, auto& tmp) {
             auto s = svc();
             Params q(req, {"label", "source", "clip_id", "start_s", "end_s", "metadata"}, nullptr);
             std::vector<std::pair<std::string, std::string>> files;  // filename, bytes
             if (req.is_multipart_form_data()) {
               auto [a, b] = req.files.equal_range("file");
               for (auto it = a; it != b; ++it) files.push_back({it->second.filename, it->second.content});
             } else if (!req.body.empty()) {
               files.push_back({"", req.body});
             }
             if (files.empty()) throw bad("no clip: send multipart 'file' parts (or the raw body)");
             if (static_cast<int>(files.size()) > o.max_batch)
               throw ServiceError(413, "too_large",
                                  "at most " + std::to_string(o.max_batch) + " clips per request");
             const auto sources = q.all("source");
             if (!sources.empty() && sources.size() != files.size())
               throw bad("give one 'source' per file (" + std::to_string(files.size()) + "), or none");
             json meta = nullptr;
             if (auto m = q.one("metadata")) {
               meta = json::parse(*m, nullptr, false);
               if (meta.is_discarded() || !meta.is_object())
                 throw ServiceError(400, "malformed_json", "'metadata' must be a JSON object");
             }
             const auto start = q.number("start_s"), end = q.number("end_s");
             if (start && end && *end <= *start) throw bad("end_s must be after start_s");
             std::vector<NewUpload> ups;
             for (size_t i = 0; i < files.size(); ++i) {
               const fs::path d = tmp / std::to_string(i);
               fs::create_directories(d);
               NewUpload u;
               u.upload = Upload::from_bytes(files[i].second, files[i].first, d);
               u.label = q.one("label").value_or("");
               if (!sources.empty()) u.source = sources[i];
               u.clip_id = q.one("clip_id").value_or("");
               u.start_s = start;
               u.end_s = end;
               u.metadata = meta;
               ups.push_back(std::move(u));
             }
             const auto items = s->memorize(ups, gone);
             json a = json::array();
             bool any = false;
             for (const auto& it : items) {
               a.push_back({{"id", it.id},
                            {"stored", it.stored},
                            {"source", it.source},
                            {"url", "/v1/episodes/" + std::to_string(it.id)}});
               any = any || it.stored;
             }
             send_json(res, any ? 201 : 200, {{"episodes", a}, {"memory_episodes", s->episodes()}});
           }));

  auto send_frames = [](httplib::Response& res, const EncodedFrames& f) {
    res.set_content(f.bytes, f.content_type.c_str());
  };
  svr.Post(R"(/v1/episodes/(\d+)/reconstruct)",
           wrap({"reconstruct", Access::kRead}, [&](auto& req, auto& res, auto& gone, auto&) {
             Params q(req, {"format"}, nullptr);
             send_frames(res, svc()->reconstruct(id_of(req), q.one("format").value_or("png"), gone));
           }));
  svr.Post("/v1/predict", wrap({"predict", Access::kRead}, [&](auto& req, auto& res, auto& gone, auto& tmp) {
             Params q(req, {"format", "id"}, nullptr);
             const std::string format = q.one("format").value_or("png");
             if (q.one("id")) {
               send_frames(res, svc()->predict(q.integer("id", 0, 0, INT64_MAX), nullptr, format, gone));
               return;
             }
             const Upload u = one_upload(req, tmp);
             send_frames(res, svc()->predict(std::nullopt, &u, format, gone));
           }));
  svr.Post("/v1/act", wrap({"act", Access::kRead}, [&](auto& req, auto& res, auto& gone, auto& tmp) {
             Params q(req, {"object", "object_box", "pca"}, nullptr);
             ActParams p;
             if (auto v = q.numbers("object", 2); !v.empty()) p.object = std::array<double, 2>{v[0], v[1]};
             if (auto v = q.numbers("object_box", 4); !v.empty())
               p.object_box = std::array<double, 4>{v[0], v[1], v[2], v[3]};
             if (p.object && p.object_box) throw bad("give object or object_box, not both");
             p.pca = q.one("pca").value_or("none");
             const Upload u = one_upload(req, tmp);
             json j = svc()->act(u, p, gone);
             j["picture"] = "data:image/png;base64," + base64(j["picture_png"].get<std::string>());
             j.erase("picture_png");
             send_json(res, 200, j);
           }));

  svr.Get(
      "/v1/events", wrap({"events", Access::kRead}, [&](auto& req, auto& res, auto&, auto&) {
        Params q(req, {"after"}, nullptr);
        auto s = svc();
        if (event_streams.fetch_add(1) >= o.max_event_streams) {
          --event_streams;
          throw ServiceError(503, "too_many_streams",
                             "at most " + std::to_string(o.max_event_streams) + " event streams at once");
        }
        int64_t after = q.integer("after", -1, -1, INT64_MAX);
        if (after < 0) s->wait_events(INT64_MAX, 0, &after);  // only what happens from now on
        res.set_header("Cache-Control", "no-cache");
        res.set_chunked_content_provider(
            "text/event-stream",
            [s, after](size_t, httplib::DataSink& sink) mutable {
              int64_t last = after;
              const std::string hello = ": episodic events\n\n";
              if (!sink.write(hello.data(), hello.size())) return false;
              while (sink.is_writable()) {
                auto ev = s->wait_events(last, 1000, &last);
                std::string out;
                for (const auto& e : ev) {
                  const json d = {{"seq", e.seq}, {"type", e.type}, {"ids", e.ids}, {"episodes", e.episodes}};
                  out += "id: " + std::to_string(e.seq) + "\nevent: " + e.type + "\ndata: " + d.dump() +
                         "\n\n";
                }
                if (out.empty()) out = ": keep-alive\n\n";
                if (!sink.write(out.data(), out.size())) return false;
              }
              return false;
            },
            [&event_streams](bool) { --event_streams; });
      }));

  svr.set_error_handler(
      httplib::Server::HandlerWithResponse([](const httplib::Request& req, httplib::Response& res) {
        if (!res.body.empty()) return httplib::Server::HandlerResponse::Unhandled;
        std::string code = "error", msg = "error";
        if (res.status == 404) code = "not_found", msg = "no endpoint " + req.method + " " + req.path;
        if (res.status == 413)
          code = "too_large", msg = "the request body is over the upload limit (--max-upload-mb)";
        if (res.status == 400) code = "bad_request", msg = "malformed HTTP request";
        if (res.status == 405)
          code = "method_not_allowed", msg = "method " + req.method + " not allowed here";
        send_error(res, res.status, code, msg);
        return httplib::Server::HandlerResponse::Handled;
      }));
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
      auto s = std::shared_ptr<MemoryService>(MemoryService::open(so));
      std::lock_guard<std::mutex> lk(service_mu);
      service = std::move(s);
    } catch (const std::exception& e) {
      {
        std::lock_guard<std::mutex> lk(service_mu);
        load_error = e.what();
      }
      failed = true;
      while (!svr.is_running()) std::this_thread::sleep_for(std::chrono::milliseconds(10));
      svr.stop();
    }
  });
  std::thread signals([&] {
    int sig = 0;
    sigwait(&sigs, &sig);
    svr.stop();
  });
  signals.detach();
  on_listening(port);
  svr.listen_after_bind();
  loader.join();
  std::error_code ec;
  fs::remove_all(temp, ec);
  if (failed) throw Error(load_error);
}

}  // namespace episodic::service
