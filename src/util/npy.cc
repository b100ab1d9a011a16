#include "util/npy.h"

#include <cstring>
#include <regex>

#include "util/error.h"
#include "util/file_util.h"

namespace episodic {

std::string npy_bytes(const float* data, int64_t rows, int64_t cols) {
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (" + std::to_string(rows) + ", " +
                       std::to_string(cols) + "), }";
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

NpyArray read_npy(const std::filesystem::path& path) {
  const std::string bytes = read_file(path);
  const std::string where = "'" + path.string() + "'";
  if (bytes.size() < 10 || bytes.compare(0, 6, "\x93NUMPY") != 0)
    throw Error(where + ": not a .npy file (magic \\x93NUMPY missing)");
  const int major = static_cast<unsigned char>(bytes[6]);
  size_t header_len = 0, offset = 0;
  if (major == 1) {
    header_len = static_cast<unsigned char>(bytes[8]) | (static_cast<unsigned char>(bytes[9]) << 8);
    offset = 10;
  } else if (major == 2 || major == 3) {
    if (bytes.size() < 12) throw Error(where + ": truncated .npy header");
    uint32_t l = 0;
    std::memcpy(&l, bytes.data() + 8, 4);
    header_len = l;
    offset = 12;
  } else {
    throw Error(where + ": .npy format version " + std::to_string(major) + " (expected 1, 2 or 3)");
  }
  if (bytes.size() < offset + header_len) throw Error(where + ": truncated .npy header");
  const std::string header = bytes.substr(offset, header_len);
  std::smatch m;
  if (!std::regex_search(header, m, std::regex("'descr'\\s*:\\s*'([^']+)'")))
    throw Error(where + ": .npy header without descr");
  const std::string descr = m[1];
  if (descr != "<f4" && descr != "<f8")
    throw Error(where + ": dtype '" + descr + "', expected float32 ('<f4') or float64 ('<f8')");
  if (std::regex_search(header, m, std::regex("'fortran_order'\\s*:\\s*True")))
    throw Error(where + ": Fortran-order array; save it C-ordered (numpy.ascontiguousarray)");
  if (!std::regex_search(header, m, std::regex("'shape'\\s*:\\s*\\(([^)]*)\\)")))
    throw Error(where + ": .npy header without shape");
  std::vector<int64_t> shape;
  const std::string dims = m[1];
  std::regex num("\\d+");
  for (auto it = std::sregex_iterator(dims.begin(), dims.end(), num); it != std::sregex_iterator(); ++it)
    shape.push_back(std::stoll(it->str()));
  int64_t count = 1;
  for (int64_t d : shape) count *= d;
  const size_t elem = descr == "<f4" ? 4 : 8;
  const size_t data_off = offset + header_len;
  const size_t need = static_cast<size_t>(count) * elem;
  if (bytes.size() < data_off + need)
    throw Error(where + ": holds " + std::to_string(bytes.size() - data_off) +
                " data bytes, the shape needs " + std::to_string(need));
  NpyArray out;
  out.shape = std::move(shape);
  out.data.resize(static_cast<size_t>(count));
  if (elem == 4) {
    std::memcpy(out.data.data(), bytes.data() + data_off, need);
  } else {
    const char* p = bytes.data() + data_off;
    for (int64_t i = 0; i < count; ++i) {
      double v;
      std::memcpy(&v, p + i * 8, 8);
      out.data[static_cast<size_t>(i)] = static_cast<float>(v);
    }
  }
  return out;
}

}  // namespace episodic
