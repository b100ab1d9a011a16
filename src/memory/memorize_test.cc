// The encode path end to end with the `tiny` model (random weights) on a tiny
// synthetic dataset: memorise (resume, skip), recall by clip and still image
// (library and CLI), fingerprint refusal, reconstruct/predict outputs, a real
// SIGKILL of a memorising process, and recall while another process memorises.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <thread>

#include "data/synth.h"
#include "memory/memorize.h"
#include "memory/recall.h"
#include "memory/reencode.h"
#include "memory/testing/pg_server.h"
#include "memory/testing/test_data.h"
#include "model/checkpoint.h"
#include "testing/episodic_cli.h"
#include "testing/temp_dir.h"
#include "util/error.h"

namespace episodic {
namespace {

namespace fs = std::filesystem;

using testing::CliRun;

CliRun run_cli(const std::string& args) {
  testing::CliOptions o;
  o.threads = 1;
  return testing::run_episodic(args, o);
}

pid_t spawn_cli(const std::vector<std::string>& args, const fs::path& log) {
  return testing::spawn_episodic(args, log, /*threads=*/1);
}

using testing::stored;

std::string read_text(const fs::path& f) {
  std::ifstream in(f);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// Shared fixture: one dataset, two tiny models, made once per test binary.
class Memorize : public ::testing::Test {
 protected:
  static fs::path root;
  static fs::path data, model_a, model_b;
  static int64_t clips;

  static void SetUpTestSuite() {
    root = testing::temp_dir("memorize");
    auto s = write_synth_dataset(testing::small_synth(data = root / "synth", 2, 1));
    clips = s.train + s.validation;
    model_a = testing::save_random_model(root / "tiny-a.pt", 1);
    model_b = testing::save_random_model(root / "tiny-b.pt", 2);
  }
  static void TearDownTestSuite() {
    std::error_code ec;
    fs::remove_all(root, ec);
  }
  static fs::path first_video() {
    std::vector<fs::path> v;
    for (const auto& f : fs::directory_iterator(data / "20bn-something-something-v2")) v.push_back(f.path());
    std::sort(v.begin(), v.end());
    return v.at(0);
  }
};
fs::path Memorize::root, Memorize::data, Memorize::model_a, Memorize::model_b;
int64_t Memorize::clips = 0;

TEST_F(Memorize, LibraryMemorizeRecallStillAndResume) {
  const fs::path db = root / "lib.db";
  EpisodeEncoder enc = EpisodeEncoder::load(model_a);
  MemorizeOptions opt;
  opt.batch_size = 8;
  opt.progress = false;
  MemorizeStats st = memorize({data}, enc, db, opt);
  EXPECT_EQ(st.stored, clips);
  EXPECT_EQ(st.skipped, 0);
  EXPECT_TRUE(st.failed.empty());
  MemorizeStats again = memorize({data}, enc, db, opt);
  EXPECT_EQ(again.stored, 0);
  EXPECT_EQ(again.skipped, clips);

  MemoryStore s = MemoryStore::open(db);
  EXPECT_EQ(s.size(), clips);
  EXPECT_EQ(s.header().latent_dim, preset("tiny").latent_dim());
  EXPECT_EQ(s.header().model_fingerprint, enc.fingerprint());
  auto e = s.get(1, true);
  ASSERT_TRUE(e);
  EXPECT_FALSE(e->label.empty());
  EXPECT_EQ(e->key_frames.size(), 3u);
  cv::Mat kf = cv::imdecode(std::vector<uchar>(e->key_frames[0].bytes.begin(), e->key_frames[0].bytes.end()),
                            cv::IMREAD_COLOR);
  EXPECT_FALSE(kf.empty());

  Recaller r = Recaller::open(db);  // the model recorded in the memory
  RecallOptions ro;
  ro.top = 3;
  // A stored clip recalls itself with similarity 1.
  auto m = r.recall_source(e->source, ro);
  ASSERT_EQ(m.size(), 3u);
  EXPECT_EQ(m[0].id, 1);
  EXPECT_NEAR(m[0].score, 1.0, 1e-4);
  EXPECT_EQ(m[0].label, e->label);
  EXPECT_EQ(m[0].key_frames.size(), 3u);
  // A still image (repeated to fill the encoder's frames).
  const fs::path still = root / "still.png";
  cv::Mat bgr(40, 60, CV_8UC3, cv::Scalar(30, 120, 200));
  ASSERT_TRUE(cv::imwrite(still.string(), bgr));
  auto ms = r.recall_still(still, ro);
  EXPECT_EQ(ms.size(), 3u);
  EXPECT_GE(ms[0].score, ms[2].score);
  Clip q = r.read_query(still);
  EXPECT_EQ(q.frames, 5);
  EXPECT_EQ(r.recall(q, ro)[0].id, ms[0].id);
  // Class-mean PCA over 12 classes: capped at 11 components.
  ro.pca = "class-mean:200";
  EXPECT_EQ(r.recall_source(e->source, ro)[0].id, 1);
  EXPECT_EQ(r.memory().transform(parse_pca_spec("class-mean:200"))->components(), 11);

  // Another model is refused, naming the memory's model.
  try {
    Recaller::open(db, model_b);
    ADD_FAILURE() << "another model was accepted";
  } catch (const Error& err) {
    const std::string msg = err.what();
    EXPECT_NE(msg.find("was built with"), std::string::npos) << msg;
    EXPECT_NE(msg.find(enc.fingerprint()), std::string::npos) << msg;
  }
  EpisodeEncoder other = EpisodeEncoder::load(model_b);
  EXPECT_THROW(memorize({data}, other, db, opt), Error);
}

TEST_F(Memorize, UnreadableClipsAreReportedAndTheOthersStoredInOrder) {
  // Decoding runs a batch ahead of encoding: failures of any batch are
  // reported, and the readable clips are stored in input order.
  std::vector<fs::path> good;
  for (const auto& f : fs::recursive_directory_iterator(data))
    if (f.path().extension() == ".webm" && good.size() < 3) good.push_back(f.path());
  ASSERT_EQ(good.size(), 3u);
  const fs::path dir = root / "mixed";
  fs::create_directories(dir);
  std::vector<fs::path> inputs;
  for (int i = 0; i < 5; ++i) {
    const fs::path p = dir / (std::string(1, static_cast<char>('a' + i)) + ".webm");
    if (i % 2 == 0) fs::copy_file(good[i / 2], p, fs::copy_options::overwrite_existing);
    else std::ofstream(p) << "not a video " << i;
    inputs.push_back(p);
  }
  EpisodeEncoder enc = EpisodeEncoder::load(model_a);
  MemorizeOptions opt;
  opt.batch_size = 2;
  opt.progress = false;
  MemorizeStats st = memorize(inputs, enc, root / "mixed.db", opt);
  EXPECT_EQ(st.stored, 3);
  ASSERT_EQ(st.failed.size(), 2u);
  EXPECT_EQ(st.failed[0].source.filename(), "b.webm");
  EXPECT_EQ(st.failed[1].source.filename(), "d.webm");
  std::vector<std::string> names;
  for (const Episode& e : MemoryStore::open(root / "mixed.db").list())
    names.push_back(fs::path(e.source).filename().string());
  EXPECT_EQ(names, (std::vector<std::string>{"a.webm", "c.webm", "e.webm"}));
}

// Two robots memorise the same dataset into one PostgreSQL memory at once
// through the CLI; every clip is stored once, with the robot that stored it;
// recall, reconstruct, eval retrieval and memory info read the same memory.
TEST_F(Memorize, TwoRobotsIntoOnePostgresMemoryThroughTheCli) {
  testing::PgServer pg;
  const std::string url = pg.create_database("fleet");
  std::vector<pid_t> kids;
  for (const char* robot : {"arm-a", "arm-b"})
    kids.push_back(spawn_cli({"memorize", "--model", model_a.string(), "--memory", url, "--robot", robot,
                              "--batch", "4", data.string()},
                             root / (std::string(robot) + ".log")));
  for (pid_t k : kids) {
    ASSERT_GT(k, 0);
    int status = 0;
    ASSERT_EQ(waitpid(k, &status, 0), k);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0)
        << read_text(root / "arm-a.log") << read_text(root / "arm-b.log");
  }
  const std::string log_a = read_text(root / "arm-a.log"), log_b = read_text(root / "arm-b.log");
  EXPECT_NE(log_a.find("now holds " + std::to_string(clips) + " episodes"), std::string::npos) << log_a;
  MemoryStore s = MemoryStore::open(url, MemoryStore::read_only());
  ASSERT_EQ(s.size(), clips);
  std::set<std::string> sources;
  int64_t by_a = 0;
  for (const Episode& e : s.list()) {
    sources.insert(e.source);
    EXPECT_TRUE(e.robot == "arm-a" || e.robot == "arm-b") << e.robot;
    by_a += e.robot == "arm-a";
  }
  EXPECT_EQ(static_cast<int64_t>(sources.size()), clips);
  std::cout << "  arm-a stored " << by_a << ", arm-b " << clips - by_a << " of " << clips << "\n";

  // Recall a clip among the episodes of the robot that stored it: itself first.
  const fs::path video = first_video();
  const std::string video_src = fs::absolute(video).lexically_normal().string();
  std::string robot;
  for (const Episode& e : s.list())
    if (e.source == video_src) robot = e.robot;
  ASSERT_FALSE(robot.empty());
  CliRun r = run_cli("recall --memory '" + url + "' " + video.string() + " --json --top 50 --robot " + robot);
  ASSERT_EQ(r.code, 0) << r.out;
  auto j = nlohmann::json::parse(r.out);
  ASSERT_FALSE(j["matches"].empty());
  for (const auto& m : j["matches"]) EXPECT_EQ(m["robot"], robot);
  EXPECT_EQ(static_cast<int64_t>(j["matches"].size()), robot == "arm-a" ? by_a : clips - by_a);
  EXPECT_EQ(j["matches"][0]["source"], video_src);
  EXPECT_NEAR(j["matches"][0]["score"].get<double>(), 1.0, 1e-4);

  CliRun rc = run_cli("reconstruct --model " + model_a.string() + " --memory '" + url + "' --id 2 --out " +
                      (root / "pg-recon").string());
  ASSERT_EQ(rc.code, 0) << rc.out;
  EXPECT_TRUE(fs::exists(root / "pg-recon" / "reconstruction.png"));
  CliRun ev = run_cli("eval retrieval --memory '" + url + "' --out " + (root / "pg-eval").string());
  ASSERT_EQ(ev.code, 0) << ev.out;
}

// The PostgreSQL server crashes (an immediate stop), or shuts down fast, and
// starts again under a running `episodic memorize` that is inside a batch's
// transaction (waiting, deterministically, on a lock of key_frames the test
// holds): memorize says it lost the connection, reconnects and finishes.
// Every episode an earlier run was told was stored is still there, and every
// clip is stored once, counted once.
TEST_F(Memorize, IntoPostgresAcrossAServerCrashAndAFastRestart) {
  testing::PgServer::Options po;
  po.synchronous_commit = true;  // what was acknowledged survives a crash
  testing::PgServer pg(po);
  for (const std::string mode : {"immediate", "fast"}) {
    SCOPED_TRACE("pg_ctl stop -m " + mode);
    const std::string name = "restart_" + mode;
    const std::string url = pg.create_database(name);
    CliRun first = run_cli("memorize --model " + model_a.string() + " --memory '" + url + "' --split train " +
                           data.string());
    ASSERT_EQ(first.code, 0) << first.out;
    std::map<int64_t, std::string> acked;
    for (const Episode& e : MemoryStore::open(url, MemoryStore::read_only()).list()) acked[e.id] = e.source;
    ASSERT_GT(acked.size(), 0u);
    ASSERT_LT(static_cast<int64_t>(acked.size()), clips);

    pg.lock_table(name, "key_frames");
    const fs::path log = root / ("restart-" + mode + ".log");
    const pid_t p = spawn_cli({"memorize", "--model", model_a.string(), "--memory",
                               url + "&application_name=memorize-restart", "--batch", "2", data.string()},
                              log);
    ASSERT_GT(p, 0);
    const std::string waiting = pg.lock_waiter(name, "memorize-restart", 60);
    EXPECT_FALSE(waiting.empty()) << "memorize never reached a batch's key frames: " << read_text(log);
    const auto t0 = std::chrono::steady_clock::now();
    pg.stop(mode);
    std::this_thread::sleep_for(std::chrono::milliseconds(1000));
    pg.start();
    int status = 0;
    ASSERT_EQ(waitpid(p, &status, 0), p);
    const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const std::string out = read_text(log);
    ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << out;
    EXPECT_NE(out.find("episodic memorize: lost the connection to memory"), std::string::npos) << out;
    EXPECT_NE(out.find("episodic memorize: reconnected to memory"), std::string::npos) << out;
    EXPECT_NE(out.find(std::to_string(clips - static_cast<int64_t>(acked.size())) + " stored, " +
                       std::to_string(acked.size()) + " already in memory"),
              std::string::npos)
        << out;
    std::printf("  -m %s: memorize finished %.1f s after the stop\n", mode.c_str(), took);
    for (size_t at = out.find("episodic memorize:"); at != std::string::npos;
         at = out.find("episodic memorize:", at + 1))
      std::printf("    %s\n", out.substr(at, out.find('\n', at) - at).c_str());

    MemoryStore s = MemoryStore::open(url, MemoryStore::read_only());
    EXPECT_EQ(s.size(), clips);
    std::set<std::string> sources;
    std::map<int64_t, std::string> now;
    for (const Episode& e : s.list()) sources.insert(e.source), now[e.id] = e.source;
    EXPECT_EQ(static_cast<int64_t>(sources.size()), clips);
    for (const auto& [id, source] : acked) EXPECT_EQ(now[id], source) << "episode " << id;
    EXPECT_EQ(std::stoll(pg.sql(name,
                                "SELECT count(*) FROM key_frames WHERE episode_id NOT IN "
                                "(SELECT id FROM episodes)")),
              0);
    EXPECT_EQ(s.integrity_check(), "ok");
  }
}

// memory reencode: every episode encoded again with another model into a
// memory of that model only, its metadata kept; an episode whose source is
// gone is reported and stays in the old memory; a rerun completes what an
// interrupted one left; in place, the old memory is kept beside the new.
TEST_F(Memorize, ReencodeWithANewModelKeepsMetadataAndReportsGoneSources) {
  const fs::path db = root / "re.db";
  EpisodeEncoder enc_a = EpisodeEncoder::load(model_a);
  MemorizeOptions mo;
  mo.progress = false;
  mo.robot = "arm-a";
  memorize({data}, enc_a, db, mo);
  const fs::path gone = root / "gone.webm";
  fs::copy_file(first_video(), gone, fs::copy_options::overwrite_existing);
  memorize({gone}, enc_a, db, mo);
  fs::remove(gone);
  const std::vector<Episode> before = MemoryStore::open(db).list();
  ASSERT_EQ(static_cast<int64_t>(before.size()), clips + 1);

  EpisodeEncoder enc_b = EpisodeEncoder::load(model_b);
  ReencodeOptions ro;
  ro.progress = false;
  ro.batch_size = 8;
  ro.out = (root / "re-b.db").string();
  ReencodeStats st = reencode(db.string(), enc_b, ro);
  EXPECT_EQ(st.episodes, clips + 1);
  EXPECT_EQ(st.encoded, clips);
  ASSERT_EQ(st.missing.size(), 1u);
  EXPECT_EQ(st.missing[0].source, fs::absolute(gone).lexically_normal().string());
  {
    MemoryStore b = MemoryStore::open(ro.out);
    EXPECT_EQ(b.header().model_fingerprint, enc_b.fingerprint());
    EXPECT_EQ(b.header().model_checkpoint, enc_b.checkpoint().string());
    EXPECT_EQ(b.size(), clips);
    for (const Episode& e : before) {
      auto n = b.get(e.id, true);
      if (e.source == st.missing[0].source) {
        EXPECT_FALSE(n);
        continue;
      }
      ASSERT_TRUE(n) << e.id;
      EXPECT_EQ(n->source, e.source);
      EXPECT_EQ(n->label, e.label);
      EXPECT_EQ(n->robot, "arm-a");
      EXPECT_EQ(n->created_at, e.created_at);
      EXPECT_EQ(n->model_fingerprint, enc_b.fingerprint());
      EXPECT_FALSE(n->key_frames.empty());
    }
    MemoryStore a = MemoryStore::open(db);  // left as it was
    EXPECT_EQ(a.header().model_fingerprint, enc_a.fingerprint());
    EXPECT_EQ(a.size(), clips + 1);
  }
  // The new memory recalls with the new model: a stored clip finds itself.
  Recaller r = Recaller::open(ro.out);
  RecallOptions q;
  q.top = 1;
  auto m = r.recall_source(first_video(), q);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].source, fs::absolute(first_video()).lexically_normal().string());
  EXPECT_NEAR(m[0].score, 1.0, 1e-4);

