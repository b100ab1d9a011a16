// serve_bench: `episodic serve` under load on loopback beside its peer, the
// CLI's `recall` started once per query on the same memory. Recall by latent,
// by still image and by clip at 1, 8 and 32 concurrent clients (each a
// bounded loop), then the server's RSS with a memory of --rss-episodes
// episodes (random latents of the model's size, one key frame each), and on
// that memory `index=hnsw` beside `index=exact`: the first hnsw request (the
// graph built), then --hnsw-queries recalls by latent (a stored latent plus
// noise) with both, their latency and how many of exact's matches hnsw finds.
// Last, --streams /v1/events streams open while --stream-writers clients
// memorise and one asks /health: the server on a small pool (fibers,
// --stream-threads) beside thread-per-connection with a thread for each
// stream plus as many for requests.
//
//   build/bench/serve_bench [--preset small-32] [--clips 48] [--seconds 4] [--rss-episodes 100000]
//                           [--hnsw-queries 200] [--skip-load] [--streams 64] [--stream-writers 4]
//                           [--stream-each 6] [--stream-threads 8]
//   build/bench/serve_bench --skip-load --rss-episodes 0      # the streams rows only
//
// Prints one table: requests/s, p50 and p99 latency per query kind and
// concurrency, and the CLI rows; then the hnsw lines; then the streams table:
// events delivered of expected, delivery latency, /health latency meanwhile.
#include <httplib.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <mutex>
#include <random>
#include <regex>
#include <sstream>
#include <thread>

#include "data/synth.h"
#include "memory/key_frames.h"
#include "memory/memorize.h"
#include "memory/memory_store.h"
#include "model/checkpoint.h"
#include "testing/episodic_cli.h"
#include "testing/process.h"
#include "testing/temp_dir.h"
#include "util/file_util.h"
#include "util/progress.h"
#include "util/memory_tuning.h"

namespace {
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using namespace episodic;

pid_t spawn(const std::vector<std::string>& args, const fs::path& log) {
  const pid_t pid = testing::spawn_episodic(args, log);
  if (pid < 0) throw std::runtime_error("cannot start " + testing::episodic_binary().string());
  return pid;
}

struct Served {
  pid_t pid = -1;
  int port = 0;
  double ready_s = 0;
  /// `serve_args` replace the defaults `--threads 40`.
  Served(const fs::path& db, const fs::path& log, std::vector<std::string> serve_args = {"--threads", "40"}) {
    const auto t0 = Clock::now();
    std::vector<std::string> args = {"--threads", "1", "serve",      "--memory", db.string(),
                                     "--port",    "0", "--encoders", "2",        "--keep-alive",
                                     "100000"};
    args.insert(args.end(), serve_args.begin(), serve_args.end());
    pid = spawn(args, log);
    const std::regex re("listening on http://127\\.0\\.0\\.1:(\\d+)/");
    for (int i = 0; i < 6000 && port == 0; ++i) {
      std::smatch m;
      std::string t = fs::exists(log) ? read_file(log) : "";
      if (std::regex_search(t, m, re)) port = std::stoi(m[1]);
      else std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    if (!port) throw std::runtime_error("server did not start: " + read_file(log));
    httplib::Client c("127.0.0.1", port);
    for (int i = 0; i < 30000; ++i) {
      auto r = c.Get("/ready");
      if (r && r->status == 200) {
        ready_s = std::chrono::duration<double>(Clock::now() - t0).count();
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    throw std::runtime_error("server never ready: " + read_file(log));
  }
  long rss_kib() const {
    std::ifstream f("/proc/" + std::to_string(pid) + "/status");
    std::string line;
    while (std::getline(f, line))
      if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
    return -1;
  }
  ~Served() {
    if (pid > 0) kill(pid, SIGTERM), waitpid(pid, nullptr, 0);
  }
};

struct Row {
  std::string what;
  int clients = 0;
  int64_t requests = 0, errors = 0;
  double seconds = 0, p50_ms = 0, p99_ms = 0;
};

double pct(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size() - 1) + 0.5))];
}

