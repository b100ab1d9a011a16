// `episodic serve` as a user runs it: the real binary on 127.0.0.1 (a free
// port), a tiny model with random weights and a memory of tiny synthetic
// clips. Endpoints, keys, errors, outside writes seen within a second,
// kill -9 in the middle of uploads, and a bounded fuzz of malformed requests.
#include <arpa/inet.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <httplib.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <fstream>
#include <functional>
#include <map>
#include <mutex>
#include <random>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include "data/synth.h"
#include "data/synth_long.h"
#include "memory/memorize.h"
#include "memory/memory_copy.h"
#include "memory/memory_store.h"
#include "memory/testing/pg_server.h"
#include "memory/testing/test_data.h"
#include "model/checkpoint.h"
#include "testing/temp_dir.h"
#include "util/file_util.h"
#include "service/testing/server_process.h"
#include "video/clip.h"

#ifndef EPISODIC_BIN
#error "EPISODIC_BIN must name the episodic binary"
#endif

namespace episodic {
namespace {

using testing::Server;
using testing::spawn;
namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

httplib::Headers key(const std::string& k) { return {{"Authorization", "Bearer " + k}}; }

json body(const httplib::Result& r) {
  if (!r) return json();
  return json::parse(r->body, nullptr, false);
}

std::string error_code(const httplib::Result& r) {
  const json j = body(r);
  return j.is_object() && j.contains("error") ? j["error"].value("code", "") : "";
}

// The /v1/events stream of a running server, read on its own thread from
// construction (connected when it returns) until stop() or destruction.
class EventsReader {
 public:
  explicit EventsReader(const Server& s)
      : reader_([this, &s] {
          auto c = s.client();
          c.Get("/v1/events", [this](const char* d, size_t n) {
            std::lock_guard<std::mutex> lk(mu_);
            text_.append(d, n);
            return !stop_.load();
          });
        }) {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
  }
  ~EventsReader() { stop(); }
  std::string text() const {
    std::lock_guard<std::mutex> lk(mu_);
    return text_;
  }
  /// Polls until done(text()) or `timeout` passes; returns the last verdict.
  bool wait_until(const std::function<bool(const std::string&)>& done,
                  std::chrono::milliseconds timeout = std::chrono::seconds(5)) const {
    const auto t0 = Clock::now();
    for (;;) {
      if (done(text())) return true;
      if (Clock::now() - t0 > timeout) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
  /// Stops reading (at the next data or heartbeat) and joins the thread.
  void stop() {
    stop_ = true;
    if (reader_.joinable()) reader_.join();
  }

 private:
  mutable std::mutex mu_;
  std::string text_;
  std::atomic<bool> stop_{false};
  std::thread reader_;  // last: starts once the members above exist
};

// Many /v1/events streams of a running server as raw sockets, read by one
// poll loop: what each has received, and the seqs and episode ids in it.
class EventStreams {
 public:
  /// Opens `n` streams; each has its answer's first line ("HTTP/1.1 200 ...") when it returns.
  EventStreams(int port, int n) : port_(port) {
    for (int i = 0; i < n; ++i) open_one();
    const auto t0 = Clock::now();
    while (Clock::now() - t0 < std::chrono::seconds(30)) {
      read_for(std::chrono::milliseconds(20));
      bool all = true;
      for (const auto& t : text_) all = all && t.find("\r\n\r\n") != std::string::npos;
      if (all) return;
    }
  }
  ~EventStreams() {
    for (int fd : fd_)
      if (fd >= 0) ::close(fd);
  }
  int size() const { return static_cast<int>(fd_.size()); }
  /// Opens one more stream (index size() - 1).
  void open_one() {
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<uint16_t>(port_));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) ADD_FAILURE() << "connect failed";
    const std::string req = "GET /v1/events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n";
    if (::send(fd, req.data(), req.size(), MSG_NOSIGNAL) != static_cast<ssize_t>(req.size()))
      ADD_FAILURE() << "send failed";
    fd_.push_back(fd);
    text_.emplace_back();
  }
  /// Closes stream i (the client goes away).
  void close(int i) {
    ::close(fd_[i]);
    fd_[i] = -1;
  }
  /// Reads whatever arrives on the open streams for `d`.
  void read_for(std::chrono::milliseconds d) {
    const auto end = Clock::now() + d;
    for (;;) {
      std::vector<pollfd> p;
      for (int fd : fd_) p.push_back({fd, POLLIN, 0});
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - Clock::now()).count();
      if (left <= 0) return;
      if (::poll(p.data(), p.size(), static_cast<int>(left)) <= 0) continue;
      for (size_t i = 0; i < p.size(); ++i) {
        if (fd_[i] < 0 || !(p[i].revents & (POLLIN | POLLHUP))) continue;
        char buf[8192];
        const ssize_t n = ::recv(fd_[i], buf, sizeof buf, MSG_DONTWAIT);
        if (n > 0) text_[i].append(buf, static_cast<size_t>(n));
        else if (n == 0) ended_.insert(static_cast<int>(i)), ::close(fd_[i]), fd_[i] = -1;
      }
    }
  }
  const std::string& text(int i) const { return text_[i]; }
  int status(int i) const {
    const auto& t = text_[i];
    return t.rfind("HTTP/1.1 ", 0) == 0 && t.size() >= 12 ? std::stoi(t.substr(9, 3)) : 0;
  }
  bool ended(int i) const { return ended_.count(i) > 0; }
  std::set<int64_t> seqs(int i) const { return numbers(text_[i], std::regex("\nid: (\\d+)\n")); }
  std::set<int64_t> ids(int i) const {
    std::set<int64_t> out;
    static const std::regex list("\"ids\":\\[([0-9,]*)\\]");
    const std::string& t = text_[i];
    for (std::sregex_iterator m(t.begin(), t.end(), list), e; m != e; ++m) {
      std::stringstream ss((*m)[1].str());
      for (std::string v; std::getline(ss, v, ',');) out.insert(std::stoll(v));
    }
    return out;
  }

 private:
  static std::set<int64_t> numbers(const std::string& t, const std::regex& re) {
    std::set<int64_t> out;
    for (std::sregex_iterator m(t.begin(), t.end(), re), e; m != e; ++m)
      out.insert(std::stoll((*m)[1].str()));
    return out;
  }
  int port_;
  std::vector<int> fd_;
  std::vector<std::string> text_;
  std::set<int> ended_;
};

class Serve : public ::testing::Test {
 protected:
  static fs::path root, data, model, db;
  static std::vector<fs::path> videos;
  static int64_t clips;

