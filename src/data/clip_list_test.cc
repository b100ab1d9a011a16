#include <gtest/gtest.h>

#include <map>

#include "data/clip_list.h"
#include "testing/clips.h"
#include "testing/errors.h"
#include "util/error.h"
#include "video/clip.h"
#include "video/video_writer.h"

namespace fs = std::filesystem;
using namespace episodic;
using episodic::testing::flat_clip;
using episodic::testing::temp_dir;
using episodic::testing::write_frame_folder;
using episodic::testing::write_text;

namespace {

std::map<std::string, const ClipInfo*> by_id(const ClipList& l) {
  std::map<std::string, const ClipInfo*> m;
  for (const auto& c : l.clips) m[c.id] = &c;
  return m;
}
std::map<std::string, std::string> unusable_by_id(const ClipList& l) {
  std::map<std::string, std::string> m;
  for (const auto& u : l.unusable) m[u.id] = u.reason;
  return m;
}
bool starts_with(const std::string& s, const std::string& p) { return s.rfind(p, 0) == 0; }

void write_truncated_webm(const fs::path& p) {
  write_video(p, flat_clip(120, 32, 32), {});
  fs::resize_file(p, fs::file_size(p) / 2);
}

using episodic::testing::error_of;

DatasetOptions probed(int min_frames = 10) {
  DatasetOptions o;
  o.probe_sources = true;
  o.min_frames = min_frames;
  o.threads = 2;
  return o;
}

}  // namespace

TEST(Dataset20bnV2, LoadsAsShippedAndReportsEveryUnusableClip) {
  fs::path root = temp_dir("v2");
  write_text(root / "labels" / "something-something-v2-labels.json",
             R"({"Pushing something from left to right": "0", "Lifting something up": "1",
                 "Putting something on something": "2"})");
  write_text(root / "labels" / "something-something-v2-train.json", R"([
    {"id": "1", "label": "pushing a cup from left to right", "template": "Pushing [something] from left to right", "placeholders": ["a cup"]},
    {"id": "2", "label": "lifting a pen up", "template": "Lifting [something] up", "placeholders": ["a pen"]},
    {"id": "3", "label": "lifting a box up", "template": "Lifting [something] up"},
    {"id": "4", "label": "no template here"},
    {"id": "5", "label": "dancing a cat", "template": "Dancing [something]"},
    {"id": 6, "label": "putting a cup on a book", "template": "Putting [something] on [something]"},
    {"id": "10", "label": "short", "template": "Lifting [something] up"}])");
  write_text(root / "labels" / "something-something-v2-validation.json", R"([
    {"id": "7", "label": "lifting a pen up", "template": "Lifting [something] up"},
    {"id": "8", "label": "lifting a pen up", "template": "Lifting [something] up"}])");
  write_text(root / "labels" / "something-something-v2-test.json", R"([{"id": "9"}])");
  const fs::path vids = root / "20bn-something-something-v2";
  for (int id : {1, 2, 4, 5, 6, 7, 9})
    write_video(vids / (std::to_string(id) + ".webm"), flat_clip(12, 16, 16, id), {});
  write_video(vids / "10.webm", flat_clip(6), {});
  write_truncated_webm(vids / "8.webm");

  EXPECT_EQ(detect_dataset_format(root), "20bn-v2");
  ClipList l = load_dataset(root, {});
  EXPECT_EQ(l.format, "20bn-v2");
  EXPECT_EQ(l.classes, (std::vector<std::string>{"Pushing something from left to right",
                                                 "Lifting something up", "Putting something on something"}));
  auto c = by_id(l);
  ASSERT_EQ(c.size(), 7u);  // 1 2 6 10 | 7 8 | 9
  EXPECT_EQ(c["1"]->label_index, 0);
  EXPECT_EQ(c["1"]->split, "train");
  EXPECT_EQ(c["1"]->source, vids / "1.webm");
  EXPECT_EQ(c["2"]->label_index, 1);
  EXPECT_EQ(c["6"]->label, "Putting something on something");
  EXPECT_EQ(c["6"]->label_index, 2);
  EXPECT_EQ(c["7"]->split, "validation");
  EXPECT_EQ(c["7"]->label_index, 1);
  EXPECT_EQ(c["9"]->split, "test");
  EXPECT_EQ(c["9"]->label_index, -1);
  auto u = unusable_by_id(l);
  EXPECT_EQ(u["3"], "missing file");
  EXPECT_TRUE(starts_with(u["4"], "id without label")) << u["4"];
  EXPECT_EQ(u["5"], "label not in the label list: 'Dancing something'");
  EXPECT_EQ(l.split("train").size(), 4u);
  EXPECT_EQ(l.split("validation").size(), 2u);

  // Probing decodes every clip: the truncated and the short one drop out,
  // and no other clip's label moves.
  ClipList p = load_dataset(root, probed());
  auto pc = by_id(p);
  auto pu = unusable_by_id(p);
  EXPECT_EQ(pc.size(), 5u);
  EXPECT_TRUE(starts_with(pu["8"], "fails to decode")) << pu["8"];
  EXPECT_EQ(pu["10"], "fewer frames than needed: has 6, needs 10");
  EXPECT_EQ(pc["1"]->label_index, 0);
  EXPECT_EQ(pc["2"]->label_index, 1);
  EXPECT_EQ(pc["6"]->label_index, 2);
  EXPECT_EQ(pc["7"]->label_index, 1);

  write_text(root / "labels" / "something-something-v2-validation.json",
             R"([{"id": "7", "template": "Lifting [something] up"}, {"label": "no id"}])");
  std::string no_id = error_of([&] { load_dataset(root, {}); });
  EXPECT_NE(no_id.find("something-something-v2-validation.json': record 1 is not an object with an \"id\""),
            std::string::npos)
      << no_id;

  write_text(root / "labels" / "something-something-v2-validation.json", "[{\"id\": \"7\",");
  std::string e = error_of([&] { load_dataset(root, {}); });
  EXPECT_NE(e.find("something-something-v2-validation.json"), std::string::npos) << e;
  EXPECT_NE(e.find("not valid JSON"), std::string::npos) << e;
}

