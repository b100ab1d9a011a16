// The SQLite backend of MemoryStore: one file in WAL mode.
#include <sqlite3.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <thread>

#include "memory/store_backend.h"
#include "util/error.h"

namespace episodic {
namespace {

// Schema version 1, as every memory started; newer versions are reached by
// the migrations below, so a new memory and a migrated one are the same.
const char* kSchemaV1 = R"sql(
CREATE TABLE meta (
  key   TEXT PRIMARY KEY,
  value TEXT NOT NULL
);
CREATE TABLE episodes (
  id                INTEGER PRIMARY KEY AUTOINCREMENT,
  source_key        TEXT NOT NULL UNIQUE,
  source            TEXT NOT NULL,
  start_s           REAL,
  end_s             REAL,
  clip_id           TEXT NOT NULL,
  label             TEXT NOT NULL DEFAULT '',
  split             TEXT NOT NULL DEFAULT '',
  latent            BLOB NOT NULL,
  model_fingerprint TEXT NOT NULL,
  created_at        TEXT NOT NULL
);
CREATE TABLE key_frames (
  episode_id  INTEGER NOT NULL REFERENCES episodes(id) ON DELETE CASCADE,
  frame_index INTEGER NOT NULL,
  format      TEXT NOT NULL,
  image       BLOB NOT NULL,
  PRIMARY KEY (episode_id, frame_index)
);
CREATE TABLE blobs (
  name  TEXT PRIMARY KEY,
  stamp TEXT NOT NULL,
  data  BLOB NOT NULL
);
)sql";

struct Migration {
  int to;           // the version it brings the memory to
  const char* sql;  // run in the migration's transaction
};

// Each step moves a memory from version `to - 1` to `to`. Append only.
const Migration kMigrations[] = {
    {2, R"sql(
ALTER TABLE episodes ADD COLUMN robot TEXT NOT NULL DEFAULT '';
CREATE INDEX episodes_robot ON episodes(robot);
CREATE TABLE changes (
  seq        INTEGER NOT NULL,
  episode_id INTEGER NOT NULL,
  op         TEXT NOT NULL CHECK (op IN ('add', 'remove'))
);
CREATE INDEX changes_seq ON changes(seq);
INSERT INTO meta(key, value) SELECT 'changes_from', value FROM meta WHERE key = 'revision';
)sql"},
    {3, R"sql(
ALTER TABLE episodes ADD COLUMN start_frame INTEGER;
ALTER TABLE episodes ADD COLUMN end_frame INTEGER;
)sql"},
    {4, R"sql(
CREATE TABLE alerts (
  name              TEXT PRIMARY KEY,
  latent            BLOB NOT NULL,
  model_fingerprint TEXT NOT NULL,
  min_score         REAL NOT NULL,
  label             TEXT NOT NULL DEFAULT '',
  robot             TEXT NOT NULL DEFAULT '',
  source_prefix     TEXT NOT NULL DEFAULT '',
  query             TEXT NOT NULL DEFAULT '',
  created_at        TEXT NOT NULL
);
INSERT INTO meta(key, value) VALUES('alerts_revision', '0');
)sql"},
};

std::string sql_error(sqlite3* db) {
  if (db == nullptr) return "out of memory";
  std::string msg = sqlite3_errmsg(db);
  const int code = sqlite3_errcode(db) & 0xff;
  if (code == SQLITE_CORRUPT || code == SQLITE_NOTADB) msg += " (the file is corrupt)";
  return msg;
}

class Stmt {
 public:
  Stmt(sqlite3* db, const std::string& sql, const std::string& file) : db_(db), file_(file) {
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &st_, nullptr) != SQLITE_OK)
      throw Error("memory '" + file + "': " + sql_error(db));
  }
  ~Stmt() { sqlite3_finalize(st_); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;

  Stmt& bind(int i, int64_t v) { return ok(sqlite3_bind_int64(st_, i, v)); }
  Stmt& bind(int i, const std::string& v) {
    return ok(sqlite3_bind_text(st_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT));
  }
  Stmt& bind(int i, std::optional<double> v) {
    return ok(v ? sqlite3_bind_double(st_, i, *v) : sqlite3_bind_null(st_, i));
  }
  Stmt& bind_null(int i) { return ok(sqlite3_bind_null(st_, i)); }
  Stmt& bind(int i, std::optional<int64_t> v) {
    return ok(v ? sqlite3_bind_int64(st_, i, *v) : sqlite3_bind_null(st_, i));
  }
  Stmt& bind_blob(int i, const void* p, size_t n) {
    return ok(sqlite3_bind_blob(st_, i, n ? p : "", static_cast<int>(n), SQLITE_TRANSIENT));
  }
  /// True while a row is available.
  bool step() {
    const int rc = sqlite3_step(st_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    throw Error("memory '" + file_ + "': " + sql_error(db_));
  }
  void reset() {
    sqlite3_reset(st_);
    sqlite3_clear_bindings(st_);
  }
  int64_t i64(int c) const { return sqlite3_column_int64(st_, c); }
  bool is_null(int c) const { return sqlite3_column_type(st_, c) == SQLITE_NULL; }
  double real(int c) const { return sqlite3_column_double(st_, c); }
  std::string text(int c) const {
    const auto* p = reinterpret_cast<const char*>(sqlite3_column_text(st_, c));
    return p ? std::string(p, static_cast<size_t>(sqlite3_column_bytes(st_, c))) : std::string();
  }
  std::string blob(int c) const {
    const auto* p = static_cast<const char*>(sqlite3_column_blob(st_, c));
    return p ? std::string(p, static_cast<size_t>(sqlite3_column_bytes(st_, c))) : std::string();
  }

 private:
  Stmt& ok(int rc) {
    if (rc != SQLITE_OK) throw Error("memory '" + file_ + "': " + sql_error(db_));
    return *this;
  }
  sqlite3* db_;
  sqlite3_stmt* st_ = nullptr;
  std::string file_;
};

std::optional<double> opt_real(const Stmt& s, int c) {
  if (s.is_null(c)) return std::nullopt;
  return s.real(c);
}

class SqliteStore final : public MemoryStore::Impl {
 public:
  std::string file;  // the path as text, for messages
  sqlite3* db = nullptr;

  ~SqliteStore() override {
    if (db) sqlite3_close_v2(db);
  }

  void exec(const std::string& sql) {
    char* err = nullptr;
    if (sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
      std::string msg = err ? err : sql_error(db);
      sqlite3_free(err);
      throw Error("memory '" + file + "': " + msg);
    }
  }
  void rollback() { sqlite3_exec(db, "ROLLBACK", nullptr, nullptr, nullptr); }
  /// Runs f inside BEGIN (IMMEDIATE for writes) … COMMIT, rolling back on error.
  template <typename F>
  auto transaction(bool write, F&& f) {
    exec(write ? "BEGIN IMMEDIATE" : "BEGIN");
    try {
      auto r = f();
      exec("COMMIT");
      return r;
    } catch (...) {
      rollback();
      throw;
    }
  }
  int64_t pragma_int(const std::string& name) {
    Stmt s(db, "PRAGMA " + name, file);
    return s.step() ? s.i64(0) : 0;
  }
  std::optional<std::string> meta(const std::string& key) {
    Stmt s(db, "SELECT value FROM meta WHERE key = ?", file);
    s.bind(1, key);
    if (!s.step()) return std::nullopt;
    return s.text(0);
  }
  std::map<std::string, std::string> all_meta() {
    Stmt s(db, "SELECT key, value FROM meta", file);
    std::map<std::string, std::string> m;
    while (s.step()) m[s.text(0)] = s.text(1);
    return m;
  }
  void set_meta(const std::string& key, const std::string& value) {
    Stmt s(db,
           "INSERT INTO meta(key, value) VALUES(?, ?) "
           "ON CONFLICT(key) DO UPDATE SET value = excluded.value",
           file);
    s.bind(1, key).bind(2, value).step();
  }
  /// Increments meta.revision; returns the new value (the change seq).
  int64_t bump_revision() {
    exec("UPDATE meta SET value = CAST(CAST(value AS INTEGER) + 1 AS TEXT) WHERE key = 'revision'");
    return revision();
  }
  void log_change(int64_t seq, int64_t id, const char* op) {
    if (version < 2) return;
    Stmt s(db, "INSERT INTO changes(seq, episode_id, op) VALUES(?, ?, ?)", file);
    s.bind(1, seq).bind(2, id).bind(3, std::string(op)).step();
  }
  std::string columns() const {
    return std::string(
               "id, source, start_s, end_s, clip_id, label, split, model_fingerprint, "
               "created_at, ") +
           (version >= 2 ? "robot" : "'' AS robot") +
           (version >= 3 ? ", start_frame, end_frame" : ", NULL AS start_frame, NULL AS end_frame");
  }
  static Episode episode_from_row(Stmt& s) {
    Episode e;
    e.id = s.i64(0);
    e.source = s.text(1);
    e.start_s = opt_real(s, 2);
    e.end_s = opt_real(s, 3);
    e.clip_id = s.text(4);
    e.label = s.text(5);
    e.split = s.text(6);
    e.model_fingerprint = s.text(7);
    e.created_at = s.text(8);
    e.robot = s.text(9);
    if (!s.is_null(10)) e.start_frame = s.i64(10);
    if (!s.is_null(11)) e.end_frame = s.i64(11);
    return e;
  }

  // ---- Impl ----
  int64_t size() override {
    Stmt s(db, "SELECT COUNT(*) FROM episodes", file);
    s.step();
    return s.i64(0);
  }

  bool contains(const std::string& key) override {
    Stmt s(db, "SELECT 1 FROM episodes WHERE source_key = ?", file);
    s.bind(1, key);
    return s.step();
  }

  std::vector<int64_t> insert_batch(const std::vector<NewEpisode>& batch) override {
    return transaction(true, [&] {
      std::vector<int64_t> ids;
      const int64_t seq = bump_revision();
      Stmt ins(db,
               "INSERT INTO episodes(id, source_key, source, start_s, end_s, clip_id, label, "
               "split, latent, model_fingerprint, created_at, robot, start_frame, end_frame) "
               "VALUES(?,?,?,?,?,?,?,?,?,?,?,?,?,?) ON CONFLICT(source_key) DO NOTHING",
               file);
      Stmt kf(db, "INSERT INTO key_frames(episode_id, frame_index, format, image) VALUES(?,?,?,?)", file);
      const std::string now = utc_now_iso();
      for (const NewEpisode& e : batch) {
        ins.reset();
        if (e.id) ins.bind(1, *e.id);
        else ins.bind_null(1);
        ins.bind(2, source_key(e.source, e.start_s, e.end_s))
            .bind(3, e.source)
            .bind(4, e.start_s)
            .bind(5, e.end_s)
            .bind(6, e.clip_id)
            .bind(7, e.label)
            .bind(8, e.split)
            .bind_blob(9, e.latent.data(), e.latent.size() * sizeof(float))
            .bind(10, header.model_fingerprint)
            .bind(11, e.created_at.empty() ? now : e.created_at)
            .bind(12, e.robot)
            .bind(13, e.start_frame)
            .bind(14, e.end_frame);
        ins.step();
        if (sqlite3_changes(db) == 0) {  // already stored
          ids.push_back(-1);
          continue;
        }
        const int64_t id = sqlite3_last_insert_rowid(db);
        ids.push_back(id);
        log_change(seq, id, "add");
        for (const KeyFrame& f : e.key_frames) {
          kf.reset();
          kf.bind(1, id).bind(2, static_cast<int64_t>(f.index)).bind(3, f.format);
          kf.bind_blob(4, f.bytes.data(), f.bytes.size());
          kf.step();
        }
      }
      return ids;
    });
  }

  std::optional<Episode> get(int64_t id, bool with_key_frames) override {
    Stmt s(db, "SELECT " + columns() + ", latent FROM episodes WHERE id = ?", file);
    s.bind(1, id);
    if (!s.step()) return std::nullopt;
    Episode e = episode_from_row(s);
    e.latent = decode_latent(s.blob(12), e.id);
    if (with_key_frames) {
      Stmt k(db,
             "SELECT frame_index, format, image FROM key_frames WHERE episode_id = ? "
             "ORDER BY frame_index",
             file);
      k.bind(1, id);
      while (k.step()) e.key_frames.push_back({static_cast<int>(k.i64(0)), k.text(1), k.blob(2)});
    }
    return e;
  }

  std::vector<Episode> list() override {
    Stmt s(db, "SELECT " + columns() + " FROM episodes ORDER BY id", file);
    std::vector<Episode> out;
    while (s.step()) out.push_back(episode_from_row(s));
    return out;
  }

  LatentTable latents() override {
    // One read transaction: a consistent snapshot while a writer commits.
    return transaction(false, [&] {
      LatentTable t;
      t.dim = header.latent_dim;
      Stmt s(db,
             std::string("SELECT id, label, latent, ") + (version >= 2 ? "robot" : "''") +
                 " FROM episodes ORDER BY id",
             file);
      while (s.step()) {
        const int64_t id = s.i64(0);
        std::vector<float> v = decode_latent(s.blob(2), id);
        t.ids.push_back(id);
        t.labels.push_back(s.text(1));
        t.robots.push_back(s.text(3));
        t.data.insert(t.data.end(), v.begin(), v.end());
      }
      return t;
    });
  }

  bool remove(int64_t id) override {
    return transaction(true, [&] {
      Stmt s(db, "DELETE FROM episodes WHERE id = ?", file);
      s.bind(1, id).step();
      const bool removed = sqlite3_changes(db) > 0;
      if (removed) log_change(bump_revision(), id, "remove");
      return removed;
    });
  }

  int64_t remove_batch(const std::vector<int64_t>& ids) override {
    return transaction(true, [&] {
      Stmt s(db, "DELETE FROM episodes WHERE id = ?", file);
      std::vector<int64_t> removed;
      for (int64_t id : ids) {
        s.reset();
        s.bind(1, id).step();
        if (sqlite3_changes(db) > 0) removed.push_back(id);
      }
      if (removed.empty()) return int64_t{0};
      const int64_t seq = bump_revision();
      for (int64_t id : removed) log_change(seq, id, "remove");
      return static_cast<int64_t>(removed.size());
    });
  }

  bool vacuum() override {
    // VACUUM runs outside any transaction; it takes the write lock (waiting
    // busy_timeout) and rewrites the file through the WAL, so a reader never
    // sees half of it. The checkpoint then folds the WAL back and truncates it.
    exec("VACUUM");
    exec("PRAGMA wal_checkpoint(TRUNCATE)");
    return true;
  }

  int64_t disk_bytes() override {
    std::error_code ec;
    int64_t total = 0;
    for (const std::string& f : {file, file + "-wal"}) {
      const auto n = std::filesystem::file_size(f, ec);
      if (!ec) total += static_cast<int64_t>(n);
    }
    return total;
  }

  int64_t revision() override {
    const std::string v = meta("revision").value_or("0");
    try {
      return std::stoll(v);
    } catch (const std::exception&) {
      throw Error(what() + " is corrupt: meta 'revision' = '" + v + "' is not an integer");
    }
  }

  MemoryChanges changes_since(int64_t seq) override {
    return transaction(false, [&] {
      MemoryChanges c;
      c.seq = revision();
      if (c.seq == seq) return c;
      const auto from = version >= 2 ? meta("changes_from") : std::nullopt;
      if (!from || seq < std::stoll(*from) || seq > c.seq) {
        c.reset = true;
        return c;
      }
      Stmt s(db, "SELECT seq, episode_id, op FROM changes WHERE seq > ? ORDER BY rowid", file);
      s.bind(1, seq);
      while (s.step()) c.changes.push_back({s.i64(0), s.i64(1), s.text(2) == "remove"});
      return c;
    });
  }

  bool wait_for_change(int64_t seq, int timeout_ms) override {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    for (;;) {
      if (revision() > seq) return true;
      if (std::chrono::steady_clock::now() >= deadline) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }

  std::map<std::string, std::string> meta_with_prefix(const std::string& prefix) override {
    std::map<std::string, std::string> out;
    for (auto& [k, v] : all_meta())
      if (k.rfind(prefix, 0) == 0) out[k] = v;
    return out;
  }

  std::optional<MemoryStore::Blob> get_blob(const std::string& name) override {
    Stmt s(db, "SELECT stamp, data FROM blobs WHERE name = ?", file);
    s.bind(1, name);
    if (!s.step()) return std::nullopt;
    return MemoryStore::Blob{s.text(0), s.blob(1)};
  }

  void put_blob(const std::string& name, const MemoryStore::Blob& blob) override {
    Stmt s(db,
           "INSERT INTO blobs(name, stamp, data) VALUES(?,?,?) ON CONFLICT(name) DO UPDATE "
           "SET stamp = excluded.stamp, data = excluded.data",
           file);
    s.bind(1, name).bind(2, blob.stamp).bind_blob(3, blob.bytes.data(), blob.bytes.size());
    s.step();
  }

  std::vector<Alert> alerts() override {
    Stmt s(db,
           "SELECT name, latent, model_fingerprint, min_score, label, robot, source_prefix, query, "
           "created_at FROM alerts ORDER BY name",
           file);
    std::vector<Alert> out;
    while (s.step()) {
      Alert a;
      a.name = s.text(0);
      const std::string b = s.blob(1);
      a.latent.resize(b.size() / sizeof(float));
      std::memcpy(a.latent.data(), b.data(), a.latent.size() * sizeof(float));
      a.model_fingerprint = s.text(2);
      a.min_score = s.real(3);
      a.label = s.text(4);
      a.robot = s.text(5);
      a.source_prefix = s.text(6);
      a.query = s.text(7);
      a.created_at = s.text(8);
      out.push_back(std::move(a));
    }
    return out;
  }

  bool add_alert(const Alert& a) override {
    return transaction(true, [&] {
      Stmt s(db,
             "INSERT INTO alerts(name, latent, model_fingerprint, min_score, label, robot, source_prefix, "
             "query, created_at) VALUES(?,?,?,?,?,?,?,?,?) ON CONFLICT(name) DO NOTHING",
             file);
      s.bind(1, a.name)
          .bind_blob(2, a.latent.data(), a.latent.size() * sizeof(float))
          .bind(3, a.model_fingerprint)
          .bind(4, std::optional<double>(a.min_score))
          .bind(5, a.label)
          .bind(6, a.robot)
          .bind(7, a.source_prefix)
          .bind(8, a.query)
          .bind(9, a.created_at);
      s.step();
      const bool added = sqlite3_changes(db) > 0;
      if (added) bump_alerts_revision();
      return added;
    });
  }

  bool remove_alert(const std::string& name) override {
    return transaction(true, [&] {
      Stmt s(db, "DELETE FROM alerts WHERE name = ?", file);
      s.bind(1, name).step();
      const bool removed = sqlite3_changes(db) > 0;
      if (removed) bump_alerts_revision();
      return removed;
    });
  }

  void bump_alerts_revision() {
    exec("UPDATE meta SET value = CAST(CAST(value AS INTEGER) + 1 AS TEXT) WHERE key = 'alerts_revision'");
  }

  int64_t alerts_revision() override {
    const std::string v = meta("alerts_revision").value_or("0");
    try {
      return std::stoll(v);
    } catch (const std::exception&) {
      throw Error(what() + " is corrupt: meta 'alerts_revision' = '" + v + "' is not an integer");
    }
  }

  std::string integrity_check() override {
    std::string out;
    {
      Stmt s(db, "PRAGMA integrity_check", file);
      while (s.step()) {
        if (!out.empty()) out += "; ";
        out += s.text(0);
      }
    }
    if (out != "ok") return out;
    std::vector<std::string> problems;
    {
      Stmt s(db, "SELECT id, length(latent) FROM episodes WHERE length(latent) <> ? ORDER BY id", file);
      s.bind(1, header.latent_dim * static_cast<int64_t>(sizeof(float)));
      while (s.step())
        problems.push_back("episode " + std::to_string(s.i64(0)) + " has a latent of " +
                           std::to_string(s.i64(1)) + " bytes");
    }
    {
      Stmt s(db, "SELECT COUNT(*) FROM episodes WHERE model_fingerprint <> ?", file);
      s.bind(1, header.model_fingerprint).step();
      if (s.i64(0) > 0) problems.push_back(std::to_string(s.i64(0)) + " episodes of another model");
    }
    {
      Stmt s(db, "SELECT COUNT(*) FROM key_frames WHERE length(image) = 0", file);
      s.step();
      if (s.i64(0) > 0) problems.push_back(std::to_string(s.i64(0)) + " empty key frames");
    }
    if (version >= 4) {
      Stmt s(db, "SELECT name, length(latent) FROM alerts WHERE length(latent) <> ? ORDER BY name", file);
      s.bind(1, header.latent_dim * static_cast<int64_t>(sizeof(float)));
      while (s.step())
        problems.push_back("alert '" + s.text(0) + "' has a latent of " + std::to_string(s.i64(1)) +
                           " bytes");
    }
    for (const auto& p : problems) out = (out == "ok" ? "" : out + "; ") + p;
    return out;
  }
};

// No second descriptor is opened on the file here (no ifstream peek at its
// header): closing any descriptor of a file drops every POSIX lock this process
// holds on it, SQLite's included, so a process that already has the memory
// open would lose its locks. SQLite itself reports a file that is not a
// database (SQLITE_NOTADB, see not_sqlite_error); only an empty file, which
// SQLite would take for a new database, is refused by its size.
void check_sqlite_file(const std::filesystem::path& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec))
    throw Error("no memory at '" + path.string() + "' (file does not exist)");
  if (std::filesystem::is_directory(path, ec))
    throw Error("'" + path.string() + "' is a folder, not a memory database");
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) throw Error("cannot read memory '" + path.string() + "': " + ec.message());
  if (size == 0)
    throw Error("'" + path.string() + "' is not an episodic memory (not a SQLite database: empty file)");
}

