#include "memory/backup.h"

#include <signal.h>
#include <sqlite3.h>

#include <cstring>
#include <nlohmann/json.hpp>

#include "memory/memory_copy.h"
#include "memory/memory_store.h"
#include "memory/searcher.h"
#include "memory/store_backend.h"
#include "util/error.h"
#include "util/file_util.h"

namespace episodic {
namespace fs = std::filesystem;
namespace {

// A raw connection: the online backup API and reads inside one transaction
// are below MemoryStore's interface.
struct Db {
  sqlite3* h = nullptr;
  std::string name;
  Db(const fs::path& path, bool write) : name(path.string()) {
    const int flags = write ? SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE : SQLITE_OPEN_READONLY;
    if (sqlite3_open_v2(name.c_str(), &h, flags, nullptr) != SQLITE_OK)
      throw Error("memory '" + name + "': cannot open: " + (h ? sqlite3_errmsg(h) : "out of memory"));
    sqlite3_busy_timeout(h, 30000);
  }
  ~Db() { sqlite3_close_v2(h); }
  Db(const Db&) = delete;
  Db& operator=(const Db&) = delete;
  void exec(const std::string& sql) {
    char* err = nullptr;
    if (sqlite3_exec(h, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
      const std::string m = err ? err : sqlite3_errmsg(h);
      sqlite3_free(err);
      throw Error("memory '" + name + "': " + m);
    }
  }
};

struct Sums {
  int64_t episodes = 0;
  std::string checksum;
};

// Count and latent checksum of the episodes as `db`'s current transaction
// sees them (latent_checksum's definition: ids and latent bytes by id).
Sums sums(Db& db, int64_t dim) {
  sqlite3_stmt* st = nullptr;
  if (sqlite3_prepare_v2(db.h, "SELECT id, latent FROM episodes ORDER BY id", -1, &st, nullptr) != SQLITE_OK)
    throw Error("memory '" + db.name + "': " + sqlite3_errmsg(db.h));
  LatentTable t;
  t.dim = dim;
  int rc;
  while ((rc = sqlite3_step(st)) == SQLITE_ROW) {
    const int64_t id = sqlite3_column_int64(st, 0);
    const auto* p = static_cast<const char*>(sqlite3_column_blob(st, 1));
    const size_t n = static_cast<size_t>(sqlite3_column_bytes(st, 1));
    if (n != static_cast<size_t>(dim) * sizeof(float)) {
      sqlite3_finalize(st);
      throw Error("memory '" + db.name + "': episode " + std::to_string(id) + " has a latent of " +
                  std::to_string(n) + " bytes, expected " + std::to_string(dim) + " floats");
    }
    t.ids.push_back(id);
    const size_t at = t.data.size();
    t.data.resize(at + static_cast<size_t>(dim));
    std::memcpy(t.data.data() + at, p, n);
  }
  sqlite3_finalize(st);
  if (rc != SQLITE_DONE) throw Error("memory '" + db.name + "': " + sqlite3_errmsg(db.h));
  return {t.size(), latent_checksum(t)};
}

// Temporary files of earlier runs that were killed (write_atomic_with names
// them <stem>.tmp.<pid><ext>; the pid no longer runs).
void remove_stale_temps(const fs::path& dest) {
  const fs::path dir = dest.has_parent_path() ? dest.parent_path() : fs::path(".");
  const std::string head = dest.stem().string() + ".tmp.", tail = dest.extension().string();
  std::error_code ec;
  for (const auto& f : fs::directory_iterator(dir, ec)) {
    std::string name = f.path().filename().string();
    for (const char* side : {"", "-journal", "-wal", "-shm"}) {
      const std::string t = tail + side;
      if (name.size() <= head.size() + t.size() || name.rfind(head, 0) != 0 ||
          name.compare(name.size() - t.size(), t.size(), t) != 0)
        continue;
      const std::string pid = name.substr(head.size(), name.size() - head.size() - t.size());
      if (pid.empty() || pid.find_first_not_of("0123456789") != std::string::npos) continue;
      if (::kill(static_cast<pid_t>(std::stol(pid)), 0) != 0 && errno == ESRCH) fs::remove(f.path(), ec);
      break;
    }
  }
}

// Records what the backup holds (checked by restore).
void record(Db& db, const Sums& s, const std::string& source) {
  const nlohmann::json j = {{"episodes", s.episodes},
                            {"checksum", s.checksum},
                            {"source", redact_locator(source)},
                            {"at", utc_now_iso()}};
  sqlite3_stmt* st = nullptr;
  if (sqlite3_prepare_v2(db.h, "INSERT OR REPLACE INTO blobs(name, stamp, data) VALUES('backup', ?, ?)", -1,
                         &st, nullptr) != SQLITE_OK)
    throw Error("memory '" + db.name + "': " + sqlite3_errmsg(db.h));
  const std::string text = j.dump();
  sqlite3_bind_text(st, 1, s.checksum.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_blob(st, 2, text.data(), static_cast<int>(text.size()), SQLITE_TRANSIENT);
  const int rc = sqlite3_step(st);
  sqlite3_finalize(st);
  if (rc != SQLITE_DONE) throw Error("memory '" + db.name + "': " + sqlite3_errmsg(db.h));
}

// `from` (inside its open read transaction) copied page by page into `to`.
void copy_pages(Db& from, const fs::path& to) {
  Db out(to, true);
  sqlite3_backup* b = sqlite3_backup_init(out.h, "main", from.h, "main");
  if (!b) throw Error("memory '" + to.string() + "': cannot start the backup: " + sqlite3_errmsg(out.h));
  const int rc = sqlite3_backup_step(b, -1);  // every page at once: one snapshot
  sqlite3_backup_finish(b);
  if (rc != SQLITE_DONE)
    throw Error("memory backup of '" + from.name + "' into '" + to.string() +
                "' failed: " + sqlite3_errstr(rc));
  // A self-contained file: no WAL to carry beside it.
  out.exec("PRAGMA journal_mode = DELETE");
}

void refuse_existing(const MemoryLocator& loc, bool force, const std::string& what) {
  if (force) return;
  const bool exists = loc.is_file() ? sqlite_exists(loc) : postgres_exists(loc, MemoryStore::Options{});
  if (exists)
    throw Error(what + ": '" + loc.display + "' already holds " + (loc.is_file() ? "a file" : "a memory") +
                "; give --force to replace it");
}

}  // namespace

BackupStats backup_memory(const std::string& source, const fs::path& dest, const BackupOptions& opt) {
  const MemoryLocator src_loc = parse_memory_locator(source);
  const MemoryLocator dst_loc = parse_memory_locator(dest.string());
  if (!dst_loc.is_file())
    throw Error("memory backup: the backup '" + dst_loc.display +
                "' must be a file (a backup is a SQLite memory file); to put a memory on a server use memory "
                "restore or memory copy");
  if (src_loc.is_file() && fs::weakly_canonical(source) == fs::weakly_canonical(dest))
    throw Error("memory backup: source and backup are the same file '" + dest.string() + "'");
  refuse_existing(dst_loc, opt.force, "memory backup");
  // Opened through the store first: a file that is not a memory, is corrupt
  // or is of a newer schema is refused here, naming it.
  MemoryStore src = MemoryStore::open(source, MemoryStore::read_only());
  const int64_t dim = src.header().latent_dim;
  remove_stale_temps(dest);
  BackupStats st;
  if (src_loc.is_file()) {
    Db from(source, false);
    from.exec("BEGIN");
    const Sums want = sums(from, dim);  // starts the read transaction the copy reads in
    write_atomic_with(dest, [&](const fs::path& tmp) {
      copy_pages(from, tmp);
      Db check(tmp, true);
      const Sums got = sums(check, dim);
      if (got.episodes != want.episodes || got.checksum != want.checksum)
        throw Error("memory backup: '" + tmp.string() + "' holds " + std::to_string(got.episodes) +
                    " episodes (latent checksum " + got.checksum + "), '" + source + "' held " +
                    std::to_string(want.episodes) + " (checksum " + want.checksum + ")");
      record(check, want, source);
    });
    from.exec("COMMIT");
    st.episodes = want.episodes;
    st.checksum = want.checksum;
  } else {
    CopyOptions co;
    co.progress = opt.progress;
    write_atomic_with(dest, [&](const fs::path& tmp) {
      const CopyStats cs = copy_memory(source, tmp.string(), co);  // counts and checksums compared
      Db out(tmp, true);
      out.exec("PRAGMA journal_mode = DELETE");
      record(out, {cs.dest_episodes, cs.dest_checksum}, source);
      st.episodes = cs.dest_episodes;
      st.checksum = cs.dest_checksum;
    });
  }
  {
    MemoryStore b = MemoryStore::open(dest, MemoryStore::read_only());
    st.schema_version = b.schema_version();
    st.bytes = b.disk_bytes();
  }
  return st;
}

BackupStats restore_memory(const fs::path& backup, const std::string& dest, const BackupOptions& opt) {
  const MemoryLocator dst_loc = parse_memory_locator(dest);
  if (!parse_memory_locator(backup.string()).is_file())
    throw Error("memory restore: the backup '" + redact_locator(backup.string()) + "' must be a SQLite file");
  if (dst_loc.is_file() && fs::weakly_canonical(backup) == fs::weakly_canonical(dest))
    throw Error("memory restore: backup and destination are the same file '" + backup.string() + "'");
  std::error_code ec;
  if (!fs::exists(backup, ec)) throw Error("memory restore: no backup file '" + backup.string() + "'");
  // Read-only: refuses what is not a memory, or a newer schema, naming it;
  // an older one is read as it is (migrated in the restored copy below).
  MemoryStore b = MemoryStore::open(backup, MemoryStore::read_only());
  const int64_t dim = b.header().latent_dim;
  const auto rec = b.get_blob("backup");
  Sums have;
  {
    Db in(backup, false);
    in.exec("BEGIN");
    have = sums(in, dim);
    in.exec("COMMIT");
  }
  if (rec) {
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(rec->bytes);
    } catch (const std::exception&) {
      throw Error("memory restore: backup '" + backup.string() + "' has an unreadable backup record");
    }
    if (j.value("episodes", int64_t{-1}) != have.episodes ||
        j.value("checksum", std::string()) != have.checksum)
      throw Error("memory restore: backup '" + backup.string() + "' holds " + std::to_string(have.episodes) +
                  " episodes (latent checksum " + have.checksum + ") but was written with " +
                  std::to_string(j.value("episodes", int64_t{-1})) + " (checksum " +
                  j.value("checksum", std::string("?")) + "): it was changed or damaged since");
  }
  refuse_existing(dst_loc, opt.force, "memory restore");
  BackupStats st;
  if (dst_loc.is_file()) {
    const fs::path dst(dest);
    remove_stale_temps(dst);
    write_atomic_with(dst, [&](const fs::path& tmp) {
      {
        Db in(backup, false);
        in.exec("BEGIN");
        copy_pages(in, tmp);
        in.exec("COMMIT");
      }
      Db(tmp, true).exec("DELETE FROM blobs WHERE name = 'backup'");  // a memory now, not a backup
      {
        MemoryStore out = MemoryStore::open(tmp);  // writable: an older schema is migrated here
        const LatentTable t = out.latents();
        if (t.size() != have.episodes || latent_checksum(t) != have.checksum)
          throw Error("memory restore: the copy of '" + backup.string() + "' does not check out");
      }
      // The replaced memory's WAL and indexes must not meet the new file.
      for (const char* side : {"-wal", "-shm", "-journal"}) fs::remove(dst.string() + side, ec);
      fs::remove_all(index_folder(dst), ec);
    });
  } else {
    if (opt.force && postgres_exists(dst_loc, MemoryStore::Options{})) {
      MemoryStore d = MemoryStore::open(dest);
      if (d.header().model_fingerprint != b.header().model_fingerprint || d.header().latent_dim != dim)
        throw Error("memory restore: '" + dst_loc.display + "' is a memory of model " +
                    d.header().model_fingerprint + "; the backup is of model " +
                    b.header().model_fingerprint + ": restore into a new database");
      std::vector<int64_t> all;
      for (const Episode& e : d.list()) all.push_back(e.id);
      d.remove_batch(all);
    }
    CopyOptions co;
    co.progress = opt.progress;
    copy_memory(backup.string(), dest, co);
  }
  MemoryStore d = MemoryStore::open(dest, MemoryStore::read_only());
  const LatentTable t = d.latents();
  st.episodes = t.size();
  st.checksum = latent_checksum(t);
  st.schema_version = d.schema_version();
  st.bytes = d.disk_bytes();
  if (st.episodes != have.episodes || st.checksum != have.checksum)
    throw Error("memory restore: '" + dst_loc.display + "' holds " + std::to_string(st.episodes) +
                " episodes (checksum " + st.checksum + "), the backup " + std::to_string(have.episodes) +
                " (checksum " + have.checksum + ")");
  return st;
}

}  // namespace episodic