TEST(Dataset20bnV1, JpegFoldersAndSemicolonCsv) {
  fs::path root = temp_dir("v1");
  write_text(root / "something-something-v1-labels.csv",
             "Pushing something from left to right\nLifting something up\n");
  write_text(root / "something-something-v1-train.csv",
             "1;Pushing something from left to right\n2;Lifting something up\n3;Lifting something up\n4\n"
             "5;Unknown thing\n");
  write_text(root / "something-something-v1-validation.csv", "6;Lifting something up\r\n");
  write_text(root / "something-something-v1-test.csv", "7\n");
  const fs::path frames = root / "20bn-something-something-v1";
  for (const char* id : {"1", "2", "4", "5", "7"}) write_frame_folder(frames / id, flat_clip(12, 16, 16));
  fs::create_directories(frames / "6");

  EXPECT_EQ(detect_dataset_format(root), "20bn-v1");
  ClipList l = load_dataset(root, {});
  auto c = by_id(l);
  auto u = unusable_by_id(l);
  EXPECT_EQ(c.size(), 4u);  // 1 2 6 7
  EXPECT_EQ(c["1"]->label_index, 0);
  EXPECT_EQ(c["2"]->label_index, 1);
  EXPECT_EQ(c["6"]->split, "validation");
  EXPECT_EQ(c["7"]->split, "test");
  EXPECT_EQ(u["3"], "missing file");
  EXPECT_TRUE(starts_with(u["4"], "id without label")) << u["4"];
  EXPECT_EQ(u["5"], "label not in the label list: 'Unknown thing'");

  ClipList p = load_dataset(root, probed());
  auto pu = unusable_by_id(p);
  EXPECT_EQ(pu["6"], "empty frame folder (no jpg/png images)");
  EXPECT_EQ(by_id(p)["2"]->label_index, 1);

  SampleOptions o;
  o.frames = 10, o.height = o.width = 8;
  Clip clip = read_clip(c["1"]->source, o);
  EXPECT_EQ(clip.source_frame_index, sample_frame_indices(12, 10));
}