  // An interrupted run (episodes missing from the output) is completed.
  {
    MemoryStore b = MemoryStore::open(ro.out);
    b.remove_batch({1, 2, 3});
  }
  ReencodeStats again = reencode(db.string(), enc_b, ro);
  EXPECT_EQ(again.encoded, 3);
  EXPECT_EQ(again.skipped, clips - 3);
  EXPECT_EQ(MemoryStore::open(ro.out).size(), clips);

  // In place, through the CLI: the memory is now of model b, the old one kept.
  CliRun c = run_cli("memory reencode " + db.string() + " --model " + model_b.string() + " --batch 8");
  ASSERT_EQ(c.code, 0) << c.out;
  EXPECT_NE(c.out.find("1 without a readable source"), std::string::npos) << c.out;
  EXPECT_NE(c.out.find("source gone: episode"), std::string::npos) << c.out;
  const fs::path kept = db.string() + ".model-" + enc_a.fingerprint() + ".db";
  EXPECT_EQ(MemoryStore::open(db).header().model_fingerprint, enc_b.fingerprint());
  EXPECT_EQ(MemoryStore::open(db).size(), clips);
  EXPECT_EQ(MemoryStore::open(kept).size(), clips + 1);
  EXPECT_EQ(MemoryStore::open(kept).header().model_fingerprint, enc_a.fingerprint());
  CliRun twice = run_cli("memory reencode " + db.string() + " --model " + model_b.string());
  EXPECT_EQ(twice.code, 1);
  EXPECT_NE(twice.out.find("is already encoded with model"), std::string::npos) << twice.out;
}

