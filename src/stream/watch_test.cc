// `episodic watch` end to end with the tiny model (random weights) on long
// synthetic videos: what is stored (the memorize schema and key, the same
// latent memorize gives for that segment), surprise cutting, SIGTERM and
// SIGKILL with a resume that loses nothing and stores nothing twice, and a
// live TCP stream served by ffmpeg (the camera stand-in) that disconnects and
// is reconnected.
#include <gtest/gtest.h>
#include <signal.h>

#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <fstream>
#include <set>
#include <sstream>
#include <algorithm>
#include <cstdio>
#include <thread>

#include "data/synth_long.h"
#include "memory/memory_store.h"
#include "memory/testing/test_data.h"
#include "model/checkpoint.h"
#include "stream/watch.h"
#include "testing/episodic_cli.h"
#include "testing/process.h"
#include "testing/temp_dir.h"
#include "util/error.h"
#include "video/frame_sequence.h"
#include "video/video_writer.h"

namespace episodic {
namespace {
namespace fs = std::filesystem;

using testing::free_port;
using testing::wait_exit;

// Starts a program, stdout to `log` and stderr to `log`.err.
pid_t spawn(const std::vector<std::string>& args, const fs::path& log) {
  testing::SpawnOptions o;
  o.log = log;
  o.err_log = log.string() + ".err";
  return testing::spawn_process(args, o);
}

std::string slurp(const fs::path& p) { return testing::read_log(p); }

using testing::stored;

std::set<std::pair<double, double>> segments(const fs::path& db) {
  std::set<std::pair<double, double>> s;
  for (const auto& e : MemoryStore::open(db, MemoryStore::read_only()).list())
    s.insert({*e.start_s, *e.end_s});
  return s;
}

std::vector<std::string> watch_args(const std::vector<std::string>& more) {
  std::vector<std::string> a = {testing::episodic_binary().string(), "--threads", "1", "watch"};
  a.insert(a.end(), more.begin(), more.end());
  return a;
}

class Watch : public ::testing::Test {
 protected:
  static fs::path root, model, long_video, long_csv;
  static void SetUpTestSuite() {
    root = testing::temp_dir("watch");
    SynthLongOptions o;
    o.out = root / "long";
    o.clips = 24;
    o.width = o.height = 32;
    o.min_frames = 12;
    o.max_frames = 24;
    const auto s = write_synth_long(o);
    long_video = s.videos.at(0);
    long_csv = root / "long" / "long-000.csv";
    model = testing::save_random_model(root / "tiny.pt", 1);
  }
  static void TearDownTestSuite() {
    std::error_code ec;
    fs::remove_all(root, ec);
  }
};
fs::path Watch::root, Watch::model, Watch::long_video, Watch::long_csv;

TEST_F(Watch, WindowsAreStoredAsMemorizeStoresSegmentsAndNeverTwice) {
  EpisodeEncoder enc = EpisodeEncoder::load(model);
  const fs::path db = root / "windows.db";
  WatchOptions opt;
  opt.window_s = 2.0;
  opt.progress = false;
  opt.robot = "arm-c";
  std::vector<WatchEpisode> seen;
  opt.on_episode = [&](const WatchEpisode& e) { seen.push_back(e); };
  const WatchStats st = watch(long_video.string(), enc, db, opt);
  const double length = read_synth_long_csv(long_csv).back().end_s;
  // Windows [k, k + 2) every second that fit in the video.
  const int64_t want = static_cast<int64_t>(std::floor(length - 2.0 + 1e-6)) + 1;
  EXPECT_EQ(st.stored, want);
  EXPECT_EQ(st.skipped, 0);
  EXPECT_NEAR(st.stream_s, length, 2e-3);
  ASSERT_EQ(static_cast<int64_t>(seen.size()), want);
  MemoryStore s = MemoryStore::open(db, MemoryStore::read_only());
  EXPECT_EQ(s.size(), want);
  const auto e = s.get(seen[3].id, true);
  ASSERT_TRUE(e);
  EXPECT_EQ(e->source, fs::absolute(long_video).lexically_normal().string());
  EXPECT_DOUBLE_EQ(*e->start_s, 3.0);
  EXPECT_DOUBLE_EQ(*e->end_s, 5.0);
  EXPECT_EQ(e->key_frames.size(), 3u);
  EXPECT_EQ(e->robot, "arm-c");        // provenance, as memorize --robot stores it
  EXPECT_EQ(seen[3].start_frame, 36);  // 12 fps
  EXPECT_EQ(seen[3].end_frame, 60);
  EXPECT_EQ(e->start_frame, std::optional<int64_t>(36));  // stored (schema 3)
  EXPECT_EQ(e->end_frame, std::optional<int64_t>(60));
  // The latent is the one memorize stores for that segment (up to the float
  // rounding of another batch size), under memorize's key.
  SampleOptions so = enc.sample_options();
  so.start_s = 3.0;
  so.end_s = 5.0;
  const auto latent = enc.encode(read_clip(long_video, so));
  ASSERT_EQ(latent.size(), e->latent.size());
  for (size_t i = 0; i < latent.size(); ++i)
    EXPECT_NEAR(latent[i], e->latent[i], 1e-5 + 1e-5 * std::fabs(latent[i]));
  EXPECT_TRUE(s.contains(source_key(e->source, 3.0, 5.0)));
  // Watching again stores nothing twice.
  seen.clear();
  const WatchStats again = watch(long_video.string(), enc, db, opt);
  EXPECT_EQ(again.stored, 0);
  EXPECT_GT(again.resumed_from_s, length - 2.5);
  EXPECT_EQ(MemoryStore::open(db, MemoryStore::read_only()).size(), want);
}

// watch --recall --json announces a saved alert (memory watch-for) as a
// {"type":"alert"} line right after the episode line of each new episode
// that matches it, and for no other: a copy of the video under another name
// matches in the segment the alert was saved from.
TEST_F(Watch, RecallPrintsAnAlertLineForEachNewEpisodeThatMatches) {
  EpisodeEncoder enc = EpisodeEncoder::load(model);
  const fs::path db = root / "alerts.db";
  WatchOptions opt;
  opt.window_s = 2.0;
  opt.progress = false;
  watch(long_video.string(), enc, db, opt);
  const LatentTable t = MemoryStore::open(db, MemoryStore::read_only()).latents();
  int64_t query_id = -1;
  for (const Episode& e : MemoryStore::open(db, MemoryStore::read_only()).list())
    if (*e.start_s == 3.0) query_id = e.id;
  ASSERT_GT(query_id, 0);
  // The threshold: half-way between 1 and the best other window's cosine.
  auto row = [&](int64_t id) {
    const size_t i = std::find(t.ids.begin(), t.ids.end(), id) - t.ids.begin();
    return std::vector<float>(t.data.begin() + i * t.dim, t.data.begin() + (i + 1) * t.dim);
  };
  auto cosine = [](const std::vector<float>& a, const std::vector<float>& b) {
    double d = 0, na = 0, nb = 0;
    for (size_t i = 0; i < a.size(); ++i) d += a[i] * b[i], na += a[i] * a[i], nb += b[i] * b[i];
    return d / std::sqrt(na * nb);
  };
  const std::vector<float> q = row(query_id);
  double best_other = -1;
  for (int64_t id : t.ids)
    if (id != query_id) best_other = std::max(best_other, cosine(q, row(id)));
  ASSERT_LT(best_other, 1 - 1e-6) << "the tiny model gives two windows the same direction";
  const double min_score = (1 + best_other) / 2;
  char ms[32];
  std::snprintf(ms, sizeof ms, "%.9f", min_score);
  const testing::CliRun saved = testing::run_episodic("memory watch-for " + db.string() +
                                                      " again --episode " + std::to_string(query_id) +
                                                      " --min-score " + ms);
  ASSERT_EQ(saved.code, 0) << saved.out;

  const fs::path copy = root / ("again" + long_video.extension().string());
  fs::copy_file(long_video, copy, fs::copy_options::overwrite_existing);
  const pid_t w = spawn(watch_args({copy.string(), "--model", model.string(), "--memory", db.string(),
                                    "--window", "2", "--json", "--recall", "--top", "1"}),
                        root / "alerts.log");
  ASSERT_EQ(wait_exit(w), 0) << slurp(root / "alerts.log.err");
  std::vector<nlohmann::json> lines;
  std::istringstream in(slurp(root / "alerts.log"));
  for (std::string l; std::getline(in, l);)
    if (!l.empty()) lines.push_back(nlohmann::json::parse(l));
  int alerts = 0, episodes = 0;
  for (size_t i = 0; i < lines.size(); ++i) {
    if (lines[i]["type"] == "episode") ++episodes;
    if (lines[i]["type"] != "alert") continue;
    ++alerts;
    const auto& a = lines[i];
    EXPECT_EQ(a["alert"], "again");
    EXPECT_NEAR(a["score"].get<double>(), 1.0, 1e-5) << a.dump();
    EXPECT_GE(a["score"].get<double>(), a["min_score"].get<double>());
    EXPECT_EQ(a["source"], fs::absolute(copy).lexically_normal().string());
    EXPECT_DOUBLE_EQ(a["start_s"].get<double>(), 3.0);
    ASSERT_GT(i, 0u);
    EXPECT_EQ(lines[i - 1]["type"], "episode");  // right after its episode
    EXPECT_EQ(lines[i - 1]["id"], a["id"]);
    EXPECT_TRUE(lines[i - 1]["stored"].get<bool>());
  }
  EXPECT_EQ(alerts, 1) << slurp(root / "alerts.log");
  EXPECT_EQ(episodes, static_cast<int>(t.size()));
}

TEST_F(Watch, SurpriseEpisodesTileTheStreamWithinTheirLengths) {
  EpisodeEncoder enc = EpisodeEncoder::load(model);
  WatchOptions opt;
  opt.cut = "surprise";
  opt.window_s = 2.0;
  opt.progress = false;
  opt.surprise.min_episode_s = 1.0;
  opt.surprise.max_episode_s = 4.0;
  std::vector<double> probes;
  opt.on_probe = [&](double t, double e) {
    probes.push_back(t);
    EXPECT_TRUE(std::isfinite(e) && e >= 0);
  };
  std::vector<WatchEpisode> seen;
  opt.on_episode = [&](const WatchEpisode& e) { seen.push_back(e); };
  const WatchStats st = watch(long_video.string(), enc, root / "surprise.db", opt);
  const double length = read_synth_long_csv(long_csv).back().end_s;
  ASSERT_GE(seen.size(), 3u);
  EXPECT_EQ(st.stored, static_cast<int64_t>(seen.size()));
  EXPECT_NEAR(probes.front(), 1.0, 1e-9);  // the first probe window [0, 2) is centred on 1 s
  EXPECT_NEAR(probes[1] - probes[0], 0.25, 1e-9);
  EXPECT_DOUBLE_EQ(seen.front().start_s, 0.0);
  EXPECT_NEAR(seen.back().end_s, length, 2e-3);  // WebM times are in ms
  for (size_t i = 0; i < seen.size(); ++i) {
    const double len = seen[i].end_s - seen[i].start_s;
    if (i + 1 < seen.size()) EXPECT_GE(len, 1.0 - 1e-9);  // the last ends with the stream
    EXPECT_LE(len, 4.0 + 1e-9);
    if (i > 0) EXPECT_DOUBLE_EQ(seen[i].start_s, seen[i - 1].end_s);
  }
}

TEST_F(Watch, SigtermAndSigkillThenResumeLoseNothingAndStoreNothingTwice) {
  const std::vector<std::string> common = {long_video.string(), "--model", model.string(), "--window", "1",
                                           "--stride",          "0.25",    "--batch",      "1"};
  // The reference: one uninterrupted run.
  const fs::path ref = root / "ref.db";
  {
    auto a = common;
    a.insert(a.end(), {"--memory", ref.string()});
    ASSERT_EQ(wait_exit(spawn(watch_args(a), root / "ref.log")), 0) << slurp(root / "ref.log.err");
  }
  const auto want = segments(ref);
  ASSERT_GT(want.size(), 30u);

  const fs::path db = root / "interrupted.db";
  auto a = common;
  a.insert(a.end(), {"--memory", db.string()});
  int killed_mid_way = 0;
  for (int sig : {SIGTERM, SIGKILL}) {
    const int64_t before = stored(db);
    const pid_t pid = spawn(watch_args(a), root / "run.log");
    ASSERT_GT(pid, 0);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (stored(db) < before + 3 && std::chrono::steady_clock::now() < deadline)
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    ::kill(pid, sig);
    const int rc = wait_exit(pid);
    if (sig == SIGTERM) {
      EXPECT_EQ(rc, 0) << slurp(root / "run.log.err");
      if (slurp(root / "run.log").find("(stopped)") != std::string::npos) ++killed_mid_way;
    } else if (rc == 128 + SIGKILL) {
      ++killed_mid_way;
    }
    EXPECT_EQ(MemoryStore::open(db, MemoryStore::read_only()).integrity_check(), "ok");
    // Whatever was stored is a subset of the reference: complete episodes only.
    for (const auto& s : segments(db)) EXPECT_TRUE(want.count(s)) << s.first << "-" << s.second;
  }
  EXPECT_GE(killed_mid_way, 1) << "neither signal arrived before the run ended";
  ASSERT_EQ(wait_exit(spawn(watch_args(a), root / "resume.log")), 0) << slurp(root / "resume.log.err");
  EXPECT_NE(slurp(root / "resume.log").find("resumed at"), std::string::npos) << slurp(root / "resume.log");
  EXPECT_EQ(segments(db), want);
  EXPECT_EQ(stored(db), static_cast<int64_t>(want.size()));
}

TEST_F(Watch, LiveStreamInRealTimeWithAReconnect) {
  // The camera stand-in: ffmpeg serves a clip in real time over TCP on
  // 127.0.0.1 (MPEG-TS), twice; watch reads it live, is cut off when the
  // first server ends, reconnects to the second, and ends when no server
  // comes back within --reconnect-timeout.
  const fs::path part = root / "part.webm";
  {
    ReadFramesOptions ro;
    ro.fit_width = ro.fit_height = 32;
    ro.end_s = 3.0;
    VideoWriteOptions w;
    w.fps = 12;
    write_video(part, to_clip(read_all_frames(long_video, ro)), w);
  }
  const int port = free_port();
  const std::string url = "tcp://127.0.0.1:" + std::to_string(port);
  auto serve = [&](const std::string& log) {
    return spawn({ffmpeg_binary(), "-nostdin", "-loglevel", "error", "-re", "-i", part.string(), "-c:v",
                  "mpeg2video", "-q:v", "3", "-f", "mpegts", url + "?listen=1"},
                 root / log);
  };
  pid_t server = serve("ffmpeg1.log");
  ASSERT_GT(server, 0);
  const fs::path db = root / "live.db";
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t w = spawn(watch_args({url, "--model", model.string(), "--memory", db.string(), "--window", "1",
                                    "--json", "--reconnect-timeout", "3", "--recall"}),
                        root / "live.log");
  ASSERT_GT(w, 0);
  EXPECT_EQ(wait_exit(server), 0) << slurp(root / "ffmpeg1.log.err");
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  server = serve("ffmpeg2.log");
  EXPECT_EQ(wait_exit(server), 0) << slurp(root / "ffmpeg2.log.err");
  ASSERT_EQ(wait_exit(w), 0) << slurp(root / "live.log.err");
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_GT(wall, 6.0);  // two 3 s streams in real time

  std::vector<nlohmann::json> lines;
  std::istringstream in(slurp(root / "live.log"));
  for (std::string l; std::getline(in, l);)
    if (!l.empty()) lines.push_back(nlohmann::json::parse(l));
  ASSERT_FALSE(lines.empty());
  const auto& sum = lines.back();
  ASSERT_EQ(sum["type"], "summary") << sum.dump();
  EXPECT_EQ(sum["reconnects"].get<int>(), 1) << sum.dump();
  EXPECT_GE(sum["frames"].get<int>(), 60) << sum.dump();  // 2 × 36 frames, a few may be lost at a reconnect
  EXPECT_NEAR(sum["real_time_factor"].get<double>(), 1.0, 0.35)
      << sum.dump();  // a live source runs in real time
  const double now = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch())
                         .count();
  int episodes = 0;
  for (const auto& j : lines) {
    if (j["type"] != "episode") continue;
    ++episodes;
    EXPECT_EQ(j["source"], url);
    EXPECT_TRUE(j["stored"].get<bool>());
    EXPECT_NEAR(j["start_s"].get<double>(), now, 60.0);  // UNIX time
    // Recall never answers with the stream's own episodes.
    for (const auto& m : j["matches"]) EXPECT_NE(m["source"], url);
  }
  EXPECT_GE(episodes, 4);
  EXPECT_EQ(stored(db), episodes);
}

}  // namespace
}  // namespace episodic
