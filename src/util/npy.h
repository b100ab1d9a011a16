// episodic/util/npy.h — NumPy .npy files, read and written in one place.
//
// Usage:
//   episodic::write_npy("latents.npy", data.data(), n, 2000);  // float32 [n, 2000]
//   // Python: numpy.load("latents.npy").shape == (n, 2000)
//   episodic::NpyArray a = episodic::read_npy("features/clip-17.npy");
//   a.shape, a.data   // float32, C order
//
// Writes format 1.0: little-endian '<f4' C-order arrays with the header padded
// to a multiple of 64 bytes, as numpy.save does; atomic (temporary name +
// rename). Reads formats 1.0, 2.0 and 3.0 of little-endian float32 ('<f4')
// or float64 ('<f8', converted to float32) C-order arrays of any rank.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace episodic {

/// data: [rows, cols] row-major float32. Throws Error naming the file.
void write_npy(const std::filesystem::path& path, const float* data, int64_t rows, int64_t cols);

/// The bytes write_npy writes (for callers that store them elsewhere).
std::string npy_bytes(const float* data, int64_t rows, int64_t cols);

/// A float array read from a .npy file.
struct NpyArray {
  std::vector<int64_t> shape;  ///< as stored; empty for a scalar
  std::vector<float> data;     ///< C order, product(shape) values
};

/// Reads `path`. Throws Error naming the file for a missing or unreadable
/// file, a bad magic, an unknown format version, a truncated header or data,
/// a dtype other than '<f4'/'<f8', or a Fortran-order array.
NpyArray read_npy(const std::filesystem::path& path);

}  // namespace episodic
