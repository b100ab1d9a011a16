// episodic/service/upload.h — an uploaded file, recognised by its bytes.
//
// Usage:
//   episodic::service::TempDir dir("/tmp/episodic-serve-123");     // removed on destruction
//   auto u = episodic::service::Upload::from_bytes(body, "clip.webm", dir.path());
//   u.kind            // kVideo, kImage or kFrames
//   u.path            // a file (video, image) or folder of frames read_clip() accepts
//
// The kind comes from the first bytes, never from the name a client gave:
//   PNG, JPEG, BMP → image; WebM/Matroska, MP4/MOV (ftyp), AVI (RIFF) → video;
//   tar, zip, gzip (a tar.gz) → frames archive: its jpg/png/bmp members are
//   extracted (libarchive) into a folder by their base names, so read_clip()
//   reads them in numeric order; other members are ignored, paths never leave
//   the folder. Anything else throws ServiceError 415; an archive that holds
//   no frame, is corrupt or expands past `max_archive_bytes` throws 422 / 413.
// Whether a video decodes is found out when it is read (ServiceError 422).
// Thread-safety: independent objects; nothing shared.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

namespace episodic::service {

class TempDir {
 public:
  /// Creates `path` (and parents); removes it with everything in it at the end.
  explicit TempDir(std::filesystem::path path);
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

struct Upload {
  enum Kind { kVideo, kImage, kFrames } kind = kVideo;
  /// The file (video, image) or folder (frames) to read.
  std::filesystem::path path;
  /// The name the client gave (for messages and clip ids), may be empty.
  std::string filename;
  /// The uploaded bytes' extension by kind: "webm", "mp4", "avi", "png", "jpg", "bmp", "tar", "zip", "tar.gz".
  std::string extension;
  /// 64-bit FNV-1a of the bytes, hex.
  std::string hash;
  int64_t bytes = 0;

  /// Writes `bytes` under `dir` (which must exist) and classifies them.
  static Upload from_bytes(const std::string& bytes, const std::string& filename,
                           const std::filesystem::path& dir, int64_t max_archive_bytes = int64_t{1} << 30);
  /// "video", "image" or "frames".
  std::string kind_name() const;
};

}  // namespace episodic::service
