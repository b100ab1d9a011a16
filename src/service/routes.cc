#include "service/routes.h"

#include <httplib.h>

#include <cmath>
#include <map>
#include <optional>
#include <set>

#include "memory/alerts.h"
#include "memory/episode_json.h"
#include "memory/searcher.h"
#include "util/error.h"

namespace episodic::service {
namespace fs = std::filesystem;
using nlohmann::json;

void send_json(httplib::Response& res, int status, const json& j) {
  res.status = status;
  res.set_content(j.dump(-1, ' ', false, json::error_handler_t::replace) + "\n", "application/json");
}

void send_error(httplib::Response& res, int status, const std::string& code, const std::string& msg) {
  send_json(res, status, {{"error", {{"status", status}, {"code", code}, {"message", msg}}}});
}


namespace {

// ---- request parameters ----------------------------------------------------

ServiceError bad(const std::string& m) { return ServiceError(400, "bad_parameter", m); }

// since / until: an ISO 8601 UTC time or its prefix (memory/searcher.h), so
// that a time in another form is refused instead of keeping the wrong
// episodes.
const std::string& time_param(const std::string& name, const std::string& v) {
  if (!is_iso_time_prefix(v))
    throw bad("parameter '" + name + "' = '" + v.substr(0, 64) +
              "': expected an ISO 8601 UTC time or its prefix, e.g. 2026-12-16 or 2026-12-16T10:00:00Z");
  return v;
}

// The options of one request, from the query string, multipart fields and a
// JSON body's keys; names outside `allowed` are a 400.
class Params {
 public:
  Params(const httplib::Request& req, const std::set<std::string>& allowed, const json* body)
      : allowed_(allowed) {
    for (const auto& [k, v] : req.params) add(k, v);
    for (const auto& [k, f] : req.files)
      if (f.filename.empty() && k != "file") add(k, f.content);
    if (body)
      for (const auto& [k, v] : body->items()) {
        if (k == "latent" || k == "queries") continue;
        if (v.is_array()) {
          for (const auto& x : v) add(k, x.is_string() ? x.get<std::string>() : x.dump());
        } else {
          add(k, v.is_string() ? v.get<std::string>() : v.dump());
        }
      }
  }
  std::optional<std::string> one(const std::string& k) const {
    auto it = values_.find(k);
    if (it == values_.end()) return std::nullopt;
    if (it->second.size() > 1) throw bad("parameter '" + k + "' given more than once");
    return it->second[0];
  }
  std::vector<std::string> all(const std::string& k) const {
    auto it = values_.find(k);
    return it == values_.end() ? std::vector<std::string>{} : it->second;
  }
  int64_t integer(const std::string& k, int64_t def, int64_t lo, int64_t hi) const {
    auto v = one(k);
    if (!v) return def;
    size_t used = 0;
    long long x = 0;
    try {
      x = std::stoll(*v, &used);
    } catch (...) {
      used = 0;
    }
    if (used == 0 || used != v->size() || x < lo || x > hi)
      throw bad("parameter '" + k + "' = '" + v->substr(0, 64) + "': expected an integer in " +
                std::to_string(lo) + ".." + std::to_string(hi));
    return x;
  }
  std::optional<double> number(const std::string& k) const {
    auto v = one(k);
    if (!v) return std::nullopt;
    size_t used = 0;
    double x = 0;
    try {
      x = std::stod(*v, &used);
    } catch (...) {
      used = 0;
    }
    if (used == 0 || used != v->size() || !std::isfinite(x))
      throw bad("parameter '" + k + "' = '" + v->substr(0, 64) + "': expected a number");
    return x;
  }
  std::vector<double> numbers(const std::string& k, size_t n) const {
    auto v = one(k);
    if (!v) return {};
    std::string s = *v;
    if (!s.empty() && s.front() == '[' && s.back() == ']') s = s.substr(1, s.size() - 2);
    std::vector<double> out;
    size_t at = 0;
    while (at <= s.size()) {
      const size_t c = std::min(s.find(',', at), s.size());
      const std::string item = s.substr(at, c - at);
      size_t used = 0;
      double x = 0;
      try {
        x = std::stod(item, &used);
      } catch (...) {
        used = 0;
      }
      if (used == 0 || used != item.size() || !std::isfinite(x))
        throw bad("parameter '" + k + "' = '" + v->substr(0, 64) + "': expected " + std::to_string(n) +
                  " comma-separated numbers");
      out.push_back(x);
      at = c + 1;
    }
    if (out.size() != n)
      throw bad("parameter '" + k + "': expected " + std::to_string(n) + " numbers, got " +
                std::to_string(out.size()));
    return out;
  }

