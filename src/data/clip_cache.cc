#include "data/clip_cache.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <condition_variable>
#include <cstring>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <sstream>
#include <unordered_map>

#include "data/cache_lock.h"
#include "util/parallel_for.h"
#include "util/error.h"
#include "util/file_util.h"
#include "util/progress.h"

namespace episodic {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr char kMagic[8] = {'E', 'P', 'C', 'L', 'I', 'P', 'S', '\0'};
constexpr uint32_t kVersion = 1;
constexpr uint32_t kHeaderBytes = 64;
constexpr uint64_t kMaxShardBytes = uint64_t{1} << 30;
constexpr const char* kIndexName = "index.json";

// The 64-byte shard header (docs/cache-format.md); little-endian on disk.
struct ShardHeader {
  char magic[8];
  uint32_t version;
  uint32_t header_bytes;
  uint32_t frames, height, width, channels;
  char channel_order[4];
  uint32_t shard_index;
  uint64_t clip_count;
  uint64_t clip_bytes;
  uint64_t reserved;
};
static_assert(sizeof(ShardHeader) == kHeaderBytes, "shard header must be 64 bytes");

std::string shard_name(size_t i) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "shard-%05zu.bin", i);
  return buf;
}

uint64_t clip_bytes_of(const CacheOptions& o) {
  return static_cast<uint64_t>(o.frames) * o.height * o.width * 3;
}

std::string settings_text(const CacheOptions& o) {
  std::ostringstream os;
  os << "frames=" << o.frames << " size=" << o.width << "x" << o.height
     << " center_crop=" << (o.center_crop ? "on" : "off");
  return os.str();
}

// A fingerprint of what the cache was made from: every clip's identity,
// source, segment, label and split, and the class list.
uint64_t list_fingerprint(const ClipList& list) {
  std::string s;
  for (const auto& c : list.classes) s += c + '\n';
  s += '\x1e';
  for (const auto& c : list.clips) {
    std::ostringstream os;
    os.precision(17);
    os << c.id << '\x1f' << c.source.string() << '\x1f' << (c.start_s ? *c.start_s : -1.0) << '\x1f'
       << (c.end_s ? *c.end_s : -1.0) << '\x1f' << c.label << '\x1f' << c.label_index << '\x1f' << c.split
       << '\n';
    s += os.str();
  }
  return fnv1a64(s.data(), s.size());
}

json clip_json(const ClipInfo& c) {
  json j = {{"id", c.id},
            {"source", c.source.string()},
            {"label", c.label},
            {"label_index", c.label_index},
            {"split", c.split}};
  if (c.start_s) j["start_s"] = *c.start_s;
  if (c.end_s) j["end_s"] = *c.end_s;
  return j;
}

class ShardWriter {
 public:
  ShardWriter(fs::path dir, const CacheOptions& o) : dir_(std::move(dir)), opt_(o) {
    clip_bytes_ = clip_bytes_of(o);
    per_shard_ = std::max<uint64_t>(1, kMaxShardBytes / std::max<uint64_t>(clip_bytes_, 1));
  }
  ~ShardWriter() {
    if (fd_ >= 0) ::close(fd_);
  }

  // Appends one clip; returns (shard, slot).
  std::pair<size_t, uint64_t> append(const uint8_t* data) {
    if (fd_ < 0 || count_ == per_shard_) open_next();
    write_all(data, clip_bytes_);
    return {shards_.size() - 1, count_++};
  }

  // Finishes the last shard; returns [{file, clips, bytes}].
  json finish() {
    if (fd_ >= 0) close_current();
    return shards_;
  }

