// The PostgreSQL backend of MemoryStore (libpqxx): the same tables as the
// SQLite file, in the database the connection string names.
//
// Writers serialise on the `meta` row 'revision' (UPDATE … at the start of
// each batch holds its row lock until commit), so ids and change seqs grow in
// commit order and followers can read the change log by seq. Every commit of
// a change sends NOTIFY episodic_memory with the new seq.
#include <pqxx/pqxx>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <optional>
#include <set>
#include <thread>

#include "memory/store_backend.h"
#include "util/error.h"

namespace episodic {
namespace {

constexpr const char* kChannel = "episodic_memory";
constexpr const char* kApplicationId = "0x4550494D";

const char* kSchemaV1 = R"sql(
CREATE TABLE meta (
  key   TEXT PRIMARY KEY,
  value TEXT NOT NULL
);
CREATE TABLE episodes (
  id                BIGSERIAL PRIMARY KEY,
  source_key        TEXT NOT NULL UNIQUE,
  source            TEXT NOT NULL,
  start_s           DOUBLE PRECISION,
  end_s             DOUBLE PRECISION,
  clip_id           TEXT NOT NULL,
  label             TEXT NOT NULL DEFAULT '',
  split             TEXT NOT NULL DEFAULT '',
  latent            BYTEA NOT NULL,
  model_fingerprint TEXT NOT NULL,
  created_at        TEXT NOT NULL
);
CREATE TABLE key_frames (
  episode_id  BIGINT NOT NULL REFERENCES episodes(id) ON DELETE CASCADE,
  frame_index INTEGER NOT NULL,
  format      TEXT NOT NULL,
  image       BYTEA NOT NULL,
  PRIMARY KEY (episode_id, frame_index)
);
CREATE TABLE blobs (
  name  TEXT PRIMARY KEY,
  stamp TEXT NOT NULL,
  data  BYTEA NOT NULL
);
-- Latents (float32) and key frames (JPEG/PNG) do not compress: store them
-- without trying.
ALTER TABLE episodes ALTER COLUMN latent SET STORAGE EXTERNAL;
ALTER TABLE key_frames ALTER COLUMN image SET STORAGE EXTERNAL;
)sql";

struct Migration {
  int to;
  const char* sql;
};

// The same steps as the SQLite file's (sqlite_store.cc). Append only.
const Migration kMigrations[] = {
    {2, R"sql(
ALTER TABLE episodes ADD COLUMN robot TEXT NOT NULL DEFAULT '';
CREATE INDEX episodes_robot ON episodes(robot);
CREATE TABLE changes (
  seq        BIGINT NOT NULL,
  episode_id BIGINT NOT NULL,
  op         TEXT NOT NULL CHECK (op IN ('add', 'remove'))
);
CREATE INDEX changes_seq ON changes(seq);
INSERT INTO meta(key, value) SELECT 'changes_from', value FROM meta WHERE key = 'revision';
)sql"},
    {3, R"sql(
ALTER TABLE episodes ADD COLUMN start_frame BIGINT;
ALTER TABLE episodes ADD COLUMN end_frame BIGINT;
)sql"},
    {4, R"sql(
CREATE TABLE alerts (
  name              TEXT PRIMARY KEY,
  latent            BYTEA NOT NULL,
  model_fingerprint TEXT NOT NULL,
  min_score         DOUBLE PRECISION NOT NULL,
  label             TEXT NOT NULL DEFAULT '',
  robot             TEXT NOT NULL DEFAULT '',
  source_prefix     TEXT NOT NULL DEFAULT '',
  query             TEXT NOT NULL DEFAULT '',
  created_at        TEXT NOT NULL
);
INSERT INTO meta(key, value) VALUES('alerts_revision', '0');
)sql"},
};

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

std::string percent_decode(const std::string& s) {
  std::string out;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '%' && i + 2 < s.size() && hex_value(s[i + 1]) >= 0 && hex_value(s[i + 2]) >= 0) {
      out += static_cast<char>(hex_value(s[i + 1]) * 16 + hex_value(s[i + 2]));
      i += 2;
    } else {
      out += s[i];
    }
  }
  return out;
}

// The passwords a message could echo: the connection string's (as written
// and percent-decoded) and PGPASSWORD.
std::vector<std::string> secrets_of(const std::string& text) {
  std::vector<std::string> raw;
  const size_t start = text.find("://");
  if (start != std::string::npos) {
    const size_t end = text.find_first_of("/?", start + 3);
    const std::string authority = text.substr(start + 3,
                                              end == std::string::npos ? std::string::npos : end - start - 3);
    const size_t at = authority.rfind('@');
    if (at != std::string::npos) {
      const size_t colon = authority.find(':');
      if (colon != std::string::npos && colon < at)
        raw.push_back(authority.substr(colon + 1, at - colon - 1));
    }
  }
  for (size_t q = text.find('?'); q != std::string::npos; q = text.find('&', q + 1)) {
    const size_t amp = text.find('&', q + 1);
    const std::string param = text.substr(q + 1, amp == std::string::npos ? std::string::npos : amp - q - 1);
    if (param.size() > 9 && (param.compare(0, 9, "password=") == 0 || param.compare(0, 9, "PASSWORD=") == 0))
      raw.push_back(param.substr(9));
  }
  std::vector<std::string> out;
  for (const auto& r : raw) {
    if (r.empty()) continue;
    out.push_back(r);
    out.push_back(percent_decode(r));
  }
  if (const char* pw = std::getenv("PGPASSWORD"); pw && *pw) out.emplace_back(pw);
  return out;
}

