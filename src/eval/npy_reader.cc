#include "eval/npy_reader.h"

#include <cstring>
#include <regex>
#include <vector>

#include "util/error.h"
#include "util/file_util.h"

namespace episodic::eval {

cv::Mat read_npy_matrix(const std::filesystem::path& path) {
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
  if (shape.empty()) throw Error(where + ": scalar array, expected [frames, features]");
  int64_t rows = shape.size() == 1 ? 1 : shape[0], cols = shape.size() == 1 ? shape[0] : 1;
  for (size_t i = 1; i < shape.size(); ++i) cols *= shape[i];
  const size_t elem = descr == "<f4" ? 4 : 8;
  const size_t data_off = offset + header_len;
  const size_t need = static_cast<size_t>(rows * cols) * elem;
  if (bytes.size() < data_off + need)
    throw Error(where + ": holds " + std::to_string(bytes.size() - data_off) + " data bytes, the shape needs " +
                std::to_string(need));
  cv::Mat out(static_cast<int>(rows), static_cast<int>(cols), CV_32F);
  if (elem == 4) {
    std::memcpy(out.data, bytes.data() + data_off, need);
  } else {
    const char* p = bytes.data() + data_off;
    for (int64_t i = 0; i < rows * cols; ++i) {
      double v;
      std::memcpy(&v, p + i * 8, 8);
      out.ptr<float>(0)[i] = static_cast<float>(v);
    }
  }
  return out;
}

cv::Mat read_feature_file(const std::filesystem::path& dir, const std::string& clip_id) {
  std::string name = clip_id;
  for (char& c : name)
    if (c == '/') c = '_';
  const auto p = dir / (name + ".npy");
  if (!std::filesystem::exists(p))
    throw Error("features for clip '" + clip_id + "': expected the file '" + p.string() + "'");
  return read_npy_matrix(p);
}

}  // namespace episodic::eval
