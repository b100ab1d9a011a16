#include "memory/npy.h"

#include "util/file_util.h"

namespace episodic {

std::string npy_bytes(const float* data, int64_t rows, int64_t cols) {
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (" +
                       std::to_string(rows) + ", " + std::to_string(cols) + "), }";
  // magic(6) + version(2) + len(2) + header + '\n' ≡ 0 (mod 64)
  const size_t unpadded = 10 + header.size() + 1;
  header.append((64 - unpadded % 64) % 64, ' ');
  header += '\n';
  std::string out("\x93NUMPY\x01\x00", 8);
  const uint16_t len = static_cast<uint16_t>(header.size());
  out += static_cast<char>(len & 0xff);
  out += static_cast<char>(len >> 8);
  out += header;
  out.append(reinterpret_cast<const char*>(data), static_cast<size_t>(rows * cols) * sizeof(float));
  return out;
}

void write_npy(const std::filesystem::path& path, const float* data, int64_t rows, int64_t cols) {
  write_file_atomic(path, npy_bytes(data, rows, cols));
}

}  // namespace episodic