TEST(DatasetActivityNet, SegmentsLeafOrCategoryAndFileNameVariants) {
  fs::path root = temp_dir("anet");
  write_text(root / "activity_net.v1-3.min.json", R"({
    "version": "VERSION 1.3",
    "taxonomy": [
      {"nodeId": 0, "nodeName": "Root", "parentId": null, "parentName": null},
      {"nodeId": 1, "nodeName": "Eating and drinking", "parentId": 0, "parentName": "Root"},
      {"nodeId": 2, "nodeName": "Sports", "parentId": 0, "parentName": "Root"},
      {"nodeId": 3, "nodeName": "Drinking coffee", "parentId": 1, "parentName": "Eating and drinking"},
      {"nodeId": 4, "nodeName": "Drinking beer", "parentId": 1, "parentName": "Eating and drinking"},
      {"nodeId": 5, "nodeName": "Long jump", "parentId": 2, "parentName": "Sports"}],
    "database": {
      "abc": {"subset": "training", "duration": 4.0, "url": "u", "resolution": "16x16",
              "annotations": [{"segment": [0.5, 2.0], "label": "Drinking coffee"},
                              {"segment": [2.0, 3.9], "label": "Long jump"}]},
      "def": {"subset": "validation", "duration": 4.0,
              "annotations": [{"segment": [1.0, 3.0], "label": "Drinking beer"}]},
      "ghi": {"subset": "training", "duration": 4.0,
              "annotations": [{"segment": [1.0, 3.0], "label": "Knitting"}]},
      "jkl": {"subset": "training", "duration": 4.0,
              "annotations": [{"segment": [1.0, 3.0], "label": "Long jump"}]},
      "mno": {"subset": "testing", "duration": 4.0, "annotations": []}}})");
  write_video(root / "v_abc.mp4", flat_clip(48), {});  // 12 fps, 4 s
  write_video(root / "videos" / "def.webm", flat_clip(48), {});
  write_video(root / "ghi.mkv", flat_clip(48), {});
  write_video(root / "mno.mp4", flat_clip(48), {});

  EXPECT_EQ(detect_dataset_format(root), "activitynet");
  EXPECT_EQ(detect_dataset_format(root / "activity_net.v1-3.min.json"), "activitynet");
  ClipList l = load_dataset(root, {});
  EXPECT_EQ(l.classes, (std::vector<std::string>{"Drinking coffee", "Drinking beer", "Long jump"}));
  auto c = by_id(l);
  ASSERT_EQ(c.size(), 4u);
  EXPECT_EQ(c["abc_0"]->label_index, 0);
  EXPECT_DOUBLE_EQ(*c["abc_0"]->start_s, 0.5);
  EXPECT_DOUBLE_EQ(*c["abc_0"]->end_s, 2.0);
  EXPECT_EQ(c["abc_0"]->source, root / "v_abc.mp4");
  EXPECT_EQ(c["abc_1"]->label_index, 2);
  EXPECT_EQ(c["def_0"]->label_index, 1);
  EXPECT_EQ(c["def_0"]->split, "validation");
  EXPECT_EQ(c["def_0"]->source, root / "videos" / "def.webm");
  EXPECT_EQ(c["mno"]->split, "test");
  EXPECT_EQ(c["mno"]->label_index, -1);
  auto u = unusable_by_id(l);
  EXPECT_EQ(u["ghi_0"], "label not in the label list: 'Knitting'");
  EXPECT_EQ(u["jkl_0"], "missing file");

  DatasetOptions cat;
  cat.activitynet_level = "category";
  ClipList k = load_dataset(root, cat);
  EXPECT_EQ(k.classes, (std::vector<std::string>{"Eating and drinking", "Sports"}));
  auto kc = by_id(k);
  EXPECT_EQ(kc["abc_0"]->label, "Eating and drinking");
  EXPECT_EQ(kc["abc_1"]->label_index, 1);
  EXPECT_EQ(kc["def_0"]->label_index, 0);

  // Frames come from inside the segment: [0.5, 2.0) s at 12 fps = frames 6..23.
  SampleOptions o;
  o.frames = 5, o.height = o.width = 8;
  o.start_s = c["abc_0"]->start_s, o.end_s = c["abc_0"]->end_s;
  Clip clip = read_clip(c["abc_0"]->source, o);
  std::vector<int> expect;
  for (int i : sample_frame_indices(18, 5)) expect.push_back(6 + i);
  EXPECT_EQ(clip.source_frame_index, expect);

  ClipList p = load_dataset(root, probed(5));
  EXPECT_EQ(p.clips.size(), 4u);
}