  static void SetUpTestSuite() {
    root = testing::temp_dir("serve");
    auto s = write_synth_dataset(testing::small_synth(data = root / "synth", 1, 1));
    clips = s.train + s.validation;
    model = testing::save_random_model(root / "tiny.pt", 1);
    EpisodeEncoder enc = EpisodeEncoder::load(model);
    MemorizeOptions mo;
    mo.progress = false;
    memorize({data}, enc, db = root / "memory.db", mo);
    for (const auto& f : fs::directory_iterator(data / "20bn-something-something-v2"))
      videos.push_back(f.path());
    std::sort(videos.begin(), videos.end());
  }
  static void TearDownTestSuite() {
    std::error_code ec;
    fs::remove_all(root, ec);
  }
  static fs::path copy_db(const std::string& name) {
    const fs::path to = root / name;
    fs::copy_file(db, to, fs::copy_options::overwrite_existing);
    return to;
  }
  static httplib::MultipartFormDataItems file_part(const fs::path& f) {
    return {{"file", read_file(f), f.filename().string(), "application/octet-stream"}};
  }
};
fs::path Serve::root, Serve::data, Serve::model, Serve::db;
std::vector<fs::path> Serve::videos;
int64_t Serve::clips = 0;

TEST_F(Serve, HealthMetricsOpenApiAndPage) {
  Server s(db, root / "health.log");
  auto c = s.client();
  auto h = c.Get("/health");
  ASSERT_TRUE(h);
  EXPECT_EQ(h->status, 200);
  auto r = c.Get("/ready");
  ASSERT_TRUE(r);
  EXPECT_EQ(body(r)["episodes"], clips);
  auto api = c.Get("/v1/openapi.json");
  ASSERT_TRUE(api);
  EXPECT_TRUE(body(api)["paths"].contains("/v1/recall"));
  auto page = c.Get("/");
  ASSERT_TRUE(page);
  EXPECT_NE(page->body.find("<html"), std::string::npos);
  c.Get("/v1/episodes?limit=1");
  auto m = c.Get("/metrics");
  ASSERT_TRUE(m);
  EXPECT_EQ(m->status, 200);
  EXPECT_NE(m->body.find("episodic_memory_episodes " + std::to_string(clips)), std::string::npos) << m->body;
  EXPECT_NE(m->body.find("episodic_http_requests_total{endpoint=\"episodes_list\",status=\"200\"} 1"),
            std::string::npos)
      << m->body;
  EXPECT_NE(m->body.find("episodic_http_request_duration_seconds_count{endpoint=\"health\"} 1"),
            std::string::npos);
  EXPECT_NE(m->body.find("episodic_index_bytes "), std::string::npos);
  EXPECT_NE(m->body.find("episodic_model_info{name=\"tiny\""), std::string::npos) << m->body;
}

TEST_F(Serve, KeysGuardReadsAndWrites) {
  const fs::path mdb = copy_db("keys.db");
  Server s(mdb, root / "keys.log", {"--api-key", "write-key", "--read-key", "read-key"});
  auto c = s.client();
  EXPECT_EQ(c.Get("/health")->status, 200);
  EXPECT_EQ(c.Get("/ready")->status, 200);
  EXPECT_EQ(c.Get("/v1/episodes")->status, 401);
  EXPECT_EQ(c.Get("/metrics")->status, 401);
  EXPECT_EQ(c.Get("/v1/episodes", key("nope"))->status, 401);
  EXPECT_EQ(c.Get("/v1/episodes", key("read-key"))->status, 200);
  EXPECT_EQ(c.Get("/v1/episodes", {{"X-Api-Key", "read-key"}})->status, 200);
  EXPECT_EQ(c.Get("/v1/episodes", key("write-key"))->status, 200);
  auto del = c.Delete("/v1/episodes/1", key("read-key"));
  EXPECT_EQ(del->status, 403);
  EXPECT_EQ(error_code(del), "forbidden");
  EXPECT_EQ(c.Delete("/v1/episodes/1")->status, 401);
  EXPECT_EQ(c.Post("/v1/episodes", key("read-key"), file_part(videos[0]))->status, 403);
  EXPECT_EQ(c.Post("/v1/alerts", key("read-key"), R"({"name": "a", "min_score": 0.5, "episode": 1})",
                   "application/json")
                ->status,
            403);
  EXPECT_EQ(c.Delete("/v1/alerts/a", key("read-key"))->status, 403);
  EXPECT_EQ(c.Get("/v1/alerts", key("read-key"))->status, 200);
  EXPECT_EQ(c.Get("/v1/episodes/1", key("read-key"))->status, 200);  // still there
  EXPECT_EQ(c.Delete("/v1/episodes/1", key("write-key"))->status, 200);
  EXPECT_EQ(c.Get("/v1/episodes/1", key("read-key"))->status, 404);
}

TEST_F(Serve, RecallByLatentClipImageAndFrames) {
  Server s(db, root / "recall.log");
  auto c = s.client();
  const json e1 = body(c.Get("/v1/episodes/1?latent=true"));
  ASSERT_TRUE(e1.contains("latent"));
  const json q = {{"latent", e1["latent"]}, {"top", 3}};
  auto r = c.Post("/v1/recall", q.dump(), "application/json");
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  json j = body(r);
  ASSERT_EQ(j["matches"].size(), 3u);
  EXPECT_EQ(j["matches"][0]["id"], 1);
  EXPECT_NEAR(j["matches"][0]["score"].get<double>(), 1.0, 1e-4);
  EXPECT_EQ(j["matches"][0]["label"], e1["label"]);
  ASSERT_EQ(j["matches"][0]["key_frames"].size(), 3u);
  auto png = c.Get(j["matches"][0]["key_frames"][0].get<std::string>());
  ASSERT_EQ(png->status, 200);
  EXPECT_EQ(png->body.substr(1, 3), "PNG");
  EXPECT_FALSE(
      cv::imdecode(std::vector<uchar>(png->body.begin(), png->body.end()), cv::IMREAD_COLOR).empty());

  // Paging: offset 1 top 2 is ranks 2..3 of top 3.
  json q2 = q;
  q2["offset"] = 1;
  q2["top"] = 2;
  const json j2 = body(c.Post("/v1/recall", q2.dump(), "application/json"));
  ASSERT_EQ(j2["matches"].size(), 2u);
  EXPECT_EQ(j2["matches"][0]["id"], j["matches"][1]["id"]);
  EXPECT_EQ(j2["matches"][0]["rank"], 2);
  // A threshold that only the episode itself passes.
  json q3 = q;
  q3["score_threshold"] = 0.99999;
  q3["top"] = 10;
  const json j3 = body(c.Post("/v1/recall", q3.dump(), "application/json"));
  ASSERT_GE(j3["matches"].size(), 1u);
  for (const auto& m : j3["matches"]) EXPECT_GE(m["score"].get<double>(), 0.99999);
  // Label filter: only that label; a label other than the episode's excludes it.
  json q4 = q;
  q4["top"] = 10;
  q4["label"] = e1["label"];
  const json j4 = body(c.Post("/v1/recall", q4.dump(), "application/json"));
  ASSERT_EQ(j4["matches"].size(), 2u);  // 2 clips per class
  for (const auto& m : j4["matches"]) EXPECT_EQ(m["label"], e1["label"]);
  // group_by=source (each clip is one source here: all kept); source prefix filter.
  json q5 = q;
  q5["top"] = 100;
  q5["group_by"] = "source";
  EXPECT_EQ(body(c.Post("/v1/recall", q5.dump(), "application/json"))["matches"].size(),
            static_cast<size_t>(clips));
  json q6 = q;
  q6["source"] = e1["source"];
  q6["top"] = 5;
  EXPECT_EQ(body(c.Post("/v1/recall", q6.dump(), "application/json"))["matches"].size(), 1u);
  // Euclidean, PCA and class-mean PCA.
  for (const std::string extra : {"metric=euclidean", "pca=4", "pca=class-mean:4"}) {
    auto rr = c.Post(("/v1/recall?" + extra).c_str(), q.dump(), "application/json");
    ASSERT_EQ(rr->status, 200) << extra << " " << rr->body;
    EXPECT_EQ(body(rr)["matches"][0]["id"], 1) << extra;
  }
  // Time range: everything was memorised before now and nothing after.
  json q7 = q;
  q7["since"] = "2999";
  EXPECT_TRUE(body(c.Post("/v1/recall", q7.dump(), "application/json"))["matches"].empty());

  // By clip (multipart) and by raw body: the stored clip recalls itself.
  const fs::path video = fs::path(e1["source"].get<std::string>());
  auto rv = c.Post("/v1/recall?top=1", file_part(video));
  ASSERT_EQ(rv->status, 200) << rv->body;
  EXPECT_EQ(body(rv)["matches"][0]["id"], 1);
  EXPECT_EQ(body(rv)["query"]["kind"], "video");
  auto raw = c.Post("/v1/recall?top=1", read_file(video), "video/webm");
  ASSERT_EQ(raw->status, 200) << raw->body;
  EXPECT_EQ(body(raw)["matches"][0]["id"], 1);

  // A still image.
  cv::Mat bgr(40, 60, CV_8UC3, cv::Scalar(30, 120, 200));
  std::vector<uchar> buf;
  cv::imencode(".png", bgr, buf);
  auto ri = c.Post("/v1/recall", std::string(buf.begin(), buf.end()), "image/png");
  ASSERT_EQ(ri->status, 200) << ri->body;
  EXPECT_EQ(body(ri)["matches"].size(), 3u);
  EXPECT_EQ(body(ri)["query"]["kind"], "image");

  // A frames archive (tar of PNGs) of the same sampled clip recalls the clip.
  SampleOptions so;
  so.frames = 10, so.width = so.height = 32;
  const Clip clip = read_clip(video, so);
  const fs::path frames = root / "frames";
  fs::create_directories(frames);
  for (int t = 0; t < clip.frames; ++t) {
    cv::Mat rgb(clip.height, clip.width, CV_8UC3, const_cast<uint8_t*>(clip.frame(t))), out;
    cv::cvtColor(rgb, out, cv::COLOR_RGB2BGR);
    cv::imwrite((frames / (std::to_string(t + 1) + ".png")).string(), out);
  }
  const fs::path tar = root / "frames.tar";
  ASSERT_EQ(std::system(("tar -cf " + tar.string() + " -C " + root.string() + " frames").c_str()), 0);
  auto rt = c.Post("/v1/recall?top=1", file_part(tar));
  ASSERT_EQ(rt->status, 200) << rt->body;
  EXPECT_EQ(body(rt)["query"]["kind"], "frames");
  EXPECT_EQ(body(rt)["matches"][0]["id"], 1);
  EXPECT_GT(body(rt)["matches"][0]["score"].get<double>(), 0.99);

  // Batch: two latents, one snapshot.
  const json e2 = body(c.Get("/v1/episodes/2?latent=true"));
  const json qb = {{"queries", {{{"latent", e1["latent"]}}, {{"latent", e2["latent"]}}}}, {"top", 1}};
  auto rb = c.Post("/v1/recall/batch", qb.dump(), "application/json");
  ASSERT_EQ(rb->status, 200) << rb->body;
  EXPECT_EQ(body(rb)["results"][0]["matches"][0]["id"], 1);
  EXPECT_EQ(body(rb)["results"][1]["matches"][0]["id"], 2);
  httplib::MultipartFormDataItems two = file_part(video);
  two.push_back(file_part(tar)[0]);
  auto rbf = c.Post("/v1/recall/batch?top=1", two);
  ASSERT_EQ(rbf->status, 200) << rbf->body;
  EXPECT_EQ(body(rbf)["results"].size(), 2u);
}

TEST_F(Serve, BadInputGetsJsonErrorsWithTheRightStatus) {
  Server s(db, root / "errors.log", {"--max-upload-mb", "1"});
  auto c = s.client();
  auto expect = [](const httplib::Result& r, int status, const std::string& code) {
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, status) << r->body;
    EXPECT_EQ(error_code(r), code) << r->body;
  };
  expect(c.Post("/v1/recall", "{\"latent\": [1, 2,", "application/json"), 400, "malformed_json");
  expect(c.Post("/v1/recall", "[1,2]", "application/json"), 400, "malformed_json");
  expect(c.Post("/v1/recall", "{\"latent\": [1, 2, 3]}", "application/json"), 400, "bad_latent");
  expect(c.Post("/v1/recall", "{\"latent\": [\"a\"]}", "application/json"), 400, "bad_latent");
  expect(c.Post("/v1/recall", "{\"latent\": [1], \"colour\": 3}", "application/json"), 400, "bad_parameter");
  expect(c.Post("/v1/recall?frobnicate=1", "xx", "video/webm"), 400, "bad_parameter");
  // A time in another form than ISO 8601 would compare as text: refused.
  expect(c.Post("/v1/recall?since=yesterday", "{\"latent\": [1]}", "application/json"), 400, "bad_parameter");
  expect(c.Get("/v1/episodes?until=16.12.2026"), 400, "bad_parameter");
  expect(c.Post("/v1/recall?top=0", "{\"latent\": []}", "application/json"), 400, "bad_parameter");
  expect(c.Post("/v1/recall?pca=class-mean:x", read_file(videos[0]), "video/webm"), 400, "bad_parameter");
  expect(c.Post("/v1/recall", "this is plain text, not a video", "video/webm"), 415, "unsupported_media");
  // A truncated video: the container starts right, the frames are cut off.
  const std::string v = read_file(videos[0]);
  expect(c.Post("/v1/recall", v.substr(0, v.size() / 5), "video/webm"), 422, "unreadable_upload");
  // A PNG header with nothing after it.
  expect(c.Post("/v1/recall", std::string("\x89PNG\r\n\x1a\n", 8) + "garbage", "image/png"), 422,
         "unreadable_upload");
  expect(c.Post("/v1/recall", std::string(2 << 20, 'x'), "video/webm"), 413, "too_large");
  expect(c.Get("/v1/episodes/99999"), 404, "unknown_episode");
  expect(c.Get("/v1/episodes/99999/frames/0.png"), 404, "unknown_frame");
  expect(c.Get("/v1/episodes/1/frames/7.png"), 404, "unknown_frame");
  expect(c.Delete("/v1/episodes/99999"), 404, "unknown_episode");
  expect(c.Post("/v1/episodes/99999/reconstruct"), 404, "unknown_episode");
  expect(c.Get("/v1/episodes?limit=0"), 400, "bad_parameter");
  expect(c.Get("/v1/episodes?colour=red"), 400, "bad_parameter");
  expect(c.Get("/v1/no-such-thing"), 404, "not_found");
  // Still serving, memory unchanged.
  EXPECT_EQ(body(c.Get("/ready"))["episodes"], clips);
}