// A PostgreSQL array literal, {e1,e2,...}, built an element at a time (one
// query parameter carries a whole column of a batch). Text is quoted with "
// and \ escaped; bytea is hex; an empty optional is NULL.
class ArrayLiteral {
 public:
  ArrayLiteral& text(const std::string& v) {
    std::string q = "\"";
    for (char c : v) {
      if (c == '"' || c == '\\') q += '\\';
      q += c;
    }
    return element(q + "\"");
  }
  ArrayLiteral& bytea(const std::string& bytes) {
    static const char* kHex = "0123456789abcdef";
    std::string q = "\"\\\\x";
    q.reserve(bytes.size() * 2 + 6);
    for (unsigned char c : bytes) {
      q += kHex[c >> 4];
      q += kHex[c & 15];
    }
    return element(q + "\"");
  }
  ArrayLiteral& integer(std::optional<int64_t> v) { return element(v ? std::to_string(*v) : "NULL"); }
  /// Exact to the last bit (exact_double), as the scalar columns are written.
  ArrayLiteral& real(std::optional<double> v) { return element(v ? exact_double(*v) : "NULL"); }
  /// The literal, closed.
  std::string str() const { return s_ + "}"; }

 private:
  ArrayLiteral& element(const std::string& e) {
    if (s_.size() > 1) s_ += ',';
    s_ += e;
    return *this;
  }
  std::string s_ = "{";
};

// Connecting failed (retried by PgStore::run until its deadline).
struct ConnectError : Error {
  using Error::Error;
};

class Receiver final : public pqxx::notification_receiver {
 public:
  Receiver(pqxx::connection_base& c, bool* flag) : pqxx::notification_receiver(c, kChannel), flag_(flag) {}
  void operator()(const std::string&, int) override { *flag_ = true; }

 private:
  bool* flag_;
};

class PgStore final : public MemoryStore::Impl {
 public:
  std::unique_ptr<pqxx::connection> conn;
  std::unique_ptr<Receiver> receiver;  // after conn: destroyed first
  bool notified = false;
  int reconnect_ms = 30000;
  std::vector<std::string> secrets;
  std::function<void(const std::string&)> on_reconnect;
  /// Set while the server cannot be reached (from the first failed attempt).
  std::optional<std::chrono::steady_clock::time_point> down_since;

  ~PgStore() override {
    receiver.reset();
    conn.reset();
  }

  std::string scrub(std::string msg) const {
    for (const std::string& s : secrets) {
      if (s.size() < 1) continue;
      for (size_t p = msg.find(s); p != std::string::npos; p = msg.find(s, p + 3))
        msg.replace(p, s.size(), "***");
    }
    while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
    for (char& c : msg)
      if (c == '\n') c = ' ';
    return msg;
  }

  void connect() {
    receiver.reset();
    conn.reset();
    try {
      conn = std::make_unique<pqxx::connection>(loc.text);
      if (read_only) {
        pqxx::nontransaction n(*conn);
        n.exec("SET default_transaction_read_only = on");
      }
    } catch (const std::exception& e) {
      conn.reset();
      throw ConnectError("cannot connect to memory '" + loc.display + "': " + scrub(e.what()));
    }
  }

  static bool retryable(const pqxx::sql_error& e) {
    const std::string st = e.sqlstate();
    // 57P01 admin shutdown, 57P02 crash shutdown, 57P03 cannot connect now, 08xxx connection.
    return st.rfind("57P", 0) == 0 || st.rfind("08", 0) == 0;
  }

  /// Runs f(connection); a dropped connection is re-established (back-off
  /// from 100 ms doubling to 2 s, until reconnect_ms have passed) and f run
  /// again (whole transactions only, so a retried batch is all-or-nothing).
  /// `in_doubt` (when given) is set by f just before it commits; after a
  /// failure it tells the next attempt (and the final message) that the
  /// commit may have happened.
  template <typename F>
  auto run(F&& f, const std::optional<int64_t>* in_doubt = nullptr) {
    const auto start = std::chrono::steady_clock::now();
    const auto deadline = start + std::chrono::milliseconds(reconnect_ms);
    std::string last;
    auto wait = std::chrono::milliseconds(100);
    for (;;) {
      try {
        if (!conn) connect();
        auto result = f(*conn);
        back_up();
        return result;
      } catch (const pqxx::broken_connection& e) {
        last = e.what();
      } catch (const pqxx::in_doubt_error& e) {
        last = e.what();
      } catch (const pqxx::sql_error& e) {
        if (!retryable(e)) throw Error(what() + ": " + scrub(e.what()));
        last = e.what();
      } catch (const ConnectError& e) {
        last = e.what();  // reconnecting failed; keep trying until the deadline
      } catch (const pqxx::failure& e) {
        throw Error(what() + ": " + scrub(e.what()));
      }
      // libpqxx reports a connection the server closed mid-statement (its
      // FATAL message lost) as a failure to read the client encoding.
      if (last.find("not connected") != std::string::npos) last = "the server closed the connection";
      receiver.reset();
      conn.reset();
      const auto now = std::chrono::steady_clock::now();
      if (!down_since) {
        down_since = now;
        if (on_reconnect)
          on_reconnect("lost the connection to memory '" + loc.display + "' (" + scrub(last) +
                       "); reconnecting (a call waits up to " + std::to_string((reconnect_ms + 999) / 1000) +
                       " s for it)");
      }
      if (now >= deadline)
        throw MemoryUnavailable(
            what() + ": lost the connection to the database server and could not reconnect within " +
            std::to_string(reconnect_ms) + " ms: " + scrub(last) +
            (in_doubt && *in_doubt
                 ? " (the last commit is in doubt: running the same batch again is safe, a source is "
                   "stored once)"
                 : ""));
      std::this_thread::sleep_for(std::min<std::chrono::steady_clock::duration>(wait, deadline - now));
      wait = std::min(wait * 2, std::chrono::milliseconds(2000));
    }
  }