TEST_F(Memorize, SplitKeepsOnlyThatSplitOfADataset) {
  const fs::path db = root / "split.db";
  EpisodeEncoder enc = EpisodeEncoder::load(model_a);
  MemorizeOptions opt;
  opt.progress = false;
  opt.split = "validation";
  MemorizeStats st = memorize({data}, enc, db, opt);
  EXPECT_EQ(st.stored, 12);  // 1 validation clip per class, 12 classes
  EXPECT_EQ(MemoryStore::open(db).size(), 12);
  opt.split = "no-such-split";
  try {
    memorize({data}, enc, root / "split2.db", opt);
    ADD_FAILURE() << "an empty split was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no-such-split"), std::string::npos) << e.what();
  }
}

TEST_F(Memorize, CliRecallReconstructPredict) {
  const fs::path db = root / "cli.db";
  CliRun m = run_cli("memorize --model " + model_a.string() + " --memory " + db.string() + " " +
                     data.string() + " --batch 16");
  ASSERT_EQ(m.code, 0) << m.out;
  EXPECT_NE(m.out.find(std::to_string(clips) + " stored"), std::string::npos) << m.out;

  const fs::path video = first_video();
  CliRun r = run_cli("recall --memory " + db.string() + " " + video.string() + " --json --picture " +
                     (root / "recall.png").string());
  ASSERT_EQ(r.code, 0) << r.out;
  auto j = nlohmann::json::parse(r.out);
  ASSERT_EQ(j["matches"].size(), 3u);
  EXPECT_EQ(j["matches"][0]["source"], fs::absolute(video).lexically_normal().string());
  EXPECT_NEAR(j["matches"][0]["score"].get<double>(), 1.0, 1e-4);
  cv::Mat pic = cv::imread((root / "recall.png").string());
  EXPECT_EQ(pic.rows, 4 * (96 + 4) + 4);  // the query and 3 matches

  // The filters of the one recall engine: only the kept episodes come back,
  // as many as asked for while the memory holds them.
  const std::string label = j["matches"][1]["label"];
  const std::string other_label = [&] {
    for (const Episode& e : MemoryStore::open(db).list())
      if (e.label != label) return e.label;
    return std::string();
  }();
  CliRun fl = run_cli("recall --memory " + db.string() + " " + video.string() + " --json --top 50 --label '" +
                      label + "' --label '" + other_label + "' --since 2000 --until 2999-12-31 --index hnsw");
  ASSERT_EQ(fl.code, 0) << fl.out;
  auto jf = nlohmann::json::parse(fl.out);
  int64_t kept = 0;
  for (const Episode& e : MemoryStore::open(db).list()) kept += e.label == label || e.label == other_label;
  EXPECT_EQ(static_cast<int64_t>(jf["matches"].size()), std::min<int64_t>(kept, 50));
  for (const auto& x : jf["matches"]) EXPECT_TRUE(x["label"] == label || x["label"] == other_label) << x;
  EXPECT_EQ(jf["filter"]["labels"].size(), 2u);
  const double cut = j["matches"][1]["score"].get<double>();
  CliRun ms = run_cli("recall --memory " + db.string() + " " + video.string() +
                      " --json --top 50 --min-score " + std::to_string(cut - 1e-6) + " --source " +
                      data.string());
  ASSERT_EQ(ms.code, 0) << ms.out;
  auto jm = nlohmann::json::parse(ms.out);
  ASSERT_GE(jm["matches"].size(), 2u);
  for (const auto& x : jm["matches"]) EXPECT_GE(x["score"].get<double>(), cut - 1e-5) << x;
  CliRun future = run_cli("recall --memory " + db.string() + " " + video.string() + " --json --since 2999");
  ASSERT_EQ(future.code, 0) << future.out;
  EXPECT_TRUE(nlohmann::json::parse(future.out)["matches"].empty()) << future.out;
  CliRun bad_time = run_cli("recall --memory " + db.string() + " " + video.string() + " --since yesterday");
  EXPECT_EQ(bad_time.code, 1);
  EXPECT_NE(bad_time.out.find("--since 'yesterday'"), std::string::npos) << bad_time.out;

  CliRun table = run_cli("recall --model " + model_a.string() + " --memory " + db.string() + " " +
                         video.string() + " --top 5 --metric euclidean --pca 4");
  ASSERT_EQ(table.code, 0) << table.out;
  EXPECT_NE(table.out.find("distance"), std::string::npos) << table.out;

  CliRun wrong = run_cli("recall --model " + model_b.string() + " --memory " + db.string() + " " +
                         video.string());
  EXPECT_EQ(wrong.code, 1);
  EXPECT_EQ(wrong.out.rfind("episodic recall: error: model ", 0), 0u) << wrong.out;
  EXPECT_NE(wrong.out.find("was built with model 'tiny'"), std::string::npos) << wrong.out;

  const fs::path out1 = root / "recon";
  CliRun rc = run_cli("reconstruct --model " + model_a.string() + " --memory " + db.string() +
                      " --id 2 --out " + out1.string());
  ASSERT_EQ(rc.code, 0) << rc.out;
  EXPECT_NE(rc.out.find("reconstruction PSNR (dB):"), std::string::npos) << rc.out;
  for (const char* f :
       {"reconstruction.png", "reconstruction.webm", "reconstruction.json", "reconstruction-4.png"})
    EXPECT_TRUE(fs::exists(out1 / f)) << f;
  auto rj = nlohmann::json::parse(std::ifstream(out1 / "reconstruction.json"));
  EXPECT_EQ(rj["psnr_db"].size(), 5u);

  const fs::path out2 = root / "pred";
  CliRun pr = run_cli("predict --model " + model_a.string() + " " + video.string() + " --out " +
                      out2.string());
  ASSERT_EQ(pr.code, 0) << pr.out;
  auto pj = nlohmann::json::parse(std::ifstream(out2 / "prediction.json"));
  ASSERT_EQ(pj["psnr_db"].size(), 5u);
  for (const auto& p : pj["psnr_db"]) EXPECT_GT(p.get<double>(), 0.0);
  EXPECT_TRUE(fs::exists(out2 / "prediction.webm"));
  EXPECT_GT(fs::file_size(out2 / "prediction.webm"), 0u);
  cv::Mat strip = cv::imread((out2 / "prediction.png").string());
  EXPECT_EQ(strip.rows, 2 * (96 + 4) + 4);  // ground truth row + prediction row
}

