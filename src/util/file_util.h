// episodic/util/file_util.h — files written so that nothing is ever lost.
//
// Usage:
//   episodic::write_file_atomic("run/ckpt.pt", bytes);   // tmp + fsync + rename
//   std::string s = episodic::read_file("labels.json");  // throws naming the file
//
// Contract: write_file_atomic either leaves the old file untouched or replaces
// it whole with the new content; a crash in between leaves at most a stray
// "<path>.tmp.<pid>" that the next write overwrites. Parent folders are created.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>

namespace episodic {

/// Reads the whole file. Throws Error("cannot read '<path>': <reason>").
std::string read_file(const std::filesystem::path& path);

/// Writes `content` to `path` atomically (temporary name in the same folder,
/// fsync, rename). Throws Error naming the path on failure.
void write_file_atomic(const std::filesystem::path& path, const std::string& content);

/// Like write_file_atomic, but the caller writes the temporary file itself
/// (e.g. cv::imwrite, torch::save): `writer(tmp_path)` must create tmp_path.
/// The extension of `path` is kept on the temporary name so that writers that
/// pick a format by extension work.
void write_atomic_with(const std::filesystem::path& path,
                       const std::function<void(const std::filesystem::path& tmp)>& writer);

/// 64-bit FNV-1a hash, for fingerprints (not cryptographic).
uint64_t fnv1a64(const void* data, size_t size, uint64_t seed = 0xcbf29ce484222325ull);

/// Lower-case hex of a 64-bit value, 16 characters.
std::string hex64(uint64_t value);

}  // namespace episodic
