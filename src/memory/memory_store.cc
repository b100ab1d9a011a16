// MemoryStore: locator parsing and dispatch to a backend (store_backend.h).
#include "memory/memory_store.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>

#include "memory/store_backend.h"
#include "util/error.h"
#include "util/strings.h"

namespace episodic {
namespace {


// The URI scheme of `text` ("" when it has none): letters, digits, + - .
// before the first ':', starting with a letter.
std::string uri_scheme(const std::string& text) {
  if (text.empty() || !std::isalpha(static_cast<unsigned char>(text[0]))) return "";
  for (size_t i = 1; i < text.size(); ++i) {
    const char c = text[i];
    if (c == ':') return text.substr(0, i);
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '+' && c != '-' && c != '.') return "";
  }
  return "";
}


std::string describe_model(const MemoryHeader& h) {
  std::string s = "model";
  if (!h.model_name.empty()) s += " '" + h.model_name + "'";
  s += " with fingerprint " + h.model_fingerprint;
  if (!h.model_checkpoint.empty()) s += " (checkpoint " + h.model_checkpoint + ")";
  return s;
}

}  // namespace

std::string redact_locator(const std::string& text) {
  const std::string scheme = to_lower(uri_scheme(text));
  if (scheme != "postgresql" && scheme != "postgres") return text;
  std::string out = text;
  // URI user info: scheme://user:password@host
  const size_t start = scheme.size() + 3;
  if (out.compare(scheme.size(), 3, "://") == 0) {
    const size_t end = out.find_first_of("/?", start);
    const size_t at = out.rfind('@', end == std::string::npos ? std::string::npos : end);
    if (at != std::string::npos && at >= start && (end == std::string::npos || at < end)) {
      const size_t colon = out.find(':', start);
      if (colon != std::string::npos && colon < at) out.replace(colon + 1, at - colon - 1, "***");
    }
  }
  // ?password=... or &password=...
  for (size_t q = out.find('?'); q != std::string::npos;) {
    const size_t key = q + 1;
    const size_t amp = out.find('&', key);
    const std::string param = out.substr(key, amp == std::string::npos ? std::string::npos : amp - key);
    if (to_lower(param.substr(0, 9)) == "password=") {
      out.replace(key + 9, param.size() - 9, "***");
      q = out.find('&', key);
    } else {
      q = amp;
    }
  }
  return out;
}

MemoryLocator parse_memory_locator(const std::string& text) {
  MemoryLocator loc;
  loc.text = text;
  loc.display = redact_locator(text);
  if (text.empty()) throw Error("no memory given (empty path)");
  const std::string scheme = to_lower(uri_scheme(text));
  const bool slashes = !scheme.empty() && text.compare(scheme.size(), 3, "://") == 0;
  if (scheme == "postgresql" || scheme == "postgres") {
    if (!slashes)
      throw Error("memory '" + loc.display + "' is not a PostgreSQL connection string: expected " + scheme +
                  "://[user@][host][:port]/dbname[?param=value...]");
    loc.kind = MemoryLocator::Kind::kPostgres;
    return loc;
  }
  if (slashes)
    throw Error("memory '" + loc.display + "' has the unknown scheme '" + scheme +
                "://': a memory is a SQLite file path or a postgresql:// connection string");
  loc.kind = MemoryLocator::Kind::kSqliteFile;
  return loc;
}