  void back_up() {
    if (!down_since) return;
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - *down_since).count();
    down_since.reset();
    if (on_reconnect) {
      char took[32];
      std::snprintf(took, sizeof took, "%.1f", s);
      on_reconnect("reconnected to memory '" + loc.display + "' after " + took + " s");
    }
  }

  std::optional<double> unreachable_for_s() override {
    if (!down_since) return std::nullopt;
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - *down_since).count();
  }

  bool try_reconnect() override {
    try {
      if (!conn) connect();
      pqxx::nontransaction n(*conn);
      n.exec("SELECT 1");
    } catch (const std::exception&) {
      receiver.reset();
      conn.reset();
      return false;
    }
    back_up();
    return true;
  }

  /// After a failed COMMIT: whether transaction `xid` committed. Waits
  /// (bounded) while the server still has it in progress (its old backend
  /// has not yet noticed the dropped connection).
  bool committed(pqxx::connection& c, int64_t xid) {
    for (int i = 0;; ++i) {
      pqxx::nontransaction n(c);
      const pqxx::row r = n.exec_params1("SELECT txid_status($1)", xid);
      const std::string st = r[0].is_null() ? "" : r[0].c_str();
      if (st != "in progress" || i >= 100) return st == "committed";
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }

  static std::map<std::string, std::string> read_meta(pqxx::transaction_base& w) {
    std::map<std::string, std::string> m;
    for (const auto& r : w.exec("SELECT key, value FROM meta")) m[r[0].c_str()] = r[1].c_str();
    return m;
  }

  static std::string bytes(const pqxx::field& f) {
    pqxx::binarystring b(f);
    return std::string(reinterpret_cast<const char*>(b.data()), b.size());
  }

  std::string columns() const {
    return std::string(
               "id, source, start_s, end_s, clip_id, label, split, model_fingerprint, "
               "created_at, ") +
           (version >= 2 ? "robot" : "'' AS robot") +
           (version >= 3 ? ", start_frame, end_frame" : ", NULL AS start_frame, NULL AS end_frame");
  }
  static Episode episode_from_row(const pqxx::row& r) {
    Episode e;
    e.id = r[0].as<int64_t>();
    e.source = r[1].c_str();
    if (!r[2].is_null()) e.start_s = r[2].as<double>();
    if (!r[3].is_null()) e.end_s = r[3].as<double>();
    e.clip_id = r[4].c_str();
    e.label = r[5].c_str();
    e.split = r[6].c_str();
    e.model_fingerprint = r[7].c_str();
    e.created_at = r[8].c_str();
    e.robot = r[9].c_str();
    if (!r[10].is_null()) e.start_frame = r[10].as<int64_t>();
    if (!r[11].is_null()) e.end_frame = r[11].as<int64_t>();
    return e;
  }

  // ---- Impl ----
  int64_t size() override {
    return run([&](pqxx::connection& c) {
      pqxx::read_transaction w(c);
      return w.exec1("SELECT COUNT(*) FROM episodes")[0].as<int64_t>();
    });
  }

  bool contains(const std::string& key) override {
    return run([&](pqxx::connection& c) {
      pqxx::read_transaction w(c);
      return !w.exec_params("SELECT 1 FROM episodes WHERE source_key = $1", key).empty();
    });
  }

  // A batch is a handful of set-based statements, whatever its size. The
  // revision row lock (taken first) keeps other writers out until commit, so
  // which sources are new can be read before inserting.
  // A COMMIT that was sent but not answered (the connection dropped during
  // it) is looked up on the next attempt: if it went through, the batch
  // returns the ids it stored, not -1s for its own episodes.
  std::vector<int64_t> insert_batch(const std::vector<NewEpisode>& batch) override {
    std::optional<int64_t> in_doubt;
    std::vector<int64_t> in_doubt_ids;
    return run(
        [&](pqxx::connection& c) {
          if (in_doubt) {
            if (committed(c, *in_doubt)) return in_doubt_ids;
            in_doubt.reset();
          }
          pqxx::work w(c);
          const pqxx::row rev = w.exec1(
              "UPDATE meta SET value = (value::bigint + 1)::text WHERE key = 'revision' "
              "RETURNING value, txid_current()");
          const int64_t seq = rev[0].as<int64_t>();
          const int64_t xid = rev[1].as<int64_t>();
          const NewRows rows = new_rows(w, batch);
          if (!rows.todo.empty()) {
            insert_rows(w, batch, rows);
            log_added(w, seq, rows);
          }
          in_doubt = xid;
          in_doubt_ids = rows.ids;
          w.commit();
          return rows.ids;
        },
        &in_doubt);
  }

  // The episodes of a batch that are not stored yet, and every episode's id.
  struct NewRows {
    std::vector<std::string> keys;  ///< source_key of each episode of the batch
    std::vector<size_t> todo;       ///< the new ones, in batch order (a source twice: once)
    std::vector<int64_t> ids;       ///< per episode of the batch; -1 where stored already
    bool explicit_ids = false;      ///< some new episode brings its own id
  };

  NewRows new_rows(pqxx::work& w, const std::vector<NewEpisode>& batch) {
    NewRows r;
    ArrayLiteral keys_a;
    for (const NewEpisode& e : batch) {
      r.keys.push_back(source_key(e.source, e.start_s, e.end_s));
      keys_a.text(r.keys.back());
    }
    std::set<std::string> stored;
    for (const auto& row :
         w.exec_params("SELECT source_key FROM episodes WHERE source_key = ANY($1::text[])", keys_a.str()))
      stored.insert(row[0].c_str());
    size_t implicit = 0;
    for (size_t i = 0; i < batch.size(); ++i) {
      if (!stored.insert(r.keys[i]).second) continue;
      r.todo.push_back(i);
      implicit += !batch[i].id;
    }
    std::vector<int64_t> fresh;
    if (implicit > 0)
      for (const auto& row : w.exec_params("SELECT nextval(pg_get_serial_sequence('episodes', 'id')) "
                                           "FROM generate_series(1, $1)",
                                           static_cast<int64_t>(implicit)))
        fresh.push_back(row[0].as<int64_t>());
    std::sort(fresh.begin(), fresh.end());
    r.ids.assign(batch.size(), -1);
    size_t next = 0;
    for (size_t i : r.todo) {
      r.explicit_ids = r.explicit_ids || batch[i].id.has_value();
      r.ids[i] = batch[i].id ? *batch[i].id : fresh[next++];
    }
    return r;
  }

  // The new episodes and their key frames, one statement each: every column
  // an array parameter, the latents one binary parameter cut by row number.
  void insert_rows(pqxx::work& w, const std::vector<NewEpisode>& batch, const NewRows& rows) {
    const std::string now = utc_now_iso();
    const size_t latent_bytes = static_cast<size_t>(header.latent_dim) * sizeof(float);
    std::string latents;
    latents.reserve(rows.todo.size() * latent_bytes);
    ArrayLiteral id_a, key_a, src_a, st_a, en_a, cid_a, lab_a, spl_a, cat_a, rob_a, sf_a, ef_a;
    ArrayLiteral kf_id, kf_index, kf_format, kf_image;
    for (size_t i : rows.todo) {
      const NewEpisode& e = batch[i];
      id_a.integer(rows.ids[i]);
      key_a.text(rows.keys[i]);
      src_a.text(e.source);
      st_a.real(e.start_s);
      en_a.real(e.end_s);
      cid_a.text(e.clip_id);
      lab_a.text(e.label);
      spl_a.text(e.split);
      cat_a.text(e.created_at.empty() ? now : e.created_at);
      rob_a.text(e.robot);
      sf_a.integer(e.start_frame);
      ef_a.integer(e.end_frame);
      latents.append(reinterpret_cast<const char*>(e.latent.data()), latent_bytes);
      for (const KeyFrame& f : e.key_frames) {
        kf_id.integer(rows.ids[i]);
        kf_index.integer(f.index);
        kf_format.text(f.format);
        kf_image.bytea(f.bytes);
      }
    }
    const pqxx::binarystring latent_bin(latents.data(), latents.size());
    const pqxx::result inserted = w.exec_params(
        "INSERT INTO episodes(id, source_key, source, start_s, end_s, clip_id, label, split, "
        "latent, model_fingerprint, created_at, robot, start_frame, end_frame) "
        "SELECT u.id, u.sk, u.src, u.st, u.en, u.cid, u.lab, u.spl, "
        "substring($11::bytea FROM ((u.ord - 1) * $12 + 1)::integer FOR $12::integer), $13, "
        "u.cat, u.rob, u.sf, u.ef "
        "FROM unnest($1::bigint[], $2::text[], $3::text[], $4::float8[], $5::float8[], "
        "$6::text[], $7::text[], $8::text[], $9::text[], $10::text[], $14::bigint[], $15::bigint[]) "
        "WITH ORDINALITY AS u(id, sk, src, st, en, cid, lab, spl, cat, rob, sf, ef, ord) ORDER BY "
        "u.ord",
        id_a.str(), key_a.str(), src_a.str(), st_a.str(), en_a.str(), cid_a.str(), lab_a.str(), spl_a.str(),
        cat_a.str(), rob_a.str(), latent_bin, static_cast<int64_t>(latent_bytes), header.model_fingerprint,
        sf_a.str(), ef_a.str());
    if (inserted.affected_rows() != rows.todo.size())
      throw Error(what() + ": stored " + std::to_string(inserted.affected_rows()) + " of " +
                  std::to_string(rows.todo.size()) + " new episodes");
    if (kf_id.str() != "{}")
      w.exec_params(
          "INSERT INTO key_frames(episode_id, frame_index, format, image) "
          "SELECT * FROM unnest($1::bigint[], $2::integer[], $3::text[], $4::bytea[])",
          kf_id.str(), kf_index.str(), kf_format.str(), kf_image.str());
  }

  // The change log, the sequence past given ids (ids are never reused) and
  // the followers' notification (sent at commit).
  void log_added(pqxx::work& w, int64_t seq, const NewRows& rows) {
    ArrayLiteral added;
    for (size_t i : rows.todo) added.integer(rows.ids[i]);
    w.exec_params(
        "WITH log AS (INSERT INTO changes(seq, episode_id, op) "
        "SELECT $1, unnest($2::bigint[]), 'add') "
        "SELECT pg_notify($3, $1::text)",
        seq, added.str(), std::string(kChannel));
    if (rows.explicit_ids)
      w.exec(
          "SELECT setval(pg_get_serial_sequence('episodes', 'id'), "
          "GREATEST((SELECT COALESCE(MAX(id), 1) FROM episodes), "
          "nextval(pg_get_serial_sequence('episodes', 'id')) - 1))");
  }

  std::optional<Episode> get(int64_t id, bool with_key_frames) override {
    return run([&](pqxx::connection& c) -> std::optional<Episode> {
      pqxx::read_transaction w(c);
      pqxx::result r = w.exec_params("SELECT " + columns() + ", latent FROM episodes WHERE id = $1", id);
      if (r.empty()) return std::nullopt;
      Episode e = episode_from_row(r[0]);
      e.latent = decode_latent(bytes(r[0][12]), e.id);
      if (with_key_frames)
        for (const auto& k : w.exec_params("SELECT frame_index, format, image FROM key_frames "
                                           "WHERE episode_id = $1 ORDER BY frame_index",
                                           id))
          e.key_frames.push_back({k[0].as<int>(), k[1].c_str(), bytes(k[2])});
      return e;
    });
  }

  std::vector<Episode> list() override {
    return run([&](pqxx::connection& c) {
      pqxx::read_transaction w(c);
      std::vector<Episode> out;
      for (const auto& r : w.exec("SELECT " + columns() + " FROM episodes ORDER BY id"))
        out.push_back(episode_from_row(r));
      return out;
    });
  }

  LatentTable latents() override {
    return run([&](pqxx::connection& c) {
      pqxx::read_transaction w(c);  // one statement: one snapshot
      LatentTable t;
      t.dim = header.latent_dim;
      for (const auto& r : w.exec(std::string("SELECT id, label, latent, ") +
                                  (version >= 2 ? "robot" : "''") + " FROM episodes ORDER BY id")) {
        const int64_t id = r[0].as<int64_t>();
        std::vector<float> v = decode_latent(bytes(r[2]), id);
        t.ids.push_back(id);
        t.labels.push_back(r[1].c_str());
        t.robots.push_back(r[3].c_str());
        t.data.insert(t.data.end(), v.begin(), v.end());
      }
      return t;
    });
  }

  bool remove(int64_t id) override {
    std::optional<int64_t> in_doubt;
    return run(
        [&](pqxx::connection& c) {
          if (in_doubt) {
            if (committed(c, *in_doubt)) return true;
            in_doubt.reset();
          }
          pqxx::work w(c);
          if (w.exec_params("SELECT 1 FROM episodes WHERE id = $1", id).empty()) return false;
          const pqxx::row rev = w.exec1(
              "UPDATE meta SET value = (value::bigint + 1)::text WHERE key = 'revision' "
              "RETURNING value, txid_current()");
          const int64_t seq = rev[0].as<int64_t>();
          const bool removed = w.exec_params("DELETE FROM episodes WHERE id = $1", id).affected_rows() > 0;
          if (!removed) return false;  // removed meanwhile: roll back the bump
          w.exec_params("INSERT INTO changes(seq, episode_id, op) VALUES($1, $2, 'remove')", seq, id);
          w.exec_params("SELECT pg_notify($1, $2)", std::string(kChannel), std::to_string(seq));
          in_doubt = rev[1].as<int64_t>();
          w.commit();
          return true;
        },
        &in_doubt);
  }

  int64_t remove_batch(const std::vector<int64_t>& ids) override {
    std::optional<int64_t> in_doubt;
    int64_t removed_count = 0;  // of the attempt whose commit may be in doubt
    return run(
        [&](pqxx::connection& c) -> int64_t {
          if (in_doubt) {
            if (committed(c, *in_doubt)) return removed_count;
            in_doubt.reset();
          }
          pqxx::work w(c);
          // Ids are integers: written into the statement, in chunks.
          std::vector<int64_t> removed;
          for (size_t at = 0; at < ids.size(); at += 10000) {
            std::string list;
            for (size_t i = at; i < std::min(ids.size(), at + 10000); ++i)
              list += (i == at ? "" : ",") + std::to_string(ids[i]);
            for (const auto& r : w.exec("DELETE FROM episodes WHERE id IN (" + list + ") RETURNING id"))
              removed.push_back(r[0].as<int64_t>());
          }
          if (removed.empty()) return 0;  // nothing to log: the empty transaction is dropped
          const pqxx::row rev = w.exec1(
              "UPDATE meta SET value = (value::bigint + 1)::text WHERE key = 'revision' "
              "RETURNING value, txid_current()");
          const int64_t seq = rev[0].as<int64_t>();
          std::sort(removed.begin(), removed.end());
          for (size_t at = 0; at < removed.size(); at += 10000) {
            std::string list;
            for (size_t i = at; i < std::min(removed.size(), at + 10000); ++i)
              list += (i == at ? "" : ",") + std::to_string(removed[i]);
            w.exec_params(
                "INSERT INTO changes(seq, episode_id, op) SELECT $1, id, 'remove' FROM unnest(ARRAY[" + list +
                    "]::bigint[]) AS id",
                seq);
          }
          w.exec_params("SELECT pg_notify($1, $2)", std::string(kChannel), std::to_string(seq));
          removed_count = static_cast<int64_t>(removed.size());
          in_doubt = rev[1].as<int64_t>();
          w.commit();
          return removed_count;
        },
        &in_doubt);
  }

  // The server's autovacuum makes deleted rows' space reusable; shrinking
  // the files (VACUUM FULL) locks the fleet's tables and is left to an
  // administrator.
  bool vacuum() override { return false; }

  int64_t disk_bytes() override {
    return run([&](pqxx::connection& c) {
      pqxx::read_transaction w(c);
      return w
          .exec1(
              "SELECT coalesce(sum(pg_total_relation_size(c.oid)), 0)::bigint FROM pg_class c "
              "JOIN pg_namespace n ON n.oid = c.relnamespace WHERE c.relkind = 'r' AND n.nspname = "
              "current_schema() AND c.relname IN ('episodes', 'key_frames', 'meta', 'changes', 'blobs', "
              "'alerts')")[0]
          .as<int64_t>();
    });
  }

  int64_t revision() override {
    const std::string v = run([&](pqxx::connection& c) {
      pqxx::read_transaction w(c);
      pqxx::result r = w.exec("SELECT value FROM meta WHERE key = 'revision'");
      return r.empty() ? std::string("0") : std::string(r[0][0].c_str());
    });
    try {
      return std::stoll(v);
    } catch (const std::exception&) {
      throw Error(what() + " is corrupt: meta 'revision' = '" + v + "' is not an integer");
    }
  }

  MemoryChanges changes_since(int64_t seq) override {
    return run([&](pqxx::connection& c) {
      // Repeatable read: the revision and the log from one snapshot.
      pqxx::transaction<pqxx::repeatable_read, pqxx::read_only> w(c);
      MemoryChanges out;
      const auto meta = read_meta(w);
      out.seq = meta_integer(meta, "revision", what());
      if (out.seq == seq) return out;
      auto from = meta.find("changes_from");
      if (version < 2 || from == meta.end() || seq < std::stoll(from->second) || seq > out.seq) {
        out.reset = true;
        return out;
      }
      for (const auto& r : w.exec_params("SELECT seq, episode_id, op FROM changes WHERE seq > $1 "
                                         "ORDER BY seq, episode_id",
                                         seq))
        out.changes.push_back(
            {r[0].as<int64_t>(), r[1].as<int64_t>(), std::string(r[2].c_str()) == "remove"});
      return out;
    });
  }

  bool wait_for_change(int64_t seq, int timeout_ms) override {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    for (;;) {
      // Listen first, then look: a commit between the two still wakes us.
      run([&](pqxx::connection& c) {
        if (!receiver) receiver = std::make_unique<Receiver>(c, &notified);
        return 0;
      });
      notified = false;
      if (revision() > seq) return true;
      const auto now = std::chrono::steady_clock::now();
      if (now >= deadline) return false;
      // Wake at least every 250 ms, in case a notification was lost with a
      // dropped connection.
      const auto left = std::min<int64_t>(
          250, std::chrono::duration_cast<std::chrono::milliseconds>(deadline - now).count() + 1);
      run([&](pqxx::connection& c) {
        if (!receiver) receiver = std::make_unique<Receiver>(c, &notified);
        c.await_notification(left / 1000, (left % 1000) * 1000);
        return 0;
      });
    }
  }

  std::map<std::string, std::string> meta_with_prefix(const std::string& prefix) override {
    return run([&](pqxx::connection& c) {
      pqxx::read_transaction w(c);
      std::map<std::string, std::string> out;
      for (auto& [k, v] : read_meta(w))
        if (k.rfind(prefix, 0) == 0) out[k] = v;
      return out;
    });
  }

  std::optional<MemoryStore::Blob> get_blob(const std::string& name) override {
    return run([&](pqxx::connection& c) -> std::optional<MemoryStore::Blob> {
      pqxx::read_transaction w(c);
      pqxx::result r = w.exec_params("SELECT stamp, data FROM blobs WHERE name = $1", name);
      if (r.empty()) return std::nullopt;
      return MemoryStore::Blob{r[0][0].c_str(), bytes(r[0][1])};
    });
  }

  void put_blob(const std::string& name, const MemoryStore::Blob& blob) override {
    run([&](pqxx::connection& c) {
      pqxx::work w(c);
      const pqxx::binarystring data(blob.bytes.data(), blob.bytes.size());
      w.exec_params(
          "INSERT INTO blobs(name, stamp, data) VALUES($1, $2, $3) ON CONFLICT (name) "
          "DO UPDATE SET stamp = excluded.stamp, data = excluded.data",
          name, blob.stamp, data);
      w.commit();
      return 0;
    });
  }

  std::vector<Alert> alerts() override {
    return run([&](pqxx::connection& c) {
      pqxx::read_transaction w(c);
      std::vector<Alert> out;
      for (const auto& r : w.exec("SELECT name, latent, model_fingerprint, min_score, label, robot, "
                                  "source_prefix, query, created_at FROM alerts ORDER BY name")) {
        Alert a;
        a.name = r[0].c_str();
        const std::string b = bytes(r[1]);
        a.latent.resize(b.size() / sizeof(float));
        std::memcpy(a.latent.data(), b.data(), a.latent.size() * sizeof(float));
        a.model_fingerprint = r[2].c_str();
        a.min_score = r[3].as<double>();
        a.label = r[4].c_str();
        a.robot = r[5].c_str();
        a.source_prefix = r[6].c_str();
        a.query = r[7].c_str();
        a.created_at = r[8].c_str();
        out.push_back(std::move(a));
      }
      return out;
    });
  }

  // One transaction each. An add run again after a dropped connection (its
  // commit's answer may have been lost) that finds its own row (same latent and created_at) and reports it added; a
  // retried remove finds the row gone and reports false (the alert is gone
  // either way).
  bool add_alert(const Alert& a) override {
    int attempt = 0;
    return run([&](pqxx::connection& c) {
      ++attempt;
      pqxx::work w(c);
      const pqxx::binarystring latent(a.latent.data(), a.latent.size() * sizeof(float));
      const bool added = w.exec_params(
                              "INSERT INTO alerts(name, latent, model_fingerprint, min_score, label, "
                              "robot, source_prefix, query, created_at) VALUES($1, $2, $3, $4, $5, "
                              "$6, $7, $8, $9) ON CONFLICT (name) DO NOTHING",
                              a.name, latent, a.model_fingerprint, exact_double(a.min_score), a.label,
                              a.robot, a.source_prefix, a.query, a.created_at)
                             .affected_rows() > 0;
      if (!added) {
        if (attempt == 1) return false;
        const pqxx::row r = w.exec_params1("SELECT latent, created_at FROM alerts WHERE name = $1", a.name);
        const std::string have = bytes(r[0]);
        return have.size() == a.latent.size() * sizeof(float) &&
               std::memcmp(have.data(), a.latent.data(), have.size()) == 0 && a.created_at == r[1].c_str();
      }
      bump_alerts_revision(w);
      w.commit();
      return true;
    });
  }

  bool remove_alert(const std::string& name) override {
    return run([&](pqxx::connection& c) {
      pqxx::work w(c);
      const bool removed = w.exec_params("DELETE FROM alerts WHERE name = $1", name).affected_rows() > 0;
      if (removed) bump_alerts_revision(w);
      w.commit();
      return removed;
    });
  }

  void bump_alerts_revision(pqxx::transaction_base& w) {
    const std::string v = w.exec1(
                               "UPDATE meta SET value = (value::bigint + 1)::text WHERE key = "
                               "'alerts_revision' RETURNING value")[0]
                              .c_str();
    w.exec_params("SELECT pg_notify($1, $2)", std::string(kChannel), "alerts " + v);
  }

  int64_t alerts_revision() override {
    const std::string v = run([&](pqxx::connection& c) {
      pqxx::read_transaction w(c);
      pqxx::result r = w.exec("SELECT value FROM meta WHERE key = 'alerts_revision'");
      return r.empty() ? std::string("0") : std::string(r[0][0].c_str());
    });
    try {
      return std::stoll(v);
    } catch (const std::exception&) {
      throw Error(what() + " is corrupt: meta 'alerts_revision' = '" + v + "' is not an integer");
    }
  }

  std::string integrity_check() override {
    return run([&](pqxx::connection& c) {
      pqxx::transaction<pqxx::repeatable_read, pqxx::read_only> w(c);
      std::vector<std::string> problems;
      for (const auto& r : w.exec_params("SELECT id, length(latent) FROM episodes "
                                         "WHERE length(latent) <> $1 ORDER BY id",
                                         header.latent_dim * static_cast<int64_t>(sizeof(float))))
        problems.push_back("episode " + std::string(r[0].c_str()) + " has a latent of " + r[1].c_str() +
                           " bytes");
      const int64_t other = w.exec_params1("SELECT COUNT(*) FROM episodes WHERE model_fingerprint <> $1",
                                           header.model_fingerprint)[0]
                                .as<int64_t>();
      if (other > 0) problems.push_back(std::to_string(other) + " episodes of another model");
      const int64_t empty = w.exec1("SELECT COUNT(*) FROM key_frames WHERE length(image) = 0")[0]
                                .as<int64_t>();
      if (empty > 0) problems.push_back(std::to_string(empty) + " empty key frames");
      if (version >= 4)
        for (const auto& r :
             w.exec_params("SELECT name, length(latent) FROM alerts WHERE length(latent) <> $1 "
                           "ORDER BY name",
                           header.latent_dim * static_cast<int64_t>(sizeof(float))))
          problems.push_back("alert '" + std::string(r[0].c_str()) + "' has a latent of " + r[1].c_str() +
                             " bytes");
      const auto seq = w.exec1(
          "SELECT last_value, (SELECT COALESCE(MAX(id), 0) FROM episodes) "
          "FROM episodes_id_seq");
      if (seq[1].as<int64_t>() > seq[0].as<int64_t>())
        problems.push_back("the id sequence (" + std::string(seq[0].c_str()) +
                           ") is behind the highest id (" + seq[1].c_str() + ")");
      const auto meta = read_meta(w);
      for (const char* k : {"latent_dim", "model_fingerprint", "frames_in", "frames_out", "image_size",
                            "revision", "schema_version", "application_id"})
        if (!meta.count(k)) problems.push_back(std::string("meta key '") + k + "' is missing");
      try {
        meta_integer(meta, "revision", what());
      } catch (const Error& e) {
        problems.push_back(e.what());
      }
      std::string out;
      for (const auto& p : problems) out += (out.empty() ? "" : "; ") + p;
      return out.empty() ? std::string("ok") : out;
    });
  }
};