 private:
  void add(const std::string& k, const std::string& v) {
    if (!allowed_.count(k)) {
      std::string names;
      for (const auto& a : allowed_) names += (names.empty() ? "" : ", ") + a;
      throw bad("unknown parameter '" + k.substr(0, 64) + "'" +
                (names.empty() ? std::string(": this endpoint takes none") : "; expected one of " + names));
    }
    values_[k].push_back(v);
  }
  std::set<std::string> allowed_;
  std::map<std::string, std::vector<std::string>> values_;
};

const std::set<std::string> kRecallParams = {"top",    "metric", "pca",      "score_threshold",
                                             "offset", "label",  "source",   "robot",
                                             "since",  "until",  "group_by", "index"};
const std::set<std::string> kListParams = {"offset", "limit", "label", "source", "robot", "since", "until"};

RecallParams recall_params(const Params& q) {
  RecallParams p;
  p.top = q.integer("top", 3, 1, 1000);
  p.offset = q.integer("offset", 0, 0, 1000000);
  if (auto m = q.one("metric")) {
    if (*m != "cosine" && *m != "euclidean")
      throw bad("metric '" + m->substr(0, 64) + "': expected cosine or euclidean");
    p.metric = *m;
  }
  if (auto v = q.one("pca")) p.pca = *v;
  if (auto v = q.one("index")) {
    if (*v != "exact" && *v != "ivf" && *v != "hnsw" && *v != "auto")
      throw bad("index '" + v->substr(0, 64) + "': expected exact, ivf, hnsw or auto");
    p.index = *v;
  }
  p.score_threshold = q.number("score_threshold");
  p.label = q.all("label");
  if (auto v = q.one("source")) p.source_prefix = *v;
  if (auto v = q.one("robot")) p.robot = *v;
  if (auto v = q.one("since")) p.since = time_param("since", *v);
  if (auto v = q.one("until")) p.until = time_param("until", *v);
  if (auto g = q.one("group_by")) {
    if (*g != "source" && *g != "none")
      throw bad("group_by '" + g->substr(0, 64) + "': expected source or none");
    p.group_by_source = *g == "source";
  }
  return p;
}

// An episode as memory/episode_json.h writes it, with its URL and key frames'.
json episode_json(const Episode& e, int key_frames) {
  const std::string base = "/v1/episodes/" + std::to_string(e.id);
  json k = json::array();
  for (int i = 0; i < key_frames; ++i) k.push_back(base + "/frames/" + std::to_string(i) + ".png");
  json j = episodic::episode_json(e);
  j["url"] = base;
  j["key_frames"] = k;
  return j;
}

// One event of GET /v1/events (its `data:` line).
json event_json(const MemoryEvent& e) {
  json d = {{"seq", e.seq}, {"type", e.type}, {"ids", e.ids}, {"episodes", e.episodes}};
  if (e.type == "alert") {
    d["alert"] = e.alert;
    d["score"] = e.score;
    d["min_score"] = e.min_score;
    if (e.episode) d["episode"] = episode_json(*e.episode, 0);
  }
  return d;
}

json match_json(const RecallMatch& m) {
  json j = episode_json(m.episode, m.key_frames);
  j["rank"] = m.rank;
  j["score"] = m.score;
  return j;
}

json result_json(const RecallResult& r, const RecallParams& p) {
  json a = json::array();
  for (const auto& m : r.matches) a.push_back(match_json(m));
  return {{"matches", a}, {"searched", r.searched}, {"metric", p.metric}, {"pca", p.pca}};
}

std::string base64(const std::string& in) {
  static const char* t = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    const uint32_t v = (uint8_t(in[i]) << 16) | (uint8_t(in[i + 1]) << 8) | uint8_t(in[i + 2]);
    out += t[v >> 18], out += t[(v >> 12) & 63], out += t[(v >> 6) & 63], out += t[v & 63];
  }
  if (i + 1 == in.size()) {
    const uint32_t v = uint8_t(in[i]) << 16;
    out += t[v >> 18], out += t[(v >> 12) & 63], out += "==";
  } else if (i + 2 == in.size()) {
    const uint32_t v = (uint8_t(in[i]) << 16) | (uint8_t(in[i + 1]) << 8);
    out += t[v >> 18], out += t[(v >> 12) & 63], out += t[(v >> 6) & 63], out += '=';
  }
  return out;
}

bool is_json(const httplib::Request& req) {
  return req.get_header_value("Content-Type").rfind("application/json", 0) == 0;
}

json parse_body(const httplib::Request& req) {
  json j = json::parse(req.body, nullptr, false);
  if (j.is_discarded()) throw ServiceError(400, "malformed_json", "the request body is not valid JSON");
  if (!j.is_object()) throw ServiceError(400, "malformed_json", "the request body must be a JSON object");
  return j;
}

std::vector<float> latent_from(const json& v) {
  if (!v.is_array()) throw ServiceError(400, "bad_latent", "'latent' must be an array of numbers");
  std::vector<float> out;
  out.reserve(v.size());
  for (const auto& x : v) {
    if (!x.is_number()) throw ServiceError(400, "bad_latent", "'latent' must be an array of numbers");
    out.push_back(x.get<float>());
  }
  return out;
}

// ---- uploads -----------------------------------------------------------------

// The files of a request: its multipart parts named "file", or (when
// `raw_body` and it is not multipart) the body itself, unnamed.
struct Part {
  std::string filename;
  const std::string* bytes;
};
std::vector<Part> file_parts(const httplib::Request& req, bool raw_body) {
  std::vector<Part> parts;
  if (req.is_multipart_form_data()) {
    auto [a, b] = req.files.equal_range("file");
    for (auto it = a; it != b; ++it) parts.push_back({it->second.filename, &it->second.content});
  } else if (raw_body && !req.body.empty()) {
    parts.push_back({"", &req.body});
  }
  return parts;
}

// Part i written to <tmp>/<i> and recognised by its bytes.
Upload save_part(const Part& p, const fs::path& tmp, size_t i) {
  const fs::path d = tmp / std::to_string(i);
  fs::create_directories(d);
  return Upload::from_bytes(*p.bytes, p.filename, d);
}

// The one upload of a request: the multipart part "file", or the raw body.
Upload one_upload(const httplib::Request& req, const fs::path& tmp) {
  const std::vector<Part> parts = file_parts(req, true);
  if (req.is_multipart_form_data() && parts.size() != 1)
    throw bad("expected one multipart part 'file', got " + std::to_string(parts.size()));
  if (parts.empty()) throw bad("no upload: send a file (multipart part 'file' or the raw body)");
  return save_part(parts[0], tmp, 0);
}

ServiceError unknown_episode(int64_t id) {
  return ServiceError(404, "unknown_episode", "no episode " + std::to_string(id) + " in this memory");
}

int64_t id_of(const httplib::Request& req) {
  try {
    return std::stoll(req.matches[1].str());
  } catch (...) {
    throw ServiceError(404, "unknown_episode", "no such episode");
  }
}

void send_frames(httplib::Response& res, const EncodedFrames& f) {
  res.set_content(f.bytes, f.content_type.c_str());
}

// ---- handlers, one per endpoint ---------------------------------------------

void page(ServeContext&, const RouteCall& c) {
  c.res.set_content(web_page_html(), "text/html; charset=utf-8");
}

void health(ServeContext&, const RouteCall& c) { send_json(c.res, 200, {{"status", "ok"}}); }

void ready(ServeContext& ctx, const RouteCall& c) {
  auto s = ctx.loaded();
  if (!s) {
    send_json(c.res, 503, {{"ready", false}, {"error", ctx.load_error()}});
    return;
  }
  send_json(c.res, 200, {{"ready", true}, {"episodes", s->episodes()}});
}

void metrics(ServeContext& ctx, const RouteCall& c) {
  auto s = ctx.loaded();
  c.res.set_content(ctx.metrics.text(s.get()), "text/plain; version=0.0.4");
}

void openapi(ServeContext&, const RouteCall& c) { c.res.set_content(openapi_json(), "application/json"); }

void memory(ServeContext& ctx, const RouteCall& c) {
  Params q(c.req, {}, nullptr);
  auto s = ctx.service();
  const MemoryHeader& h = s->header();
  send_json(c.res, 200,
            {{"episodes", s->episodes()},
             {"latent_dim", h.latent_dim},
             {"model",
              {{"name", h.model_name},
               {"fingerprint", h.model_fingerprint},
               {"checkpoint", s->model_checkpoint()}}},
             {"frames_in", h.frames_in},
             {"frames_out", h.frames_out},
             {"image_size", h.image_size},
             {"index_bytes", s->index_bytes()},
             {"max_upload_mb", ctx.options.max_upload_mb},
             {"max_batch", ctx.options.max_batch}});
}

void recall(ServeContext& ctx, const RouteCall& c) {
  auto s = ctx.service();
  if (is_json(c.req)) {
    const json body = parse_body(c.req);
    const RecallParams p = recall_params(Params(c.req, kRecallParams, &body));
    if (!body.contains("latent")) throw bad("a JSON recall needs 'latent' (or upload a file)");
    send_json(c.res, 200, result_json(s->recall_latent(latent_from(body["latent"]), p, c.gone), p));
    return;
  }
  const RecallParams p = recall_params(Params(c.req, kRecallParams, nullptr));
  const Upload u = one_upload(c.req, c.tmp);
  json j = result_json(s->recall_upload(u, p, c.gone), p);
  j["query"] = {{"kind", u.kind_name()}, {"bytes", u.bytes}};
  send_json(c.res, 200, j);
}

void recall_batch(ServeContext& ctx, const RouteCall& c) {
  auto s = ctx.service();
  std::vector<std::vector<float>> latents;
  RecallParams p;
  if (is_json(c.req)) {
    const json body = parse_body(c.req);
    p = recall_params(Params(c.req, kRecallParams, &body));
    if (!body.contains("queries") || !body["queries"].is_array())
      throw bad("a JSON batch needs 'queries': [{\"latent\": [...]}, ...]");
    for (const auto& q : body["queries"]) {
      if (!q.is_object() || !q.contains("latent") || q.size() != 1)
        throw bad("each query is {\"latent\": [...]}");
      latents.push_back(latent_from(q["latent"]));
    }
  } else {
    p = recall_params(Params(c.req, kRecallParams, nullptr));
    if (!c.req.is_multipart_form_data()) throw bad("send JSON latents or multipart 'file' parts");
    const std::vector<Part> parts = file_parts(c.req, false);
    for (size_t i = 0; i < parts.size(); ++i)
      latents.push_back(s->encode_upload(save_part(parts[i], c.tmp, i), c.gone));
  }
  if (latents.empty()) throw bad("the batch holds no query");
  if (static_cast<int>(latents.size()) > ctx.options.max_batch)
    throw ServiceError(413, "too_large",
                       "the batch holds " + std::to_string(latents.size()) + " queries; at most " +
                           std::to_string(ctx.options.max_batch));
  json out = json::array();
  for (const auto& r : s->recall_batch(latents, p, c.gone)) out.push_back(result_json(r, p));
  send_json(c.res, 200, {{"results", out}});
}

void episodes_list(ServeContext& ctx, const RouteCall& c) {
  Params q(c.req, kListParams, nullptr);
  ListParams p;
  p.offset = q.integer("offset", 0, 0, int64_t{1} << 40);
  p.limit = q.integer("limit", 50, 1, 1000);
  p.label = q.all("label");
  if (auto v = q.one("source")) p.source_prefix = *v;
  if (auto v = q.one("robot")) p.robot = *v;
  if (auto v = q.one("since")) p.since = time_param("since", *v);
  if (auto v = q.one("until")) p.until = time_param("until", *v);
  const EpisodePage page = ctx.service()->list(p);
  json a = json::array();
  for (const auto& m : page.episodes) a.push_back(episode_json(m.episode, m.key_frames));
  send_json(c.res, 200, {{"total", page.total}, {"offset", p.offset}, {"limit", p.limit}, {"episodes", a}});
}

void episode(ServeContext& ctx, const RouteCall& c) {
  Params q(c.req, {"latent"}, nullptr);
  const bool with_latent = q.one("latent").value_or("false") == "true";
  const int64_t id = id_of(c.req);
  auto s = ctx.service();
  auto e = s->get(id, with_latent, true);
  if (!e) throw unknown_episode(id);
  json j = episode_json(*e, static_cast<int>(e->key_frames.size()));
  j["model_fingerprint"] = e->model_fingerprint;
  j["metadata"] = nullptr;
  const json m = s->metadata(id);
  if (m.is_object() && m.contains("metadata")) j["metadata"] = m["metadata"];
  if (with_latent) j["latent"] = e->latent;
  send_json(c.res, 200, j);
}

void episode_frame(ServeContext& ctx, const RouteCall& c) {
  Params q(c.req, {}, nullptr);
  const int64_t id = id_of(c.req);
  int k = -1;
  try {
    k = std::stoi(c.req.matches[2].str());
  } catch (...) {
  }
  auto png = ctx.service()->key_frame_png(id, k);
  if (!png)
    throw ServiceError(404, "unknown_frame",
                       "episode " + std::to_string(id) + " has no key frame " + c.req.matches[2].str());
  c.res.set_header("Cache-Control", "max-age=3600");
  c.res.set_content(*png, "image/png");
}

void episode_delete(ServeContext& ctx, const RouteCall& c) {
  Params q(c.req, {}, nullptr);
  const int64_t id = id_of(c.req);
  if (!ctx.service()->remove(id)) throw unknown_episode(id);
  send_json(c.res, 200, {{"removed", id}});
}

void memorize(ServeContext& ctx, const RouteCall& c) {
  auto s = ctx.service();
  Params q(c.req, {"label", "source", "clip_id", "start_s", "end_s", "metadata"}, nullptr);
  const std::vector<Part> parts = file_parts(c.req, true);
  if (parts.empty()) throw bad("no clip: send multipart 'file' parts (or the raw body)");
  if (static_cast<int>(parts.size()) > ctx.options.max_batch)
    throw ServiceError(413, "too_large",
                       "at most " + std::to_string(ctx.options.max_batch) + " clips per request");
  const auto sources = q.all("source");
  if (!sources.empty() && sources.size() != parts.size())
    throw bad("give one 'source' per file (" + std::to_string(parts.size()) + "), or none");
  json meta = nullptr;
  if (auto m = q.one("metadata")) {
    meta = json::parse(*m, nullptr, false);
    if (meta.is_discarded() || !meta.is_object())
      throw ServiceError(400, "malformed_json", "'metadata' must be a JSON object");
  }
  const auto start = q.number("start_s"), end = q.number("end_s");
  if (start && end && *end <= *start) throw bad("end_s must be after start_s");
  std::vector<NewUpload> ups;
  for (size_t i = 0; i < parts.size(); ++i) {
    NewUpload u;
    u.upload = save_part(parts[i], c.tmp, i);
    u.label = q.one("label").value_or("");
    if (!sources.empty()) u.source = sources[i];
    u.clip_id = q.one("clip_id").value_or("");
    u.start_s = start;
    u.end_s = end;
    u.metadata = meta;
    ups.push_back(std::move(u));
  }
  const auto items = s->memorize(ups, c.gone);
  json a = json::array();
  bool any = false;
  for (const auto& it : items) {
    a.push_back({{"id", it.id},
                 {"stored", it.stored},
                 {"source", it.source},
                 {"url", "/v1/episodes/" + std::to_string(it.id)}});
    any = any || it.stored;
  }
  send_json(c.res, any ? 201 : 200, {{"episodes", a}, {"memory_episodes", s->episodes()}});
}

void reconstruct(ServeContext& ctx, const RouteCall& c) {
  Params q(c.req, {"format"}, nullptr);
  send_frames(c.res, ctx.service()->reconstruct(id_of(c.req), q.one("format").value_or("png"), c.gone));
}

void predict(ServeContext& ctx, const RouteCall& c) {
  Params q(c.req, {"format", "id"}, nullptr);
  const std::string format = q.one("format").value_or("png");
  if (q.one("id")) {
    send_frames(c.res, ctx.service()->predict(q.integer("id", 0, 0, INT64_MAX), nullptr, format, c.gone));
    return;
  }
  const Upload u = one_upload(c.req, c.tmp);
  send_frames(c.res, ctx.service()->predict(std::nullopt, &u, format, c.gone));
}

void act(ServeContext& ctx, const RouteCall& c) {
  Params q(c.req, {"object", "object_box", "pca"}, nullptr);
  ActParams p;
  if (auto v = q.numbers("object", 2); !v.empty()) p.object = std::array<double, 2>{v[0], v[1]};
  if (auto v = q.numbers("object_box", 4); !v.empty())
    p.object_box = std::array<double, 4>{v[0], v[1], v[2], v[3]};
  if (p.object && p.object_box) throw bad("give object or object_box, not both");
  p.pca = q.one("pca").value_or("none");
  const Upload u = one_upload(c.req, c.tmp);
  json j = ctx.service()->act(u, p, c.gone);
  j["picture"] = "data:image/png;base64," + base64(j["picture_png"].get<std::string>());
  j.erase("picture_png");
  send_json(c.res, 200, j);
}

// The events after *last into *ev, waiting up to a second for one (parked off
// the worker inside a fiber task: service/fiber_task_queue.h); false once the
// server is stopping.
bool next_events(const MemoryService& s, SeqNotifier& news, int64_t* last, std::vector<MemoryEvent>* ev) {
  *ev = s.wait_events(*last, 0, last);
  if (!ev->empty()) return true;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(1);
  if (news.wait(*last, deadline) == SeqNotifier::Wake::kShutdown) return false;
  *ev = s.wait_events(*last, 0, last);
  return true;
}

// An alert as /v1/alerts answers it: alert_json() and its url.
json served_alert_json(const Alert& al, const MemoryHeader& h) {
  json j = alert_json(al, h);
  j["url"] = "/v1/alerts/" + al.name;
  return j;
}

// Alerts (docs/api.md): the query is an upload or a stored episode.
void alerts_add(ServeContext& ctx, const RouteCall& c) {
  auto s = ctx.service();
  const std::set<std::string> allowed = {"name", "min_score", "episode", "label", "robot", "source"};
  std::optional<json> body;
  if (is_json(c.req)) body = parse_body(c.req);
  const Params q(c.req, allowed, body ? &*body : nullptr);
  NewAlert a;
  a.name = q.one("name").value_or("");
  if (a.name.empty()) throw bad("parameter 'name' is required: the alert's name");
  const auto min_score = q.number("min_score");
  if (!min_score)
    throw bad("parameter 'min_score' is required: the cosine similarity to announce at, in [-1, 1]");
  a.min_score = *min_score;
  if (q.one("episode")) a.episode = q.integer("episode", 0, 0, INT64_MAX);
  a.label = q.one("label").value_or("");
  a.robot = q.one("robot").value_or("");
  a.source_prefix = q.one("source").value_or("");
  std::optional<Upload> u;
  if (!a.episode) {
    if (body) throw bad("give the query as 'episode' (an id), or upload a clip or image (multipart 'file')");
    u = one_upload(c.req, c.tmp);
    a.upload = &*u;
  } else if (!file_parts(c.req, false).empty()) {
    throw bad("give the query as 'episode' or an upload, not both");
  }
  send_json(c.res, 201, {{"alert", served_alert_json(s->add_alert(a, c.gone), s->header())}});
}

void alerts_list(ServeContext& ctx, const RouteCall& c) {
  Params q(c.req, {}, nullptr);
  auto s = ctx.service();
  json a = json::array();
  for (const Alert& al : s->alerts()) a.push_back(served_alert_json(al, s->header()));
  send_json(c.res, 200, {{"alerts", a}});
}

void alert_delete(ServeContext& ctx, const RouteCall& c) {
  Params q(c.req, {}, nullptr);
  const std::string name = c.req.matches[1].str();
  if (!ctx.service()->remove_alert(name))
    throw ServiceError(404, "unknown_alert", "no alert named '" + name.substr(0, 128) + "' in this memory");
  send_json(c.res, 200, {{"removed", name}});
}

void events(ServeContext& ctx, const RouteCall& c) {
  Params q(c.req, {"after"}, nullptr);
  auto s = ctx.service();
  if (ctx.event_streams.fetch_add(1) >= ctx.options.max_event_streams) {
    --ctx.event_streams;
    throw ServiceError(503, "too_many_streams",
                       "at most " + std::to_string(ctx.options.max_event_streams) + " event streams at once");
  }
  int64_t after = q.integer("after", -1, -1, INT64_MAX);
  if (after < 0) s->wait_events(INT64_MAX, 0, &after);  // only what happens from now on
  c.res.set_header("Cache-Control", "no-cache");
  std::atomic<int>* streams = &ctx.event_streams;
  SeqNotifier* news = &ctx.event_seq;
  c.res.set_chunked_content_provider(
      "text/event-stream",
      [s, news, after](size_t, httplib::DataSink& sink) mutable {
        int64_t last = after;
        const std::string hello = ": episodic events\n\n";
        if (!sink.write(hello.data(), hello.size())) return false;
        while (sink.is_writable()) {
          std::vector<MemoryEvent> ev;
          if (!next_events(*s, *news, &last, &ev)) return false;  // the server is stopping
          std::string out;
          for (const auto& e : ev) {
            const json d = event_json(e);
            out += "id: " + std::to_string(e.seq) + "\nevent: " + e.type + "\ndata: " + d.dump() + "\n\n";
          }
          if (out.empty()) out = ": keep-alive\n\n";
          if (!sink.write(out.data(), out.size())) return false;
        }
        return false;
      },
      [streams](bool) { --*streams; });
}

}  // namespace

