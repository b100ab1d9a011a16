// episodic/memory/memory_copy.h — copy a memory between stores (SQLite file
// <-> PostgreSQL), checked at the end.
//
// Usage:
//   episodic::CopyStats st = episodic::copy_memory("robot.db", "postgresql://fleet@db/memory", {});
//   st.copied, st.skipped, st.source_checksum == st.dest_checksum
//
// The destination is created with the source's header (model fingerprint,
// checkpoint, latent size, creation time), or opened when it exists: then it
// must be of the same model and hold nothing but episodes of the source (a
// copy interrupted earlier is completed: episodes already there are skipped).
// Episodes keep their ids, creation times, labels, segments, provenance and
// key frames; saved alerts of the memory's model are copied (a name the
// destination has already is left as it is); fitted transforms (blobs) are
// not copied (they are refitted).
// Episodes go in batches, one transaction each, with a progress bar. At the
// end both sides' counts and latent checksums are compared; a difference is
// an Error naming both memories.
#pragma once

#include <cstdint>
#include <string>

#include "memory/memory_store.h"

namespace episodic {

struct CopyOptions {
  int batch_size = 64;  ///< episodes per transaction
  bool progress = true;
};

struct CopyStats {
  int64_t source_episodes = 0;  ///< in the source when the copy started
  int64_t copied = 0;           ///< stored by this copy
  int64_t skipped = 0;          ///< already in the destination
  int64_t dest_episodes = 0;    ///< in the destination at the end
  std::string source_checksum, dest_checksum;
};

/// FNV-1a (64 bit, hex) over each episode's id (int64, little-endian) and its
/// latent's float32 bytes, by ascending id: equal for two memories exactly
/// when they hold the same latents under the same ids.
std::string latent_checksum(const LatentTable& t);

CopyStats copy_memory(const std::string& source, const std::string& dest, const CopyOptions& opt);

}  // namespace episodic