// `memory watch-for`: an alert saved from a clip (encoded as recall encodes
// its query, so the stored clip scores 1) or from a stored episode's latent;
// listed, refused twice under one name, removed; bad input named.
TEST_F(Memorize, WatchForSavesListsAndRemovesAlerts) {
  const fs::path db = root / "watch-for.db";
  const fs::path video = first_video();
  CliRun m = run_cli("memorize --model " + model_a.string() + " --memory " + db.string() + " " +
                     video.string());
  ASSERT_EQ(m.code, 0) << m.out;
  const std::string source = fs::absolute(video).lexically_normal().string();
  int64_t video_id = -1;
  for (const Episode& e : MemoryStore::open(db, MemoryStore::read_only()).list())
    if (e.source == source) video_id = e.id;
  ASSERT_GT(video_id, 0);

  CliRun clip = run_cli("memory watch-for " + db.string() + " 'first clip' " + video.string() +
                        " --min-score 0.95 --label wave");
  ASSERT_EQ(clip.code, 0) << clip.out;
  EXPECT_NE(clip.out.find("saved alert 'first clip'"), std::string::npos) << clip.out;
  CliRun ep = run_cli("memory watch-for " + db.string() + " like-" + std::to_string(video_id) +
                      " --episode " + std::to_string(video_id) + " --min-score 0.5");
  ASSERT_EQ(ep.code, 0) << ep.out;
  {
    MemoryStore s = MemoryStore::open(db, MemoryStore::read_only());
    const auto alerts = s.alerts();
    ASSERT_EQ(alerts.size(), 2u);
    EXPECT_EQ(alerts[0].name, "first clip");
    EXPECT_EQ(alerts[0].label, "wave");
    EXPECT_EQ(alerts[0].min_score, 0.95);
    EXPECT_EQ(alerts[0].model_fingerprint, s.header().model_fingerprint);
    const auto stored = s.get(video_id, false);
    // The clip query is the stored clip's latent (the same sampling rule).
    double dot = 0, na = 0, nb = 0;
    for (size_t i = 0; i < stored->latent.size(); ++i) {
      dot += alerts[0].latent[i] * stored->latent[i];
      na += alerts[0].latent[i] * alerts[0].latent[i];
      nb += stored->latent[i] * stored->latent[i];
    }
    EXPECT_NEAR(dot / std::sqrt(na * nb), 1.0, 1e-5);
    EXPECT_EQ(alerts[1].latent, stored->latent);  // --episode: byte-exact
    EXPECT_EQ(alerts[1].query, "episode " + std::to_string(video_id));
  }

  CliRun list = run_cli("memory watch-for " + db.string() + " --list");
  ASSERT_EQ(list.code, 0) << list.out;
  EXPECT_NE(list.out.find("first clip"), std::string::npos) << list.out;
  EXPECT_NE(list.out.find("min-score 0.9500"), std::string::npos) << list.out;
  EXPECT_NE(list.out.find("label wave"), std::string::npos) << list.out;
  CliRun lj = run_cli("memory watch-for " + db.string() + " --list --json");
  ASSERT_EQ(lj.code, 0) << lj.out;
  const auto j = nlohmann::json::parse(lj.out);
  ASSERT_EQ(j["alerts"].size(), 2u);
  EXPECT_EQ(j["alerts"][1]["name"], "like-" + std::to_string(video_id));
  EXPECT_TRUE(j["alerts"][1]["active"].get<bool>());
  EXPECT_FALSE(j["alerts"][1].contains("latent"));
  EXPECT_NE(run_cli("memory info " + db.string()).out.find("alerts       2"), std::string::npos);

  CliRun twice = run_cli("memory watch-for " + db.string() + " 'first clip' --episode 1 --min-score 0.5");
  EXPECT_EQ(twice.code, 1);
  EXPECT_NE(twice.out.find("episodic memory watch-for: error: memory '" + db.string() +
                           "' has an alert named 'first clip' already"),
            std::string::npos)
      << twice.out;
  CliRun far = run_cli("memory watch-for " + db.string() + " far --episode 1 --min-score 1.5");
  EXPECT_EQ(far.code, 1);
  EXPECT_NE(far.out.find("min_score 1.5: expected a cosine similarity in [-1, 1]"), std::string::npos)
      << far.out;
  CliRun none = run_cli("memory watch-for " + db.string() + " none --episode 1");
  EXPECT_EQ(none.code, 1);
  EXPECT_NE(none.out.find("--min-score is required"), std::string::npos) << none.out;
  CliRun gone = run_cli("memory watch-for " + db.string() + " gone --episode 99999 --min-score 0.5");
  EXPECT_EQ(gone.code, 1);
  EXPECT_NE(gone.out.find("has no episode 99999"), std::string::npos) << gone.out;

  CliRun rm = run_cli("memory watch-for " + db.string() + " --remove 'first clip'");
  ASSERT_EQ(rm.code, 0) << rm.out;
  CliRun rm2 = run_cli("memory watch-for " + db.string() + " --remove 'first clip'");
  EXPECT_EQ(rm2.code, 1);
  EXPECT_NE(rm2.out.find("has no alert named 'first clip'"), std::string::npos) << rm2.out;
  EXPECT_EQ(MemoryStore::open(db, MemoryStore::read_only()).alerts().size(), 1u);
}