// ---- context -----------------------------------------------------------------

std::shared_ptr<MemoryService> ServeContext::service() const {
  std::lock_guard<std::mutex> lk(mu_);
  if (!service_) throw ServiceError(503, "not_ready", "the memory and model are still loading");
  return service_;
}

std::shared_ptr<MemoryService> ServeContext::loaded() const {
  std::lock_guard<std::mutex> lk(mu_);
  return service_;
}

std::string ServeContext::load_error() const {
  std::lock_guard<std::mutex> lk(mu_);
  return load_error_;
}

void ServeContext::set_loaded(std::shared_ptr<MemoryService> s) {
  std::lock_guard<std::mutex> lk(mu_);
  service_ = std::move(s);
}

void ServeContext::set_load_error(const std::string& e) {
  std::lock_guard<std::mutex> lk(mu_);
  load_error_ = e;
}

// ---- the table ---------------------------------------------------------------

const std::vector<Route>& routes() {
  static const std::vector<Route> table = {
      {"GET", "/", "/", "page", Access::kOpen, page},
      {"GET", "/health", "/health", "health", Access::kOpen, health},
      {"GET", "/ready", "/ready", "ready", Access::kOpen, ready},
      {"GET", "/metrics", "/metrics", "metrics", Access::kRead, metrics},
      {"GET", "/v1/openapi.json", "/v1/openapi.json", "openapi", Access::kOpen, openapi},
      {"GET", "/v1/memory", "/v1/memory", "memory", Access::kRead, memory},
      {"POST", "/v1/recall", "/v1/recall", "recall", Access::kRead, recall},
      {"POST", "/v1/recall/batch", "/v1/recall/batch", "recall_batch", Access::kRead, recall_batch},
      {"GET", "/v1/episodes", "/v1/episodes", "episodes_list", Access::kRead, episodes_list},
      {"GET", "/v1/episodes/{id}", R"(/v1/episodes/(\d+))", "episode", Access::kRead, episode},
      {"GET", "/v1/episodes/{id}/frames/{k}.png", R"(/v1/episodes/(\d+)/frames/(\d+)\.png)", "episode_frame",
       Access::kRead, episode_frame},
      {"DELETE", "/v1/episodes/{id}", R"(/v1/episodes/(\d+))", "episode_delete", Access::kWrite,
       episode_delete},
      {"POST", "/v1/episodes", "/v1/episodes", "memorize", Access::kWrite, memorize},
      {"POST", "/v1/episodes/{id}/reconstruct", R"(/v1/episodes/(\d+)/reconstruct)", "reconstruct",
       Access::kRead, reconstruct},
      {"POST", "/v1/predict", "/v1/predict", "predict", Access::kRead, predict},
      {"POST", "/v1/act", "/v1/act", "act", Access::kRead, act},
      {"POST", "/v1/alerts", "/v1/alerts", "alerts_add", Access::kWrite, alerts_add},
      {"GET", "/v1/alerts", "/v1/alerts", "alerts_list", Access::kRead, alerts_list},
      {"DELETE", "/v1/alerts/{name}", R"(/v1/alerts/([^/]+))", "alert_delete", Access::kWrite, alert_delete},
      {"GET", "/v1/events", "/v1/events", "events", Access::kRead, events},
  };
  return table;
}

}  // namespace episodic::service
