// episodic/memory/npy.h — NumPy .npy files (format version 1.0).
//
// Usage:
//   episodic::write_npy("latents.npy", data.data(), n, 2000);  // float32 [n, 2000]
//   // Python: numpy.load("latents.npy").shape == (n, 2000)
//
// Writes little-endian '<f4' C-order arrays with the header padded to a
// multiple of 64 bytes, as numpy.save does; atomic (temporary name + rename).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

namespace episodic {

/// data: [rows, cols] row-major float32. Throws Error naming the file.
void write_npy(const std::filesystem::path& path, const float* data, int64_t rows, int64_t cols);

/// The bytes write_npy writes (for callers that store them elsewhere).
std::string npy_bytes(const float* data, int64_t rows, int64_t cols);

}  // namespace episodic
