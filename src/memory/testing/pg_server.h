// episodic/memory/testing/pg_server.h — a throw-away PostgreSQL server for tests.
//
// Usage (in a gtest):
//   episodic::testing::PgServer pg;                 // initdb + pg_ctl start
//   std::string url = pg.create_database("m1");     // postgresql:///m1?host=<dir>&port=5432&user=episodic
//   pg.sql("m1", "SELECT count(*) FROM episodes");  // psql -At, returns stdout
//   pg.restart();                                   // pg_ctl restart -m fast
//   pg.stop("immediate");  pg.start();              // a crash and its recovery
//   pg.lock_table("m1", "key_frames");              // held by a session of its own
//   std::string pid = pg.lock_waiter("m1", "robot-a");  // a backend stuck behind it
//   pg.release_locks();                             // that session ends (rolls back)
//   // the destructor stops the server (-m immediate) and removes its folder
//
// The cluster lives in a fresh folder under the temp directory; the server
// listens on a Unix socket in that folder only (listen_addresses = ''), so it
// touches nothing else on the machine. initdb refuses to run as root: as root
// the server runs as the unprivileged system user `episodic-pg` (created with
// useradd --system when missing) through runuser. The binaries are found in
// $EPISODIC_PG_BINDIR or /usr/lib/postgresql/<newest>/bin; when they are
// missing the constructor throws std::runtime_error saying so (the test
// fails: scripts/setup.sh installs the `postgresql` package).
// Only the process that started the server stops it (forked children that
// leave with _exit or exit do not).
#pragma once

#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <stdexcept>
#include <string>
#include <thread>

namespace episodic::testing {

class PgServer {
 public:
  struct Options {
    bool fsync = false;      ///< on for benchmarks that compare durable commits
    bool passwords = false;  ///< scram-sha-256 for every role but the superuser
    /// Commits wait for their WAL write (synchronous_commit = on), so an
    /// acknowledged commit survives an immediate stop (a crash of the
    /// server's processes) even with fsync off. Off by default (faster).
    bool synchronous_commit = false;
  };
  static constexpr const char* kSuperuser = "episodic";
  static constexpr const char* kOsUser = "episodic-pg";

  PgServer() : PgServer(Options{}) {}
  explicit PgServer(const Options& opt) : opt_(opt), owner_(getpid()) {
    bindir_ = find_bindir();
    std::random_device rd;
    dir_ = std::filesystem::temp_directory_path() /
           ("episodic-pg-" + std::to_string(getpid()) + "-" + std::to_string(rd() % 100000));
    std::filesystem::create_directories(dir_);
    if (geteuid() == 0) {
      ensure_os_user();
      run_or_throw("chown " + std::string(kOsUser) + " '" + dir_.string() + "'");
      ::chmod(dir_.c_str(), 0755);
    }
    run_or_throw(as_user(bin("initdb")) + " -D '" + data().string() + "' -U " + kSuperuser +
                 " -A trust -E UTF8 --no-locale --no-sync >'" + (dir_ / "initdb.log").string() + "' 2>&1");
    {
      std::ofstream conf(data() / "postgresql.conf", std::ios::app);
      conf << "listen_addresses = ''\nunix_socket_directories = '" << dir_.string() << "'\n"
           << "port = " << kPort << "\nfsync = " << (opt_.fsync ? "on" : "off") << "\n"
           << "max_connections = 60\nshared_buffers = 32MB\n";
      if (!opt_.fsync) conf << "full_page_writes = off\n";
      if (!opt_.fsync && !opt_.synchronous_commit) conf << "synchronous_commit = off\n";
    }
    if (opt_.passwords) {
      std::ofstream hba(data() / "pg_hba.conf", std::ios::trunc);
      hba << "local all " << kSuperuser << " trust\nlocal all all scram-sha-256\n";
    }
    start();
  }
  ~PgServer() {
    if (getpid() != owner_) return;
    std::system(
        (as_user(bin("pg_ctl")) + " -D '" + data().string() + "' -m immediate -w stop >/dev/null 2>&1")
            .c_str());
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }
  PgServer(const PgServer&) = delete;
  PgServer& operator=(const PgServer&) = delete;