// `clients` threads, each with its own keep-alive connection, send requests
// until `seconds` have passed (at most `max_requests` each).
Row load(const std::string& what, int port, int clients, double seconds, int max_requests,
         const std::function<httplib::Result(httplib::Client&)>& send) {
  std::vector<std::vector<double>> lat(static_cast<size_t>(clients));
  std::atomic<int64_t> errors{0};
  std::atomic<int> ready{0};
  std::atomic<bool> go{false};
  std::mutex err_mu;
  std::string first_error;
  auto t0 = Clock::now();
  auto stop = t0;  // set once every client is connected
  std::vector<std::thread> th;
  for (int c = 0; c < clients; ++c)
    th.emplace_back([&, c] {
      httplib::Client cl("127.0.0.1", port);
      cl.set_keep_alive(true);
      cl.set_tcp_nodelay(true);
      cl.set_read_timeout(120);
      send(cl);  // connect first: the timed loop measures requests, not connection set-up
      ready.fetch_add(1);
      while (!go.load()) std::this_thread::yield();
      for (int i = 0; i < max_requests && Clock::now() < stop; ++i) {
        const auto a = Clock::now();
        auto r = send(cl);
        const double ms = std::chrono::duration<double, std::milli>(Clock::now() - a).count();
        if (!r || r->status != 200) {
          if (errors.fetch_add(1) == 0) {
            std::lock_guard<std::mutex> lk(err_mu);
            first_error = r ? std::to_string(r->status) + " " + r->body : httplib::to_string(r.error());
          }
        } else lat[static_cast<size_t>(c)].push_back(ms);
      }
    });
  while (ready.load() < clients) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  t0 = Clock::now();
  stop = t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
  go = true;
  for (auto& t : th) t.join();
  if (!first_error.empty())
    std::fprintf(stderr, "%s x%d: first error: %s\n", what.c_str(), clients, first_error.c_str());
  Row row;
  row.what = what;
  row.clients = clients;
  row.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  std::vector<double> all;
  for (auto& v : lat) all.insert(all.end(), v.begin(), v.end());
  row.requests = static_cast<int64_t>(all.size());
  row.errors = errors;
  row.p50_ms = pct(all, 0.5);
  row.p99_ms = pct(all, 0.99);
  return row;
}

Row cli_rows(const std::string& what, const fs::path& db, const fs::path& query, int runs) {
  std::vector<double> lat;
  const auto t0 = Clock::now();
  int64_t errors = 0;
  for (int i = 0; i < runs; ++i) {
    const auto a = Clock::now();
    const pid_t p = spawn({"recall", "--memory", db.string(), query.string(), "--top", "3", "--json"},
                          db.parent_path() / "cli.log");
    if (testing::wait_exit(p) != 0) ++errors;
    else lat.push_back(std::chrono::duration<double, std::milli>(Clock::now() - a).count());
  }
  Row r;
  r.what = what;
  r.clients = 1;
  r.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  r.requests = static_cast<int64_t>(lat.size());
  r.errors = errors;
  r.p50_ms = pct(lat, 0.5);
  r.p99_ms = pct(lat, 0.99);
  return r;
}

// ---- event streams ---------------------------------------------------------------

// One run of the streams rows: `streams` /v1/events streams open while
// `writers` clients memorise `each` clips apiece and one client asks for
// /health every 10 ms.
struct StreamsRow {
  std::string what;
  int streams = 0, opened = 0;
  int64_t expected = 0;                      // memorised episodes, per stream
  int64_t delivered_min = 0;                 // fewest of them one stream received
  int64_t delivered_total = 0;               // over every stream
  int64_t alerts_min = 0, alerts_total = 0;  // `alert` events, as delivered_* (one per episode)
  bool alert_saved = false;
  double deliver_p50_ms = 0, deliver_p99_ms = 0;  // stream receipt − the writer's answer
  double health_p50_ms = 0, health_p99_ms = 0;
  int64_t health_requests = 0, health_errors = 0, memorise_errors = 0;
  double memorise_p50_ms = 0;
};