std::string utc_now_iso() {
  std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string source_key(const std::string& source, std::optional<double> start_s,
                       std::optional<double> end_s) {
  std::string k = source;
  if (start_s || end_s)
    k += "#" + (start_s ? fixed(*start_s, 6) : std::string()) + "-" +
         (end_s ? fixed(*end_s, 6) : std::string());
  return k;
}

std::string exact_double(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.17g", v);
  return buf;
}

// ---- shared by the backends -------------------------------------------------

std::vector<float> MemoryStore::Impl::decode_latent(const std::string& blob, int64_t id) const {
  if (blob.size() != static_cast<size_t>(header.latent_dim) * sizeof(float))
    throw Error(what() + ": episode " + std::to_string(id) + " has a latent of " +
                std::to_string(blob.size()) + " bytes (" + std::to_string(blob.size() / 4) +
                " floats), expected " + std::to_string(header.latent_dim) + " floats");
  std::vector<float> v(static_cast<size_t>(header.latent_dim));
  std::memcpy(v.data(), blob.data(), blob.size());
  return v;
}

std::vector<std::pair<std::string, std::string>> header_meta(const MemoryHeader& header) {
  MemoryHeader h = header;
  if (h.created_at.empty()) h.created_at = utc_now_iso();
  return {{"latent_dim", std::to_string(h.latent_dim)},
          {"model_fingerprint", h.model_fingerprint},
          {"model_checkpoint", h.model_checkpoint},
          {"model_name", h.model_name},
          {"model_options_json", h.model_options_json},
          {"frames_in", std::to_string(h.frames_in)},
          {"frames_out", std::to_string(h.frames_out)},
          {"image_size", std::to_string(h.image_size)},
          {"created_at", h.created_at},
          {"revision", "0"}};
}

int64_t meta_integer(const std::map<std::string, std::string>& meta, const std::string& key,
                     const std::string& what) {
  auto it = meta.find(key);
  if (it == meta.end()) throw Error(what + " is corrupt: meta key '" + key + "' is missing");
  const std::string& v = it->second;
  try {
    size_t used = 0;
    const long long x = std::stoll(v, &used);
    if (used != v.size()) throw std::invalid_argument(v);
    return x;
  } catch (const std::exception&) {
    throw Error(what + " is corrupt: meta '" + key + "' = '" + v + "' is not an integer");
  }
}

MemoryHeader header_from_meta(const std::map<std::string, std::string>& meta, const std::string& what) {
  auto text = [&](const std::string& key) {
    auto it = meta.find(key);
    return it == meta.end() ? std::string() : it->second;
  };
  MemoryHeader h;
  h.latent_dim = meta_integer(meta, "latent_dim", what);
  if (h.latent_dim < 1) throw Error(what + " is corrupt: latent_dim " + std::to_string(h.latent_dim));
  if (!meta.count("model_fingerprint"))
    throw Error(what + " is corrupt: meta key 'model_fingerprint' is missing");
  h.model_fingerprint = text("model_fingerprint");
  h.model_checkpoint = text("model_checkpoint");
  h.model_name = text("model_name");
  h.model_options_json = text("model_options_json");
  h.frames_in = static_cast<int>(meta_integer(meta, "frames_in", what));
  h.frames_out = static_cast<int>(meta_integer(meta, "frames_out", what));
  h.image_size = static_cast<int>(meta_integer(meta, "image_size", what));
  h.created_at = text("created_at");
  return h;
}

// ---- MemoryStore -------------------------------------------------------------

MemoryStore::MemoryStore(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
MemoryStore::MemoryStore(MemoryStore&&) noexcept = default;
MemoryStore& MemoryStore::operator=(MemoryStore&&) noexcept = default;
MemoryStore::~MemoryStore() = default;

MemoryStore MemoryStore::open(const std::filesystem::path& path, const Options& opt) {
  const MemoryLocator loc = parse_memory_locator(path.string());
  std::unique_ptr<Impl> impl = loc.is_file() ? open_sqlite(loc, opt) : open_postgres(loc, opt);
  impl->display = impl->loc.display;
  return MemoryStore(std::move(impl));
}

MemoryStore MemoryStore::create_or_open(const std::filesystem::path& path, const MemoryHeader& header) {
  return create_or_open(path, header, Options{});
}

MemoryStore MemoryStore::create_or_open(const std::filesystem::path& path, const MemoryHeader& header,
                                        const Options& opt) {
  EPISODIC_CHECK(header.latent_dim > 0, "latent_dim " << header.latent_dim);
  EPISODIC_CHECK(!opt.read_only, "create_or_open of a read-only memory");
  const MemoryLocator loc = parse_memory_locator(path.string());
  const bool exists = loc.is_file() ? sqlite_exists(loc) : postgres_exists(loc, opt);
  if (!exists) {
    if (loc.is_file()) create_sqlite(loc, header, kMemorySchemaVersion);
    else create_postgres(loc, header, kMemorySchemaVersion, opt);
  }
  MemoryStore s = open(path, opt);
  const MemoryHeader& have = s.header();
  if (have.model_fingerprint != header.model_fingerprint)
    throw Error("memory '" + loc.display + "' was built with " + describe_model(have) +
                "; the given model has fingerprint " + header.model_fingerprint +
                " — use that model or another memory");
  if (have.latent_dim != header.latent_dim)
    throw Error("memory '" + loc.display + "' holds " + std::to_string(have.latent_dim) +
                "-d latents, the model makes " + std::to_string(header.latent_dim) + "-d ones");
  return s;
}

const std::filesystem::path& MemoryStore::path() const { return impl_->display; }
const MemoryLocator& MemoryStore::locator() const { return impl_->loc; }
const MemoryHeader& MemoryStore::header() const { return impl_->header; }
int MemoryStore::schema_version() const { return impl_->version; }

std::map<std::string, std::string> MemoryStore::migrations() const {
  std::map<std::string, std::string> out;
  for (const auto& [k, v] : impl_->meta_with_prefix("migration/")) out[k.substr(10)] = v;
  return out;
}

int64_t MemoryStore::size() const { return impl_->size(); }
bool MemoryStore::contains(const std::string& key) const { return impl_->contains(key); }

std::vector<int64_t> MemoryStore::insert_batch(const std::vector<NewEpisode>& batch) {
  if (impl_->read_only) throw Error(impl_->what() + " is open read-only");
  const int64_t dim = impl_->header.latent_dim;
  for (const NewEpisode& e : batch)
    if (static_cast<int64_t>(e.latent.size()) != dim)
      throw Error(impl_->what() + ": episode from '" + e.source + "' has a latent of " +
                  std::to_string(e.latent.size()) + " floats, the memory holds " + std::to_string(dim) +
                  "-d latents");
  if (batch.empty()) return {};
  return impl_->insert_batch(batch);
}

std::optional<Episode> MemoryStore::get(int64_t id, bool with_key_frames) const {
  return impl_->get(id, with_key_frames);
}
std::vector<Episode> MemoryStore::list() const { return impl_->list(); }
LatentTable MemoryStore::latents() const { return impl_->latents(); }

bool MemoryStore::remove(int64_t id) {
  if (impl_->read_only) throw Error(impl_->what() + " is open read-only");
  return impl_->remove(id);
}

int64_t MemoryStore::remove_batch(const std::vector<int64_t>& ids) {
  if (impl_->read_only) throw Error(impl_->what() + " is open read-only");
  std::vector<int64_t> sorted = ids;
  std::sort(sorted.begin(), sorted.end());
  sorted.erase(std::unique(sorted.begin(), sorted.end()), sorted.end());
  if (sorted.empty()) return 0;
  return impl_->remove_batch(sorted);
}

bool MemoryStore::vacuum() {
  if (impl_->read_only) throw Error(impl_->what() + " is open read-only");
  return impl_->vacuum();
}

int64_t MemoryStore::disk_bytes() const { return impl_->disk_bytes(); }

std::string MemoryStore::content_stamp() const { return "rev" + std::to_string(impl_->revision()); }
int64_t MemoryStore::change_seq() const { return impl_->revision(); }
MemoryChanges MemoryStore::changes_since(int64_t seq) const { return impl_->changes_since(seq); }
bool MemoryStore::wait_for_change(int64_t seq, int timeout_ms) const {
  return impl_->wait_for_change(seq, timeout_ms);
}

std::optional<MemoryStore::Blob> MemoryStore::get_blob(const std::string& name) const {
  return impl_->get_blob(name);
}

void MemoryStore::put_blob(const std::string& name, const Blob& blob) {
  if (impl_->read_only) throw Error(impl_->what() + " is open read-only");
  impl_->put_blob(name, blob);
}

std::string alert_name_problem(const std::string& name) {
  if (name.empty() || name.size() > 128)
    return "an alert name must be 1 to 128 characters, got " + std::to_string(name.size());
  for (unsigned char c : name)
    if (c < 0x20 || c == 0x7f || c == '/')
      return "alert name '" + name + "' holds a control character or '/'";
  return "";
}

std::vector<Alert> MemoryStore::alerts() const {
  if (impl_->version < 4) return {};
  return impl_->alerts();
}

bool MemoryStore::add_alert(const Alert& alert) {
  const std::string& w = impl_->what();
  if (impl_->read_only) throw Error(w + " is open read-only");
  EPISODIC_CHECK(impl_->version >= 4, "add_alert on schema " << impl_->version);
  const std::string& name = alert.name;
  if (const std::string why = alert_name_problem(name); !why.empty()) throw Error(w + ": " + why);
  if (static_cast<int64_t>(alert.latent.size()) != impl_->header.latent_dim)
    throw Error(w + ": alert '" + name + "' has a latent of " + std::to_string(alert.latent.size()) +
                " floats, the memory holds " + std::to_string(impl_->header.latent_dim) + "-d latents");
  for (float x : alert.latent)
    if (!std::isfinite(x)) throw Error(w + ": alert '" + name + "' has a non-finite latent value");
  if (!(alert.min_score >= -1.0 && alert.min_score <= 1.0))
    throw Error(w + ": alert '" + name + "' min_score " + exact_double(alert.min_score) +
                ": expected a cosine similarity in [-1, 1]");
  if (alert.model_fingerprint != impl_->header.model_fingerprint)
    throw Error(w + ": alert '" + name + "' was encoded by the model with fingerprint " +
                alert.model_fingerprint + "; the memory's model has fingerprint " +
                impl_->header.model_fingerprint);
  Alert a = alert;
  if (a.created_at.empty()) a.created_at = utc_now_iso();
  return impl_->add_alert(a);
}

bool MemoryStore::remove_alert(const std::string& name) {
  if (impl_->read_only) throw Error(impl_->what() + " is open read-only");
  if (impl_->version < 4) return false;
  return impl_->remove_alert(name);
}

int64_t MemoryStore::alerts_seq() const { return impl_->version < 4 ? 0 : impl_->alerts_revision(); }

std::string MemoryStore::integrity_check() const { return impl_->integrity_check(); }
std::optional<double> MemoryStore::unreachable_for_s() const { return impl_->unreachable_for_s(); }
bool MemoryStore::try_reconnect() { return impl_->try_reconnect(); }

}  // namespace episodic
