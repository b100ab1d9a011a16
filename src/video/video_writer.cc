#include "video/video_writer.h"

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/imgutils.h>
#include <libavutil/opt.h>
#include <libswscale/swscale.h>
}

#include <cctype>
#include <cstdlib>
#include <memory>
#include <mutex>
#include <string>

#include "util/error.h"
#include "util/file_util.h"
#include "util/strings.h"

namespace episodic {
namespace fs = std::filesystem;

std::string ffmpeg_binary() {
  const char* env = std::getenv("EPISODIC_FFMPEG");
  return env && *env ? env : "ffmpeg";
}

namespace {


std::string av_error(int code) {
  char buf[AV_ERROR_MAX_STRING_SIZE] = {0};
  av_strerror(code, buf, sizeof buf);
  return buf;
}

struct Codec {
  const char* encoder;
  AVPixelFormat pix_fmt;
};

Codec codec_for(const std::string& ext) {
  if (ext == ".webm") return {"libvpx-vp9", AV_PIX_FMT_YUV420P};
  if (ext == ".mp4" || ext == ".mov" || ext == ".mkv" || ext == ".m4v")
    return {"libx264", AV_PIX_FMT_YUV420P};
  if (ext == ".avi") return {"mjpeg", AV_PIX_FMT_YUVJ420P};
  throw Error("cannot write video with extension '" + ext + "': expected .webm, .mp4, .mov, .mkv or .avi");
}

// Owns the libav objects of one encoding.
struct Encoder {
  AVFormatContext* oc = nullptr;
  AVCodecContext* cc = nullptr;
  AVFrame* frame = nullptr;
  AVPacket* pkt = nullptr;
  SwsContext* sws = nullptr;
  AVStream* st = nullptr;
  bool header_written = false;
  ~Encoder() {
    sws_freeContext(sws);
    av_packet_free(&pkt);
    av_frame_free(&frame);
    avcodec_free_context(&cc);
    if (oc) {
      if (oc->pb) avio_closep(&oc->pb);
      avformat_free_context(oc);
    }
  }
};

void encode(const fs::path& tmp, const fs::path& shown, const Clip& clip, const VideoWriteOptions& opt) {
  auto fail = [&](const std::string& what, int code) {
    return Error("cannot write video '" + shown.string() + "': " + what +
                 (code < 0 ? ": " + av_error(code) : std::string()));
  };
  const Codec codec = codec_for(to_lower(shown.extension().string()));
  if (std::string(codec.encoder) == "libx264" && (clip.width % 2 || clip.height % 2))
    throw fail("H.264 needs an even width and height, got " + std::to_string(clip.width) + "x" +
                   std::to_string(clip.height) + " (use .webm)",
               0);
  Encoder e;
  int rc = avformat_alloc_output_context2(&e.oc, nullptr, nullptr, tmp.c_str());
  if (rc < 0 || !e.oc) throw fail("no container for this extension", rc);
  const AVCodec* enc = avcodec_find_encoder_by_name(codec.encoder);
  if (!enc) throw fail(std::string("this FFmpeg has no ") + codec.encoder + " encoder", 0);
  e.st = avformat_new_stream(e.oc, nullptr);
  e.cc = avcodec_alloc_context3(enc);
  if (!e.st || !e.cc) throw fail("out of memory", 0);
  const AVRational fps = av_d2q(opt.fps > 0 ? opt.fps : 12.0, 100000);
  e.cc->width = clip.width;
  e.cc->height = clip.height;
  e.cc->pix_fmt = codec.pix_fmt;
  e.cc->time_base = av_inv_q(fps);
  e.cc->framerate = fps;
  e.cc->gop_size = 12;
  e.cc->thread_count = std::max(1, opt.threads);
  if (e.oc->oformat->flags & AVFMT_GLOBALHEADER) e.cc->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
  AVDictionary* o = nullptr;
  const std::string crf = std::to_string(opt.crf);
  if (std::string(codec.encoder) == "libvpx-vp9") {
    av_dict_set(&o, "crf", crf.c_str(), 0);
    av_dict_set(&o, "b", "0", 0);
    av_dict_set(&o, "deadline", "realtime", 0);
    av_dict_set(&o, "cpu-used", "8", 0);
    av_dict_set(&o, "row-mt", "0", 0);
  } else if (std::string(codec.encoder) == "libx264") {
    av_dict_set(&o, "preset", "veryfast", 0);
    av_dict_set(&o, "crf", std::to_string(std::min(opt.crf, 51)).c_str(), 0);
  } else {
    e.cc->flags |= AV_CODEC_FLAG_QSCALE;
    e.cc->global_quality = FF_QP2LAMBDA * 3;
  }
  rc = avcodec_open2(e.cc, enc, &o);
  av_dict_free(&o);
  if (rc < 0) throw fail(std::string("cannot open the ") + codec.encoder + " encoder", rc);
  rc = avcodec_parameters_from_context(e.st->codecpar, e.cc);
  if (rc < 0) throw fail("codec parameters", rc);
  e.st->time_base = e.cc->time_base;
  rc = avio_open(&e.oc->pb, tmp.c_str(), AVIO_FLAG_WRITE);
  if (rc < 0) throw fail("cannot create the file", rc);
  rc = avformat_write_header(e.oc, nullptr);
  if (rc < 0) throw fail("cannot write the container header", rc);

  e.frame = av_frame_alloc();
  e.pkt = av_packet_alloc();
  e.frame->format = codec.pix_fmt;
  e.frame->width = clip.width;
  e.frame->height = clip.height;
  if ((rc = av_frame_get_buffer(e.frame, 0)) < 0) throw fail("frame buffer", rc);
  e.sws = sws_getContext(clip.width, clip.height, AV_PIX_FMT_RGB24, clip.width, clip.height, codec.pix_fmt,
                         SWS_BICUBIC, nullptr, nullptr, nullptr);
  if (!e.sws) throw fail("no RGB to YUV conversion", 0);

  auto drain = [&]() {
    for (;;) {
      int r = avcodec_receive_packet(e.cc, e.pkt);
      if (r == AVERROR(EAGAIN) || r == AVERROR_EOF) return;
      if (r < 0) throw fail("encoding failed", r);
      av_packet_rescale_ts(e.pkt, e.cc->time_base, e.st->time_base);
      e.pkt->stream_index = e.st->index;
      r = av_interleaved_write_frame(e.oc, e.pkt);
      if (r < 0) throw fail("writing failed (disk full?)", r);
    }
  };
  for (int t = 0; t < clip.frames; ++t) {
    if ((rc = av_frame_make_writable(e.frame)) < 0) throw fail("frame buffer", rc);
    const uint8_t* src[1] = {clip.frame(t)};
    const int stride[1] = {clip.width * 3};
    sws_scale(e.sws, src, stride, 0, clip.height, e.frame->data, e.frame->linesize);
    e.frame->pts = t;
    if ((rc = avcodec_send_frame(e.cc, e.frame)) < 0) throw fail("encoding failed", rc);
    drain();
  }
  if ((rc = avcodec_send_frame(e.cc, nullptr)) < 0) throw fail("encoding failed", rc);
  drain();
  if ((rc = av_write_trailer(e.oc)) < 0) throw fail("cannot finish the container", rc);
}

}  // namespace

void write_video(const fs::path& path, const Clip& clip, const VideoWriteOptions& opt) {
  EPISODIC_CHECK(clip.frames > 0 && clip.height > 0 && clip.width > 0 &&
                     clip.rgb.size() == clip.frame_bytes() * clip.frames,
                 "clip has " << clip.rgb.size() << " bytes for " << clip.frames << "x" << clip.height << "x"
                             << clip.width << "x3");
  // Encoder statistics (x264 prints them at the info level) stay off the terminal.
  static std::once_flag quiet;
  std::call_once(quiet, [] { av_log_set_level(AV_LOG_ERROR); });
  codec_for(to_lower(path.extension().string()));  // reject an unknown extension before any file exists
  write_atomic_with(path, [&](const fs::path& tmp) { encode(tmp, path, clip, opt); });
}

}  // namespace episodic