std::unique_ptr<PgStore> make_store(const MemoryLocator& loc, const MemoryStore::Options& opt) {
  auto s = std::make_unique<PgStore>();
  s->loc = loc;
  s->read_only = opt.read_only;
  s->reconnect_ms = opt.reconnect_timeout_ms;
  s->on_reconnect = opt.on_reconnect;
  s->secrets = secrets_of(loc.text);
  s->connect();  // the first connection fails at once (a typo is not retried)
  return s;
}

bool has_tables(pqxx::transaction_base& w) {
  return !w.exec1("SELECT to_regclass('meta') IS NULL")[0].as<bool>();
}

void migrate(pqxx::transaction_base& w, int from, int target, bool record) {
  for (const Migration& m : kMigrations) {
    if (m.to <= from || m.to > target) continue;
    w.exec(m.sql);
    if (record)
      w.exec_params(
          "INSERT INTO meta(key, value) VALUES($1, $2) ON CONFLICT (key) DO UPDATE "
          "SET value = excluded.value",
          "migration/" + std::to_string(m.to), utc_now_iso() + " from version " + std::to_string(m.to - 1));
  }
  w.exec_params("UPDATE meta SET value = $1 WHERE key = 'schema_version'", std::to_string(target));
}

// Serialises creating and migrating a memory among processes.
void lock_schema(pqxx::transaction_base& w) {
  w.exec("SELECT pg_advisory_xact_lock(" + std::to_string(kMemoryApplicationId) + ")");
}

}  // namespace