  void start() {
    run_or_throw(as_user(bin("pg_ctl")) + " -D '" + data().string() + "' -l '" +
                 (dir_ / "server.log").string() + "' -w -t 60 start >/dev/null");
  }
  /// pg_ctl stop -m `mode`: "fast" (sessions terminated, a clean shutdown)
  /// or "immediate" (every server process killed; start() then recovers).
  void stop(const std::string& mode = "fast") {
    run_or_throw(as_user(bin("pg_ctl")) + " -D '" + data().string() + "' -m " + mode + " -w stop >/dev/null");
  }
  void restart() {
    run_or_throw(as_user(bin("pg_ctl")) + " -D '" + data().string() + "' -l '" +
                 (dir_ / "server.log").string() + "' -m fast -w -t 60 restart >/dev/null");
  }

  /// A connection string for `db` as `user` (the superuser by default);
  /// `extra` is appended as further parameters ("application_name=w1").
  std::string url(const std::string& db, const std::string& user = kSuperuser,
                  const std::string& extra = "") const {
    return "postgresql:///" + db + "?host=" + dir_.string() + "&port=" + std::to_string(kPort) +
           "&user=" + user + (extra.empty() ? "" : "&" + extra);
  }
  /// CREATE DATABASE name (OWNER owner); returns url(name).
  std::string create_database(const std::string& name, const std::string& owner = "") {
    sql("postgres", "CREATE DATABASE \"" + name + "\"" + (owner.empty() ? "" : " OWNER " + owner));
    return url(name, owner.empty() ? kSuperuser : owner);
  }
  /// Runs SQL as the superuser with psql; returns its unaligned output.
  /// Throws std::runtime_error with psql's message on failure.
  std::string sql(const std::string& db, const std::string& statement) const {
    const auto file = dir_ / ("q" + std::to_string(++queries_) + ".sql");
    std::ofstream(file) << statement << "\n";
    const std::string cmd = bin("psql") + " -X -q -At -v ON_ERROR_STOP=1 -h '" + dir_.string() + "' -p " +
                            std::to_string(kPort) + " -U " + kSuperuser + " -d '" + db + "' -f '" +
                            file.string() + "' 2>&1";
    std::string out;
    const int rc = capture(cmd, out);
    std::filesystem::remove(file);
    if (rc != 0) throw std::runtime_error("psql failed: " + out + " (" + statement + ")");
    return out;
  }
  const std::filesystem::path& dir() const { return dir_; }