TEST_F(Serve, MemoriseBrowseReconstructPredictAndEvents) {
  const fs::path mdb = copy_db("memorise.db");
  Server s(mdb, root / "memorise.log");
  auto c = s.client();

  EventsReader events(s);

  httplib::MultipartFormDataItems form = file_part(videos[0]);
  form.push_back({"label", "uploaded wave", "", ""});
  form.push_back({"source", "cam0/take-1", "", ""});
  form.push_back({"metadata", "{\"robot\": \"arm-2\"}", "", ""});
  auto r = c.Post("/v1/episodes", form);
  ASSERT_EQ(r->status, 201) << r->body;
  const int64_t id = body(r)["episodes"][0]["id"];
  EXPECT_TRUE(body(r)["episodes"][0]["stored"].get<bool>());
  EXPECT_EQ(body(r)["memory_episodes"], clips + 1);
  // Idempotent on source and segment.
  auto again = c.Post("/v1/episodes", form);
  ASSERT_EQ(again->status, 200) << again->body;
  EXPECT_EQ(body(again)["episodes"][0]["id"], id);
  EXPECT_FALSE(body(again)["episodes"][0]["stored"].get<bool>());

  const json e = body(c.Get(("/v1/episodes/" + std::to_string(id)).c_str()));
  EXPECT_EQ(e["label"], "uploaded wave");
  EXPECT_EQ(e["source"], "cam0/take-1");
  EXPECT_EQ(e["metadata"]["robot"], "arm-2");
  EXPECT_EQ(e["key_frames"].size(), 3u);
  // It is recalled at once (the answer came after its snapshot was published).
  auto rv = c.Post("/v1/recall?top=2&label=uploaded%20wave", file_part(videos[0]));
  ASSERT_EQ(rv->status, 200) << rv->body;
  EXPECT_EQ(body(rv)["matches"][0]["id"], id);

  // Browse: pages are disjoint and add up; the label filter.
  const json p1 = body(c.Get("/v1/episodes?limit=5"));
  const json p2 = body(c.Get("/v1/episodes?limit=5&offset=5"));
  EXPECT_EQ(p1["total"], clips + 1);
  ASSERT_EQ(p1["episodes"].size(), 5u);
  EXPECT_NE(p1["episodes"][0]["id"], p2["episodes"][0]["id"]);
  const json pl = body(c.Get("/v1/episodes?label=uploaded%20wave"));
  EXPECT_EQ(pl["total"], 1);
  EXPECT_EQ(body(c.Get("/v1/episodes?source=cam0/"))["total"], 1);

  // Reconstruct and predict: PNG strips of the model's frame count, and WebM.
  auto rec = c.Post(("/v1/episodes/" + std::to_string(id) + "/reconstruct?format=png").c_str());
  ASSERT_EQ(rec->status, 200) << rec->body;
  cv::Mat strip = cv::imdecode(std::vector<uchar>(rec->body.begin(), rec->body.end()), cv::IMREAD_COLOR);
  ASSERT_FALSE(strip.empty());
  const ModelOptions mo = preset("tiny");
  EXPECT_EQ(strip.cols, strip.rows * mo.frames_in());
  auto web = c.Post(("/v1/episodes/" + std::to_string(id) + "/reconstruct?format=webm").c_str());
  ASSERT_EQ(web->status, 200);
  EXPECT_EQ(web->get_header_value("Content-Type"), "video/webm");
  EXPECT_EQ(web->body.substr(0, 4), std::string("\x1A\x45\xDF\xA3", 4));
  auto pred = c.Post(("/v1/predict?format=png&id=" + std::to_string(id)).c_str());
  ASSERT_EQ(pred->status, 200) << pred->body;
  auto predu = c.Post("/v1/predict?format=webm", file_part(videos[1]));
  ASSERT_EQ(predu->status, 200) << predu->body;

  // Remove it; the memory is back to what it was.
  EXPECT_EQ(c.Delete(("/v1/episodes/" + std::to_string(id)).c_str())->status, 200);
  EXPECT_EQ(body(c.Get("/ready"))["episodes"], clips);

  // The events stream saw both.
  events.wait_until([](const std::string& t) { return t.find("event: removed") != std::string::npos; });
  events.stop();
  const std::string stream = events.text();
  EXPECT_NE(stream.find("event: memorised\ndata: {\"episodes\":" + std::to_string(clips + 1) + ",\"ids\":[" +
                        std::to_string(id) + "]"),
            std::string::npos)
      << stream;
  EXPECT_NE(stream.find("event: removed"), std::string::npos) << stream;
}

