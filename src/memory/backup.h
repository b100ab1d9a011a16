// episodic/memory/backup.h — consistent backups of a memory into one SQLite
// file, and restoring them.
//
// Usage:
//   episodic::BackupStats b = episodic::backup_memory("robot.db", "backups/robot-2026-12-24.db", {});
//   episodic::BackupStats r = episodic::restore_memory("backups/robot-2026-12-24.db", "robot.db", {});
//   b.episodes, b.checksum                 // latent_checksum (memory/memory_copy.h)
//
// A backup is a SQLite memory file (docs/memory-schema.md), whatever the
// source's store:
// * a SQLite source is copied page by page with SQLite's online backup API
//   inside one read transaction of the source: the copy is the memory as one
//   commit left it, while writers keep committing (WAL: a reader never blocks
//   them). Its count and latent checksum are read in that same transaction
//   and compared with the copy's. The copy keeps the source's schema version.
// * a PostgreSQL source goes through memory copy's checked path
//   (copy_memory: ids, times, labels, key frames; count and checksum
//   compared) into a new SQLite file at the current schema version.
// Either way the copy is written under a temporary name beside DST, checked,
// fsynced and renamed onto DST, so a process killed at any moment leaves DST
// as it was (absent or the previous backup) and never half a file. The
// backup records what it holds (blob "backup": episodes, checksum, source,
// time) so that restore can check it before using it.
//
// restore_memory puts a backup at DST (a file or a PostgreSQL database):
// * the backup is opened read-only first: a file that is not a memory, is
//   corrupt, or is of a newer schema version than this build reads is
//   refused naming it and its version; an older version is migrated in the
//   restored copy (never in the backup);
// * its count and checksum must equal what the backup recorded;
// * a DST holding a memory is refused unless `force`: a file is then
//   replaced whole (its -wal/-shm and its index folder `<db>.index` go too;
//   processes that have it open must be stopped first), a PostgreSQL memory
//   of the same model has every episode removed (one logged transaction, so
//   followers drop them) before the copy; one of another model is refused;
// * a file DST is written under a temporary name and renamed, as above.
// Thread-safety: the functions open their own connections.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

namespace episodic {

struct BackupOptions {
  /// Replace an existing DST (backup: an older backup file; restore: a
  /// memory). Without it an existing DST is an Error naming it.
  bool force = false;
  /// Progress bar on stderr (PostgreSQL copies).
  bool progress = true;
};

struct BackupStats {
  int64_t episodes = 0;    ///< in the backup (restore: in DST at the end)
  std::string checksum;    ///< latent_checksum of those episodes
  int schema_version = 0;  ///< of the backup file (restore: of DST)
  int64_t bytes = 0;       ///< DST's size on disk
};

/// Backs `source` (a SQLite file or a PostgreSQL connection string) up into
/// the SQLite file `dest`. Error naming the memory when the source cannot be
/// read, dest is a connection string, dest exists without opt.force, or the
/// copy does not check out.
BackupStats backup_memory(const std::string& source, const std::filesystem::path& dest,
                          const BackupOptions& opt);

/// Restores the backup file `backup` to `dest` (file or connection string).
BackupStats restore_memory(const std::filesystem::path& backup, const std::string& dest,
                           const BackupOptions& opt);

}  // namespace episodic