  /// Runs `query` every 20 ms until it returns a non-empty result (returned,
  /// without its newline) or `timeout_s` passed ("" then). Errors (the
  /// server restarting) count as empty results.
  std::string wait_for_row(const std::string& db, const std::string& query, double timeout_s = 30) const {
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    for (;;) {
      std::string out;
      try {
        out = sql(db, query);
      } catch (const std::runtime_error&) {
      }
      while (!out.empty() && (out.back() == '\n' || out.back() == ' ')) out.pop_back();
      if (!out.empty() || std::chrono::steady_clock::now() >= end) return out;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  /// Takes LOCK TABLE `table` IN EXCLUSIVE MODE in `db` from a session of its
  /// own (psql in the background, application_name episodic-test-lock) and
  /// returns once it is held: reads go on, but a writer of that table waits
  /// inside its open transaction, where a test can drop or restart it. Held
  /// until release_locks() or the server stops.
  void lock_table(const std::string& db, const std::string& table) {
    const std::string cmd = "PGAPPNAME=" + std::string(kLockApp) + " " + bin("psql") + " -X -q -h '" +
                            dir_.string() + "' -p " + std::to_string(kPort) + " -U " + kSuperuser + " -d '" +
                            db + "' -c BEGIN -c 'LOCK TABLE " + table +
                            " IN EXCLUSIVE MODE' -c 'SELECT pg_sleep(600)' >/dev/null 2>&1 &";
    if (std::system(cmd.c_str()) != 0) throw std::runtime_error("cannot start psql: " + cmd);
    if (wait_for_row(db,
                     "SELECT pid FROM pg_stat_activity WHERE application_name = '" + std::string(kLockApp) +
                         "' AND wait_event = 'PgSleep'",
                     30)
            .empty())
      throw std::runtime_error("the lock on " + table + " was not taken within 30 s");
  }
  /// Ends the sessions of lock_table() (their transactions roll back).
  void release_locks() {
    sql("postgres", "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE application_name = '" +
                        std::string(kLockApp) + "'");
  }
  /// The pid of a backend of `application_name` that waits for a lock in
  /// `db` (other than `not_pid`), or "" when none does within `timeout_s`.
  std::string lock_waiter(const std::string& db, const std::string& application_name, double timeout_s = 30,
                          const std::string& not_pid = "0") const {
    return wait_for_row(db,
                        "SELECT pid FROM pg_stat_activity WHERE application_name = '" + application_name +
                            "' AND wait_event_type = 'Lock' AND pid <> " + not_pid + " LIMIT 1",
                        timeout_s);
  }

 private:
  static constexpr int kPort = 5432;
  static constexpr const char* kLockApp = "episodic-test-lock";

  std::filesystem::path data() const { return dir_ / "data"; }
  std::string bin(const std::string& name) const { return (bindir_ / name).string(); }
  std::string as_user(const std::string& cmd) const {
    return geteuid() == 0 ? "runuser -u " + std::string(kOsUser) + " -- " + cmd : cmd;
  }

  static int capture(const std::string& cmd, std::string& out) {
    FILE* p = popen(cmd.c_str(), "r");
    if (!p) return -1;
    std::array<char, 4096> buf{};
    size_t n;
    while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
    const int st = pclose(p);
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  }
  void run_or_throw(const std::string& cmd) const {
    std::string out;
    if (capture(cmd + " 2>&1", out) != 0) {
      std::string log;
      std::ifstream in(dir_ / "initdb.log");
      std::getline(in, log, '\0');
      throw std::runtime_error("PostgreSQL test server: '" + cmd + "' failed: " + out + log);
    }
  }
  static void ensure_os_user() {
    const std::string u = kOsUser;
    if (std::system(("id -u " + u + " >/dev/null 2>&1").c_str()) == 0) return;
    if (std::system(("useradd --system --no-create-home --shell /usr/sbin/nologin " + u +
                     " >/dev/null 2>&1 || id -u " + u + " >/dev/null 2>&1")
                        .c_str()) != 0)
      throw std::runtime_error("cannot create the system user '" + u +
                               "' to run the PostgreSQL test server (initdb refuses root)");
  }
  static std::filesystem::path find_bindir() {
    std::error_code ec;
    auto usable = [&](const std::filesystem::path& b) {
      return std::filesystem::exists(b / "initdb", ec) && std::filesystem::exists(b / "pg_ctl", ec) &&
             std::filesystem::exists(b / "psql", ec);
    };
    if (const char* d = std::getenv("EPISODIC_PG_BINDIR"); d && *d) {
      if (!usable(d))
        throw std::runtime_error(std::string("EPISODIC_PG_BINDIR '") + d +
                                 "' holds no initdb, pg_ctl and psql");
      return d;
    }
    std::filesystem::path best;
    int best_version = -1;
    for (const auto& e : std::filesystem::directory_iterator("/usr/lib/postgresql", ec)) {
      const std::string name = e.path().filename().string();
      const int version = std::atoi(name.c_str());  // "15"; 0 for anything else
      if (usable(e.path() / "bin") && version > best_version) {
        best = e.path() / "bin";
        best_version = version;
      }
    }
    if (best.empty())
      throw std::runtime_error(
          "PostgreSQL server binaries (initdb, pg_ctl) not found in /usr/lib/postgresql/*/bin: "
          "install the `postgresql` package (scripts/setup.sh) or set EPISODIC_PG_BINDIR");
    return best;
  }

  Options opt_;
  pid_t owner_;
  std::filesystem::path bindir_, dir_;
  mutable int queries_ = 0;
};

}  // namespace episodic::testing