 private:
  void open_next() {
    if (fd_ >= 0) close_current();
    path_ = dir_ / shard_name(shards_.size());
    fd_ = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd_ < 0) throw Error("cannot write '" + path_.string() + "': " + std::strerror(errno));
    shards_.push_back({{"file", path_.filename().string()}, {"clips", 0}, {"bytes", 0}});
    count_ = 0;
    ShardHeader h = header(0);
    write_all(reinterpret_cast<const uint8_t*>(&h), sizeof h);
  }
  ShardHeader header(uint64_t count) const {
    ShardHeader h{};
    std::memcpy(h.magic, kMagic, 8);
    h.version = kVersion;
    h.header_bytes = kHeaderBytes;
    h.frames = static_cast<uint32_t>(opt_.frames);
    h.height = static_cast<uint32_t>(opt_.height);
    h.width = static_cast<uint32_t>(opt_.width);
    h.channels = 3;
    std::memcpy(h.channel_order, "RGB", 4);
    h.shard_index = static_cast<uint32_t>(shards_.size() - 1);
    h.clip_count = count;
    h.clip_bytes = clip_bytes_;
    return h;
  }
  void close_current() {
    ShardHeader h = header(count_);
    if (::pwrite(fd_, &h, sizeof h, 0) != static_cast<ssize_t>(sizeof h) || ::fsync(fd_) != 0)
      throw Error("cannot write '" + path_.string() + "': " + std::strerror(errno));
    ::close(fd_);
    fd_ = -1;
    shards_.back()["clips"] = count_;
    shards_.back()["bytes"] = kHeaderBytes + count_ * clip_bytes_;
  }
  void write_all(const uint8_t* p, uint64_t n) {
    while (n > 0) {
      ssize_t w = ::write(fd_, p, n);
      if (w < 0 && errno == EINTR) continue;
      if (w <= 0)
        throw Error("cannot write '" + path_.string() + "': " + std::strerror(errno) + " (disk full?)");
      p += w;
      n -= static_cast<uint64_t>(w);
    }
  }

  fs::path dir_, path_;
  CacheOptions opt_;
  uint64_t clip_bytes_ = 0, per_shard_ = 1, count_ = 0;
  int fd_ = -1;
  json shards_ = json::array();
};

// With the build lock held, the `<out>.tmp-<pid>` folders beside `out` are
// left by builders that stopped before renaming theirs (every builder holds
// the lock while its folder exists); they are never read.
void remove_unfinished_builds(const fs::path& out) {
  const fs::path norm = out.lexically_normal();
  const fs::path name = norm.filename().empty() ? norm.parent_path().filename() : norm.filename();
  const fs::path parent = fs::absolute(out).lexically_normal().parent_path();
  const std::string prefix = name.string() + ".tmp-";
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(parent, ec)) {
    const std::string n = e.path().filename().string();
    if (n.size() <= prefix.size() || n.compare(0, prefix.size(), prefix) != 0) continue;
    if (n.find_first_not_of("0123456789", prefix.size()) != std::string::npos) continue;
    if (!e.is_directory(ec)) continue;
    std::fprintf(stderr, "removing '%s', an unfinished build of clip cache '%s'\n", e.path().string().c_str(),
                 out.string().c_str());
    fs::remove_all(e.path(), ec);
  }
}

void check_cache_options(const CacheOptions& o) {
  if (o.frames < 1 || o.height < 1 || o.width < 1)
    throw Error("cache needs frames >= 1 and a positive size, got " + settings_text(o));
}

}  // namespace

// ------------------------------------------------------------------ reading

struct ClipCache::Impl {
  fs::path dir;
  CacheOptions opt;
  std::vector<std::string> classes;
  std::vector<ClipInfo> infos;
  std::vector<UnusableClip> unusable;
  std::vector<std::pair<uint32_t, uint64_t>> where;  // (shard, slot) per clip
  std::vector<uint64_t> hashes;
  std::unordered_map<std::string, size_t> by_id;
  struct Map {
    fs::path path;
    void* base = nullptr;
    size_t size = 0;
  };
  std::vector<Map> maps;
  uint64_t clip_bytes = 0;
  std::string settings_fp, list_fp;