Error not_sqlite_error(const std::string& file) {
  return Error("'" + file + "' is not an episodic memory (not a SQLite database: bad header)");
}

std::unique_ptr<SqliteStore> connect(const MemoryLocator& loc, bool read_only, bool create, int busy_ms) {
  auto impl = std::make_unique<SqliteStore>();
  impl->loc = loc;
  impl->file = loc.text;
  impl->read_only = read_only;
  int flags = read_only ? SQLITE_OPEN_READONLY : SQLITE_OPEN_READWRITE;
  if (create) flags |= SQLITE_OPEN_CREATE;
  flags |= SQLITE_OPEN_NOMUTEX;
  if (sqlite3_open_v2(impl->file.c_str(), &impl->db, flags, nullptr) != SQLITE_OK)
    throw Error("cannot open memory '" + impl->file + "': " + sql_error(impl->db));
  sqlite3_extended_result_codes(impl->db, 1);
  sqlite3_busy_timeout(impl->db, busy_ms);
  return impl;
}

// Runs the migrations from the file's version up to `target` (in the caller's
// transaction) and sets user_version.
void migrate(SqliteStore& s, int from, int target, bool record) {
  for (const Migration& m : kMigrations) {
    if (m.to <= from || m.to > target) continue;
    s.exec(m.sql);
    if (record)
      s.set_meta("migration/" + std::to_string(m.to),
                 utc_now_iso() + " from version " + std::to_string(m.to - 1));
  }
  s.exec("PRAGMA user_version = " + std::to_string(target));
}

}  // namespace

