#include "memory/memory_store.h"

#include <sqlite3.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <sstream>

#include "util/error.h"

namespace episodic {
namespace {

const char* kSchema = R"sql(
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

std::string fmt_double(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.6f", v);
  return buf;
}

}  // namespace

std::string utc_now_iso() {
  std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string source_key(const std::string& source, std::optional<double> start_s,
                       std::optional<double> end_s) {
  std::string k = source;
  if (start_s || end_s)
    k += "#" + (start_s ? fmt_double(*start_s) : std::string()) + "-" +
         (end_s ? fmt_double(*end_s) : std::string());
  return k;
}

struct MemoryStore::Impl {
  std::filesystem::path path;
  std::string file;  // path as text, for messages
  sqlite3* db = nullptr;
  MemoryHeader header;
  bool read_only = false;

  ~Impl() {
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
  std::string meta_required(const std::string& key) {
    auto v = meta(key);
    if (!v) throw Error("memory '" + file + "' is corrupt: meta key '" + key + "' is missing");
    return *v;
  }
  void set_meta(const std::string& key, const std::string& value) {
    Stmt s(db, "INSERT INTO meta(key, value) VALUES(?, ?) "
               "ON CONFLICT(key) DO UPDATE SET value = excluded.value", file);
    s.bind(1, key).bind(2, value).step();
  }
  void bump_revision() {
    exec("UPDATE meta SET value = CAST(CAST(value AS INTEGER) + 1 AS TEXT) WHERE key = 'revision'");
  }
  int64_t meta_int(const std::string& key) {
    const std::string v = meta_required(key);
    try {
      size_t used = 0;
      const long long x = std::stoll(v, &used);
      if (used != v.size()) throw std::invalid_argument(v);
      return x;
    } catch (const std::exception&) {
      throw Error("memory '" + file + "' is corrupt: meta '" + key + "' = '" + v +
                  "' is not an integer");
    }
  }
  void read_header() {
    header.latent_dim = meta_int("latent_dim");
    if (header.latent_dim < 1)
      throw Error("memory '" + file + "' is corrupt: latent_dim " +
                  std::to_string(header.latent_dim));
    header.model_fingerprint = meta_required("model_fingerprint");
    header.model_checkpoint = meta("model_checkpoint").value_or("");
    header.model_name = meta("model_name").value_or("");
    header.model_options_json = meta("model_options_json").value_or("");
    header.frames_in = static_cast<int>(meta_int("frames_in"));
    header.frames_out = static_cast<int>(meta_int("frames_out"));
    header.image_size = static_cast<int>(meta_int("image_size"));
    header.created_at = meta("created_at").value_or("");
  }
  std::vector<float> decode_latent(const std::string& blob, int64_t id) const {
    if (blob.size() != static_cast<size_t>(header.latent_dim) * sizeof(float))
      throw Error("memory '" + file + "': episode " + std::to_string(id) + " has a latent of " +
                  std::to_string(blob.size()) + " bytes (" + std::to_string(blob.size() / 4) +
                  " floats), expected " + std::to_string(header.latent_dim) + " floats");
    std::vector<float> v(static_cast<size_t>(header.latent_dim));
    std::memcpy(v.data(), blob.data(), blob.size());
    return v;
  }
};

namespace {

void check_sqlite_file(const std::filesystem::path& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec))
    throw Error("no memory at '" + path.string() + "' (file does not exist)");
  if (std::filesystem::is_directory(path, ec))
    throw Error("'" + path.string() + "' is a folder, not a memory database");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("cannot read memory '" + path.string() + "'");
  char head[16] = {};
  in.read(head, sizeof(head));
  if (in.gcount() < 16 || std::memcmp(head, "SQLite format 3", 16) != 0)
    throw Error("'" + path.string() +
                "' is not an episodic memory (not a SQLite database: bad header)");
}

std::unique_ptr<MemoryStore::Impl> connect(const std::filesystem::path& path, bool read_only,
                                           bool create, int busy_ms) {
  auto impl = std::make_unique<MemoryStore::Impl>();
  impl->path = path;
  impl->file = path.string();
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

void verify_identity(MemoryStore::Impl& impl) {
  const int64_t app = impl.pragma_int("application_id");
  const int64_t version = impl.pragma_int("user_version");
  if (app != kMemoryApplicationId) {
    char buf[16];
    std::snprintf(buf, sizeof(buf), "0x%08llX", static_cast<unsigned long long>(app) & 0xffffffffull);
    throw Error("'" + impl.file + "' is a SQLite database but not an episodic memory "
                "(application_id " + buf + ", expected 0x4550494D)");
  }
  if (version != kMemorySchemaVersion)
    throw Error("memory '" + impl.file + "' has schema version " + std::to_string(version) +
                ", this episodic reads version " + std::to_string(kMemorySchemaVersion));
}

void setup_connection(MemoryStore::Impl& impl) {
  impl.exec("PRAGMA foreign_keys = ON");
  if (!impl.read_only) {
    impl.exec("PRAGMA journal_mode = WAL");
    impl.exec("PRAGMA synchronous = FULL");
  }
}

std::string describe_model(const MemoryHeader& h) {
  std::string s = "model";
  if (!h.model_name.empty()) s += " '" + h.model_name + "'";
  s += " with fingerprint " + h.model_fingerprint;
  if (!h.model_checkpoint.empty()) s += " (checkpoint " + h.model_checkpoint + ")";
  return s;
}

}  // namespace

MemoryStore::MemoryStore(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
MemoryStore::MemoryStore(MemoryStore&&) noexcept = default;
MemoryStore& MemoryStore::operator=(MemoryStore&&) noexcept = default;
MemoryStore::~MemoryStore() = default;

MemoryStore MemoryStore::open(const std::filesystem::path& path, const Options& opt) {
  check_sqlite_file(path);
  auto impl = connect(path, opt.read_only, false, opt.busy_timeout_ms);
  verify_identity(*impl);
  setup_connection(*impl);
  impl->read_header();
  return MemoryStore(std::move(impl));
}

MemoryStore MemoryStore::create_or_open(const std::filesystem::path& path,
                                        const MemoryHeader& header) {
  EPISODIC_CHECK(header.latent_dim > 0, "latent_dim " << header.latent_dim);
  std::error_code ec;
  if (std::filesystem::exists(path, ec) && std::filesystem::file_size(path, ec) > 0) {
    MemoryStore s = open(path);
    const MemoryHeader& have = s.header();
    if (have.model_fingerprint != header.model_fingerprint)
      throw Error("memory '" + path.string() + "' was built with " + describe_model(have) +
                  "; the given model has fingerprint " + header.model_fingerprint +
                  " — use that model or another memory");
    if (have.latent_dim != header.latent_dim)
      throw Error("memory '" + path.string() + "' holds " + std::to_string(have.latent_dim) +
                  "-d latents, the model makes " + std::to_string(header.latent_dim) + "-d ones");
    return s;
  }
  if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path(), ec);
  auto impl = connect(path, false, true, 30000);
  impl->exec("PRAGMA journal_mode = WAL");
  impl->exec("PRAGMA synchronous = FULL");
  impl->exec("BEGIN IMMEDIATE");
  try {
    // Another process may have created it meanwhile.
    if (impl->pragma_int("user_version") == 0) {
      impl->exec(kSchema);
      impl->exec("PRAGMA application_id = " + std::to_string(kMemoryApplicationId));
      impl->exec("PRAGMA user_version = " + std::to_string(kMemorySchemaVersion));
      MemoryHeader h = header;
      if (h.created_at.empty()) h.created_at = utc_now_iso();
      impl->set_meta("latent_dim", std::to_string(h.latent_dim));
      impl->set_meta("model_fingerprint", h.model_fingerprint);
      impl->set_meta("model_checkpoint", h.model_checkpoint);
      impl->set_meta("model_name", h.model_name);
      impl->set_meta("model_options_json", h.model_options_json);
      impl->set_meta("frames_in", std::to_string(h.frames_in));
      impl->set_meta("frames_out", std::to_string(h.frames_out));
      impl->set_meta("image_size", std::to_string(h.image_size));
      impl->set_meta("created_at", h.created_at);
      impl->set_meta("revision", "0");
    }
    impl->exec("COMMIT");
  } catch (...) {
    sqlite3_exec(impl->db, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
  impl.reset();
  return create_or_open(path, header);
}

const std::filesystem::path& MemoryStore::path() const { return impl_->path; }
const MemoryHeader& MemoryStore::header() const { return impl_->header; }

int64_t MemoryStore::size() const {
  Stmt s(impl_->db, "SELECT COUNT(*) FROM episodes", impl_->file);
  s.step();
  return s.i64(0);
}

bool MemoryStore::contains(const std::string& key) const {
  Stmt s(impl_->db, "SELECT 1 FROM episodes WHERE source_key = ?", impl_->file);
  s.bind(1, key);
  return s.step();
}

std::vector<int64_t> MemoryStore::insert_batch(const std::vector<NewEpisode>& batch) {
  if (impl_->read_only) throw Error("memory '" + impl_->file + "' is open read-only");
  const int64_t dim = impl_->header.latent_dim;
  for (size_t i = 0; i < batch.size(); ++i)
    if (static_cast<int64_t>(batch[i].latent.size()) != dim)
      throw Error("memory '" + impl_->file + "': episode from '" + batch[i].source +
                  "' has a latent of " + std::to_string(batch[i].latent.size()) +
                  " floats, the memory holds " + std::to_string(dim) + "-d latents");
  std::vector<int64_t> ids;
  impl_->exec("BEGIN IMMEDIATE");
  try {
    Stmt ins(impl_->db,
             "INSERT INTO episodes(source_key, source, start_s, end_s, clip_id, label, split, "
             "latent, model_fingerprint, created_at) VALUES(?,?,?,?,?,?,?,?,?,?) "
             "ON CONFLICT(source_key) DO NOTHING",
             impl_->file);
    Stmt kf(impl_->db,
            "INSERT INTO key_frames(episode_id, frame_index, format, image) VALUES(?,?,?,?)",
            impl_->file);
    const std::string now = utc_now_iso();
    for (const NewEpisode& e : batch) {
      ins.reset();
      ins.bind(1, source_key(e.source, e.start_s, e.end_s))
          .bind(2, e.source)
          .bind(3, e.start_s)
          .bind(4, e.end_s)
          .bind(5, e.clip_id)
          .bind(6, e.label)
          .bind(7, e.split)
          .bind_blob(8, e.latent.data(), e.latent.size() * sizeof(float))
          .bind(9, impl_->header.model_fingerprint)
          .bind(10, now);
      ins.step();
      if (sqlite3_changes(impl_->db) == 0) {  // already stored
        ids.push_back(-1);
        continue;
      }
      const int64_t id = sqlite3_last_insert_rowid(impl_->db);
      ids.push_back(id);
      for (const KeyFrame& f : e.key_frames) {
        kf.reset();
        kf.bind(1, id).bind(2, static_cast<int64_t>(f.index)).bind(3, f.format);
        kf.bind_blob(4, f.bytes.data(), f.bytes.size());
        kf.step();
      }
    }
    impl_->bump_revision();
    impl_->exec("COMMIT");
  } catch (...) {
    sqlite3_exec(impl_->db, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
  return ids;
}

namespace {
// The metadata columns of an episode row, in the order episode_from_row reads them.
constexpr const char* kEpisodeColumns =
    "id, source, start_s, end_s, clip_id, label, split, model_fingerprint, created_at";

Episode episode_from_row(Stmt& s) {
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
  return e;
}

}  // namespace

std::optional<Episode> MemoryStore::get(int64_t id, bool with_key_frames) const {
  Stmt s(impl_->db,
         std::string("SELECT ") + kEpisodeColumns + ", latent FROM episodes WHERE id = ?",
         impl_->file);
  s.bind(1, id);
  if (!s.step()) return std::nullopt;
  Episode e = episode_from_row(s);
  e.latent = impl_->decode_latent(s.blob(9), e.id);
  if (with_key_frames) {
    Stmt k(impl_->db,
           "SELECT frame_index, format, image FROM key_frames WHERE episode_id = ? "
           "ORDER BY frame_index",
           impl_->file);
    k.bind(1, id);
    while (k.step()) e.key_frames.push_back({static_cast<int>(k.i64(0)), k.text(1), k.blob(2)});
  }
  return e;
}

std::vector<Episode> MemoryStore::list() const {
  Stmt s(impl_->db, std::string("SELECT ") + kEpisodeColumns + " FROM episodes ORDER BY id",
         impl_->file);
  std::vector<Episode> out;
  while (s.step()) out.push_back(episode_from_row(s));
  return out;
}

LatentTable MemoryStore::latents() const {
  LatentTable t;
  t.dim = impl_->header.latent_dim;
  // One read transaction: a consistent snapshot while a writer commits.
  impl_->exec("BEGIN");
  try {
    Stmt s(impl_->db, "SELECT id, label, latent FROM episodes ORDER BY id", impl_->file);
    while (s.step()) {
      const int64_t id = s.i64(0);
      std::vector<float> v = impl_->decode_latent(s.blob(2), id);
      t.ids.push_back(id);
      t.labels.push_back(s.text(1));
      t.data.insert(t.data.end(), v.begin(), v.end());
    }
    impl_->exec("COMMIT");
  } catch (...) {
    sqlite3_exec(impl_->db, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
  return t;
}

bool MemoryStore::remove(int64_t id) {
  if (impl_->read_only) throw Error("memory '" + impl_->file + "' is open read-only");
  impl_->exec("BEGIN IMMEDIATE");
  try {
    Stmt s(impl_->db, "DELETE FROM episodes WHERE id = ?", impl_->file);
    s.bind(1, id).step();
    const bool removed = sqlite3_changes(impl_->db) > 0;
    if (removed) impl_->bump_revision();
    impl_->exec("COMMIT");
    return removed;
  } catch (...) {
    sqlite3_exec(impl_->db, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

std::string MemoryStore::content_stamp() const {
  return "rev" + impl_->meta("revision").value_or("0");
}

std::optional<MemoryStore::Blob> MemoryStore::get_blob(const std::string& name) const {
  Stmt s(impl_->db, "SELECT stamp, data FROM blobs WHERE name = ?", impl_->file);
  s.bind(1, name);
  if (!s.step()) return std::nullopt;
  return Blob{s.text(0), s.blob(1)};
}

void MemoryStore::put_blob(const std::string& name, const Blob& blob) {
  if (impl_->read_only) throw Error("memory '" + impl_->file + "' is open read-only");
  Stmt s(impl_->db,
         "INSERT INTO blobs(name, stamp, data) VALUES(?,?,?) ON CONFLICT(name) DO UPDATE "
         "SET stamp = excluded.stamp, data = excluded.data",
         impl_->file);
  s.bind(1, name).bind(2, blob.stamp).bind_blob(3, blob.bytes.data(), blob.bytes.size());
  s.step();
}

std::string MemoryStore::integrity_check() const {
  Stmt s(impl_->db, "PRAGMA integrity_check", impl_->file);
  std::string out;
  while (s.step()) {
    if (!out.empty()) out += "; ";
    out += s.text(0);
  }
  return out;
}

}  // namespace episodic
