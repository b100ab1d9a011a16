#include "viz/html_report.h"

#include <sstream>

#include "util/error.h"
#include "util/file_util.h"

namespace episodic::viz {

HtmlReport::HtmlReport(std::string title) : title_(std::move(title)) {}

void HtmlReport::section(const std::string& heading) { body_ += "<h2>" + html_escape(heading) + "</h2>\n"; }
void HtmlReport::subsection(const std::string& heading) {
  body_ += "<h3>" + html_escape(heading) + "</h3>\n";
}
void HtmlReport::paragraph(const std::string& text) { body_ += "<p>" + html_escape(text) + "</p>\n"; }
void HtmlReport::preformatted(const std::string& text) { body_ += "<pre>" + html_escape(text) + "</pre>\n"; }
void HtmlReport::table(const Table& t, const std::string& caption) {
  body_ += "<div class=\"tbl\">\n";
  if (!caption.empty()) body_ += "<div class=\"cap\">" + html_escape(caption) + "</div>\n";
  body_ += t.to_html() + "</div>\n";
}

void HtmlReport::markdown(const std::string& text) {
  std::istringstream in(text);
  std::string line;
  std::vector<std::string> block;
  enum { kNone, kTable, kList, kPara } kind = kNone;
  auto flush = [&] {
    if (block.empty()) return;
    if (kind == kTable) {
      std::string t;
      for (const auto& l : block) t += l + "\n";
      table(parse_markdown_table(t));
    } else if (kind == kList) {
      body_ += "<ul>\n";
      for (const auto& l : block) body_ += "<li>" + html_escape(l.substr(2)) + "</li>\n";
      body_ += "</ul>\n";
    } else {
      std::string p;
      for (const auto& l : block) p += (p.empty() ? "" : " ") + l;
      paragraph(p);
    }
    block.clear();
    kind = kNone;
  };
  while (std::getline(in, line)) {
    const size_t b = line.find_first_not_of(" \t\r");
    if (b == std::string::npos) {
      flush();
      continue;
    }
    const std::string l = line.substr(b);
    if (l.rfind("### ", 0) == 0) {
      flush();
      subsection(l.substr(4));
      continue;
    }
    if (l.rfind("## ", 0) == 0) {
      flush();
      section(l.substr(3));
      continue;
    }
    if (l.rfind("# ", 0) == 0) {
      flush();
      body_ += "<h1>" + html_escape(l.substr(2)) + "</h1>\n";
      continue;
    }
    const auto k = l[0] == '|' ? kTable : l.rfind("- ", 0) == 0 ? kList : kPara;
    if (k != kind) flush();
    kind = k;
    block.push_back(l);
  }
  flush();
}

std::string HtmlReport::figure(const std::string& path, const std::string& caption, int max_width_px) {
  const std::filesystem::path p(path);
  if (path.empty() || p.is_absolute() || path.find("..") != std::string::npos)
    throw Error("report '" + title_ + "': image path '" + path +
                "' must be relative to the report folder and stay inside it");
  images_.push_back(path);
  std::string style = max_width_px > 0 ? " style=\"max-width:" + std::to_string(max_width_px) + "px\"" : "";
  std::string s = "<figure><img src=\"" + html_escape(path) + "\" alt=\"" +
                  html_escape(caption.empty() ? path : caption) + "\"" + style + ">";
  if (!caption.empty()) s += "<figcaption>" + html_escape(caption) + "</figcaption>";
  return s + "</figure>\n";
}

void HtmlReport::image(const std::string& relative_path, const std::string& caption, int max_width_px) {
  body_ += figure(relative_path, caption, max_width_px);
}

void HtmlReport::image_row(const std::vector<std::string>& paths, const std::vector<std::string>& captions) {
  body_ += "<div class=\"row\">\n";
  for (size_t i = 0; i < paths.size(); ++i)
    body_ += figure(paths[i], i < captions.size() ? captions[i] : "", 0);
  body_ += "</div>\n";
}

std::string HtmlReport::html() const {
  static const char* kCss =
      "body{font-family:sans-serif;max-width:1400px;margin:2em auto;padding:0 1em;color:#222}"
      "h1{border-bottom:2px solid #ccc}h2{margin-top:1.8em;border-bottom:1px solid #ddd}"
      "table{border-collapse:collapse;margin:.5em 0;font-size:14px}"
      "th,td{border:1px solid #ccc;padding:3px 8px;text-align:left}"
      "td.num{text-align:right;font-variant-numeric:tabular-nums}th{background:#f2f2f2}"
      "figure{display:inline-block;margin:.5em 1em .5em 0;vertical-align:top}"
      "figure img{max-width:100%;height:auto;border:1px solid #ddd}"
      "figcaption{font-size:13px;color:#555}.row{display:flex;flex-wrap:wrap}"
      ".cap{font-size:13px;color:#555}pre{background:#f6f6f6;padding:.5em;overflow-x:auto}";
  return "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>" +
         html_escape(title_) + "</title>\n<style>" + kCss + "</style>\n</head>\n<body>\n<h1>" +
         html_escape(title_) + "</h1>\n" + body_ + "</body>\n</html>\n";
}

void HtmlReport::write(const std::filesystem::path& html_path) const {
  const std::filesystem::path dir = html_path.parent_path();
  for (const auto& rel : images_) {
    const std::filesystem::path p = dir / rel;
    if (!std::filesystem::is_regular_file(p))
      throw Error("report '" + html_path.string() + "': image '" + rel + "' not found at '" + p.string() +
                  "'");
  }
  write_file_atomic(html_path, html());
}

}  // namespace episodic::viz
