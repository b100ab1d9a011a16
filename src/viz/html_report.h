// episodic/viz/html_report.h — one self-contained HTML page of a run's tables and pictures.
//
// Usage:
//   episodic::viz::HtmlReport page("retrieval on synth-12");
//   page.section("Retrieval (Table I)");
//   page.paragraph("5 folds, 80/20 memory/query, seed 1.");
//   page.table(table);                          // viz::Table
//   page.markdown("| a | b |\n|---|---|\n| 1 | 2 |");
//   page.image("retrieval/sim_raw.png", "class × class cosine similarity");
//   page.write("runs/x/report/index.html");      // atomic
//
// Images are referenced by a path relative to the page's folder (so the
// folder can be copied or zipped as a whole); write() checks that each one
// exists there and throws episodic::Error naming the missing file otherwise.
// The page has inline CSS only: no script, no network, no lazy loading, so it
// renders offline and in headless browsers with every image loaded.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "viz/table.h"

namespace episodic::viz {

class HtmlReport {
 public:
  explicit HtmlReport(std::string title);

  /// A numbered section heading (h2); subsequent content belongs to it.
  void section(const std::string& heading);
  /// A sub-heading (h3).
  void subsection(const std::string& heading);
  /// A paragraph of plain text (escaped).
  void paragraph(const std::string& text);
  /// Preformatted text (logs, command lines), escaped.
  void preformatted(const std::string& text);
  /// A table with an optional caption.
  void table(const Table& t, const std::string& caption = "");
  /// Markdown-like text: lines starting with "#", "##", "###" become
  /// headings, blocks of lines starting with '|' become tables, "- " lines
  /// become lists, other blocks paragraphs.
  void markdown(const std::string& text);
  /// An image by path relative to the page's folder (forward slashes), with
  /// a caption. max_width_px = 0: natural size, limited to the page width.
  /// Throws episodic::Error for an absolute path or one containing "..".
  void image(const std::string& relative_path, const std::string& caption = "", int max_width_px = 0);
  /// Several images side by side (wrapping on narrow screens).
  void image_row(const std::vector<std::string>& relative_paths, const std::vector<std::string>& captions);

  /// The complete page.
  std::string html() const;
  /// Relative image paths referenced so far.
  const std::vector<std::string>& images() const { return images_; }
  /// Writes the page atomically; checks every image exists relative to the
  /// page's folder first (throws naming the first missing one).
  void write(const std::filesystem::path& html_path) const;

 private:
  std::string figure(const std::string& path, const std::string& caption, int max_width_px);

  std::string title_;
  std::string body_;
  std::vector<std::string> images_;
};

}  // namespace episodic::viz
