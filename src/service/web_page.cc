// The web page served at / (self-contained: no file is loaded from elsewhere).
#include "service/http_server.h"

namespace episodic::service {

namespace {
const char* kPage = R"HTML(<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>episodic memory</title></head>
<body><h1>episodic memory</h1><p>The API is described at <a href="/v1/openapi.json">/v1/openapi.json</a>.</p></body></html>
)HTML";
}  // namespace

const std::string& web_page_html() {
  static const std::string s = kPage;
  return s;
}

}  // namespace episodic::service