int connect_loopback(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

StreamsRow streams_row(const std::string& what, int port, int streams, int writers, int each,
                       const std::vector<fs::path>& videos) {
  StreamsRow row;
  row.what = what;
  row.streams = streams;
  struct Stream {
    int fd = -1;
    std::string text;
    size_t scanned = 0;
    bool ok = false;
    std::map<int64_t, Clock::time_point> got;  // episode id → when it arrived
    std::set<int64_t> alerted;                 // episode ids of its `alert` events
  };
  // A saved alert every episode matches (min_score -1): each memorise is
  // then also an `alert` event on every stream.
  const std::string alert_name = "every-episode";
  {
    httplib::Client c("127.0.0.1", port);
    c.set_read_timeout(120);
    const fs::path& v = videos.at(0);
    httplib::MultipartFormDataItems form = {
        {"file", read_file(v), v.filename().string(), "application/octet-stream"}};
    auto r = c.Post(("/v1/alerts?name=" + alert_name + "&min_score=-1").c_str(), form);
    row.alert_saved = r && r->status == 201;
    if (!row.alert_saved)
      std::fprintf(stderr, "serve_bench: saving the alert failed: %s\n", r ? r->body.c_str() : "no answer");
  }
  std::vector<Stream> ss(static_cast<size_t>(streams));
  const std::string req = "GET /v1/events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n";
  for (auto& st : ss) {
    st.fd = connect_loopback(port);
    if (st.fd >= 0) ::send(st.fd, req.data(), req.size(), MSG_NOSIGNAL);
  }
  std::atomic<bool> reading{true};
  std::mutex mu;  // ss
  auto read_once = [&](int timeout_ms) {
    std::vector<pollfd> p;
    for (auto& st : ss) p.push_back({st.fd, POLLIN, 0});
    if (::poll(p.data(), p.size(), timeout_ms) <= 0) return;
    const auto now = Clock::now();
    static const std::regex ids("\"ids\":\\[([0-9,]*)\\]");
    static const std::regex alert("event: alert\ndata: \\{[^\\n]*?\"ids\":\\[([0-9]+)\\]");
    std::lock_guard<std::mutex> lk(mu);
    for (size_t i = 0; i < p.size(); ++i) {
      Stream& st = ss[i];
      if (st.fd < 0 || !(p[i].revents & (POLLIN | POLLHUP))) continue;
      char buf[16384];
      const ssize_t n = ::recv(st.fd, buf, sizeof buf, MSG_DONTWAIT);
      if (n <= 0) {
        ::close(st.fd);
        st.fd = -1;
        continue;
      }
      st.text.append(buf, static_cast<size_t>(n));
      if (!st.ok)
        st.ok = st.text.rfind("HTTP/1.1 200", 0) == 0 &&
                st.text.find(": episodic events") != std::string::npos;
      // Whole events only (they end in a blank line), each scanned once.
      const size_t end = st.text.rfind("\n\n");
      if (end == std::string::npos || end + 2 <= st.scanned) continue;
      const auto from = st.text.cbegin() + static_cast<std::ptrdiff_t>(st.scanned);
      const auto to = st.text.cbegin() + static_cast<std::ptrdiff_t>(end + 2);
      for (std::sregex_iterator m(from, to, ids), e; m != e; ++m) {
        std::stringstream list((*m)[1].str());
        for (std::string v; std::getline(list, v, ',');) st.got.emplace(std::stoll(v), now);
      }
      for (std::sregex_iterator m(from, to, alert), e; m != e; ++m)
        st.alerted.insert(std::stoll((*m)[1].str()));
      st.scanned = end + 2;
    }
  };
  // Until every stream has its answer's head (bounded).
  for (auto t0 = Clock::now(); Clock::now() - t0 < std::chrono::seconds(30);) {
    read_once(20);
    std::lock_guard<std::mutex> lk(mu);
    int ok = 0;
    for (auto& st : ss) ok += st.ok;
    row.opened = ok;
    if (ok == streams) break;
  }
  std::thread reader([&] {
    while (reading) read_once(5);
  });

  std::mutex wmu;
  std::map<int64_t, Clock::time_point> answered;
  std::vector<double> memorise_ms;
  std::atomic<int> left{writers};
  std::atomic<int64_t> mem_errors{0};
  std::vector<std::thread> ws;
  for (int w = 0; w < writers; ++w)
    ws.emplace_back([&, w] {
      httplib::Client c("127.0.0.1", port);
      c.set_read_timeout(120);
      for (int k = 0; k < each; ++k) {
        const fs::path& v = videos[static_cast<size_t>(w * each + k) % videos.size()];
        httplib::MultipartFormDataItems form = {
            {"file", read_file(v), v.filename().string(), "application/octet-stream"},
            {"source", what + "/writer-" + std::to_string(w) + "/take-" + std::to_string(k), "", ""}};
        const auto a = Clock::now();
        auto r = c.Post("/v1/episodes", form);
        const auto b = Clock::now();
        if (!r || r->status != 201) {
          ++mem_errors;
          continue;
        }
        const int64_t id = nlohmann::json::parse(r->body)["episodes"][0]["id"].get<int64_t>();
        std::lock_guard<std::mutex> lk(wmu);
        answered[id] = b;
        memorise_ms.push_back(std::chrono::duration<double, std::milli>(b - a).count());
      }
      --left;
    });
  std::vector<double> health_ms;
  std::thread health([&] {
    httplib::Client c("127.0.0.1", port);
    c.set_read_timeout(120);
    while (left > 0) {
      const auto a = Clock::now();
      auto r = c.Get("/health");
      if (!r || r->status != 200) ++row.health_errors;
      else health_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - a).count());
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  });
  for (auto& t : ws) t.join();
  health.join();
  // Until every stream has every memorised episode, or 10 s.
  for (auto t0 = Clock::now(); Clock::now() - t0 < std::chrono::seconds(10);) {
    {
      std::lock_guard<std::mutex> lk(mu);
      bool all = true;
      for (auto& st : ss)
        for (const auto& a : answered) all = all && st.got.count(a.first) && st.alerted.count(a.first);
      if (all) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  reading = false;
  reader.join();

  row.expected = static_cast<int64_t>(answered.size());
  row.delivered_min = row.expected;
  row.alerts_min = row.expected;
  std::vector<double> lat;
  for (auto& st : ss) {
    int64_t n = 0, alerts = 0;
    for (const auto& a : answered) alerts += st.alerted.count(a.first);
    row.alerts_min = std::min(row.alerts_min, alerts);
    row.alerts_total += alerts;
    for (const auto& a : answered) {
      auto it = st.got.find(a.first);
      if (it == st.got.end()) continue;
      ++n;
      lat.push_back(std::chrono::duration<double, std::milli>(it->second - a.second).count());
    }
    row.delivered_min = std::min(row.delivered_min, n);
    row.delivered_total += n;
    if (st.fd >= 0) ::close(st.fd);
  }
  row.deliver_p50_ms = pct(lat, 0.5);
  row.deliver_p99_ms = pct(lat, 0.99);
  row.health_p50_ms = pct(health_ms, 0.5);
  row.health_p99_ms = pct(health_ms, 0.99);
  row.health_requests = static_cast<int64_t>(health_ms.size());
  row.memorise_errors = mem_errors;
  row.memorise_p50_ms = pct(memorise_ms, 0.5);
  httplib::Client c("127.0.0.1", port);
  c.Delete(("/v1/alerts/" + alert_name).c_str());
  return row;
}

}  // namespace

int main(int argc, char** argv) {
  episodic::keep_freed_memory_for_reuse();  // as the episodic tool runs (util/memory_tuning.h)
  CLI::App app{"episodic serve under load beside the CLI recall"};
  std::string preset_name = "small-32";
  int clips = 48, rss_episodes = 100000, cli_runs = 5, max_clients = 32, hnsw_queries = 200;
  int streams = 64, stream_writers = 4, stream_each = 6, stream_threads = 8;
  bool skip_load = false;
  double seconds = 4;
  app.add_option("--preset", preset_name, "Model preset (random weights: timing only)");
  app.add_option("--clips", clips, "Episodes in the load memory (synthetic clips)");
  app.add_option("--seconds", seconds, "Seconds per load row (bounded)");
  app.add_option("--cli-runs", cli_runs, "CLI recall runs per query kind");
  app.add_option("--rss-episodes", rss_episodes, "Episodes in the RSS memory (0 = skip)");
  app.add_option("--max-clients", max_clients, "Largest concurrency (1, 8, 32)");
  app.add_option("--hnsw-queries", hnsw_queries, "Recalls with index=hnsw and index=exact on the RSS memory");
  app.add_flag("--skip-load", skip_load, "Only the large memory (no load rows, no CLI rows)");
  app.add_option("--streams", streams, "Open /v1/events streams in the streams rows (0 = skip them)");
  app.add_option("--stream-writers", stream_writers, "Clients memorising meanwhile");
  app.add_option("--stream-each", stream_each, "Clips each of them memorises");
  app.add_option("--stream-threads", stream_threads,
                 "--threads of the fiber server; its peer (--thread-per-connection) gets streams + this");
  CLI11_PARSE(app, argc, argv);

  const testing::TempDir tmp;  // removed at the end
  const fs::path root = tmp.path;
  ModelOptions mo = preset(preset_name);
  const int size = static_cast<int>(mo.image_size());
  SynthDatasetOptions so;
  so.out = root / "synth";
  so.per_class = std::max(1, clips / 12);
  so.val_per_class = 0;
  so.width = so.height = std::max(64, size);
  so.min_frames = so.max_frames = 24;
  write_synth_dataset(so);
  torch::manual_seed(1);
  CompositeModel model(mo);
  save_checkpoint(root / "model.pt", model);
  EpisodeEncoder enc = EpisodeEncoder::load(root / "model.pt");
  MemorizeOptions memo;
  const fs::path db = root / "memory.db";
  memorize({so.out}, enc, db, memo);
  std::vector<fs::path> videos;
  for (const auto& f : fs::directory_iterator(so.out / "20bn-something-something-v2"))
    videos.push_back(f.path());
  std::sort(videos.begin(), videos.end());
  const fs::path clip = videos.at(0);
  const fs::path still = root / "still.png";
  {
    SampleOptions s1 = enc.sample_options();
    s1.frames = 1;
    s1.width = s1.height = so.width;
    Clip c = read_clip(clip, s1);
    cv::Mat rgb(c.height, c.width, CV_8UC3, c.frame(0)), bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    cv::imwrite(still.string(), bgr);
  }
  const std::string clip_bytes = read_file(clip), still_bytes = read_file(still);
  const std::vector<float> latent = MemoryStore::open(db, MemoryStore::read_only()).get(1, false)->latent;
  const std::string latent_body = nlohmann::json({{"latent", latent}, {"top", 3}}).dump();

  std::vector<Row> rows;
  double ready_small = 0;
  long rss_small = 0;
  if (!skip_load) {
    Served s(db, root / "serve.log");
    ready_small = s.ready_s;
    rss_small = s.rss_kib();
    std::vector<int> conc;
    for (int c : {1, 8, 32})
      if (c <= max_clients) conc.push_back(c);
    for (int c : conc)
      rows.push_back(load("serve: recall by latent", s.port, c, seconds, 100000, [&](httplib::Client& cl) {
        return cl.Post("/v1/recall", latent_body, "application/json");
      }));
    for (int c : conc)
      rows.push_back(
          load("serve: recall by still image", s.port, c, seconds, 100000,
               [&](httplib::Client& cl) { return cl.Post("/v1/recall?top=3", still_bytes, "image/png"); }));
    for (int c : conc)
      rows.push_back(load("serve: recall by clip", s.port, c, seconds, 100000, [&](httplib::Client& cl) {
        return cl.Post("/v1/recall?top=3", clip_bytes, "video/webm");
      }));
  }
  if (!skip_load) {
    rows.push_back(cli_rows("CLI recall (one process per query): still image", db, still, cli_runs));
    rows.push_back(cli_rows("CLI recall (one process per query): clip", db, clip, cli_runs));
  }

  // Streams: the fiber server on a small pool beside thread-per-connection
  // with a thread for every stream and as many again for requests.
  std::vector<StreamsRow> srows;
  if (streams > 0) {
    const fs::path sdb = root / "streams.db";
    fs::copy_file(db, sdb);
    const int peer_threads = streams + stream_threads;
    {
      Served s(sdb, root / "serve-fibers.log",
               {"--threads", std::to_string(stream_threads), "--max-event-streams", std::to_string(streams)});
      srows.push_back(streams_row("fibers, --threads " + std::to_string(stream_threads), s.port, streams,
                                  stream_writers, stream_each, videos));
    }
    {
      Served s(sdb, root / "serve-threads.log",
               {"--threads", std::to_string(peer_threads), "--max-event-streams", std::to_string(streams),
                "--thread-per-connection"});
      srows.push_back(streams_row("thread per connection, --threads " + std::to_string(peer_threads), s.port,
                                  streams, stream_writers, stream_each, videos));
    }
  }

  // RSS with a large memory: random latents of the model's size.
  long rss_big = 0;
  double ready_big = 0;
  std::string hnsw_report;
  std::vector<std::vector<float>> kept;  // the first latents, for the hnsw queries
  if (rss_episodes > 0) {
    const fs::path big = root / "big.db";
    MemoryStore st = MemoryStore::create_or_open(big, enc.memory_header());
    std::mt19937 rng(3);
    std::normal_distribution<float> nd;
    KeyFrame kf;
    kf.format = "png";
    {
      std::vector<uchar> small;  // a 16x16 key frame: the file stays small
      cv::imencode(".png", cv::Mat(16, 16, CV_8UC3, cv::Scalar(40, 90, 160)), small);
      kf.bytes.assign(small.begin(), small.end());
    }
    Progress bar("rss memory", rss_episodes, "episodes");
    for (int64_t done = 0; done < rss_episodes;) {
      std::vector<NewEpisode> batch;
      for (int i = 0; i < 2000 && done < rss_episodes; ++i, ++done) {
        NewEpisode e;
        e.source = "/bench/clip-" + std::to_string(done) + ".webm";
        e.clip_id = std::to_string(done);
        e.label = "class-" + std::to_string(done % 50);
        e.latent.resize(static_cast<size_t>(enc.latent_dim()));
        for (float& x : e.latent) x = nd(rng);
        if (static_cast<int>(kept.size()) < hnsw_queries) kept.push_back(e.latent);
        e.key_frames = {kf};
        batch.push_back(std::move(e));
      }
      st.insert_batch(batch);
      bar.set(done);
    }
    bar.finish();
    Served s(big, root / "serve-big.log");
    ready_big = s.ready_s;
    httplib::Client c("127.0.0.1", s.port);
    c.Post("/v1/recall", latent_body, "application/json");  // builds the index
    rss_big = s.rss_kib();
    if (hnsw_queries > 0) {
      c.set_read_timeout(3600, 0);
      auto ask = [&](const std::vector<float>& q, const std::string& index, double* ms) {
        const auto t0 = std::chrono::steady_clock::now();
        auto r = c.Post("/v1/recall", nlohmann::json({{"latent", q}, {"top", 10}, {"index", index}}).dump(),
                        "application/json");
        *ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        std::vector<int64_t> ids;
        if (!r || r->status != 200)
          std::fprintf(stderr, "serve_bench: index=%s recall failed: %s\n", index.c_str(),
                       r ? r->body.substr(0, 300).c_str() : "no answer");
        if (r && r->status == 200) {
          const nlohmann::json j = nlohmann::json::parse(r->body);
          for (const auto& m : j["matches"]) ids.push_back(m["id"].get<int64_t>());
        }
        return ids;
      };
      double first_ms = 0, ms = 0;
      ask(kept[0], "hnsw", &first_ms);  // the graph is built here
      std::vector<double> t_exact, t_hnsw;
      int64_t top1 = 0, overlap = 0, self = 0;
      std::normal_distribution<float> noise(0.0f, 0.1f);
      for (int i = 0; i < hnsw_queries; ++i) {
        std::vector<float> q = kept[static_cast<size_t>(i)];
        for (float& x : q) x += noise(rng);
        const auto ex = ask(q, "exact", &ms);
        t_exact.push_back(ms);
        const auto hn = ask(q, "hnsw", &ms);
        t_hnsw.push_back(ms);
        if (!ex.empty() && !hn.empty() && ex[0] == hn[0]) ++top1;
        if (!hn.empty() && hn[0] == i + 1) ++self;
        for (int64_t id : hn) overlap += std::count(ex.begin(), ex.end(), id);
      }
      auto pct = [](std::vector<double> v, double p) {
        std::sort(v.begin(), v.end());
        return v[std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size())))];
      };
      char line[512];
      std::snprintf(line, sizeof line,
                    "index=hnsw on %d episodes: first request %.1f s (graph built); %d recalls by latent "
                    "(top 10): hnsw p50 %.2f ms, p99 %.2f ms; exact p50 %.2f ms, p99 %.2f ms; hnsw's first "
                    "match = exact's in %.1f %%, recall@10 %.1f %%, the noised episode first in %.1f %%\n",
                    rss_episodes, first_ms / 1000.0, hnsw_queries, pct(t_hnsw, 0.5), pct(t_hnsw, 0.99),
                    pct(t_exact, 0.5), pct(t_exact, 0.99), 100.0 * top1 / hnsw_queries,
                    100.0 * overlap / (10.0 * hnsw_queries), 100.0 * self / hnsw_queries);
      hnsw_report = line;
    }
  }

  std::printf(
      "\nserve_bench: preset %s (latent %lld floats, %dx%d input), memory of %lld episodes, "
      "loopback, %u cores\n\n",
      preset_name.c_str(), static_cast<long long>(enc.latent_dim()), size, size,
      static_cast<long long>(MemoryStore::open(db, MemoryStore::read_only()).size()),
      std::thread::hardware_concurrency());
  std::printf("| %-48s | %7s | %8s | %9s | %9s | %9s | %6s |\n", "query", "clients", "requests", "req/s",
              "p50 ms", "p99 ms", "errors");
  std::printf("|%s|%s|%s|%s|%s|%s|%s|\n", std::string(50, '-').c_str(), std::string(9, '-').c_str(),
              std::string(10, '-').c_str(), std::string(11, '-').c_str(), std::string(11, '-').c_str(),
              std::string(11, '-').c_str(), std::string(8, '-').c_str());
  for (const Row& r : rows)
    std::printf("| %-48s | %7d | %8lld | %9.1f | %9.2f | %9.2f | %6lld |\n", r.what.c_str(), r.clients,
                static_cast<long long>(r.requests), static_cast<double>(r.requests) / r.seconds, r.p50_ms,
                r.p99_ms, static_cast<long long>(r.errors));
  std::printf("\nserver RSS: %.1f MiB with %lld episodes (ready after %.2f s)", rss_small / 1024.0,
              static_cast<long long>(MemoryStore::open(db, MemoryStore::read_only()).size()), ready_small);
  if (rss_episodes > 0)
    std::printf("; %.1f MiB with %d episodes (ready after %.2f s, index built)", rss_big / 1024.0,
                rss_episodes, ready_big);
  std::printf("\n%s", hnsw_report.c_str());
  if (!srows.empty()) {
    std::printf(
        "\nevent streams: %d open while %d clients memorise %d clips each and one asks /health every 10 ms; "
        "a saved alert matches every episode, so each memorise is a `memorised` and an `alert` event on "
        "every "
        "stream; delivery = a stream's receipt of `memorised` minus the writer's answer (negative: the "
        "stream "
        "was first)\n\n",
        streams, stream_writers, stream_each);
    std::printf("| %-40s | %7s | %19s | %19s | %12s | %12s | %12s | %12s | %11s |\n", "server", "streams",
                "memorised/expected", "alerts/expected", "deliver p50", "deliver p99", "/health p50",
                "/health p99", "memorise p50");
    std::printf("|%s|%s|%s|%s|%s|%s|%s|%s|%s|\n", std::string(42, '-').c_str(), std::string(9, '-').c_str(),
                std::string(21, '-').c_str(), std::string(21, '-').c_str(), std::string(14, '-').c_str(),
                std::string(14, '-').c_str(), std::string(14, '-').c_str(), std::string(14, '-').c_str(),
                std::string(13, '-').c_str());
    for (const StreamsRow& r : srows) {
      char got[64], alerts[64];
      std::snprintf(got, sizeof got, "%lld/%lld (min %lld)", static_cast<long long>(r.delivered_total),
                    static_cast<long long>(r.expected * r.streams), static_cast<long long>(r.delivered_min));
      std::snprintf(alerts, sizeof alerts, "%lld/%lld (min %lld)", static_cast<long long>(r.alerts_total),
                    static_cast<long long>(r.expected * r.streams), static_cast<long long>(r.alerts_min));
      std::printf(
          "| %-40s | %3d/%3d | %19s | %19s | %9.2f ms | %9.2f ms | %9.2f ms | %9.2f ms | %8.1f ms |\n",
          r.what.c_str(), r.opened, r.streams, got, r.alert_saved ? alerts : "(not saved)", r.deliver_p50_ms,
          r.deliver_p99_ms, r.health_p50_ms, r.health_p99_ms, r.memorise_p50_ms);
      if (r.health_errors || r.memorise_errors)
        std::printf("  (%lld /health errors, %lld memorise errors)\n",
                    static_cast<long long>(r.health_errors), static_cast<long long>(r.memorise_errors));
    }
  }
  return 0;
}