TEST(DatasetFolders, FolderPerClassWithVideosAndFrameFolders) {
  fs::path root = temp_dir("folders");
  write_video(root / "pushing" / "a.webm", flat_clip(12), {});
  write_video(root / "pushing" / "b.mp4", flat_clip(12), {});
  write_frame_folder(root / "lifting" / "c", flat_clip(12));
  fs::create_directories(root / "lifting" / "d");
  fs::create_directories(root / "zeta");
  write_text(root / "README.txt", "notes");

  EXPECT_EQ(detect_dataset_format(root), "folders");
  ClipList l = load_dataset(root, {});
  EXPECT_EQ(l.classes, (std::vector<std::string>{"lifting", "pushing", "zeta"}));
  auto c = by_id(l);
  ASSERT_EQ(c.size(), 3u);
  EXPECT_EQ(c["lifting/c"]->label_index, 0);
  EXPECT_EQ(c["pushing/a.webm"]->label_index, 1);
  EXPECT_EQ(c["pushing/b.mp4"]->label_index, 1);
  EXPECT_EQ(unusable_by_id(l)["lifting/d"], "empty frame folder (no jpg/png images)");

  fs::path split_root = temp_dir("folders_split");
  write_video(split_root / "train" / "x" / "1.webm", flat_clip(12), {});
  write_video(split_root / "validation" / "x" / "2.webm", flat_clip(12), {});
  write_video(split_root / "validation" / "y" / "3.webm", flat_clip(12), {});
  ClipList s = load_dataset(split_root, {});
  EXPECT_EQ(s.format, "folders");
  EXPECT_EQ(s.classes, (std::vector<std::string>{"x", "y"}));
  EXPECT_EQ(s.split("train").size(), 1u);
  EXPECT_EQ(s.split("validation").size(), 2u);
  EXPECT_EQ(by_id(s)["validation/y/3.webm"]->label_index, 1);
}

TEST(DatasetCsv, ManifestWithOptionalSegments) {
  fs::path root = temp_dir("csv");
  write_video(root / "vids" / "a.webm", flat_clip(24), {});
  write_video(root / "vids" / "b.mp4", flat_clip(24), {});
  write_text(root / "manifest.csv",
             "path,label,start_s,end_s\nvids/a.webm,push,,\nvids/b.mp4,\"lift, slowly\",0.5,1.5\n"
             "vids/missing.mp4,push,,\nvids/a.webm,,1.0,2.0\n");
  EXPECT_EQ(detect_dataset_format(root), "csv");
  ClipList l = load_dataset(root, {});
  EXPECT_EQ(l.classes, (std::vector<std::string>{"lift, slowly", "push"}));
  auto c = by_id(l);
  ASSERT_EQ(c.size(), 3u);
  EXPECT_EQ(c["vids/a.webm"]->label_index, 1);
  EXPECT_FALSE(c["vids/a.webm"]->start_s.has_value());
  ASSERT_TRUE(c.count("vids/b.mp4@0.5-1.5"));
  EXPECT_EQ(c["vids/b.mp4@0.5-1.5"]->label_index, 0);
  EXPECT_DOUBLE_EQ(*c["vids/b.mp4@0.5-1.5"]->end_s, 1.5);
  EXPECT_EQ(c["vids/a.webm@1-2"]->label_index, -1);  // unlabelled row
  EXPECT_EQ(unusable_by_id(l)["vids/missing.mp4"], "missing file");

  write_text(root / "bad.csv", "path,label,start_s,end_s\nvids/a.webm,push,zero,1\n");
  std::string e = error_of([&] { load_dataset(root / "bad.csv", {}); });
  EXPECT_NE(e.find("bad.csv' line 2"), std::string::npos) << e;
  EXPECT_NE(e.find("start_s must be a number of seconds, found 'zero'"), std::string::npos) << e;
}

TEST(DatasetUnlabelled, ClipsAtAnyDepthAndForcedFormat) {
  fs::path root = temp_dir("unlabelled");
  write_video(root / "a.webm", flat_clip(12), {});
  write_video(root / "day2" / "b.mp4", flat_clip(12), {});
  write_frame_folder(root / "frames1", flat_clip(12));
  EXPECT_EQ(detect_dataset_format(root), "unlabelled");
  ClipList l = load_dataset(root, {});
  ASSERT_EQ(l.clips.size(), 3u);
  EXPECT_EQ(l.clips[0].id, "a.webm");
  EXPECT_EQ(l.clips[1].id, "day2/b.mp4");
  EXPECT_EQ(l.clips[2].id, "frames1");
  for (const auto& c : l.clips) EXPECT_EQ(c.label_index, -1);

  DatasetOptions forced;
  forced.format = "folders";
  ClipList f = load_dataset(root, forced);
  EXPECT_EQ(f.format, "folders");
  EXPECT_EQ(f.classes, (std::vector<std::string>{"day2", "frames1"}));

  forced.format = "kinetics";
  std::string e = error_of([&] { load_dataset(root, forced); });
  EXPECT_NE(e.find("unknown dataset format 'kinetics'"), std::string::npos) << e;
  e = error_of([&] { load_dataset(root / "nope", {}); });
  EXPECT_NE(e.find("does not exist"), std::string::npos) << e;

  ClipList one = load_dataset(root / "a.webm", {});
  EXPECT_EQ(one.format, "file");
  ASSERT_EQ(one.clips.size(), 1u);
}