// Alerts: saved over HTTP (from a stored episode) and by `memory watch-for`
// in another process while the server runs (picked up without a restart);
// then two clips memorised, each matching one alert and not the other:
// exactly one `alert` event each, after its `memorised` event, with the
// alert's name, the new episode's id and its cosine score.
TEST_F(Serve, AlertsSavedOverHttpAndByTheCliAreAnnouncedOnTheEventsStream) {
  const fs::path mdb = copy_db("alerts.db");
  Server s(mdb, root / "alerts.log");
  auto c = s.client();
  // Two stored episodes (clips of the dataset) and how alike they are.
  const json all = body(c.Get("/v1/episodes?limit=2"));
  ASSERT_EQ(all["episodes"].size(), 2u) << all.dump();
  const int64_t id0 = all["episodes"][0]["id"], id1 = all["episodes"][1]["id"];
  const fs::path clip0 = all["episodes"][0]["source"].get<std::string>();
  const fs::path clip1 = all["episodes"][1]["source"].get<std::string>();
  auto latent = [&](int64_t id) {
    return body(c.Get(("/v1/episodes/" + std::to_string(id) + "?latent=true").c_str()))["latent"]
        .get<std::vector<float>>();
  };
  const std::vector<float> a = latent(id0), b = latent(id1);
  double dot = 0, na = 0, nb = 0;
  for (size_t i = 0; i < a.size(); ++i) dot += a[i] * b[i], na += a[i] * a[i], nb += b[i] * b[i];
  const double cos01 = dot / std::sqrt(na * nb);
  ASSERT_LT(cos01, 1 - 1e-6) << "the tiny model gives two clips the same direction";
  const double min_score = (1 + cos01) / 2;

  // Bad requests name what is wrong.
  auto post = [&](const json& j) { return c.Post("/v1/alerts", j.dump(), "application/json"); };
  auto r = post({{"name", "x"}, {"min_score", 1.5}, {"episode", id0}});
  EXPECT_EQ(r->status, 400);
  EXPECT_NE(body(r)["error"]["message"].get<std::string>().find("min_score"), std::string::npos) << r->body;
  r = post({{"name", "x"}, {"min_score", "high"}, {"episode", id0}});
  EXPECT_EQ(r->status, 400);
  EXPECT_NE(body(r)["error"]["message"].get<std::string>().find("min_score"), std::string::npos) << r->body;
  r = post({{"min_score", 0.5}, {"episode", id0}});
  EXPECT_EQ(r->status, 400);
  EXPECT_NE(body(r)["error"]["message"].get<std::string>().find("'name'"), std::string::npos) << r->body;
  EXPECT_EQ(error_code(post({{"name", "x"}, {"min_score", 0.5}, {"episode", 999999}})), "unknown_episode");
  EXPECT_EQ(error_code(post({{"name", "x"}, {"min_score", 0.5}})), "bad_parameter");

  EventsReader events(s);
  r = post({{"name", "like-0"}, {"min_score", min_score}, {"episode", id0}});
  ASSERT_EQ(r->status, 201) << r->body;
  EXPECT_EQ(body(r)["alert"]["name"], "like-0");
  EXPECT_EQ(body(r)["alert"]["query"], "episode " + std::to_string(id0));
  EXPECT_TRUE(body(r)["alert"]["active"].get<bool>());
  EXPECT_EQ(post({{"name", "like-0"}, {"min_score", 0.1}, {"episode", id1}})->status, 409);

  // Another process saves one from a clip; the server picks it up.
  char ms[32];
  std::snprintf(ms, sizeof ms, "%.9f", min_score);
  const pid_t p = spawn({"memory", "watch-for", mdb.string(), "like-1", clip1.string(), "--min-score", ms},
                        root / "alerts-cli.log");
  int st = 0;
  waitpid(p, &st, 0);
  ASSERT_EQ(WEXITSTATUS(st), 0) << read_file(root / "alerts-cli.log");
  const auto t0 = Clock::now();
  json listed;
  while (Clock::now() - t0 < std::chrono::seconds(5)) {
    listed = body(c.Get("/v1/alerts"));
    if (listed["alerts"].size() == 2) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_EQ(listed["alerts"].size(), 2u) << listed.dump() << "\n" << read_file(s.log);
  std::printf("alert saved by the CLI seen after %.3f s\n",
              std::chrono::duration<double>(Clock::now() - t0).count());
  EXPECT_EQ(listed["alerts"][1]["name"], "like-1");
  EXPECT_EQ(listed["alerts"][1]["query"], clip1.string());

  // The two clips again under new sources: each matches its own alert only.
  httplib::MultipartFormDataItems form = file_part(clip0);
  form.push_back(file_part(clip1)[0]);
  form.push_back({"source", "again/0", "", ""});
  form.push_back({"source", "again/1", "", ""});
  r = c.Post("/v1/episodes", form);
  ASSERT_EQ(r->status, 201) << r->body;
  const int64_t new0 = body(r)["episodes"][0]["id"], new1 = body(r)["episodes"][1]["id"];
  ASSERT_TRUE(events.wait_until([](const std::string& t) {
    size_t n = 0;
    for (size_t at = t.find("event: alert"); at != std::string::npos; at = t.find("event: alert", at + 1))
      ++n;
    return n >= 2;
  })) << events.text();
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // no third one comes
  events.stop();
  std::vector<json> got;
  int64_t memorised_seq = -1;
  const std::string text = events.text();
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) {
    if (l.rfind("data: ", 0) != 0) continue;
    const json d = json::parse(l.substr(6));
    if (d["type"] == "memorised") memorised_seq = d["seq"];
    if (d["type"] == "alert") got.push_back(d);
  }
  ASSERT_EQ(got.size(), 2u) << text;
  std::map<std::string, json> by_name;
  for (const json& d : got) by_name[d["alert"]] = d;
  ASSERT_EQ(by_name.count("like-0"), 1u) << text;
  ASSERT_EQ(by_name.count("like-1"), 1u) << text;
  EXPECT_EQ(by_name["like-0"]["ids"], json::array({new0}));
  EXPECT_EQ(by_name["like-1"]["ids"], json::array({new1}));
  for (const json& d : got) {
    EXPECT_NEAR(d["score"].get<double>(), 1.0, 1e-4) << d.dump();
    EXPECT_GE(d["score"].get<double>(), d["min_score"].get<double>());
    EXPECT_GT(d["seq"].get<int64_t>(), memorised_seq);  // after the memorised event
    EXPECT_EQ(d["episode"]["id"], d["ids"][0]);
  }
  EXPECT_EQ(by_name["like-1"]["episode"]["source"], "again/1");

  // Removed over HTTP; the CLI sees the same alerts.
  EXPECT_EQ(c.Delete("/v1/alerts/like-1")->status, 200);
  EXPECT_EQ(error_code(c.Delete("/v1/alerts/like-1")), "unknown_alert");
  EXPECT_EQ(body(c.Get("/v1/alerts"))["alerts"].size(), 1u);
  EXPECT_EQ(MemoryStore::open(mdb, MemoryStore::read_only()).alerts().size(), 1u);
}

