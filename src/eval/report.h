// episodic/eval/report.h — one HTML page with every table and picture of an evaluation run.
//
// Usage:
//   episodic::eval::ReportSection s;
//   s.name = "retrieval"; s.title = "Retrieval (Table I)"; s.order = 10;
//   s.markdown = table.to_markdown();
//   s.images = {{"retrieval/similarity_raw.png", "class × class cosine similarity"}};
//   episodic::eval::write_report_section("runs/x/report", s);  // sections/retrieval.json
//   episodic::eval::build_report("runs/x/report", "evaluation of run x");  // index.html
//
// Each evaluation command writes its results into a report folder and one
// section file `sections/<name>.json` (title, order, Markdown-like text,
// images relative to the folder). build_report() gathers every section of
// the folder, sorted by (order, name), into `index.html` beside them, so
// `episodic eval retrieval … --report DIR` and `episodic eval psnr … --report
// DIR` add to the same page and `episodic report DIR` rebuilds it. A section
// rewritten by a later run replaces the earlier one of the same name.
// Files are written atomically.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace episodic::eval {

struct ReportImage {
  std::string path;  ///< relative to the report folder, forward slashes
  std::string caption;
};

struct ReportSection {
  std::string name;      ///< file name stem: [A-Za-z0-9_-]+
  std::string title;     ///< section heading
  int order = 100;       ///< position on the page (smaller first)
  std::string markdown;  ///< text, "| … |" tables, "- " lists, "### " sub-headings
  std::vector<ReportImage> images;
};

/// Writes dir/sections/<name>.json. Throws episodic::Error for a bad name.
void write_report_section(const std::filesystem::path& dir, const ReportSection& section);

/// Reads every dir/sections/*.json (Error naming a malformed file).
std::vector<ReportSection> read_report_sections(const std::filesystem::path& dir);

/// Writes dir/index.html from the sections; returns its path. Throws
/// episodic::Error when there is no section or an image is missing.
std::filesystem::path build_report(const std::filesystem::path& dir, const std::string& title);

}  // namespace episodic::eval
