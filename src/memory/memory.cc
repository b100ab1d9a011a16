#include "memory/memory.h"

#include <unistd.h>

#include "util/error.h"

namespace episodic {

Memory::Memory(std::unique_ptr<MemoryStore> store, bool writable)
    : store_(std::move(store)), writable_(writable) {}
Memory::Memory(Memory&&) noexcept = default;
Memory& Memory::operator=(Memory&&) noexcept = default;
Memory::~Memory() = default;

Memory Memory::open(const std::filesystem::path& path) {
  if (!parse_memory_locator(path.string()).is_file())  // the server decides what may be written
    return Memory(std::make_unique<MemoryStore>(MemoryStore::open(path)), true);
  std::error_code ec;
  const auto dir = path.has_parent_path() ? path.parent_path() : std::filesystem::path(".");
  const bool writable = std::filesystem::exists(path, ec) && ::access(path.c_str(), W_OK) == 0 &&
                        ::access(dir.c_str(), W_OK) == 0;
  MemoryStore::Options opt;
  opt.read_only = !writable;
  return Memory(std::make_unique<MemoryStore>(MemoryStore::open(path, opt)), writable);
}

std::optional<Pca> Memory::transform(const PcaSpec& spec) {
  if (spec.kind == PcaSpec::kNone) return std::nullopt;
  return transform(spec, *MemorySnapshot::read(*store_));
}

std::optional<Pca> Memory::transform(const PcaSpec& spec, const MemorySnapshot& snapshot) {
  if (spec.kind == PcaSpec::kNone) return std::nullopt;
  const std::string name = "pca/" + spec.name();
  const std::string file = store_->path().string();
  if (auto blob = store_->get_blob(name); blob && blob->stamp == snapshot.stamp)
    return Pca::deserialize(blob->bytes, "memory '" + file + "', transform " + spec.name());
  std::optional<Pca> pca = fit_pca(snapshot.table, spec, "memory '" + file + "'");
  if (writable_) store_->put_blob(name, {snapshot.stamp, pca->serialize()});
  return pca;
}

const Searcher& Memory::searcher(const RecallOptions& opt) {
  SearcherOptions so;
  so.metric = opt.metric;
  so.pca = parse_pca_spec(opt.pca);
  so.index = opt.index;
  so.nprobe = opt.nprobe;
  const std::string stamp = store_->content_stamp();
  const int64_t out_dim = so.pca.kind == PcaSpec::kNone ? header().latent_dim
                                                        : std::min(so.pca.components, header().latent_dim);
  const std::string kind = resolve_index_kind(opt.index, store_->size(), out_dim);
  const std::string key = stamp + "|" + so.pca.name() + "|" + to_string(opt.metric) + "|" + kind + "|" +
                          std::to_string(opt.nprobe);
  if (searcher_ && key_ == key) return *searcher_;
  std::shared_ptr<const MemorySnapshot> snap = MemorySnapshot::read(*store_);
  std::optional<Pca> pca = transform(so.pca, *snap);
  so.index = kind;
  key_.clear();
  searcher_ = open_searcher(std::move(snap), so, std::move(pca), IndexFiles::of(*store_, writable_),
                            std::move(searcher_));
  key_ = key;
  return *searcher_;
}

std::vector<std::vector<Match>> Memory::recall_batch(const float* latents, int64_t n,
                                                     const RecallOptions& opt) {
  if (opt.top < 1) throw Error("--top must be >= 1, got " + std::to_string(opt.top));
  const Searcher& s = searcher(opt);
  const auto hits = s.search(latents, n, opt.top, opt.filter);
  std::vector<std::vector<Match>> out(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i) {
    for (const Hit& h : hits[static_cast<size_t>(i)]) {
      std::optional<Episode> e = store_->get(h.id, opt.key_frames);
      if (!e) continue;  // removed since the snapshot was read
      Match m;
      m.rank = static_cast<int>(out[i].size()) + 1;
      m.id = h.id;
      m.score = h.score;
      m.label = e->label;
      m.clip_id = e->clip_id;
      m.source = e->source;
      m.start_s = e->start_s;
      m.end_s = e->end_s;
      m.robot = e->robot;
      m.split = e->split;
      m.created_at = e->created_at;
      m.key_frames = std::move(e->key_frames);
      out[i].push_back(std::move(m));
    }
  }
  return out;
}

std::vector<Match> Memory::recall(const std::vector<float>& latent, const RecallOptions& opt) {
  if (static_cast<int64_t>(latent.size()) != header().latent_dim)
    throw Error("query latent has " + std::to_string(latent.size()) + " values; memory '" +
                store_->path().string() + "' holds " + std::to_string(header().latent_dim) + "-d latents");
  return recall_batch(latent.data(), 1, opt).front();
}

}  // namespace episodic
