// MemoryService in process: one served `act` on a segmented episode loads
// the model once (the service's own), and recalls once; alerts against
// episodes another writer commits; the same clip memorised by several
// requests at once is kept and stored for each.
#include "service/memory_service.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>
#include <thread>

#include "memory/episode_encoder.h"
#include "memory/testing/test_data.h"
#include "testing/temp_dir.h"
#include "video/clip.h"

namespace episodic {
namespace {
namespace fs = std::filesystem;

std::string bytes_of(const fs::path& f) {
  std::ifstream in(f, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(MemoryServiceAct, OneServedActLoadsTheModelOnceAndActsOnTheRecalledSegment) {
  const fs::path root = testing::temp_dir("service-act");
  write_synth_dataset(testing::small_synth(root / "synth", 1, 0));
  const fs::path model = testing::save_random_model(root / "tiny.pt", 1);
  const fs::path db = root / "memory.db";
  MemoryStore::create_or_open(db, EpisodeEncoder::load(model).memory_header());
  std::vector<fs::path> videos;
  for (const auto& f : fs::directory_iterator(root / "synth" / "20bn-something-something-v2"))
    videos.push_back(f.path());
  std::sort(videos.begin(), videos.end());
  ASSERT_GE(videos.size(), 4u);

  const int64_t before = EpisodeEncoder::loads();
  service::ServiceOptions o;
  o.memory = db;
  o.model = model;
  o.temp_dir = root / "tmp";
  auto svc = service::MemoryService::open(o);
  const service::Cancelled never = [] { return false; };
  // Every episode a segment of its video: act must read that segment.
  service::TempDir up(root / "up");
  std::vector<service::NewUpload> ups;
  for (size_t i = 0; i < videos.size(); ++i) {
    fs::create_directories(up.path() / std::to_string(i));
    service::NewUpload u;
    u.upload = service::Upload::from_bytes(bytes_of(videos[i]), videos[i].filename().string(),
                                           up.path() / std::to_string(i));
    u.source = videos[i].string();
    u.label = "clip" + std::to_string(i);
    u.start_s = 0.0;
    u.end_s = 1.0;
    ups.push_back(std::move(u));
  }
  ASSERT_EQ(svc->memorize(ups, never).size(), videos.size());

  // The scene: the first frame of a stored clip.
  SampleOptions so;
  so.frames = 1, so.width = so.height = 32;
  const Clip first = read_clip(videos[0], so);
  cv::Mat rgb(first.height, first.width, CV_8UC3, const_cast<uint8_t*>(first.frame(0))), bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  std::vector<uchar> png;
  cv::imencode(".png", bgr, png);
  fs::create_directories(up.path() / "scene");
  const service::Upload scene = service::Upload::from_bytes(std::string(png.begin(), png.end()), "scene.png",
                                                            up.path() / "scene");
  const nlohmann::json j = svc->act(scene, {}, never);

  EXPECT_EQ(EpisodeEncoder::loads() - before, 1) << "one served act request loads the model once";
  ASSERT_TRUE(j["episode"]["id"].is_number());
  EXPECT_EQ(j["episode"]["start_s"], 0.0);
  EXPECT_EQ(j["episode"]["end_s"], 1.0);
  EXPECT_EQ(j["episode"]["frames_read"], 12);  // 1 s at 12 fps: the segment, not the whole clip
  EXPECT_EQ(j["episode"]["label"].get<std::string>().rfind("clip", 0), 0u);
  EXPECT_TRUE(j["episode"].contains("robot"));
  EXPECT_FALSE(j.contains("recall") && j["recall"].contains("memory"));  // not reopened by the pipeline
  EXPECT_GT(j["trajectory"].size(), 2u);
  svc.reset();
  std::error_code ec;
  fs::remove_all(root, ec);
}

// Alerts against episodes another writer commits (the poller's path): one
// event per (alert, new episode) match with the cosine score, none for an
// episode out of the alert's scope or below its threshold; errors by code.
TEST(MemoryServiceAlerts, EpisodesCommittedElsewhereAreCheckedOnceAgainstEachAlert) {
  const fs::path root = testing::temp_dir("service-alerts");
  const fs::path model = testing::save_random_model(root / "tiny.pt", 1);
  const fs::path db = root / "memory.db";
  const MemoryHeader h = EpisodeEncoder::load(model).memory_header();
  MemoryStore other = MemoryStore::create_or_open(db, h);  // "another process"
  const size_t dim = static_cast<size_t>(h.latent_dim);
  auto axis = [&](size_t k, float rest = 0) {
    std::vector<float> v(dim, rest);
    v[k] = 1;
    return v;
  };
  auto episode = [&](const std::string& source, std::vector<float> latent, const std::string& label) {
    NewEpisode e;
    e.source = source;
    e.clip_id = source;
    e.label = label;
    e.latent = std::move(latent);
    return e;
  };
  other.insert_batch({episode("/old/0", axis(0), "")});  // before any alert: never announced

  service::ServiceOptions o;
  o.memory = db;
  o.model = model;
  o.temp_dir = root / "tmp";
  o.poll_ms = 50;
  auto svc = service::MemoryService::open(o);
  const service::Cancelled never = [] { return false; };
  int64_t after = 0;
  svc->wait_events(INT64_MAX, 0, &after);

  service::NewAlert a;
  a.name = "x-axis";
  a.min_score = 0.9;
  a.episode = 1;  // its latent is axis 0
  EXPECT_EQ(svc->add_alert(a, never).query, "episode 1");
  Alert scoped;
  scoped.name = "door";
  scoped.latent = axis(1);
  scoped.model_fingerprint = h.model_fingerprint;
  scoped.min_score = 0.5;
  scoped.label = "door";
  ASSERT_TRUE(other.add_alert(scoped));  // saved elsewhere while the service runs

  std::vector<float> near_x = axis(0);
  near_x[1] = 0.1f;  // cosine 1 / sqrt(1.01) with axis 0
  const std::vector<int64_t> ids = other.insert_batch(
      {episode("/new/near-x", near_x, ""), episode("/new/y-wave", axis(1), "wave"),
       episode("/new/y-door", axis(1), "door"), episode("/new/z", axis(2), "door")});
  svc->refresh();
  std::vector<service::MemoryEvent> alerts;
  for (const auto& e : svc->wait_events(after, 2000, nullptr))
    if (e.type == "alert") alerts.push_back(e);
  ASSERT_EQ(alerts.size(), 2u);
  EXPECT_EQ(alerts[0].alert, "x-axis");
  EXPECT_EQ(alerts[0].ids, std::vector<int64_t>{ids[0]});
  EXPECT_NEAR(alerts[0].score, 1 / std::sqrt(1.01), 1e-6);
  EXPECT_EQ(alerts[0].min_score, 0.9);
  ASSERT_TRUE(alerts[0].episode);
  EXPECT_EQ(alerts[0].episode->source, "/new/near-x");
  EXPECT_EQ(alerts[1].alert, "door");
  EXPECT_EQ(alerts[1].ids, std::vector<int64_t>{ids[2]});  // y-wave is out of scope, z is orthogonal
  EXPECT_NEAR(alerts[1].score, 1.0, 1e-6);
  EXPECT_EQ(svc->alerts().size(), 2u);

  auto code_of = [&](const service::NewAlert& x) {
    try {
      svc->add_alert(x, never);
    } catch (const service::ServiceError& e) {
      return std::to_string(e.status) + " " + e.code;
    }
    return std::string("saved");
  };
  EXPECT_EQ(code_of(a), "409 alert_exists");
  service::NewAlert bad = a;
  bad.name = "far";
  bad.min_score = -2;
  EXPECT_EQ(code_of(bad), "400 bad_parameter");
  bad.min_score = 0.5;
  bad.episode = 999;
  EXPECT_EQ(code_of(bad), "404 unknown_episode");
  EXPECT_TRUE(svc->remove_alert("door"));
  EXPECT_FALSE(svc->remove_alert("door"));
  EXPECT_EQ(other.alerts().size(), 1u);
  svc.reset();
  std::error_code ec;
  fs::remove_all(root, ec);
}

TEST(MemoryServiceMemorise, TheSameClipFromSeveralRequestsAtOnceIsStoredForEach) {
  const fs::path root = testing::temp_dir("service-same");
  write_synth_dataset(testing::small_synth(root / "synth", 1, 0));
  const fs::path model = testing::save_random_model(root / "tiny.pt", 1);
  const fs::path db = root / "memory.db";
  MemoryStore::create_or_open(db, EpisodeEncoder::load(model).memory_header());
  fs::path video;
  for (const auto& f : fs::directory_iterator(root / "synth" / "20bn-something-something-v2"))
    if (video.empty() || f.path() < video) video = f.path();
  service::ServiceOptions o;
  o.memory = db;
  o.model = model;
  o.temp_dir = root / "tmp";
  auto svc = service::MemoryService::open(o);
  const service::Cancelled never = [] { return false; };
  const std::string bytes = bytes_of(video);
  const int requests = 6;
  std::vector<std::string> errors(requests);
  std::vector<size_t> stored(requests, 0);
  std::vector<std::thread> clients;
  for (int r = 0; r < requests; ++r)
    clients.emplace_back([&, r] {
      try {
        const fs::path dir = root / "up" / std::to_string(r);
        fs::create_directories(dir);
        service::NewUpload u;
        u.upload = service::Upload::from_bytes(bytes, video.filename().string(), dir);
        u.source = "robot-" + std::to_string(r) + "/" + video.filename().string();  // one episode each
        stored[static_cast<size_t>(r)] = svc->memorize({u}, never).size();
      } catch (const std::exception& e) {
        errors[static_cast<size_t>(r)] = e.what();
      }
    });
  for (auto& t : clients) t.join();
  for (int r = 0; r < requests; ++r) {
    EXPECT_EQ(errors[static_cast<size_t>(r)], "") << "request " << r;
    EXPECT_EQ(stored[static_cast<size_t>(r)], 1u) << "request " << r;
  }
  EXPECT_EQ(MemoryStore::open(db).size(), requests);
  size_t kept = 0;
  for (const auto& f : fs::recursive_directory_iterator(db.string() + ".uploads")) {
    const std::string name = f.path().filename().string();
    EXPECT_EQ(name.find(".tmp"), std::string::npos) << "left behind: " << f.path();
    kept += f.is_regular_file() && f.path().extension() == video.extension();
  }
  EXPECT_EQ(kept, 1u) << "one kept copy of the clip";
  svc.reset();
  std::error_code ec;
  fs::remove_all(root, ec);
}

}  // namespace
}  // namespace episodic
