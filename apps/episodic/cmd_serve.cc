// `episodic serve` — the memory as a long-running HTTP/JSON service with a web
// page (service/http_server.h; endpoints in docs/api.md).
#include <cstdio>

#include "apps/episodic/commands.h"
#include "memory/memory_store.h"
#include "service/http_server.h"

namespace episodic::cli {

void add_serve_commands(CLI::App& app) {
  auto* c = app.add_subcommand(
      "serve", "Serve a memory over HTTP/JSON (recall, memorise, browse) with a web page at /");
  static service::ServeOptions o;
  static std::string memory, model;
  c->add_option("--memory", memory, "Memory database")->required();
  c->add_option("--model", model, "Model checkpoint (default: the one the memory was built with)");
  c->add_option("--host", o.host, "Address to listen on (127.0.0.1 = this machine only)");
  c->add_option("--port", o.port, "TCP port (0 = any free one)")->check(CLI::Range(0, 65535));
  c->add_option("--api-key", o.api_key, "Key needed for every /v1 request; the only key for writes");
  c->add_option("--read-key", o.read_key, "Key for reads and recalls only (needs --api-key)");
  c->add_option("--max-upload-mb", o.max_upload_mb, "Largest request body, MiB (larger: 413)")
      ->check(CLI::Range(1, 4096));
  c->add_option("--threads", o.threads, "Worker threads answering requests (event streams hold none)")
      ->check(CLI::Range(1, 1024));
  c->add_option("--max-event-streams", o.max_event_streams,
                "Open /v1/events streams at most (more: 503 too_many_streams)")
      ->check(CLI::Range(1, 100000));
  c->add_flag("!--thread-per-connection", o.fibers,
              "Each connection holds a worker thread to its end, event streams included "
              "(the way before streams were parked; for comparison)");
  c->add_option("--encoders", o.service.encoders,
                "Model copies encoding at once (each holds the model's weights)")
      ->check(CLI::Range(1, 64));
  c->add_option("--keep-alive", o.keep_alive_max, "Requests per keep-alive connection")
      ->check(CLI::Range(1, 100000));
  c->add_option("--keep-alive-timeout", o.keep_alive_timeout_s, "Idle keep-alive timeout, s")
      ->check(CLI::Range(1, 3600));
  c->add_option("--timeout", o.read_timeout_s, "Socket read and write timeout, s")
      ->check(CLI::Range(1, 3600));
  c->add_option("--index", o.service.index,
                "Index a recall searches unless it asks for another: exact, ivf, hnsw or auto (hnsw once "
                "the latents fill 256 MiB)")
      ->check(CLI::IsMember({"exact", "ivf", "hnsw", "auto"}));
  c->add_option("--poll-ms", o.service.poll_ms, "How often outside changes to the memory are looked for, ms")
      ->check(CLI::Range(10, 60000));
  c->add_option("--uploads-dir", o.service.uploads_dir,
                "Where memorised uploads are kept (default: <db>.uploads beside a file, "
                "./episodic-uploads for PostgreSQL)");
  c->callback([] {
    o.service.memory = memory;
    o.service.model = model;
    o.write_timeout_s = o.read_timeout_s;
    service::serve(o, [](int port) {
      std::printf("episodic serve: listening on http://%s:%d/ (memory %s)\n", o.host.c_str(), port,
                  redact_locator(memory).c_str());
      std::fflush(stdout);
    });
  });
}

}  // namespace episodic::cli
