#include "service/upload.h"

#include <archive.h>
#include <archive_entry.h>

#include <algorithm>
#include <cctype>
#include <fstream>

#include "service/service_error.h"
#include "util/file_util.h"
#include "util/strings.h"

namespace episodic::service {
namespace fs = std::filesystem;

TempDir::TempDir(fs::path path) : path_(std::move(path)) { fs::create_directories(path_); }
TempDir::~TempDir() {
  std::error_code ec;
  fs::remove_all(path_, ec);
}

std::string Upload::kind_name() const {
  switch (kind) {
    case kVideo: return "video";
    case kImage: return "image";
    case kFrames: return "frames";
  }
  return "video";
}

namespace {

bool starts(const std::string& b, size_t at, const char* magic, size_t n) {
  return b.size() >= at + n && b.compare(at, n, magic, n) == 0;
}


bool is_frame_name(const std::string& name) {
  const std::string e = to_lower(fs::path(name).extension().string());
  return e == ".jpg" || e == ".jpeg" || e == ".png" || e == ".bmp";
}

std::string first_bytes_hex(const std::string& b) {
  static const char* d = "0123456789abcdef";
  std::string s;
  for (size_t i = 0; i < std::min<size_t>(b.size(), 8); ++i) {
    s += d[static_cast<unsigned char>(b[i]) >> 4];
    s += d[static_cast<unsigned char>(b[i]) & 15];
  }
  return s.empty() ? "(empty)" : s;
}

// Extracts the archive's image members into `folder` by base name.
void extract_frames(const std::string& bytes, const std::string& what, const fs::path& folder,
                    int64_t max_bytes) {
  struct Closer {
    archive* a;
    ~Closer() { archive_read_free(a); }
  } ar{archive_read_new()};
  archive_read_support_filter_all(ar.a);
  archive_read_support_format_tar(ar.a);
  archive_read_support_format_zip(ar.a);
  if (archive_read_open_memory(ar.a, bytes.data(), bytes.size()) != ARCHIVE_OK)
    throw ServiceError(422, "unreadable_upload",
                       what + ": not a readable archive: " + archive_error_string(ar.a));
  fs::create_directories(folder);
  int64_t total = 0;
  int frames = 0;
  archive_entry* e = nullptr;
  for (;;) {
    const int r = archive_read_next_header(ar.a, &e);
    if (r == ARCHIVE_EOF) break;
    if (r != ARCHIVE_OK && r != ARCHIVE_WARN)
      throw ServiceError(422, "unreadable_upload", what + ": corrupt archive: " + archive_error_string(ar.a));
    if (archive_entry_filetype(e) != AE_IFREG) continue;
    const char* raw = archive_entry_pathname(e);
    const std::string base = raw ? fs::path(raw).filename().string() : "";
    if (base.empty() || base[0] == '.' || !is_frame_name(base)) continue;
    std::string data;
    char buf[1 << 16];
    for (;;) {
      const la_ssize_t n = archive_read_data(ar.a, buf, sizeof buf);
      if (n < 0)
        throw ServiceError(422, "unreadable_upload",
                           what + ": corrupt archive member '" + base + "': " + archive_error_string(ar.a));
      if (n == 0) break;
      total += n;
      if (total > max_bytes)
        throw ServiceError(413, "too_large",
                           what + ": archive expands past " + std::to_string(max_bytes >> 20) + " MiB");
      data.append(buf, static_cast<size_t>(n));
    }
    std::ofstream(folder / base, std::ios::binary)
        .write(data.data(), static_cast<std::streamsize>(data.size()));
    ++frames;
  }
  if (frames == 0)
    throw ServiceError(422, "unreadable_upload", what + ": the archive holds no jpg, png or bmp frame");
}

}  // namespace

Upload Upload::from_bytes(const std::string& bytes, const std::string& filename, const fs::path& dir,
                          int64_t max_archive_bytes) {
  Upload u;
  u.filename = filename;
  u.bytes = static_cast<int64_t>(bytes.size());
  u.hash = hex64(fnv1a64(bytes.data(), bytes.size()));
  const std::string what = "upload '" + (filename.empty() ? std::string("(unnamed)") : filename) + "'";
  if (starts(bytes, 0, "\x89PNG", 4)) {
    u.kind = kImage, u.extension = "png";
  } else if (starts(bytes, 0, "\xFF\xD8\xFF", 3)) {
    u.kind = kImage, u.extension = "jpg";
  } else if (starts(bytes, 0, "BM", 2) && bytes.size() > 26) {
    u.kind = kImage, u.extension = "bmp";
  } else if (starts(bytes, 0, "\x1A\x45\xDF\xA3", 4)) {
    u.kind = kVideo, u.extension = "webm";
  } else if (starts(bytes, 4, "ftyp", 4)) {
    u.kind = kVideo, u.extension = "mp4";
  } else if (starts(bytes, 0, "RIFF", 4) && starts(bytes, 8, "AVI ", 4)) {
    u.kind = kVideo, u.extension = "avi";
  } else if (starts(bytes, 257, "ustar", 5)) {
    u.kind = kFrames, u.extension = "tar";
  } else if (starts(bytes, 0, "PK\x03\x04", 4)) {
    u.kind = kFrames, u.extension = "zip";
  } else if (starts(bytes, 0, "\x1F\x8B", 2)) {
    u.kind = kFrames, u.extension = "tar.gz";
  } else {
    throw ServiceError(415, "unsupported_media",
                       what +
                           " is not a video (webm, mp4, avi), image (png, jpg, bmp) or "
                           "frames archive (tar, tar.gz, zip); its first bytes are " +
                           first_bytes_hex(bytes));
  }
  const fs::path file = dir / ("upload-" + u.hash + "." + u.extension);
  std::ofstream(file, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (u.kind == kFrames) {
    u.path = dir / ("frames-" + u.hash);
    extract_frames(bytes, what, u.path, max_archive_bytes);
  } else {
    u.path = file;
  }
  return u;
}

}  // namespace episodic::service