TEST_F(Memorize, SigkillMidRunLosesNoBatchAndRerunCompletes) {
  const fs::path db = root / "kill.db";
  pid_t child = spawn_cli(
      {"memorize", "--model", model_a.string(), "--memory", db.string(), data.string(), "--batch", "1"},
      root / "kill.log");
  ASSERT_GT(child, 0);
  const auto t0 = std::chrono::steady_clock::now();
  while (stored(db) < 3 && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(120))
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_EQ(kill(child, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status)) << "memorize ended before it was killed";
  {
    MemoryStore s = MemoryStore::open(db);
    EXPECT_EQ(s.integrity_check(), "ok");
    const int64_t n = s.size();
    EXPECT_GE(n, 3);
    EXPECT_LT(n, clips);
    for (const auto& e : s.list()) EXPECT_TRUE(s.get(e.id, true));  // each readable whole
  }
  CliRun again = run_cli("memorize --model " + model_a.string() + " --memory " + db.string() + " " +
                         data.string());
  ASSERT_EQ(again.code, 0) << again.out;
  MemoryStore s = MemoryStore::open(db);
  EXPECT_EQ(s.size(), clips);
  std::set<std::string> sources;
  for (const auto& e : s.list()) sources.insert(e.source);
  EXPECT_EQ(static_cast<int64_t>(sources.size()), clips) << "duplicates after resuming";
}