bool postgres_exists(const MemoryLocator& loc, const MemoryStore::Options& opt) {
  MemoryStore::Options o = opt;
  o.read_only = false;
  auto s = make_store(loc, o);
  return s->run([&](pqxx::connection& c) {
    pqxx::read_transaction w(c);
    return has_tables(w);
  });
}

void create_postgres(const MemoryLocator& loc, const MemoryHeader& header, int version,
                     const MemoryStore::Options& opt) {
  MemoryStore::Options o = opt;
  o.read_only = false;
  auto s = make_store(loc, o);
  s->run([&](pqxx::connection& c) {
    pqxx::work w(c);
    lock_schema(w);
    if (has_tables(w)) return 0;  // another process created it meanwhile
    w.exec(kSchemaV1);
    for (const auto& [k, v] : header_meta(header))
      w.exec_params("INSERT INTO meta(key, value) VALUES($1, $2)", k, v);
    w.exec_params(
        "INSERT INTO meta(key, value) VALUES('application_id', $1), "
        "('schema_version', '1')",
        std::string(kApplicationId));
    migrate(w, 1, version, false);
    w.commit();
    return 0;
  });
}

std::unique_ptr<MemoryStore::Impl> open_postgres(const MemoryLocator& loc, const MemoryStore::Options& opt) {
  auto s = make_store(loc, opt);
  const std::string what = s->what();
  auto meta = s->run([&](pqxx::connection& c) {
    pqxx::read_transaction w(c);
    if (!has_tables(w))
      throw Error("no memory in '" + loc.display +
                  "' (the database holds no episodic memory; memorize creates one)");
    return PgStore::read_meta(w);
  });
  auto app = meta.find("application_id");
  if (app == meta.end() || app->second != kApplicationId)
    throw Error("'" + loc.display +
                "' is a PostgreSQL database but not an episodic memory "
                "(its table meta has no application_id " +
                kApplicationId + ")");
  auto check_version = [&](int64_t v) {
    if (v < 1 || v > kMemorySchemaVersion)
      throw Error(what + " has schema version " + std::to_string(v) + ", this episodic reads versions 1 to " +
                  std::to_string(kMemorySchemaVersion));
  };
  int64_t version = meta_integer(meta, "schema_version", what);
  check_version(version);
  if (!opt.read_only && version < kMemorySchemaVersion) {
    version = s->run([&](pqxx::connection& c) {
      pqxx::work w(c);
      lock_schema(w);
      const int64_t v = meta_integer(PgStore::read_meta(w), "schema_version", what);
      check_version(v);
      if (v < kMemorySchemaVersion) migrate(w, static_cast<int>(v), kMemorySchemaVersion, true);
      w.commit();
      return static_cast<int64_t>(kMemorySchemaVersion);
    });
    meta = s->meta_with_prefix("");
  }
  s->version = static_cast<int>(version);
  s->header = header_from_meta(meta, what);
  return s;
}

}  // namespace episodic
