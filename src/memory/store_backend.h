// episodic/memory/store_backend.h — the interface behind MemoryStore (internal).
//
// MemoryStore (memory_store.h) parses the locator and forwards every call to
// one backend: SQLite (sqlite_store.cc) or PostgreSQL (pg_store.cc). Both keep
// the same tables (docs/memory-schema.md) and the same guarantees; what they
// share (header <-> meta keys, latent checks, migrations' bookkeeping) is here.
// Only the memory component includes this header (and its tests).
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "memory/memory_store.h"

namespace episodic {

struct MemoryStore::Impl {
  MemoryLocator loc;
  std::filesystem::path display;  ///< loc.display, as path() returns it
  MemoryHeader header;
  bool read_only = false;
  int version = 0;  ///< schema version of the memory as opened

  virtual ~Impl() = default;
  virtual int64_t size() = 0;
  virtual bool contains(const std::string& key) = 0;
  /// The batch is already validated (latent sizes).
  virtual std::vector<int64_t> insert_batch(const std::vector<NewEpisode>& batch) = 0;
  virtual std::optional<Episode> get(int64_t id, bool with_key_frames) = 0;
  virtual std::vector<Episode> list() = 0;
  virtual LatentTable latents() = 0;
  virtual bool remove(int64_t id) = 0;
  /// `ids` ascending, without repeats.
  virtual int64_t remove_batch(const std::vector<int64_t>& ids) = 0;
  virtual bool vacuum() = 0;
  virtual int64_t disk_bytes() = 0;
  /// meta 'revision' (the change sequence).
  virtual int64_t revision() = 0;
  virtual MemoryChanges changes_since(int64_t seq) = 0;
  virtual bool wait_for_change(int64_t seq, int timeout_ms) = 0;
  virtual std::map<std::string, std::string> meta_with_prefix(const std::string& prefix) = 0;
  virtual std::optional<MemoryStore::Blob> get_blob(const std::string& name) = 0;
  virtual void put_blob(const std::string& name, const MemoryStore::Blob& blob) = 0;
  virtual std::string integrity_check() = 0;
  /// Alerts (schema >= 4; the facade checks version and arguments).
  virtual std::vector<Alert> alerts() = 0;
  /// `a` validated, created_at set; false when the name is taken.
  virtual bool add_alert(const Alert& a) = 0;
  virtual bool remove_alert(const std::string& name) = 0;
  virtual int64_t alerts_revision() = 0;
  /// See MemoryStore::unreachable_for_s() / try_reconnect(); a file is always reachable.
  virtual std::optional<double> unreachable_for_s() { return std::nullopt; }
  virtual bool try_reconnect() { return true; }

  /// "memory '<display>'" — the start of most messages.
  std::string what() const { return "memory '" + loc.display + "'"; }
  /// Throws Error unless `blob` holds exactly latent_dim floats.
  std::vector<float> decode_latent(const std::string& blob, int64_t id) const;
};

/// Opens an existing memory (refusing foreign or newer ones; migrating an
/// older one unless read-only).
std::unique_ptr<MemoryStore::Impl> open_sqlite(const MemoryLocator& loc, const MemoryStore::Options& opt);
std::unique_ptr<MemoryStore::Impl> open_postgres(const MemoryLocator& loc, const MemoryStore::Options& opt);
/// Creates the memory's tables at schema `version` (kMemorySchemaVersion, or
/// an older one for migration tests) unless it exists; never checks the model.
void create_sqlite(const MemoryLocator& loc, const MemoryHeader& header, int version);
void create_postgres(const MemoryLocator& loc, const MemoryHeader& header, int version,
                     const MemoryStore::Options& opt);
/// True when the locator names a memory that exists (a non-empty file; a
/// database holding the memory's tables).
bool sqlite_exists(const MemoryLocator& loc);
bool postgres_exists(const MemoryLocator& loc, const MemoryStore::Options& opt);

/// The meta rows a new memory starts with.
std::vector<std::pair<std::string, std::string>> header_meta(const MemoryHeader& header);
/// The header from meta rows; Error naming the memory when a key is missing
/// or malformed.
MemoryHeader header_from_meta(const std::map<std::string, std::string>& meta, const std::string& what);
/// Parses a meta integer; Error naming the memory and key otherwise.
int64_t meta_integer(const std::map<std::string, std::string>& meta, const std::string& key,
                     const std::string& what);

/// The text of a double that reads back bit-exact ("%.17g").
std::string exact_double(double v);

}  // namespace episodic