// kill -9 of an in-place reencode: the memory is only read until the final
// rename, so it is left whole under the old model; the partial new memory
// holds whole batches; the same command run again skips them and completes.
TEST_F(Memorize, ReencodeSigkillLeavesTheMemoryWholeAndRerunCompletes) {
  const fs::path db = root / "rekill.db";
  {
    EpisodeEncoder enc_a = EpisodeEncoder::load(model_a);
    MemorizeOptions mo;
    mo.progress = false;
    memorize({data}, enc_a, db, mo);
  }
  const std::string fp_a = MemoryStore::open(db).header().model_fingerprint;
  const std::string fp_b = EpisodeEncoder::load(model_b).fingerprint();
  const fs::path partial = db.string() + ".reencode-" + fp_b + ".db";
  pid_t child = spawn_cli({"memory", "reencode", db.string(), "--model", model_b.string(), "--batch", "1"},
                          root / "rekill.log");
  ASSERT_GT(child, 0);
  const auto t0 = std::chrono::steady_clock::now();
  while (stored(partial) < 2 && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(120))
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_EQ(kill(child, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status)) << "reencode ended before it was killed";
  int64_t done = 0;
  {
    MemoryStore s = MemoryStore::open(db);
    EXPECT_EQ(s.integrity_check(), "ok");
    EXPECT_EQ(s.header().model_fingerprint, fp_a);
    EXPECT_EQ(s.size(), clips);
    MemoryStore p = MemoryStore::open(partial);
    EXPECT_EQ(p.integrity_check(), "ok");
    EXPECT_EQ(p.header().model_fingerprint, fp_b);
    done = p.size();
    EXPECT_GE(done, 2);
    EXPECT_LT(done, clips);
    for (const auto& e : p.list()) EXPECT_TRUE(p.get(e.id, true));  // each readable whole
  }
  CliRun again = run_cli("memory reencode " + db.string() + " --model " + model_b.string());
  ASSERT_EQ(again.code, 0) << again.out;
  EXPECT_NE(again.out.find("(" + std::to_string(done) + " already there"), std::string::npos) << again.out;
  MemoryStore s = MemoryStore::open(db);
  EXPECT_EQ(s.header().model_fingerprint, fp_b);
  EXPECT_EQ(s.size(), clips);
  std::set<int64_t> ids;
  for (const auto& e : s.list()) ids.insert(e.id);
  EXPECT_EQ(static_cast<int64_t>(ids.size()), clips);
  EXPECT_EQ(MemoryStore::open(db.string() + ".model-" + fp_a + ".db").size(), clips);
  EXPECT_FALSE(fs::exists(partial));
}

