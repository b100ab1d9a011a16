// episodic/viz/table.h — one small table type, printed as Markdown, CSV or HTML.
//
// Usage:
//   episodic::viz::Table t;
//   t.header = {"method", "P@1 (%)", "mAP@3 (%)"};
//   t.rows.push_back({"raw latent", "44.3 ± 1.2", "26.9 ± 0.8"});
//   std::cout << t.to_markdown();              // GitHub-style pipe table
//   episodic::write_file_atomic("out/table.csv", t.to_csv());
//
// Cells are plain text. Markdown escapes '|' inside cells; CSV quotes cells
// holding ',', '"' or a line break (RFC 4180).
#pragma once

#include <string>
#include <vector>

namespace episodic::viz {

struct Table {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  /// Per column: true = right-aligned (numbers). Empty = all left-aligned
  /// except columns whose cells all start with a digit, sign or '.'.
  std::vector<bool> align_right;

  /// Pipe table with a header separator; columns padded to equal width.
  std::string to_markdown() const;
  /// RFC 4180 CSV with a header line.
  std::string to_csv() const;
  /// <table> element (HTML-escaped), no surrounding page.
  std::string to_html() const;
  /// Number of columns (header or the widest row).
  size_t columns() const;
};

/// Parses a Markdown pipe table ("| a | b |\n|---|---|\n| 1 | 2 |").
/// Throws episodic::Error naming the line for a malformed table.
Table parse_markdown_table(const std::string& text);

/// Escapes &, <, >, " and ' for HTML text and attributes.
std::string html_escape(const std::string& s);

}  // namespace episodic::viz