TEST_F(Serve, ActDrawsTheRecalledMotionOnAScene) {
  Server s(db, root / "act.log");
  auto c = s.client();
  // The scene: the first frame of a stored clip, whose object stands out.
  SampleOptions so;
  so.frames = 1, so.width = so.height = 32;
  const Clip first = read_clip(videos[0], so);
  cv::Mat rgb(first.height, first.width, CV_8UC3, const_cast<uint8_t*>(first.frame(0))), bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  std::vector<uchar> png;
  cv::imencode(".png", bgr, png);
  const std::string scene(png.begin(), png.end());
  auto r = c.Post("/v1/act", httplib::MultipartFormDataItems{{"file", scene, "scene.png", "image/png"}});
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  const json j = body(r);
  EXPECT_GE(j["episode"]["id"].get<int64_t>(), 1);
  EXPECT_FALSE(j["episode"]["label"].get<std::string>().empty());
  EXPECT_GT(j["trajectory"].size(), 2u);
  EXPECT_EQ(j["scene"]["width"], 32);
  EXPECT_EQ(j["picture"].get<std::string>().rfind("data:image/png;base64,", 0), 0u);
  // A given object point; bad inputs.
  auto given = c.Post("/v1/act?object=10,12",
                      httplib::MultipartFormDataItems{{"file", scene, "scene.png", ""}});
  ASSERT_EQ(given->status, 200) << given->body;
  EXPECT_EQ(body(given)["scene"]["object"]["from"], "given");
  EXPECT_EQ(c.Post("/v1/act?object=1", scene, "image/png")->status, 400);
  EXPECT_EQ(c.Post("/v1/act?object=500,500", scene, "image/png")->status, 422);
  EXPECT_EQ(c.Post("/v1/act", read_file(videos[0]), "video/webm")->status, 415);
}