TEST_F(Memorize, RecallWhileAnotherProcessMemorizes) {
  const fs::path db = root / "concurrent.db";
  pid_t child = spawn_cli(
      {"memorize", "--model", model_a.string(), "--memory", db.string(), data.string(), "--batch", "1"},
      root / "concurrent.log");
  ASSERT_GT(child, 0);
  int status = 0;
  bool exited = false;
  const auto t0 = std::chrono::steady_clock::now();
  while (stored(db) < 1 && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(120)) {
    if (waitpid(child, &status, WNOHANG) == child) {
      exited = true;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_FALSE(exited) << "memorize ended before storing anything";
  const fs::path video = first_video();
  int recalls = 0, overlapped = 0;
  for (;;) {
    const bool running = waitpid(child, &status, WNOHANG) == 0;
    Recaller r = Recaller::open(db);
    RecallOptions ro;
    ro.top = 2;
    auto m = r.recall_source(video, ro);
    EXPECT_GE(m.size(), 1u);
    ++recalls;
    if (!running) break;
    ++overlapped;
  }
  ASSERT_TRUE(WIFEXITED(status)) << "memorize failed";
  EXPECT_EQ(WEXITSTATUS(status), 0);
  EXPECT_GE(overlapped, 1) << "no recall ran while memorize was running";
  EXPECT_EQ(stored(db), clips);
}

}  // namespace
}  // namespace episodic
