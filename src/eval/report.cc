#include "eval/report.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <regex>

#include "util/error.h"
#include "util/file_util.h"
#include "viz/html_report.h"

namespace episodic::eval {
namespace fs = std::filesystem;

void write_report_section(const fs::path& dir, const ReportSection& s) {
  if (!std::regex_match(s.name, std::regex("[A-Za-z0-9_-]+")))
    throw Error("report section name '" + s.name + "': use letters, digits, '_' and '-' only");
  nlohmann::json j;
  j["title"] = s.title;
  j["order"] = s.order;
  j["markdown"] = s.markdown;
  j["images"] = nlohmann::json::array();
  for (const auto& im : s.images) j["images"].push_back({{"path", im.path}, {"caption", im.caption}});
  write_file_atomic(dir / "sections" / (s.name + ".json"), j.dump(2) + "\n");
}

std::vector<ReportSection> read_report_sections(const fs::path& dir) {
  std::vector<ReportSection> out;
  const fs::path sdir = dir / "sections";
  if (!fs::is_directory(sdir)) return out;
  for (const auto& e : fs::directory_iterator(sdir)) {
    if (e.path().extension() != ".json" || e.path().filename().string().find(".tmp.") != std::string::npos)
      continue;
    try {
      const auto j = nlohmann::json::parse(read_file(e.path()));
      ReportSection s;
      s.name = e.path().stem().string();
      s.title = j.at("title").get<std::string>();
      s.order = j.value("order", 100);
      s.markdown = j.value("markdown", "");
      for (const auto& im : j.value("images", nlohmann::json::array()))
        s.images.push_back({im.at("path").get<std::string>(), im.value("caption", "")});
      out.push_back(std::move(s));
    } catch (const nlohmann::json::exception& ex) {
      throw Error("report section '" + e.path().string() + "': " + ex.what());
    }
  }
  std::sort(out.begin(), out.end(), [](const ReportSection& a, const ReportSection& b) {
    return a.order != b.order ? a.order < b.order : a.name < b.name;
  });
  return out;
}

fs::path build_report(const fs::path& dir, const std::string& title) {
  const auto sections = read_report_sections(dir);
  if (sections.empty())
    throw Error("report '" + dir.string() +
                "': no sections (run `episodic eval retrieval|psnr ... --report " + dir.string() +
                "` first)");
  viz::HtmlReport page(title);
  for (const auto& s : sections) {
    page.section(s.title);
    if (!s.markdown.empty()) page.markdown(s.markdown);
    for (const auto& im : s.images) page.image(im.path, im.caption);
  }
  const fs::path html = dir / "index.html";
  page.write(html);
  return html;
}

}  // namespace episodic::eval