  ~Impl() {
    for (auto& m : maps)
      if (m.base) ::munmap(m.base, m.size);
  }
  const uint8_t* clip_ptr(size_t i) const {
    const auto& [s, slot] = where[i];
    return static_cast<const uint8_t*>(maps[s].base) + kHeaderBytes + slot * clip_bytes;
  }
};

ClipCache::ClipCache(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
ClipCache::ClipCache(ClipCache&&) noexcept = default;
ClipCache& ClipCache::operator=(ClipCache&&) noexcept = default;
ClipCache::~ClipCache() = default;

ClipCache ClipCache::open(const fs::path& dir) {
  auto impl = std::make_unique<Impl>();
  impl->dir = dir;
  const fs::path index_path = dir / kIndexName;
  std::error_code ec;
  // A cache being built by another process is read once it is complete.
  if (!fs::is_regular_file(index_path, ec)) CacheBuildLock::wait_for_builder(dir);
  if (!fs::is_regular_file(index_path, ec))
    throw Error("'" + dir.string() + "' is not a clip cache: no " + kIndexName +
                " (make one with `episodic dataset cache`)");
  json idx;
  try {
    idx = json::parse(read_file(index_path));
  } catch (const json::parse_error& e) {
    throw Error("clip cache index '" + index_path.string() + "' is corrupt: " + e.what());
  }
  auto bad = [&](const std::string& what) {
    return Error("clip cache index '" + index_path.string() + "' is corrupt: " + what);
  };
  try {
    if (!idx.is_object() || idx.value("format", "") != "episodic-clip-cache")
      throw bad("not an episodic clip cache index");
    const int version = idx.at("version").get<int>();
    if (version != static_cast<int>(kVersion))
      throw Error("clip cache '" + dir.string() + "' has format version " + std::to_string(version) +
                  "; this build reads version " + std::to_string(kVersion) + " (rebuild the cache)");
    if (idx.at("channels").get<int>() != 3 || idx.at("channel_order").get<std::string>() != "RGB")
      throw bad("expected 3 channels in RGB order");
    impl->opt.frames = idx.at("frames").get<int>();
    impl->opt.height = idx.at("height").get<int>();
    impl->opt.width = idx.at("width").get<int>();
    impl->opt.center_crop = idx.at("center_crop").get<bool>();
    check_cache_options(impl->opt);
    impl->clip_bytes = clip_bytes_of(impl->opt);
    impl->settings_fp = idx.at("settings").get<std::string>();
    impl->list_fp = idx.at("list_fingerprint").get<std::string>();
    impl->classes = idx.at("classes").get<std::vector<std::string>>();
    const json& shards = idx.at("shards");
    std::vector<uint64_t> shard_clips;
    for (size_t s = 0; s < shards.size(); ++s) {
      Impl::Map m;
      m.path = dir / shards[s].at("file").get<std::string>();
      const uint64_t clips = shards[s].at("clips").get<uint64_t>();
      shard_clips.push_back(clips);
      const uint64_t expect = kHeaderBytes + clips * impl->clip_bytes;
      int fd = ::open(m.path.c_str(), O_RDONLY | O_CLOEXEC);
      if (fd < 0)
        throw Error("clip cache shard '" + m.path.string() + "' is missing: " + std::strerror(errno));
      struct stat st {};
      ::fstat(fd, &st);
      if (static_cast<uint64_t>(st.st_size) != expect) {
        ::close(fd);
        throw Error("clip cache shard '" + m.path.string() + "' is " +
                    (static_cast<uint64_t>(st.st_size) < expect ? "truncated" : "too long") + ": " +
                    std::to_string(st.st_size) + " bytes, expected " + std::to_string(expect) +
                    " (64-byte header + " + std::to_string(clips) + " clips of " +
                    std::to_string(impl->clip_bytes) + " bytes)");
      }
      ShardHeader h{};
      if (::pread(fd, &h, sizeof h, 0) != static_cast<ssize_t>(sizeof h)) {
        ::close(fd);
        throw Error("cannot read clip cache shard '" + m.path.string() + "'");
      }
      std::string why;
      if (std::memcmp(h.magic, kMagic, 8) != 0) why = "bad magic (not a clip cache shard)";
      else if (h.version != kVersion)
        why = "format version " + std::to_string(h.version) + ", expected " + std::to_string(kVersion);
      else if (h.header_bytes != kHeaderBytes || h.channels != 3 ||
               std::memcmp(h.channel_order, "RGB", 4) != 0)
        why = "unexpected header size or channel layout";
      else if (h.frames != static_cast<uint32_t>(impl->opt.frames) ||
               h.height != static_cast<uint32_t>(impl->opt.height) ||
               h.width != static_cast<uint32_t>(impl->opt.width))
        why = "header says " + std::to_string(h.frames) + " frames of " + std::to_string(h.width) + "x" +
              std::to_string(h.height) + ", the index says " + settings_text(impl->opt);
      else if (h.clip_count != clips || h.clip_bytes != impl->clip_bytes || h.shard_index != s)
        why = "header clip count, clip size or shard number disagree with the index";
      if (!why.empty()) {
        ::close(fd);
        throw Error("clip cache shard '" + m.path.string() + "' is corrupt: " + why);
      }
      m.size = static_cast<size_t>(expect);
      m.base = ::mmap(nullptr, m.size, PROT_READ, MAP_SHARED, fd, 0);
      ::close(fd);
      if (m.base == MAP_FAILED) {
        m.base = nullptr;
        throw Error("cannot map clip cache shard '" + m.path.string() + "': " + std::strerror(errno));
      }
      impl->maps.push_back(m);
    }
    for (const auto& j : idx.at("clips")) {
      ClipInfo c;
      c.id = j.at("id").get<std::string>();
      c.source = j.at("source").get<std::string>();
      c.label = j.at("label").get<std::string>();
      c.label_index = j.at("label_index").get<int>();
      c.split = j.at("split").get<std::string>();
      if (j.contains("start_s")) c.start_s = j["start_s"].get<double>();
      if (j.contains("end_s")) c.end_s = j["end_s"].get<double>();
      const uint32_t s = j.at("shard").get<uint32_t>();
      const uint64_t slot = j.at("slot").get<uint64_t>();
      if (s >= impl->maps.size() || slot >= shard_clips[s])
        throw bad("clip '" + c.id + "' points at shard " + std::to_string(s) + " slot " +
                  std::to_string(slot) + ", which does not exist");
      if (c.label_index < -1 || c.label_index >= static_cast<int>(impl->classes.size()))
        throw bad("clip '" + c.id + "' has label index " + std::to_string(c.label_index) + " for " +
                  std::to_string(impl->classes.size()) + " classes");
      impl->by_id.emplace(c.id, impl->infos.size());
      impl->where.emplace_back(s, slot);
      impl->hashes.push_back(std::stoull(j.at("fnv").get<std::string>(), nullptr, 16));
      impl->infos.push_back(std::move(c));
    }
    for (const auto& j : idx.at("unusable"))
      impl->unusable.push_back({j.at("id").get<std::string>(), j.at("source").get<std::string>(),
                                j.at("reason").get<std::string>()});
  } catch (const json::exception& e) {
    throw bad(e.what());
  } catch (const std::invalid_argument& e) {
    throw bad(std::string("bad checksum field: ") + e.what());
  }
  return ClipCache(std::move(impl));
}

size_t ClipCache::size() const { return impl_->infos.size(); }
const ClipInfo& ClipCache::info(size_t i) const {
  EPISODIC_CHECK(i < impl_->infos.size(), "clip " << i << " of " << impl_->infos.size());
  return impl_->infos[i];
}
const std::vector<ClipInfo>& ClipCache::infos() const { return impl_->infos; }
const std::vector<std::string>& ClipCache::classes() const { return impl_->classes; }
const std::vector<UnusableClip>& ClipCache::unusable() const { return impl_->unusable; }
const CacheOptions& ClipCache::options() const { return impl_->opt; }
const std::filesystem::path& ClipCache::dir() const { return impl_->dir; }

std::optional<size_t> ClipCache::find(const std::string& id) const {
  auto it = impl_->by_id.find(id);
  if (it == impl_->by_id.end()) return std::nullopt;
  return it->second;
}

void ClipCache::read_into(size_t i, uint8_t* dst) const {
  EPISODIC_CHECK(i < impl_->infos.size(), "clip " << i << " of " << impl_->infos.size());
  std::memcpy(dst, impl_->clip_ptr(i), impl_->clip_bytes);
}

Clip ClipCache::read(size_t i) const {
  Clip c;
  c.frames = impl_->opt.frames;
  c.height = impl_->opt.height;
  c.width = impl_->opt.width;
  c.rgb.resize(impl_->clip_bytes);
  read_into(i, c.rgb.data());
  // Source indices are not stored; frames are in sampling order.
  c.source_frame_index.assign(c.frames, -1);
  return c;
}

void ClipCache::verify() const {
  for (size_t i = 0; i < impl_->infos.size(); ++i) {
    if (fnv1a64(impl_->clip_ptr(i), impl_->clip_bytes) != impl_->hashes[i])
      throw Error("clip cache shard '" + impl_->maps[impl_->where[i].first].path.string() +
                  "' is corrupt: clip '" + impl_->infos[i].id + "' (slot " +
                  std::to_string(impl_->where[i].second) + ") fails its checksum");
  }
}

// ------------------------------------------------------------------ building

int64_t build_cache(const ClipList& list, const fs::path& out, const CacheOptions& opt) {
  check_cache_options(opt);
  const std::string settings = hex64(fnv1a64(settings_text(opt).data(), settings_text(opt).size()));
  const std::string list_fp = hex64(list_fingerprint(list));
  std::error_code ec;
  // A complete cache is taken as it is (checked against the request).
  auto take_existing = [&] {
    ClipCache existing = ClipCache::open(out);
    if (existing.impl_->settings_fp != settings)
      throw Error("clip cache '" + out.string() + "' was made with " + settings_text(existing.options()) +
                  "; asked for " + settings_text(opt) + ": use another folder or delete it");
    if (existing.impl_->list_fp != list_fp)
      throw Error("clip cache '" + out.string() + "' was made from a different clip list (" +
                  std::to_string(existing.size() + existing.unusable().size()) +
                  " clips); use another folder or delete it");
    return static_cast<int64_t>(existing.size());  // up to date: nothing to do
  };
  if (fs::exists(out / kIndexName, ec)) return take_existing();
  // One builder at a time; whoever comes second waits and then finds the
  // cache complete (cache_lock.h).
  CacheBuildLock lock = CacheBuildLock::acquire(out);
  if (fs::exists(out / kIndexName, ec)) return take_existing();
  if (fs::exists(out, ec) && !(fs::is_directory(out, ec) && fs::is_empty(out, ec)))
    throw Error("'" + out.string() + "' exists and is not a clip cache (no " + kIndexName +
                "); refusing to write over it");
  remove_unfinished_builds(out);

  fs::path tmp = out;
  tmp += ".tmp-" + std::to_string(::getpid());
  fs::remove_all(tmp, ec);
  fs::create_directories(tmp);
  try {
    // Clips of one source (ActivityNet segments) are sampled in one pass.
    std::vector<std::pair<size_t, size_t>> groups;
    for (size_t i = 0; i < list.clips.size();) {
      size_t j = i + 1;
      while (j < list.clips.size() && list.clips[j].source == list.clips[i].source) ++j;
      groups.emplace_back(i, j);
      i = j;
    }
    ShardWriter writer(tmp, opt);
    json clips = json::array(), unusable = json::array();
    for (const auto& u : list.unusable)
      unusable.push_back({{"id", u.id}, {"source", u.source.string()}, {"reason", u.reason}});
    const int threads = resolve_threads(opt.threads);
    const size_t window = static_cast<size_t>(threads) * 4;
    std::mutex mu;
    std::condition_variable cv;
    size_t next_group = 0;
    std::map<size_t, std::vector<ClipResult>> pending;
    Progress bar("cache", static_cast<int64_t>(list.clips.size()), "clips");

    auto write_ready = [&] {  // under mu: writes finished groups in list order
      for (auto it = pending.find(next_group); it != pending.end(); it = pending.find(next_group)) {
        const auto [b, e] = groups[next_group];
        for (size_t k = 0; k < it->second.size(); ++k) {
          const ClipInfo& c = list.clips[b + k];
          const ClipResult& r = it->second[k];
          if (!r.clip) {
            unusable.push_back({{"id", c.id}, {"source", c.source.string()}, {"reason", r.reason}});
            continue;
          }
          auto [shard, slot] = writer.append(r.clip->rgb.data());
          json j = clip_json(c);
          j["shard"] = shard;
          j["slot"] = slot;
          j["fnv"] = hex64(fnv1a64(r.clip->rgb.data(), r.clip->rgb.size()));
          clips.push_back(std::move(j));
        }
        (void)e;
        pending.erase(it);
        ++next_group;
      }
      cv.notify_all();
    };

    bool aborted = false;
    parallel_for(groups.size(), threads, [&](size_t g) {
      {
        std::unique_lock<std::mutex> lock(mu);
        cv.wait(lock, [&] { return aborted || g < next_group + window; });
        if (aborted) return;
      }
      try {
        std::vector<SampleOptions> reqs;
        for (size_t i = groups[g].first; i < groups[g].second; ++i) {
          SampleOptions o;
          o.frames = opt.frames;
          o.height = opt.height;
          o.width = opt.width;
          o.center_crop = opt.center_crop;
          o.start_s = list.clips[i].start_s;
          o.end_s = list.clips[i].end_s;
          reqs.push_back(o);
        }
        auto res = read_clips(list.clips[groups[g].first].source, reqs);
        const auto n = static_cast<int64_t>(res.size());
        {
          std::lock_guard<std::mutex> lock(mu);
          pending.emplace(g, std::move(res));
          write_ready();
        }
        bar.advance(n);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mu);
        aborted = true;
        cv.notify_all();
        throw;
      }
    });
    json shards = writer.finish();
    bar.finish(std::to_string(clips.size()) + " stored, " +
               std::to_string(unusable.size() - list.unusable.size()) + " unusable");

    json idx = {{"format", "episodic-clip-cache"},
                {"version", kVersion},
                {"frames", opt.frames},
                {"height", opt.height},
                {"width", opt.width},
                {"channels", 3},
                {"channel_order", "RGB"},
                {"layout", "[T,H,W,C] uint8"},
                {"center_crop", opt.center_crop},
                {"settings", settings},
                {"list_fingerprint", list_fp},
                {"dataset", {{"format", list.format}, {"root", list.root.string()}}},
                {"classes", list.classes},
                {"shards", shards},
                {"clips", clips},
                {"unusable", unusable}};
    write_file_atomic(tmp / kIndexName, idx.dump(1));
    if (fs::exists(out, ec)) fs::remove(out);  // an empty folder
    if (out.has_parent_path()) fs::create_directories(out.parent_path());
    fs::rename(tmp, out);
    lock.remove_file();
    return static_cast<int64_t>(clips.size());
  } catch (...) {
    fs::remove_all(tmp, ec);
    throw;
  }
}

}  // namespace episodic
