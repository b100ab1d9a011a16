#include "video/video_writer.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <csignal>
#include <mutex>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "util/error.h"
#include "util/file_util.h"

extern char** environ;

namespace episodic {
namespace fs = std::filesystem;

std::string ffmpeg_binary() {
  const char* env = std::getenv("EPISODIC_FFMPEG");
  return env && *env ? env : "ffmpeg";
}

namespace {

std::string lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::vector<std::string> codec_args(const std::string& ext, const VideoWriteOptions& o) {
  const std::string crf = std::to_string(o.crf), th = std::to_string(o.threads);
  if (ext == ".webm")
    return {"-c:v", "libvpx-vp9", "-b:v", "0", "-crf", crf, "-deadline", "realtime",
            "-cpu-used", "8", "-row-mt", "0", "-threads", th, "-pix_fmt", "yuv420p"};
  if (ext == ".mp4" || ext == ".mov" || ext == ".mkv" || ext == ".m4v")
    return {"-c:v", "libx264", "-preset", "veryfast", "-crf", std::to_string(std::min(o.crf, 51)),
            "-threads", th, "-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"};
  if (ext == ".avi") return {"-c:v", "mjpeg", "-q:v", "3", "-threads", th, "-pix_fmt", "yuvj420p"};
  throw Error("cannot write video with extension '" + ext +
              "': expected .webm, .mp4, .mov, .mkv or .avi");
}

// Runs ffmpeg with `args`, writing `data` to its stdin; returns its stderr.
int run_with_stdin(const std::vector<std::string>& args, const uint8_t* data, size_t size,
                   std::string& err_text) {
  int in_pipe[2], err_pipe[2];
  if (::pipe2(in_pipe, O_CLOEXEC) != 0) throw Error(std::string("pipe: ") + std::strerror(errno));
  if (::pipe2(err_pipe, O_CLOEXEC) != 0) {
    ::close(in_pipe[0]), ::close(in_pipe[1]);
    throw Error(std::string("pipe: ") + std::strerror(errno));
  }
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, in_pipe[0], 0);
  posix_spawn_file_actions_adddup2(&fa, err_pipe[1], 2);
  posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  pid_t pid = 0;
  int rc = posix_spawnp(&pid, argv[0], &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  ::close(in_pipe[0]);
  ::close(err_pipe[1]);
  if (rc != 0) {
    ::close(in_pipe[1]);
    ::close(err_pipe[0]);
    err_text = std::string("cannot run '") + args[0] + "': " + std::strerror(rc);
    return -1;
  }
  // ffmpeg reads all input before it writes much to stderr (-loglevel error),
  // so writing first and reading stderr after cannot dead-lock.
  size_t off = 0;
  while (off < size) {
    ssize_t w = ::write(in_pipe[1], data + off, size - off);
    if (w < 0) {
      if (errno == EINTR) continue;
      break;  // ffmpeg exited early; its stderr says why
    }
    off += static_cast<size_t>(w);
  }
  ::close(in_pipe[1]);
  char buf[4096];
  for (;;) {
    ssize_t r = ::read(err_pipe[0], buf, sizeof buf);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) break;
    err_text.append(buf, static_cast<size_t>(r));
  }
  ::close(err_pipe[0]);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

}  // namespace

void write_video(const fs::path& path, const Clip& clip, const VideoWriteOptions& opt) {
  EPISODIC_CHECK(clip.frames > 0 && clip.height > 0 && clip.width > 0 &&
                     clip.rgb.size() == clip.frame_bytes() * clip.frames,
                 "clip has " << clip.rgb.size() << " bytes for " << clip.frames << "x"
                             << clip.height << "x" << clip.width << "x3");
  // An encoder that dies mid-stream must give an error, not kill the process.
  static std::once_flag ignore_sigpipe;
  std::call_once(ignore_sigpipe, [] { std::signal(SIGPIPE, SIG_IGN); });
  const std::string ext = lower(path.extension().string());
  const auto codec = codec_args(ext, opt);
  write_atomic_with(path, [&](const fs::path& tmp) {
    std::vector<std::string> args = {ffmpeg_binary(), "-nostdin", "-hide_banner", "-loglevel",
                                     "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
                                     "-s", std::to_string(clip.width) + "x" + std::to_string(clip.height),
                                     "-r", std::to_string(opt.fps), "-i", "pipe:0"};
    args.insert(args.end(), codec.begin(), codec.end());
    args.push_back(tmp.string());
    std::string err;
    int rc = run_with_stdin(args, clip.rgb.data(), clip.rgb.size(), err);
    if (rc != 0) {
      while (!err.empty() && std::isspace(static_cast<unsigned char>(err.back()))) err.pop_back();
      throw Error("cannot write video '" + path.string() + "': ffmpeg failed (exit " +
                  std::to_string(rc) + "): " + (err.empty() ? "no message" : err));
    }
  });
}

}  // namespace episodic