bool sqlite_exists(const MemoryLocator& loc) {
  std::error_code ec;
  return std::filesystem::exists(loc.text, ec) && std::filesystem::file_size(loc.text, ec) > 0;
}

std::unique_ptr<MemoryStore::Impl> open_sqlite(const MemoryLocator& loc, const MemoryStore::Options& opt) {
  check_sqlite_file(loc.text);
  auto impl = connect(loc, opt.read_only, false, opt.busy_timeout_ms);
  SqliteStore& s = *impl;
  int64_t app = 0;
  try {
    app = s.pragma_int("application_id");
  } catch (const Error& e) {
    if ((sqlite3_errcode(s.db) & 0xff) == SQLITE_NOTADB ||
        std::string(e.what()).find(sqlite3_errstr(SQLITE_NOTADB)) != std::string::npos)
      throw not_sqlite_error(s.file);
    throw;
  }
  if (app != kMemoryApplicationId) {
    char buf[16];
    std::snprintf(buf, sizeof(buf), "0x%08llX", static_cast<unsigned long long>(app) & 0xffffffffull);
    throw Error("'" + s.file +
                "' is a SQLite database but not an episodic memory "
                "(application_id " +
                buf + ", expected 0x4550494D)");
  }
  auto check_version = [&](int64_t v) {
    if (v < 1 || v > kMemorySchemaVersion)
      throw Error("memory '" + s.file + "' has schema version " + std::to_string(v) +
                  ", this episodic reads versions 1 to " + std::to_string(kMemorySchemaVersion));
  };
  int64_t version = s.pragma_int("user_version");
  check_version(version);
  s.exec("PRAGMA foreign_keys = ON");
  if (!opt.read_only) {
    s.exec("PRAGMA journal_mode = WAL");
    s.exec("PRAGMA synchronous = FULL");
    if (version < kMemorySchemaVersion) {
      version = s.transaction(true, [&] {
        const int64_t v = s.pragma_int("user_version");  // another process may have migrated it
        check_version(v);
        if (v < kMemorySchemaVersion) migrate(s, static_cast<int>(v), kMemorySchemaVersion, true);
        return static_cast<int64_t>(kMemorySchemaVersion);
      });
    }
  }
  s.version = static_cast<int>(version);
  s.header = header_from_meta(s.all_meta(), "memory '" + s.file + "'");
  return impl;
}

void create_sqlite(const MemoryLocator& loc, const MemoryHeader& header, int version) {
  const std::filesystem::path path = loc.text;
  std::error_code ec;
  if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path(), ec);
  auto impl = connect(loc, false, true, 30000);
  SqliteStore& s = *impl;
  s.exec("PRAGMA journal_mode = WAL");
  s.exec("PRAGMA synchronous = FULL");
  s.transaction(true, [&] {
    // Another process may have created it meanwhile.
    if (s.pragma_int("user_version") == 0) {
      s.exec(kSchemaV1);
      s.exec("PRAGMA application_id = " + std::to_string(kMemoryApplicationId));
      for (const auto& [k, v] : header_meta(header)) s.set_meta(k, v);
      migrate(s, 1, version, false);
    }
    return 0;
  });
}

}  // namespace episodic
