// The route table is the one list of endpoints: every registered route is
// described in /v1/openapi.json and docs/api.md, and every endpoint either
// describes is registered.
#include "service/routes.h"

#include <gtest/gtest.h>

#include <fstream>
#include <regex>
#include <set>
#include <sstream>

#ifndef EPISODIC_SOURCE_DIR
#error "EPISODIC_SOURCE_DIR must name the source tree"
#endif

namespace episodic::service {
namespace {

using Endpoint = std::pair<std::string, std::string>;  // method, documented path

std::set<Endpoint> registered() {
  std::set<Endpoint> out;
  for (const Route& r : routes()) out.insert({r.method, r.path});
  return out;
}

std::set<Endpoint> in_openapi() {
  const nlohmann::json j = nlohmann::json::parse(openapi_json());
  std::set<Endpoint> out;
  for (const auto& [path, ops] : j.at("paths").items())
    for (const auto& [method, op] : ops.items()) {
      std::string m = method;
      for (char& ch : m) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
      out.insert({m, path});
    }
  return out;
}

// The endpoints docs/api.md gives a heading: "### `GET /health`, `GET /ready`".
std::set<Endpoint> in_docs() {
  std::ifstream in(std::string(EPISODIC_SOURCE_DIR) + "/docs/api.md");
  EXPECT_TRUE(in) << "docs/api.md";
  std::set<Endpoint> out;
  const std::regex code("`(GET|POST|DELETE|PUT|PATCH) (/[^` ]*)`");
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("### ", 0) != 0) continue;
    for (std::sregex_iterator it(line.begin(), line.end(), code), end; it != end; ++it)
      out.insert({(*it)[1].str(), (*it)[2].str()});
  }
  return out;
}

std::string list(const std::set<Endpoint>& s) {
  std::string o;
  for (const auto& [m, p] : s) o += "  " + m + " " + p + "\n";
  return o.empty() ? "  (none)\n" : o;
}

std::set<Endpoint> minus(const std::set<Endpoint>& a, const std::set<Endpoint>& b) {
  std::set<Endpoint> d;
  for (const auto& e : a)
    if (!b.count(e)) d.insert(e);
  return d;
}

TEST(Routes, EveryRegisteredRouteIsInTheOpenApiDescriptionAndBack) {
  const auto reg = registered(), api = in_openapi();
  EXPECT_TRUE(minus(reg, api).empty()) << "registered but not in /v1/openapi.json (openapi.cc):\n"
                                       << list(minus(reg, api));
  EXPECT_TRUE(minus(api, reg).empty()) << "in /v1/openapi.json (openapi.cc) but not registered:\n"
                                       << list(minus(api, reg));
}

TEST(Routes, EveryRegisteredRouteIsInDocsApiAndBack) {
  const auto reg = registered(), docs = in_docs();
  EXPECT_TRUE(minus(reg, docs).empty()) << "registered but without a heading in docs/api.md:\n"
                                        << list(minus(reg, docs));
  EXPECT_TRUE(minus(docs, reg).empty()) << "a heading in docs/api.md but not registered:\n"
                                        << list(minus(docs, reg));
}

TEST(Routes, EachPatternMatchesItsDocumentedPathAndNamesAreUnique) {
  std::set<std::string> names;
  std::set<Endpoint> seen;
  for (const Route& r : routes()) {
    std::string concrete = std::regex_replace(r.path, std::regex(R"(\{[a-z_]+\})"), "12");
    EXPECT_TRUE(std::regex_match(concrete, std::regex(r.pattern)))
        << r.name << ": " << r.pattern << " vs " << r.path;
    EXPECT_TRUE(names.insert(r.name).second) << "two routes named " << r.name;
    EXPECT_TRUE(seen.insert({r.method, r.path}).second) << "registered twice: " << r.method << " " << r.path;
    EXPECT_NE(r.handler, nullptr) << r.name;
  }
  EXPECT_GE(routes().size(), 17u);
}

}  // namespace
}  // namespace episodic::service
