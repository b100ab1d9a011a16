// `episodic memorize | recall | memory info|export|remove|forget|reencode|backup|restore|copy|watch-for |
// reconstruct | predict`.
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <map>
#include <memory>
#include <optional>

#include "apps/episodic/commands.h"
#include "memory/alerts.h"
#include "memory/backup.h"
#include "memory/episode_json.h"
#include "memory/forget.h"
#include "memory/key_frames.h"
#include "memory/memory.h"
#include "memory/memory_copy.h"
#include "memory/memory_store.h"
#include "util/npy.h"
#include "util/error.h"
#include "util/file_util.h"
#include "memory/frames_output.h"
#include "memory/memorize.h"
#include "memory/recall.h"
#include "memory/reencode.h"
#include "model/clip_tensor.h"

namespace episodic::cli {
namespace {

// The flags of each command, owned by its callback.
struct InfoArgs {
  std::string db;
  bool check = false;
};

struct ExportArgs {
  std::string db, out, meta;
};

struct RemoveArgs {
  std::string db;
  std::vector<int64_t> ids;
};

struct ForgetArgs {
  std::string db, per = "label";
  ForgetOptions opt;
  bool dry_run = false, vacuum = false;
};

std::string megabytes(int64_t bytes) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1f MB", static_cast<double>(bytes) / 1e6);
  return b;
}

struct ReencodeArgs {
  std::string db, ckpt;
  ReencodeOptions opt;
};

struct BackupArgs {
  std::string src, dst;
  BackupOptions opt;
};

struct CopyArgs {
  std::string src, dst;
  CopyOptions opt;
};

struct WatchForArgs {
  std::string db, name, query, ckpt, remove;
  std::optional<int64_t> episode;
  std::optional<double> min_score;
  Alert scope;  // label, robot, source_prefix
  bool list = false, json = false;
};

// `memory watch-for`: save, list or remove the memory's alerts.
void run_watch_for(const WatchForArgs& a) {
  const int modes = (a.list ? 1 : 0) + (a.remove.empty() ? 0 : 1) + (a.name.empty() ? 0 : 1);
  if (modes != 1) throw Error("give NAME and a query to save an alert, or --list, or --remove NAME");
  if (a.list) {
    MemoryStore s = MemoryStore::open(a.db, MemoryStore::read_only());
    const auto alerts = s.alerts();
    if (a.json) {
      nlohmann::json j = nlohmann::json::array();
      for (const Alert& al : alerts) j.push_back(alert_json(al, s.header()));
      std::cout << nlohmann::json{{"memory", s.path().string()}, {"alerts", j}}.dump(2) << "\n";
      return;
    }
    if (alerts.empty()) std::printf("no alerts in %s\n", s.path().c_str());
    for (const Alert& al : alerts) {
      std::string scope;
      if (!al.label.empty()) scope += "  label " + al.label;
      if (!al.robot.empty()) scope += "  robot " + al.robot;
      if (!al.source_prefix.empty()) scope += "  source " + al.source_prefix + "*";
      const bool active = alert_json(al, s.header())["active"].get<bool>();
      std::printf("%-24s min-score %.4f  query %s  since %s%s%s\n", al.name.c_str(), al.min_score,
                  al.query.c_str(), al.created_at.c_str(), scope.c_str(),
                  active ? "" : "  (inactive: another model's latent)");
    }
    return;
  }
  if (!a.remove.empty()) {
    MemoryStore s = MemoryStore::open(a.db);
    if (!s.remove_alert(a.remove))
      throw Error("memory '" + s.path().string() + "' has no alert named '" + a.remove + "'");
    std::printf("removed alert '%s'\n", a.remove.c_str());
    return;
  }
  if (!a.min_score) throw Error("--min-score is required: the cosine similarity to announce at, in [-1, 1]");
  if (a.query.empty() == !a.episode)
    throw Error("give the query as QUERY (a clip or image) or --episode ID, one of them");
  Alert al = a.scope;
  al.name = a.name;
  al.min_score = *a.min_score;
  std::optional<MemoryStore> own;
  std::optional<Recaller> rec;
  MemoryStore* store;
  if (a.episode) {  // the episode's stored latent: no model needed
    own.emplace(MemoryStore::open(a.db));
    store = &*own;
    auto e = store->get(*a.episode, false);
    if (!e)
      throw Error("memory '" + store->path().string() + "' has no episode " + std::to_string(*a.episode));
    al.latent = std::move(e->latent);
    al.query = "episode " + std::to_string(*a.episode);
  } else {                       // encoded as recall encodes its query
    parse_memory_locator(a.db);  // a bad locator fails before the model loads
    rec.emplace(
        Recaller::open(a.db, a.ckpt.empty() ? std::nullopt : std::optional<std::filesystem::path>(a.ckpt)));
    store = &rec->memory().store();
    al.latent = rec->encoder().encode(rec->read_query(a.query));
    al.query = a.query;
  }
  al.model_fingerprint = store->header().model_fingerprint;
  if (!store->add_alert(al))
    throw Error("memory '" + store->path().string() + "' has an alert named '" + al.name +
                "' already; remove it first (--remove " + al.name + ")");
  std::printf("saved alert '%s': episodes committed from now on with cosine >= %g to %s are announced\n",
              al.name.c_str(), al.min_score, al.query.c_str());
}

struct MemorizeArgs {
  std::string ckpt, db;
  std::vector<std::string> paths;
  MemorizeOptions opt;
};

struct RecallArgs {
  std::string ckpt, db, query, metric = "cosine", picture;
  RecallOptions opt;
  bool json = false;
};

struct ReconstructArgs {
  std::string ckpt, db, clip, out;
  int64_t id = -1;
};

struct PredictArgs {
  std::string ckpt, clip, out;
};

std::string segment_text(std::optional<double> a, std::optional<double> b) {
  if (!a && !b) return "";
  char buf[64];
  std::snprintf(buf, sizeof(buf), " [%.2fs-%.2fs]", a.value_or(0.0), b.value_or(0.0));
  return buf;
}

void add_memory_group(CLI::App& app) {
  auto* mem = app.add_subcommand("memory", "Inspect, export and edit a memory database");
  mem->require_subcommand(1);

  {
    auto* c = mem->add_subcommand("info", "Model, size and classes of a memory");
    auto a = std::make_shared<InfoArgs>();
    c->add_option("DB", a->db, "Memory: SQLite file or postgresql:// connection string")->required();
    c->add_flag("--check", a->check, "Also run a full integrity check of the file");
    c->callback([a] {
      MemoryStore s = MemoryStore::open(a->db, MemoryStore::read_only());
      const MemoryHeader& h = s.header();
      const auto episodes = s.list();
      std::map<std::string, int64_t> labels, robots;
      for (const auto& e : episodes) {
        ++labels[e.label.empty() ? "(unlabelled)" : e.label];
        if (!e.robot.empty()) ++robots[e.robot];
      }
      std::printf("memory       %s\n", s.path().c_str());
      std::printf("store        %s\n", s.locator().is_file() ? "SQLite file" : "PostgreSQL");
      std::printf("schema       version %d%s\n", s.schema_version(),
                  s.schema_version() < kMemorySchemaVersion
                      ? (" (read as it is; opening it for writing migrates it to " +
                         std::to_string(kMemorySchemaVersion) + ")")
                            .c_str()
                      : "");
      for (const auto& [v, when] : s.migrations())
        std::printf("migrated     to version %s at %s\n", v.c_str(), when.c_str());
      std::printf("episodes     %zu\n", episodes.size());
      std::printf("latent       %lld float32\n", static_cast<long long>(h.latent_dim));
      std::printf("model        %s  fingerprint %s\n", h.model_name.c_str(), h.model_fingerprint.c_str());
      std::printf("checkpoint   %s\n", h.model_checkpoint.c_str());
      std::printf("frames       %d in, %d predicted, %dx%d\n", h.frames_in, h.frames_out, h.image_size,
                  h.image_size);
      std::printf("created      %s\n", h.created_at.c_str());
      std::printf("classes      %zu\n", labels.size());
      for (const auto& [l, n] : labels) std::printf("  %-28s %lld\n", l.c_str(), static_cast<long long>(n));
      if (!robots.empty()) {
        std::printf("robots       %zu\n", robots.size());
        for (const auto& [r, n] : robots) std::printf("  %-28s %lld\n", r.c_str(), static_cast<long long>(n));
      }
      if (const auto alerts = s.alerts(); !alerts.empty())
        std::printf("alerts       %zu (memory watch-for DB --list)\n", alerts.size());
      if (a->check) {
        const std::string r = s.integrity_check();
        std::printf("integrity    %s\n", r.c_str());
        if (r != "ok") throw Error("memory '" + s.path().string() + "' failed its integrity check: " + r);
      }
    });
  }
  {
    auto* c = mem->add_subcommand("export", "Latents as a NumPy .npy file, metadata as JSON");
    auto a = std::make_shared<ExportArgs>();
    c->add_option("DB", a->db, "Memory: SQLite file or postgresql:// connection string")->required();
    c->add_option("--out", a->out, "Latents file (.npy, float32 [n, latent_dim])")->required();
    c->add_option("--meta", a->meta, "Metadata file (.json): one record per row of --out");
    c->callback([a] {
      MemoryStore s = MemoryStore::open(a->db, MemoryStore::read_only());
      LatentTable t = s.latents();
      write_npy(a->out, t.data.data(), t.size(), t.dim);
      if (!a->meta.empty()) {
        const auto episodes = s.list();
        std::map<int64_t, const Episode*> by_id;
        for (const auto& e : episodes) by_id[e.id] = &e;
        nlohmann::json j;
        j["memory"] = s.path().string();
        j["latent_dim"] = t.dim;
        j["model_fingerprint"] = s.header().model_fingerprint;
        j["model_checkpoint"] = s.header().model_checkpoint;
        j["episodes"] = nlohmann::json::array();
        for (int64_t i = 0; i < t.size(); ++i) {
          auto it = by_id.find(t.ids[i]);
          nlohmann::json r;
          if (it != by_id.end()) {
            r = episode_json(*it->second);
          } else {
            r["id"] = t.ids[i];
            r["label"] = t.labels[i];
          }
          r["row"] = i;
          j["episodes"].push_back(r);
        }
        write_file_atomic(a->meta, j.dump(1) + "\n");
      }
      std::printf("exported %lld latents of %lld floats to %s\n", static_cast<long long>(t.size()),
                  static_cast<long long>(t.dim), a->out.c_str());
    });
  }
  {
    auto* c = mem->add_subcommand(
        "watch-for",
        "Save a query to announce every new episode like it (serve: 'alert' events; "
        "watch --recall: alert lines); --list, --remove NAME");
    auto a = std::make_shared<WatchForArgs>();
    c->add_option("DB", a->db, "Memory: SQLite file or postgresql:// connection string")->required();
    c->add_option("NAME", a->name, "The alert's name (unique in the memory)");
    c->add_option("QUERY", a->query, "Video file, frame folder or a still image (encoded as recall does)");
    c->add_option("--episode", a->episode, "Use this stored episode's latent as the query instead of QUERY");
    c->add_option("--min-score", a->min_score,
                  "Announce episodes with cosine similarity >= this, in [-1, 1]");
    c->add_option("--label", a->scope.label, "Only episodes of this label");
    c->add_option("--robot", a->scope.robot, "Only episodes recorded by this robot or site");
    c->add_option("--source", a->scope.source_prefix, "Only episodes whose source starts with this");
    c->add_option("--model", a->ckpt, "Model checkpoint (default: the one the memory was built with)");
    c->add_flag("--list", a->list, "List the saved alerts");
    c->add_flag("--json", a->json, "With --list: JSON for programs");
    c->add_option("--remove", a->remove, "Remove the alert of this name");
    c->callback([a] { run_watch_for(*a); });
  }
  {
    auto* c = mem->add_subcommand("remove", "Remove an episode (and its key frames)");
    auto a = std::make_shared<RemoveArgs>();
    c->add_option("DB", a->db, "Memory: SQLite file or postgresql:// connection string")->required();
    c->add_option("--id", a->ids, "Episode id (repeatable)")->required();
    c->callback([a] {
      MemoryStore s = MemoryStore::open(a->db);
      for (int64_t id : a->ids) {
        if (!s.remove(id))
          throw Error("memory '" + s.path().string() + "' has no episode " + std::to_string(id));
        std::printf("removed episode %lld\n", static_cast<long long>(id));
      }
    });
  }
  {
    auto* c = mem->add_subcommand(
        "forget", "Forget episodes by age, count per label or robot, or as duplicates; reclaim the space");
    auto a = std::make_shared<ForgetArgs>();
    c->add_option("DB", a->db, "Memory: SQLite file or postgresql:// connection string")->required();
    c->add_option("--older-than", a->opt.older_than,
                  "Forget episodes recorded before this: a duration back from now (90m, 12h, 30d, 8w) or an "
                  "ISO 8601 UTC time (2026-12-01: before that day)");
    c->add_option("--keep-last", a->opt.keep_last,
                  "Keep the newest N episodes of each label (or robot, --per robot); with --older-than they "
                  "survive however old")
        ->check(CLI::NonNegativeNumber);
    c->add_option("--per", a->per, "Groups of --keep-last: label or robot")
        ->check(CLI::IsMember({"label", "robot"}));
    c->add_option("--label", a->opt.scope.labels,
                  "Only consider episodes of this label (repeatable); alone: forget them");
    c->add_option("--robot", a->opt.scope.robot,
                  "Only consider episodes of this robot or site; alone: forget them");
    c->add_option("--source", a->opt.scope.source_prefix,
                  "Only consider episodes whose source starts with this; alone: forget them");
    c->add_option("--merge-duplicates", a->opt.merge_duplicates,
                  "Episodes of one source whose latents have cosine similarity >= S with an earlier one are "
                  "forgotten (the earliest stays)");
    c->add_flag("--dry-run", a->dry_run, "List what would be forgotten; change nothing");
    c->add_flag("--vacuum", a->vacuum,
                "Then give the space back (SQLite VACUUM; PostgreSQL's autovacuum makes it reusable by the "
                "server)");
    c->callback([a] {
      a->opt.keep_last_per = a->per == "robot" ? ForgetOptions::kPerRobot : ForgetOptions::kPerLabel;
      const bool selects = !a->opt.older_than.empty() || a->opt.keep_last >= 0 || a->opt.merge_duplicates ||
                           a->opt.scope.selects_episodes();
      MemoryStore s = a->dry_run ? MemoryStore::open(a->db, MemoryStore::read_only())
                                 : MemoryStore::open(a->db);
      const std::string where = redact_locator(a->db);
      if (selects || !a->vacuum) {
        const int64_t before = s.size();
        ForgetStats st = forget(s, a->opt, a->dry_run);
        const ForgetPlan& p = st.plan;
        if (a->dry_run) {
          std::printf("%-6s  %-20s  %-12s  %-10s  %s\n", "id", "recorded", "label", "robot", "source");
          std::map<int64_t, const Episode*> by_id;
          const auto episodes = s.list();
          for (const Episode& e : episodes) by_id[e.id] = &e;
          for (int64_t id : p.ids)
            if (auto it = by_id.find(id); it != by_id.end())
              std::printf(
                  "%-6lld  %-20s  %-12s  %-10s  %s%s\n", static_cast<long long>(id),
                  it->second->created_at.c_str(), it->second->label.empty() ? "-" : it->second->label.c_str(),
                  it->second->robot.empty() ? "-" : it->second->robot.c_str(), it->second->source.c_str(),
                  segment_text(it->second->start_s, it->second->end_s).c_str());
        }
        std::printf(
            "%s %zu of %lld episodes of %s (%lld considered: %lld by age or count, %lld duplicates%s)\n",
            a->dry_run ? "would forget" : "forgot",
            a->dry_run ? p.ids.size() : static_cast<size_t>(st.removed), static_cast<long long>(before),
            where.c_str(), static_cast<long long>(p.considered), static_cast<long long>(p.retention),
            static_cast<long long>(p.duplicates),
            p.cut.empty() ? "" : (", recorded before " + p.cut).c_str());
        if (a->dry_run) {
          std::printf("dry run: nothing was removed\n");
          return;
        }
        std::printf("episodes     %lld now\n", static_cast<long long>(st.episodes_after));
      }
      if (a->vacuum) {
        const int64_t was = s.disk_bytes();
        if (s.vacuum())
          std::printf("vacuum       %s -> %s\n", megabytes(was).c_str(), megabytes(s.disk_bytes()).c_str());
        else
          std::printf(
              "vacuum       %s: PostgreSQL's autovacuum makes the space reusable by the server; its "
              "files shrink only with an administrator's VACUUM FULL\n",
              megabytes(was).c_str());
      }
    });
  }
  {
    auto* c = mem->add_subcommand("reencode",
                                  "Encode every episode again from its source with a new model (resumable)");
    auto a = std::make_shared<ReencodeArgs>();
    c->add_option("DB", a->db, "Memory: SQLite file or postgresql:// connection string")->required();
    c->add_option("--model", a->ckpt, "The new model checkpoint")->required();
    c->add_option(
        "--out", a->opt.out,
        "The new memory (file or connection string); the memory itself is left as it is. Without it "
        "(a SQLite file) the memory is replaced and the old one kept as DB.model-<fingerprint>.db");
    c->add_flag("--drop-missing", a->opt.drop_missing,
                "In place: do not keep the old memory (the episodes whose source is gone are then lost)");
    c->add_option("--batch", a->opt.batch_size, "Episodes per batch (one transaction each)")
        ->check(CLI::PositiveNumber);
    c->callback([a] {
      parse_memory_locator(a->db);  // a bad locator fails before the model loads
      if (!a->opt.out.empty()) parse_memory_locator(a->opt.out);
      EpisodeEncoder enc = EpisodeEncoder::load(a->ckpt);
      const ReencodeStats st = reencode(a->db, enc, a->opt);
      for (const ReencodeMissing& m : st.missing)
        std::fprintf(stderr, "source gone: episode %lld (%s): %s\n", static_cast<long long>(m.id),
                     m.source.c_str(), m.reason.c_str());
      std::printf(
          "re-encoded %lld of %lld episodes with %s into %s (%lld already there, %zu without a readable "
          "source)\n",
          static_cast<long long>(st.encoded + st.skipped), static_cast<long long>(st.episodes),
          a->ckpt.c_str(), redact_locator(st.memory).c_str(), static_cast<long long>(st.skipped),
          st.missing.size());
      if (!st.missing.empty())
        std::printf("kept         the %zu episodes without a source under the old model in %s\n",
                    st.missing.size(),
                    st.kept_old.empty()
                        ? (a->opt.out.empty() ? "(dropped: --drop-missing)" : redact_locator(a->db).c_str())
                        : st.kept_old.c_str());
      else if (!st.kept_old.empty()) std::printf("kept         the old memory as %s\n", st.kept_old.c_str());
    });
  }
  {
    auto* c = mem->add_subcommand(
        "backup", "Back a memory up into one SQLite file, consistent while writers run, checked at the end");
    auto a = std::make_shared<BackupArgs>();
    c->add_option("SRC", a->src, "Memory: SQLite file or postgresql:// connection string")->required();
    c->add_option("DST", a->dst, "Backup file (written under a temporary name, then renamed)")->required();
    c->add_flag("--force", a->opt.force, "Replace DST when it exists");
    c->callback([a] {
      const BackupStats st = backup_memory(a->src, a->dst, a->opt);
      std::printf("backed up %lld episodes of %s to %s\n", static_cast<long long>(st.episodes),
                  redact_locator(a->src).c_str(), a->dst.c_str());
      std::printf("checksum     %s (latents, FNV-1a 64; equal to the source's at the backup's moment)\n",
                  st.checksum.c_str());
      std::printf("schema       version %d, %s\n", st.schema_version, megabytes(st.bytes).c_str());
    });
  }
  {
    auto* c = mem->add_subcommand("restore",
                                  "Restore a backup file to a memory (a file or PostgreSQL), checked");
    auto a = std::make_shared<BackupArgs>();
    c->add_option("BACKUP", a->src, "Backup file written by memory backup")->required();
    c->add_option("DST", a->dst, "Memory to restore to: SQLite file or postgresql:// connection string")
        ->required();
    c->add_flag("--force", a->opt.force,
                "Replace a memory at DST (stop the processes that have it open first)");
    c->callback([a] {
      const BackupStats st = restore_memory(a->src, a->dst, a->opt);
      std::printf("restored %lld episodes from %s to %s\n", static_cast<long long>(st.episodes),
                  a->src.c_str(), redact_locator(a->dst).c_str());
      std::printf("checksum     %s (latents, FNV-1a 64; equal to the backup's)\n", st.checksum.c_str());
      std::printf("schema       version %d\n", st.schema_version);
    });
  }
  {
    auto* c = mem->add_subcommand(
        "copy", "Copy a memory between stores (SQLite file <-> PostgreSQL), checked at the end");
    auto a = std::make_shared<CopyArgs>();
    c->add_option("SRC", a->src, "Memory to copy: SQLite file or postgresql:// connection string")
        ->required();
    c->add_option("DST", a->dst, "Destination (created when missing, or a copy to complete)")->required();
    c->add_option("--batch", a->opt.batch_size, "Episodes per transaction")->check(CLI::PositiveNumber);
    c->callback([a] {
      CopyStats st = copy_memory(a->src, a->dst, a->opt);
      std::printf("copied %lld episodes (%lld already there) from %s to %s\n",
                  static_cast<long long>(st.copied), static_cast<long long>(st.skipped),
                  redact_locator(a->src).c_str(), redact_locator(a->dst).c_str());
      std::printf("episodes     %lld in the source, %lld in the destination\n",
                  static_cast<long long>(st.source_episodes), static_cast<long long>(st.dest_episodes));
      std::printf("checksum     %s source, %s destination (latents, FNV-1a 64)\n", st.source_checksum.c_str(),
                  st.dest_checksum.c_str());
    });
  }
}

void print_matches(const std::vector<Match>& m, Metric metric) {
  int w = 5;
  for (const Match& x : m) w = std::max(w, static_cast<int>(x.label.size()));
  w = std::min(w, 60);
  // A robot column when any match names the robot that recorded it.
  int rw = 0;
  for (const Match& x : m) rw = std::max(rw, static_cast<int>(x.robot.size()));
  if (rw > 0) rw = std::max(rw, 5);
  auto robot_cell = [&](const std::string& r) {
    if (rw == 0) return std::string();
    std::string c = r.empty() ? "-" : r;
    return c + std::string(static_cast<size_t>(rw) - c.size() + 2, ' ');
  };
  std::printf("%-4s  %-6s  %-*s  %-10s  %s%s\n", "rank", "id", w, "label",
              metric == Metric::kCosine ? "similarity" : "distance", robot_cell("robot").c_str(), "source");
  for (const Match& x : m)
    std::printf("%-4d  %-6lld  %-*s  %-10.4f  %s%s%s\n", x.rank, static_cast<long long>(x.id), w,
                x.label.empty() ? "-" : x.label.c_str(), x.score, robot_cell(x.robot).c_str(),
                x.source.c_str(), segment_text(x.start_s, x.end_s).c_str());
}

void add_memorize(CLI::App& app) {
  auto* c = app.add_subcommand("memorize", "Encode clips and store them as episodes in a memory");
  auto a = std::make_shared<MemorizeArgs>();
  c->add_option("--model", a->ckpt, "Model checkpoint")->required();
  c->add_option("--memory", a->db,
                "Memory: SQLite file or postgresql:// connection string "
                "(created when missing)")
      ->required();
  c->add_option("PATH", a->paths, "Dataset roots, video files or frame folders")->required();
  c->add_option("--format", a->opt.format,
                "Dataset layout (auto, 20bn-v1, 20bn-v2, activitynet, "
                "folders, csv, unlabelled)");
  c->add_option("--label", a->opt.label, "Label for episodes whose source has none");
  c->add_option("--split", a->opt.split,
                "Only this split of a dataset (train, validation, ...; "
                "\"\" = all)");
  c->add_option("--batch", a->opt.batch_size, "Clips per batch (one transaction each)")
      ->check(CLI::PositiveNumber);
  c->add_flag("--center-crop", a->opt.center_crop, "Crop the centred square before resizing");
  c->add_option("--robot", a->opt.robot, "The robot or site recording these episodes (provenance)");
  c->add_option("--key-frames", a->opt.key_frames.count, "Key frames stored per episode")
      ->check(CLI::NonNegativeNumber);
  c->callback([a] {
    parse_memory_locator(a->db);  // a bad locator fails before the model loads
    EpisodeEncoder enc = EpisodeEncoder::load(a->ckpt);
    std::vector<std::filesystem::path> in(a->paths.begin(), a->paths.end());
    MemorizeStats st = memorize(in, enc, a->db, a->opt);
    for (const auto& f : st.failed)
      std::fprintf(stderr, "skipped %s (%s): %s\n", f.id.c_str(), f.source.string().c_str(),
                   f.reason.c_str());
    std::printf("%lld stored, %lld already in memory, %zu failed; memory %s now holds %lld episodes\n",
                static_cast<long long>(st.stored), static_cast<long long>(st.skipped), st.failed.size(),
                redact_locator(a->db).c_str(),
                static_cast<long long>(MemoryStore::open(a->db, MemoryStore::read_only()).size()));
  });
}

void add_recall(CLI::App& app) {
  auto* c = app.add_subcommand("recall", "Find the episodes most like a video, frame folder or image");
  auto a = std::make_shared<RecallArgs>();
  c->add_option("--model", a->ckpt, "Model checkpoint (default: the one the memory was built with)");
  c->add_option("--memory", a->db, "Memory: SQLite file or postgresql:// connection string")->required();
  c->add_option("QUERY", a->query, "Video file, frame folder or a single still image")->required();
  c->add_option("--top", a->opt.top, "Matches to show")->check(CLI::PositiveNumber);
  c->add_option("--metric", a->metric, "cosine or euclidean")->check(CLI::IsMember({"cosine", "euclidean"}));
  c->add_option("--pca", a->opt.pca, "none, K (plain PCA) or class-mean:K (PCA on class means)");
  c->add_option("--index", a->opt.index,
                "exact, ivf or hnsw (approximate, for large memories), or auto (hnsw once the "
                "latents fill 256 MiB, exact below)")
      ->check(CLI::IsMember({"exact", "ivf", "hnsw", "auto"}));
  c->add_option("--nprobe", a->opt.nprobe, "IVF cells searched per query (0 = default)");
  c->add_option("--robot", a->opt.filter.robot, "Only episodes recorded by this robot or site");
  c->add_option("--label", a->opt.filter.labels, "Only episodes of this label (repeatable: any of them)");
  c->add_option("--source", a->opt.filter.source_prefix, "Only episodes whose source starts with this");
  c->add_option("--since", a->opt.filter.since,
                "Only episodes recorded at or after this UTC time (ISO 8601 or a prefix: 2026-12-16)");
  c->add_option(
      "--until", a->opt.filter.until,
      "Only episodes recorded up to this UTC time (a prefix keeps all of it: 2026-12-16 is the day)");
  c->add_option("--min-score", a->opt.filter.min_score,
                "Only matches with cosine similarity >= this (Euclidean: distance <= this)");
  c->add_flag("--json", a->json, "Print JSON for programs");
  c->add_option("--picture", a->picture, "Write the query beside each match's key frames (PNG)");
  c->callback([a] {
    a->opt.metric = metric_from_string(a->metric);
    a->opt.filter.check_times("--since", "--until");
    parse_memory_locator(a->db);  // a bad locator fails before the model loads
    Recaller r = Recaller::open(
        a->db, a->ckpt.empty() ? std::nullopt : std::optional<std::filesystem::path>(a->ckpt));
    Clip q;
    auto m = r.recall_source(a->query, a->opt, &q);
    if (a->json) {
      nlohmann::json j;
      j["query"] = a->query;
      j["memory"] = redact_locator(a->db);
      j["metric"] = a->metric;
      j["robot"] = a->opt.filter.robot;
      const RecallFilter& f = a->opt.filter;
      nlohmann::json fj = nlohmann::json::object();
      if (!f.labels.empty()) fj["labels"] = f.labels;
      if (!f.robot.empty()) fj["robot"] = f.robot;
      if (!f.source_prefix.empty()) fj["source"] = f.source_prefix;
      if (!f.since.empty()) fj["since"] = f.since;
      if (!f.until.empty()) fj["until"] = f.until;
      if (f.min_score) fj["min_score"] = *f.min_score;
      j["filter"] = fj;
      j["pca"] = a->opt.pca;
      j["index"] = a->opt.index;
      j["matches"] = matches_json(m);
      std::cout << j.dump(2) << "\n";
    } else {
      print_matches(m, a->opt.metric);
    }
    if (!a->picture.empty()) {
      std::vector<SheetRow> rows = {{"query\n" + std::filesystem::path(a->query).filename().string(), q}};
      for (const Match& x : m) {
        Clip frames;
        for (const KeyFrame& k : x.key_frames)
          append_frames(frames, decode_key_frame(k, "episode " + std::to_string(x.id)));
        char cap[128];
        std::snprintf(cap, sizeof(cap), "#%d  id %lld\n%s\n%s %.4f", x.rank, static_cast<long long>(x.id),
                      x.label.empty() ? "-" : x.label.c_str(),
                      a->opt.metric == Metric::kCosine ? "cos" : "dist", x.score);
        if (frames.frames > 0) rows.push_back({cap, frames});
      }
      write_sheet(a->picture, rows, 96);
      if (!a->json) std::printf("picture: %s\n", a->picture.c_str());
    }
  });
}

void print_psnr(const std::string& what, const FramesResult& r) {
  if (r.psnr.empty()) return;
  std::printf("%s PSNR (dB):", what.c_str());
  double mean = 0;
  for (double p : r.psnr) {
    std::printf(" %.2f", p);
    mean += p;
  }
  std::printf("   mean %.2f\n", mean / static_cast<double>(r.psnr.size()));
}

void add_reconstruct_predict(CLI::App& app) {
  {
    auto* c = app.add_subcommand("reconstruct", "Decode an episode's frames from its latent");
    auto a = std::make_shared<ReconstructArgs>();
    c->add_option("--model", a->ckpt, "Model checkpoint")->required();
    c->add_option("--memory", a->db, "Memory: SQLite file or postgresql:// connection string (with --id)");
    c->add_option("--id", a->id, "Episode id: reconstruct from its stored latent only");
    c->add_option("CLIP", a->clip, "Or a video file / frame folder to encode and reconstruct");
    c->add_option("--out", a->out, "Output folder")->required();
    c->callback([a] {
      if (a->clip.empty() == (a->db.empty() || a->id < 0))
        throw Error("give either --memory DB --id ID or a CLIP");
      if (!a->db.empty()) parse_memory_locator(a->db);  // a bad locator fails before the model loads
      EpisodeEncoder enc = EpisodeEncoder::load(a->ckpt);
      const int fin = static_cast<int>(enc.options().frames_in());
      std::vector<float> latent;
      std::optional<Clip> truth, input;  // input: the clip, for a model that decodes from its last frame too
      std::string caption;
      if (!a->clip.empty()) {
        Clip c = read_clip(a->clip, enc.sample_options());
        latent = enc.encode(c);
        truth = clip_range(c, 0, fin);
        input = c;
        caption = "reconstruction";
      } else {
        MemoryStore s = MemoryStore::open(a->db, MemoryStore::read_only());
        check_model_matches(s, enc);
        auto e = s.get(a->id, false);
        if (!e) throw Error("memory '" + s.path().string() + "' has no episode " + std::to_string(a->id));
        latent = e->latent;
        caption = "episode " + std::to_string(a->id) + (e->label.empty() ? "" : "\n" + e->label);
        // Ground truth when the source can still be read.
        try {
          SampleOptions so = enc.sample_options();
          so.start_s = e->start_s;
          so.end_s = e->end_s;
          input = read_clip(e->source, so);
          truth = clip_range(*input, 0, fin);
        } catch (const Error& err) {
          if (enc.reads_context())
            throw Error("episode " + std::to_string(a->id) + ": model '" + a->ckpt +
                        "' decodes from the latent and the episode's last observed frame, and its source "
                        "cannot be read: " +
                        err.what());
          std::fprintf(stderr, "no ground truth: %s\n", err.what());
        }
      }
      torch::Tensor f;
      Clip recon = enc.reconstruct(latent, &f, input ? &*input : nullptr);
      FramesResult r = write_frames_output(a->out, "reconstruction", recon, f, truth ? &*truth : nullptr,
                                           caption);
      print_psnr("reconstruction", r);
      std::printf("wrote %zu files to %s\n", r.files.size(), a->out.c_str());
    });
  }
  {
    auto* c = app.add_subcommand("predict", "Predict the frames that follow a clip");
    auto a = std::make_shared<PredictArgs>();
    c->add_option("--model", a->ckpt, "Model checkpoint")->required();
    c->add_option("CLIP", a->clip, "Video file or frame folder")->required();
    c->add_option("--out", a->out, "Output folder")->required();
    c->callback([a] {
      EpisodeEncoder enc = EpisodeEncoder::load(a->ckpt);
      const int fin = static_cast<int>(enc.options().frames_in());
      const int fout = static_cast<int>(enc.options().frames_out());
      Clip c = read_clip(a->clip, enc.sample_options());
      const auto latent = enc.encode(c);
      torch::Tensor fr, fp;
      Clip recon = enc.reconstruct(latent, &fr, &c);
      Clip pred = enc.predict(latent, &fp, &c);
      const Clip truth_in = clip_range(c, 0, fin), truth_future = clip_range(c, fin, fout);
      FramesResult rr = write_frames_output(a->out, "reconstruction", recon, fr, &truth_in, "reconstruction");
      FramesResult rp = write_frames_output(a->out, "prediction", pred, fp, &truth_future, "prediction");
      print_psnr("reconstruction", rr);
      print_psnr("prediction", rp);
      // The two baselines of the predicted frames (docs/evaluation.md): the
      // input frames' mean colour, and the last input frame copied.
      const torch::Tensor in = clip_to_tensor(c, 0, fin), future = clip_to_tensor(c, fin, fout);
      const torch::Tensor mean_colour = in.mean({0, 2, 3}, true).expand_as(future);
      const torch::Tensor copy_last = in.narrow(0, fin - 1, 1).expand_as(future);
      print_psnr("  baseline mean colour", FramesResult{psnr_per_frame(mean_colour, future), {}});
      print_psnr("  baseline copy last frame", FramesResult{psnr_per_frame(copy_last, future), {}});
      std::printf("wrote %zu files to %s\n", rr.files.size() + rp.files.size(), a->out.c_str());
    });
  }
}

}  // namespace

void add_memory_commands(CLI::App& app) {
  add_memory_group(app);
  add_memorize(app);
  add_recall(app);
  add_reconstruct_predict(app);
}

}  // namespace episodic::cli
