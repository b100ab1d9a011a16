// Reading user features from .npy files.
#include <gtest/gtest.h>

#include <filesystem>

#include "eval/npy_reader.h"
#include "testing/temp_dir.h"
#include "util/npy.h"
#include "util/error.h"
#include "util/file_util.h"

namespace fs = std::filesystem;
using namespace episodic::eval;

namespace {
std::string npy_v1(const std::string& header_dict, const std::string& data) {
  std::string h = header_dict;
  while ((10 + h.size() + 1) % 64) h += ' ';
  h += '\n';
  std::string out = "\x93NUMPY";
  out += '\x01';
  out += '\x00';
  out += static_cast<char>(h.size() & 0xff);
  out += static_cast<char>(h.size() >> 8);
  return out + h + data;
}
}  // namespace

TEST(NpyReader, Float32FromTheMemoryWriterAndFloat64ByHand) {
  const fs::path dir = episodic::testing::temp_root() / "npy_reader";  // the writer makes it
  fs::remove_all(dir);
  const float v[6] = {1, 2, 3, 4, 5, 6.5f};
  episodic::write_npy(dir / "clip_a.npy", v, 2, 3);
  cv::Mat m = read_feature_file(dir, "clip/a");  // '/' → '_'
  ASSERT_EQ(m.rows, 2);
  ASSERT_EQ(m.cols, 3);
  EXPECT_FLOAT_EQ(m.at<float>(1, 2), 6.5f);

  const double d[4] = {0.25, -1, 2, 3};
  episodic::write_file_atomic(dir / "b.npy",
                              npy_v1("{'descr': '<f8', 'fortran_order': False, 'shape': (4,), }",
                                     std::string(reinterpret_cast<const char*>(d), sizeof d)));
  m = read_npy_matrix(dir / "b.npy");
  ASSERT_EQ(m.rows, 1);
  ASSERT_EQ(m.cols, 4);
  EXPECT_FLOAT_EQ(m.at<float>(0, 0), 0.25f);

  episodic::write_file_atomic(dir / "i.npy",
                              npy_v1("{'descr': '<i4', 'fortran_order': False, 'shape': (1,), }", "abcd"));
  EXPECT_THROW(read_npy_matrix(dir / "i.npy"), episodic::Error);
  episodic::write_file_atomic(dir / "t.npy",
                              npy_v1("{'descr': '<f4', 'fortran_order': False, 'shape': (9,), }", "abcd"));
  EXPECT_THROW(read_npy_matrix(dir / "t.npy"), episodic::Error);  // truncated data
  episodic::write_file_atomic(dir / "x.npy", "not numpy");
  EXPECT_THROW(read_npy_matrix(dir / "x.npy"), episodic::Error);
  EXPECT_THROW(read_feature_file(dir, "missing"), episodic::Error);
  fs::remove_all(dir);
}