TEST_F(Serve, SeesAnotherProcessMemoriseWithinASecond) {
  const fs::path mdb = copy_db("outside.db");
  Server s(mdb, root / "outside.log");
  auto c = s.client();
  // Another process adds a clip under a new source (a copy of a stored one).
  const fs::path extra = root / "outside-clip.webm";
  fs::copy_file(videos[0], extra, fs::copy_options::overwrite_existing);
  const pid_t p = spawn({"memorize", "--model", model.string(), "--memory", mdb.string(), extra.string(),
                         "--label", "from outside"},
                        root / "outside-memorize.log");
  int st = 0;
  waitpid(p, &st, 0);
  ASSERT_EQ(WEXITSTATUS(st), 0) << read_file(root / "outside-memorize.log");
  const auto t0 = Clock::now();
  double seen = -1;
  while (Clock::now() - t0 < std::chrono::seconds(5)) {
    const json j = body(c.Get("/v1/episodes?label=from%20outside"));
    if (j.value("total", 0) == 1) {
      seen = std::chrono::duration<double>(Clock::now() - t0).count();
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_GE(seen, 0) << "the server never saw the outside episode";
  std::printf("outside memorise seen after %.3f s\n", seen);
  EXPECT_LT(seen, 1.0);
  const int64_t id = body(c.Get("/v1/episodes?label=from%20outside"))["episodes"][0]["id"];
  // Its latent is the stored one: a recall by it finds it first.
  const json e = body(c.Get(("/v1/episodes/" + std::to_string(id) + "?latent=true").c_str()));
  const json q = {{"latent", e["latent"]}, {"top", 1}, {"label", "from outside"}};
  EXPECT_EQ(body(c.Post("/v1/recall", q.dump(), "application/json"))["matches"][0]["id"], id);
  // Another process removes it again.
  const pid_t rm = spawn({"memory", "remove", mdb.string(), "--id", std::to_string(id)},
                         root / "outside-remove.log");
  waitpid(rm, &st, 0);
  ASSERT_EQ(WEXITSTATUS(st), 0) << read_file(root / "outside-remove.log");
  const auto t1 = Clock::now();
  double gone = -1;
  while (Clock::now() - t1 < std::chrono::seconds(5)) {
    if (c.Get(("/v1/episodes/" + std::to_string(id)).c_str())->status == 404) {
      gone = std::chrono::duration<double>(Clock::now() - t1).count();
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_GE(gone, 0) << "the server never saw the outside removal of " << id << "; server log:\n"
                     << read_file(s.log);
  std::printf("outside removal seen after %.3f s\n", gone);
  EXPECT_LT(gone, 1.0);
  EXPECT_EQ(body(c.Get("/ready"))["episodes"], clips);
}

TEST_F(Serve, AWatchInAnotherProcessShowsOnTheEventsStream) {
  // A robot's `episodic watch` memorising a video into the memory a running
  // `episodic serve` serves: every episode it stores comes out on
  // /v1/events (the server follows the memory's change log) and is served.
  const fs::path mdb = copy_db("watch.db");
  Server s(mdb, root / "watch.log");
  auto c = s.client();
  EventsReader events(s);

  SynthLongOptions o;
  o.out = root / "long";
  o.clips = 6;
  o.width = o.height = 32;
  o.min_frames = 12;
  o.max_frames = 24;
  const fs::path video = write_synth_long(o).videos.at(0);
  const pid_t p = spawn({"watch", video.string(), "--model", model.string(), "--memory", mdb.string(),
                         "--window", "1", "--stride", "1", "--batch", "1"},
                        root / "watch-run.log");
  int st = 0;
  waitpid(p, &st, 0);
  ASSERT_EQ(WEXITSTATUS(st), 0) << read_file(root / "watch-run.log");
  // What it stored (the database itself says how many), as the server serves it.
  const int64_t watched = MemoryStore::open(mdb).size() - clips;
  ASSERT_GE(watched, 3);
  const std::string by_source = "/v1/episodes?limit=1000&source=" + video.string();
  std::set<int64_t> stored;
  const auto t0 = Clock::now();
  while (Clock::now() - t0 < std::chrono::seconds(5)) {
    const json j = body(c.Get(by_source.c_str()));
    if (j.value("total", 0) == watched) {
      for (const auto& e : j["episodes"]) stored.insert(e["id"].get<int64_t>());
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_EQ(static_cast<int64_t>(stored.size()), watched) << "the server did not serve the watched episodes";
  EXPECT_EQ(body(c.Get("/ready"))["episodes"], clips + watched);
  // Every one of them on the events stream, as memorised.
  const std::regex memorised("event: memorised\ndata: \\{[^\\n]*\"ids\":\\[([0-9,]*)\\]");
  auto announced = [&](const std::string& text) {
    std::set<int64_t> ids;
    for (std::sregex_iterator m(text.begin(), text.end(), memorised), end; m != end; ++m) {
      std::stringstream list((*m)[1].str());
      for (std::string id; std::getline(list, id, ',');) ids.insert(std::stoll(id));
    }
    return ids;
  };
  auto covers = [&](const std::set<int64_t>& ids) {
    return std::includes(ids.begin(), ids.end(), stored.begin(), stored.end());
  };
  events.wait_until([&](const std::string& t) { return covers(announced(t)); });
  events.stop();
  const std::set<int64_t> seen = announced(events.text());
  EXPECT_TRUE(covers(seen)) << seen.size() << " announced of " << stored.size() << " stored; stream:\n"
                            << events.text();
  EXPECT_EQ(seen.size(), stored.size());  // and nothing else
}

// `memory reencode` in place records the new checkpoint in the memory: a
// serve restarted on it (no --model) loads that model, names its
// fingerprint, and a stored clip recalls itself under it; a watch restarted
// with the old model is refused, naming the memory's model, and with the
// new one it appends episodes of the new model.
TEST_F(Serve, ARestartAfterAReencodeServesAndWatchesWithTheNewModel) {
  const fs::path mdb = copy_db("reencode.db");
  const fs::path model_b = testing::save_random_model(root / "tiny-b.pt", 2);
  const std::string fp_a = MemoryStore::open(mdb).header().model_fingerprint;
  const std::string fp_b = EpisodeEncoder::load(model_b).fingerprint();
  ASSERT_NE(fp_a, fp_b);
  {
    Server s(mdb, root / "reencode-a.log");
    EXPECT_EQ(body(s.client().Get("/v1/memory"))["model"]["fingerprint"], fp_a);
  }
  const testing::CliRun re = testing::run_episodic("memory reencode " + mdb.string() + " --model " +
                                                   model_b.string());
  ASSERT_EQ(re.code, 0) << re.out;
  {
    Server s(mdb, root / "reencode-b.log");
    auto c = s.client();
    const json m = body(c.Get("/v1/memory"));
    EXPECT_EQ(m["model"]["fingerprint"], fp_b);
    EXPECT_EQ(fs::path(m["model"]["checkpoint"].get<std::string>()).filename(), model_b.filename());
    EXPECT_EQ(m["episodes"], clips);
    const json e1 = body(c.Get("/v1/episodes/1"));
    EXPECT_EQ(e1["model_fingerprint"], fp_b);
    auto rv = c.Post("/v1/recall?top=1", file_part(fs::path(e1["source"].get<std::string>())));
    ASSERT_EQ(rv->status, 200) << rv->body;
    EXPECT_EQ(body(rv)["matches"][0]["id"], 1);
    EXPECT_NEAR(body(rv)["matches"][0]["score"].get<double>(), 1.0, 1e-4);
  }
  const std::string watch = "watch " + videos.at(0).string() + " --memory " + mdb.string() +
                            " --window 1 --stride 1 --batch 1 --model ";
  const testing::CliRun old = testing::run_episodic(watch + model.string());
  EXPECT_NE(old.code, 0) << old.out;
  EXPECT_NE(old.out.find(fp_b), std::string::npos) << "the refusal should name the memory's model:\n"
                                                   << old.out;
  EXPECT_EQ(MemoryStore::open(mdb).size(), clips);
  const testing::CliRun now = testing::run_episodic(watch + model_b.string());
  ASSERT_EQ(now.code, 0) << now.out;
  MemoryStore after = MemoryStore::open(mdb);
  EXPECT_GT(after.size(), clips);
  for (const Episode& e : after.list()) EXPECT_EQ(e.model_fingerprint, fp_b) << "episode " << e.id;
}

// A PostgreSQL memory whose server shuts down fast, and then crashes (an
// immediate stop), under a running `episodic serve`, for 3 s each time. The
// server keeps answering: /health at once, recalls from its snapshot or a 503
// `memory_unavailable` naming the memory while the database is away (never a
// dropped request, never a crash). It reconnects by itself, its follower
// learns an episode another robot commits after each restart, and every
// episode acknowledged before (through the server or outside it) is there.
TEST_F(Serve, PostgresMemoryRestartsAndCrashesUnderTheServer) {
  testing::PgServer::Options po;
  po.synchronous_commit = true;  // an acknowledged commit survives the crash
  testing::PgServer pg(po);
  const std::string url = pg.create_database("served");
  CopyOptions co;
  co.progress = false;
  ASSERT_EQ(copy_memory(db.string(), url, co).dest_episodes, clips);
  // A password in the connection string (the test server trusts local
  // connections and ignores it) must never be printed or answered.
  const std::string secret = "Not-Printed-42";
  Server s(url + "&password=" + secret, root / "pg-serve.log",
           {"--uploads-dir", (root / "pg-uploads").string()});
  auto c = s.client();
  const json e1 = body(c.Get("/v1/episodes/1?latent=true"));
  ASSERT_TRUE(e1.contains("latent")) << e1.dump();
  const json q = {{"latent", e1["latent"]}, {"top", 3}};
  ASSERT_EQ(c.Post("/v1/recall", q.dump(), "application/json")->status, 200);
  // Acknowledged through the server before the outages.
  std::vector<int64_t> acked;
  httplib::MultipartFormDataItems form = file_part(videos[0]);
  form.push_back({"source", "cam0/before-restart", "", ""});
  auto m = c.Post("/v1/episodes", form);
  ASSERT_EQ(m->status, 201) << m->body;
  acked.push_back(body(m)["episodes"][0]["id"]);
  int64_t episodes = clips + 1;

  std::map<int, int> statuses;  // of recalls during the outages
  for (const std::string mode : {"fast", "immediate"}) {
    SCOPED_TRACE("pg_ctl stop -m " + mode);
    pg.stop(mode);
    const auto t0 = Clock::now();
    bool memorised_during = false;
    while (Clock::now() - t0 < std::chrono::seconds(3)) {
      auto h = c.Get("/health");
      ASSERT_TRUE(h) << "the server stopped answering";
      EXPECT_EQ(h->status, 200);
      auto r = c.Post("/v1/recall", q.dump(), "application/json");
      ASSERT_TRUE(r) << "a recall got no answer during the outage";
      if (r->status == 503 && statuses[503] == 0) std::printf("503: %s\n", r->body.c_str());
      ++statuses[r->status];
      EXPECT_EQ(r->body.find(secret), std::string::npos) << r->body;
      if (r->status == 503) {
        EXPECT_EQ(error_code(r), "memory_unavailable") << r->body;
        EXPECT_EQ(r->get_header_value("Retry-After"), "1");
        EXPECT_NE(r->body.find("memory 'postgresql:///served"), std::string::npos) << r->body;
      } else {
        EXPECT_EQ(r->status, 200) << r->body;
      }
      if (!memorised_during) {  // a memorise is stored whole, or refused
        memorised_during = true;
        httplib::MultipartFormDataItems f = file_part(videos[1]);
        f.push_back({"source", "cam0/during-" + mode, "", ""});
        auto w = c.Post("/v1/episodes", f);
        ASSERT_TRUE(w);
        if (w->status == 201) {
          acked.push_back(body(w)["episodes"][0]["id"]);
          ++episodes;
        } else {
          EXPECT_EQ(w->status, 503) << w->body;
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    pg.start();
    // Back by itself: a recall answers again.
    const auto t1 = Clock::now();
    int status = 0;
    while (Clock::now() - t1 < std::chrono::seconds(15) && status != 200) {
      auto r = c.Post("/v1/recall", q.dump(), "application/json");
      status = r ? r->status : -1;
      if (status != 200) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    ASSERT_EQ(status, 200) << read_file(s.log);
    std::printf("-m %s: recall answers again %.2f s after the server started\n", mode.c_str(),
                std::chrono::duration<double>(Clock::now() - t1).count());
    // Another robot commits an episode: the follower learns it.
    {
      MemoryStore w = MemoryStore::open(url);
      NewEpisode e;
      e.source = "/robots/arm-b/after-" + mode + ".webm";
      e.clip_id = "after-" + mode;
      e.robot = "arm-b";
      e.latent = e1["latent"].get<std::vector<float>>();
      const auto ids = w.insert_batch({e});
      ASSERT_GT(ids.at(0), 0);
      acked.push_back(ids[0]);
      ++episodes;
    }
    const auto t2 = Clock::now();
    double seen = -1;
    while (Clock::now() - t2 < std::chrono::seconds(5)) {
      if (body(c.Get("/ready")).value("episodes", int64_t{0}) == episodes) {
        seen = std::chrono::duration<double>(Clock::now() - t2).count();
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ASSERT_GE(seen, 0) << "the follower never saw the episode committed after the restart; log:\n"
                       << read_file(s.log);
    std::printf("-m %s: follower saw the new episode after %.3f s\n", mode.c_str(), seen);
  }
  for (const auto& [st, n] : statuses) std::printf("recalls during the outages: %d x %d\n", n, st);
  EXPECT_GT(statuses[503], 0) << "no recall found the database away";
  int st = 0;
  EXPECT_EQ(waitpid(s.pid, &st, WNOHANG), 0) << "the server exited";
  for (int64_t id : acked)
    EXPECT_EQ(c.Get(("/v1/episodes/" + std::to_string(id)).c_str())->status, 200) << id;
  MemoryStore r = MemoryStore::open(url, MemoryStore::read_only());
  EXPECT_EQ(r.size(), episodes);
  EXPECT_EQ(r.integrity_check(), "ok");
  const std::string log = read_file(s.log);
  EXPECT_NE(log.find("episodic serve: lost the connection to memory"), std::string::npos) << log;
  EXPECT_NE(log.find("episodic serve: reconnected to memory"), std::string::npos) << log;
  EXPECT_EQ(log.find(secret), std::string::npos) << log;
  for (size_t at = log.find("episodic serve: "); at != std::string::npos;
       at = log.find("episodic serve: ", at + 1))
    std::printf("  %s\n", log.substr(at, log.find('\n', at) - at).c_str());
}

TEST_F(Serve, KillNineDuringUploadsKeepsEveryAcknowledgedEpisode) {
  const fs::path mdb = copy_db("kill.db");
  std::vector<int64_t> acked;
  std::mutex mu;
  pid_t killed = -1;
  {
    Server s(mdb, root / "kill.log");
    std::atomic<bool> stop{false};
    std::vector<std::thread> uploaders;
    for (int t = 0; t < 4; ++t)
      uploaders.emplace_back([&, t] {
        auto c = s.client();
        for (int i = 0; !stop && i < 1000; ++i) {
          httplib::MultipartFormDataItems f = file_part(videos[static_cast<size_t>(i) % videos.size()]);
          f.push_back({"source", "kill/" + std::to_string(t) + "/" + std::to_string(i), "", ""});
          auto r = c.Post("/v1/episodes", f);
          if (!r) return;  // the server is gone
          if (r->status == 201) {
            std::lock_guard<std::mutex> lk(mu);
            acked.push_back(body(r)["episodes"][0]["id"].get<int64_t>());
          }
        }
      });
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    killed = s.pid;
    s.kill9();
    stop = true;
    for (auto& u : uploaders) u.join();
  }
  ASSERT_FALSE(acked.empty());
  std::printf("kill -9: %zu acknowledged episodes before the kill\n", acked.size());
  EXPECT_EQ(MemoryStore::open(mdb, MemoryStore::read_only()).integrity_check(), "ok");
  Server again(mdb, root / "kill-again.log");
  auto c = again.client();
  for (int64_t id : acked)
    EXPECT_EQ(c.Get(("/v1/episodes/" + std::to_string(id)).c_str())->status, 200) << id;
  EXPECT_GE(body(c.Get("/ready"))["episodes"].get<int64_t>(), clips + static_cast<int64_t>(acked.size()));
  // The killed server's request files are gone once another server starts;
  // the running one's folder stays.
  EXPECT_FALSE(fs::exists(fs::temp_directory_path() / ("episodic-serve-" + std::to_string(killed))))
      << "the killed server's temporary folder is still there";
  EXPECT_TRUE(fs::exists(fs::temp_directory_path() / ("episodic-serve-" + std::to_string(again.pid))));
}

// Sends raw bytes on a fresh connection and reads what comes back (bounded).
std::string raw_request(int port, const std::string& bytes, bool half_close = true) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  timeval tv{2, 0};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
  std::string out;
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0) {
    ::send(fd, bytes.data(), bytes.size(), MSG_NOSIGNAL);
    if (half_close) ::shutdown(fd, SHUT_WR);
    char buf[4096];
    // Until one whole answer is in (a server may keep the connection open).
    for (ssize_t n; (n = ::recv(fd, buf, sizeof buf, 0)) > 0 && out.size() < 65536;) {
      out.append(buf, static_cast<size_t>(n));
      const size_t end = out.find("\r\n\r\n");
      if (end == std::string::npos) continue;
      std::smatch m;
      const std::string head = out.substr(0, end);
      static const std::regex len("[Cc]ontent-[Ll]ength: (\\d+)");
      if (std::regex_search(head, m, len) && out.size() >= end + 4 + std::stoul(m[1])) break;
    }
  }
  ::close(fd);
  return out;
}

TEST_F(Serve, FuzzedRequestsLeaveTheServerUpAndTheMemoryUnchanged) {
  const fs::path mdb = copy_db("fuzz.db");
  const std::string stamp = MemoryStore::open(mdb, MemoryStore::read_only()).content_stamp();
  Server s(mdb, root / "fuzz.log", {"--max-upload-mb", "1", "--api-key", "k", "--read-key", "r"});
  std::mt19937 rng(7);
  auto pick = [&](const std::vector<std::string>& v) { return v[rng() % v.size()]; };
  auto noise = [&](size_t n) {
    std::string b(n, '\0');
    for (auto& ch : b) ch = static_cast<char>(rng());
    return b;
  };
  const std::vector<std::string> methods = {"GET",   "POST",    "DELETE", "PUT",
                                            "PATCH", "OPTIONS", "HEAD",   "BREW"};
  const std::vector<std::string> paths = {"/v1/recall",
                                          "/v1/recall/batch",
                                          "/v1/episodes",
                                          "/v1/episodes/1",
                                          "/v1/episodes/1/frames/0.png",
                                          "/v1/episodes/abc",
                                          "/v1/predict",
                                          "/v1/act",
                                          "/v1/episodes/1/reconstruct",
                                          "/metrics",
                                          "/%00%ff",
                                          "/v1/recall?top=-1&pca=class-mean:0",
                                          "/v1/episodes?limit=99999999999999999999",
                                          "/" + std::string(3000, 'a')};
  const std::vector<std::string> keys = {"", "Authorization: Bearer r\r\n", "X-Api-Key: wrong\r\n",
                                         "Authorization: Bearer\r\n"};
  const std::vector<std::string> types = {"application/json",    "multipart/form-data; boundary=xyz",
                                          "multipart/form-data", "video/webm",
                                          "image/png",           "text/plain"};
  const std::string video = read_file(videos[0]);
  int answered = 0, well_formed = 0, well_formed_answered = 0;
  const int kRequests = 2500;
  for (int i = 0; i < kRequests; ++i) {
    std::string b;
    switch (rng() % 6) {
      case 0: b = noise(rng() % 300); break;
      case 1: b = "{\"latent\": [" + std::to_string(rng()) + ", \"x\"], \"top\": {}}"; break;
      case 2: b = video.substr(0, rng() % video.size()); break;
      case 3:
        b = "--xyz\r\nContent-Disposition: form-data; name=\"file\"; filename=\"a\"\r\n\r\n" +
            noise(rng() % 200);
        break;
      case 4: b = std::string("\x89PNG\r\n\x1a\n", 8) + noise(rng() % 100); break;
      default: b = "";
    }
    std::string req;
    bool proper = false;
    if (rng() % 10 == 0) {
      req = noise(rng() % 400);  // not HTTP at all
    } else {
      req = pick(methods) + " " + pick(paths) + " HTTP/1.1\r\nHost: 127.0.0.1\r\n" + pick(keys) +
            "Content-Type: " + pick(types) + "\r\n";
      const int len_kind = static_cast<int>(rng() % 5);
      if (len_kind == 0) req += "Content-Length: " + std::to_string(b.size() + rng() % 50) + "\r\n";
      else if (len_kind == 1) req += "Content-Length: -5\r\n";
      else if (len_kind == 2) req += "Transfer-Encoding: chunked\r\n";
      else req += "Content-Length: " + std::to_string(b.size()) + "\r\n", proper = true;
      req += "Connection: close\r\n\r\n" + b;
    }
    const std::string out = raw_request(s.port, req, !proper);
    const bool ok = out.rfind("HTTP/1.1 ", 0) == 0;
    answered += ok;
    well_formed += proper;
    well_formed_answered += proper && ok;
    if (proper && !ok) ADD_FAILURE() << "no answer to " << req.substr(0, 200);
  }
  // Every request with a right length is answered (others may be dropped).
  EXPECT_EQ(well_formed_answered, well_formed);
  EXPECT_GT(well_formed, kRequests / 4);
  std::printf("fuzz: %d requests, %d answered, %d well-formed all answered\n", kRequests, answered,
              well_formed);
  auto c = s.client();
  auto h = c.Get("/health");
  ASSERT_TRUE(h);
  EXPECT_EQ(h->status, 200);
  EXPECT_EQ(body(c.Get("/ready"))["episodes"], clips);
  EXPECT_EQ(MemoryStore::open(mdb, MemoryStore::read_only()).content_stamp(), stamp);
  EXPECT_EQ(MemoryStore::open(mdb, MemoryStore::read_only()).integrity_check(), "ok");
}

TEST_F(Serve, ARequestWhoseClientLeavesStops) {
  Server s(db, root / "gone.log");
  // A batch of many clips: the client sends it and hangs up at once.
  std::string boundary = "episodicboundary";
  std::string b;
  const std::string v = read_file(videos[0]);
  for (int i = 0; i < 60; ++i)
    b += "--" + boundary + "\r\nContent-Disposition: form-data; name=\"file\"; filename=\"c" +
         std::to_string(i) + ".webm\"\r\nContent-Type: video/webm\r\n\r\n" + v + "\r\n";
  b += "--" + boundary + "--\r\n";
  const std::string req =
      "POST /v1/recall/batch HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: multipart/form-data; boundary=" +
      boundary + "\r\nContent-Length: " + std::to_string(b.size()) + "\r\n\r\n" + b;
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(s.port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  ASSERT_EQ(::send(fd, req.data(), req.size(), MSG_NOSIGNAL), static_cast<ssize_t>(req.size()));
  ::close(fd);
  auto c = s.client();
  std::string m;
  for (int i = 0; i < 100; ++i) {
    m = c.Get("/metrics")->body;
    if (m.find("recall_batch\",status=\"499\"} 1") != std::string::npos) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_NE(m.find("episodic_http_cancelled_total 1"), std::string::npos) << m;
  EXPECT_NE(m.find("episodic_http_requests_total{endpoint=\"recall_batch\",status=\"499\"} 1"),
            std::string::npos)
      << m;
}

// 64 streams on two workers: they hold no worker, so requests are answered
// while they are open, and four clients memorising at once reach every one.
TEST_F(Serve, SixtyFourEventStreamsOnTwoWorkersSeeEveryMemorise) {
  const fs::path mdb = copy_db("streams.db");
  Server s(mdb, root / "streams.log", {"--threads", "2"});
  EventStreams streams(s.port, 64);
  for (int i = 0; i < streams.size(); ++i) ASSERT_EQ(streams.status(i), 200) << streams.text(i);

  auto c = s.client();
  c.set_read_timeout(20);
  auto h = c.Get("/health");
  ASSERT_TRUE(h);
  EXPECT_EQ(h->status, 200);
  auto rv = c.Post("/v1/recall?top=1", file_part(videos[0]));
  ASSERT_TRUE(rv);
  EXPECT_EQ(rv->status, 200) << rv->body;

  // Four clients memorise three episodes each (distinct sources), while a
  // fifth asks for /v1/health and the streams are read.
  constexpr int kClients = 4, kEach = 3;
  std::mutex mu;
  std::set<int64_t> memorised;
  std::atomic<int> failures{0}, writers_left{kClients}, health_ok{0}, health_failed{0};
  std::vector<std::thread> writers;
  for (int w = 0; w < kClients; ++w)
    writers.emplace_back([&, w] {
      auto wc = s.client();
      wc.set_read_timeout(60);
      for (int k = 0; k < kEach; ++k) {
        // A clip of its own: two uploads of one file at once race where it is kept.
        auto form = file_part(videos[static_cast<size_t>(w * kEach + k) % videos.size()]);
        form.push_back({"source", "client-" + std::to_string(w) + "/take-" + std::to_string(k), "", ""});
        auto r = wc.Post("/v1/episodes", form);
        std::lock_guard<std::mutex> lk(mu);
        if (!r || r->status != 201) {
          ADD_FAILURE() << "memorise: " << (r ? std::to_string(r->status) + " " + r->body : "no answer");
          ++failures;
          continue;
        }
        memorised.insert(body(r)["episodes"][0]["id"].get<int64_t>());
      }
      --writers_left;
    });
  std::thread health([&] {
    auto hc = s.client();
    hc.set_read_timeout(20);
    while (writers_left > 0) {
      auto r = hc.Get("/health");
      (r && r->status == 200 ? health_ok : health_failed)++;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  });
  while (writers_left > 0) streams.read_for(std::chrono::milliseconds(50));
  for (auto& t : writers) t.join();
  health.join();
  EXPECT_EQ(failures.load(), 0);
  EXPECT_EQ(health_failed.load(), 0);
  EXPECT_GT(health_ok.load(), 0);
  ASSERT_EQ(memorised.size(), static_cast<size_t>(kClients * kEach));

  // Every stream sees every memorised episode, and the same seqs.
  auto covered = [&](int i) {
    const std::set<int64_t> got = streams.ids(i);
    return std::includes(got.begin(), got.end(), memorised.begin(), memorised.end());
  };
  const auto t0 = Clock::now();
  for (bool all = false; !all && Clock::now() - t0 < std::chrono::seconds(20);) {
    streams.read_for(std::chrono::milliseconds(100));
    all = true;
    for (int i = 0; i < streams.size(); ++i) all = all && covered(i);
  }
  const std::set<int64_t> seqs = streams.seqs(0);
  EXPECT_FALSE(seqs.empty());
  for (int i = 0; i < streams.size(); ++i) {
    EXPECT_TRUE(covered(i)) << "stream " << i << ":\n" << streams.text(i);
    EXPECT_EQ(streams.seqs(i), seqs) << "stream " << i;
    EXPECT_FALSE(streams.ended(i)) << "stream " << i;
  }

  // SIGTERM with the 64 streams parked: the server ends them and exits.
  ::kill(s.pid, SIGTERM);
  int st = -1;
  bool exited = false;
  for (int i = 0; i < 200 && !exited; ++i) {
    exited = waitpid(s.pid, &st, WNOHANG) == s.pid;
    if (!exited) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_TRUE(exited) << "serve did not stop within 10 s of SIGTERM with 64 streams open";
  s.pid = -1;
  EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << st << "\n" << read_file(s.log);
}

// Above --max-event-streams a stream is 503; one whose client leaves frees its slot.
TEST_F(Serve, AStreamWhoseClientLeavesFreesItsSlot) {
  Server s(db, root / "slots.log", {"--threads", "2", "--max-event-streams", "8"});
  EventStreams streams(s.port, 8);
  for (int i = 0; i < 8; ++i) ASSERT_EQ(streams.status(i), 200) << streams.text(i);
  auto c = s.client();
  auto full = c.Get("/v1/events");
  ASSERT_TRUE(full);
  EXPECT_EQ(full->status, 503);
  EXPECT_EQ(error_code(full), "too_many_streams");

  streams.close(3);
  bool served = false;
  for (int i = 0; i < 50 && !served; ++i) {  // freed at its next keep-alive (about a second)
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    streams.open_one();
    const int k = streams.size() - 1;
    for (int j = 0; j < 50 && streams.status(k) == 0; ++j) streams.read_for(std::chrono::milliseconds(20));
    served = streams.status(k) == 200;
    if (!served) streams.close(k);
  }
  EXPECT_TRUE(served) << "no stream slot came free after a client left";
  EXPECT_EQ(c.Get("/health")->status, 200);
}

// The old way, kept to compare: each stream holds a worker; a stop still ends them.
TEST_F(Serve, ThreadPerConnectionStreamsEndWhenTheServerStops) {
  Server s(db, root / "threads.log", {"--threads", "3", "--thread-per-connection"});
  EventStreams streams(s.port, 2);
  for (int i = 0; i < 2; ++i) ASSERT_EQ(streams.status(i), 200) << streams.text(i);
  EXPECT_EQ(s.client().Get("/health")->status, 200);  // the third worker
  ::kill(s.pid, SIGTERM);
  int st = -1;
  bool exited = false;
  for (int i = 0; i < 200 && !exited; ++i) {
    exited = waitpid(s.pid, &st, WNOHANG) == s.pid;
    if (!exited) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  ASSERT_TRUE(exited) << "serve did not stop within 10 s of SIGTERM with 2 streams open";
  s.pid = -1;
  EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << st;
  streams.read_for(std::chrono::milliseconds(100));
  EXPECT_TRUE(streams.ended(0) && streams.ended(1));
}

}  // namespace
}  // namespace episodic
