#include "viz/table.h"

#include <algorithm>
#include <cctype>
#include <sstream>

#include "util/error.h"
#include "util/strings.h"

namespace episodic::viz {

size_t Table::columns() const {
  size_t n = header.size();
  for (const auto& r : rows) n = std::max(n, r.size());
  return n;
}

namespace {

// Display width in code points (UTF-8 continuation bytes do not count), so
// that "±" pads like one character.
size_t display_width(const std::string& s) {
  size_t n = 0;
  for (unsigned char c : s)
    if ((c & 0xC0) != 0x80) ++n;
  return n;
}

std::string cell(const std::vector<std::string>& row, size_t i) {
  return i < row.size() ? row[i] : std::string();
}

bool numeric_like(const std::string& s) {
  if (s.empty()) return true;
  const unsigned char c = static_cast<unsigned char>(s[0]);
  return std::isdigit(c) || c == '-' || c == '+' || c == '.';
}

std::vector<bool> alignment(const Table& t) {
  const size_t n = t.columns();
  if (t.align_right.size() == n) return t.align_right;
  std::vector<bool> a(n, false);
  for (size_t c = 0; c < n; ++c) {
    bool all = !t.rows.empty();
    for (const auto& r : t.rows) all = all && numeric_like(cell(r, c));
    a[c] = all;
  }
  return a;
}

std::string md_escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '|') o += "\\|";
    else if (c == '\n') o += ' ';
    else o += c;
  }
  return o;
}


std::vector<std::string> split_pipe_row(const std::string& line) {
  std::string l = trim(line);
  if (!l.empty() && l.front() == '|') l.erase(0, 1);
  if (!l.empty() && l.back() == '|' && (l.size() < 2 || l[l.size() - 2] != '\\')) l.pop_back();
  std::vector<std::string> cells;
  std::string cur;
  for (size_t i = 0; i < l.size(); ++i) {
    if (l[i] == '\\' && i + 1 < l.size() && l[i + 1] == '|') {
      cur += '|';
      ++i;
    } else if (l[i] == '|') {
      cells.push_back(trim(cur));
      cur.clear();
    } else {
      cur += l[i];
    }
  }
  cells.push_back(trim(cur));
  return cells;
}

}  // namespace

std::string Table::to_markdown() const {
  const size_t n = columns();
  const std::vector<bool> right = alignment(*this);
  std::vector<size_t> w(n, 3);
  for (size_t c = 0; c < n; ++c) {
    w[c] = std::max(w[c], display_width(md_escape(cell(header, c))));
    for (const auto& r : rows) w[c] = std::max(w[c], display_width(md_escape(cell(r, c))));
  }
  auto line = [&](const std::vector<std::string>& r) {
    std::string s = "|";
    for (size_t c = 0; c < n; ++c) {
      const std::string v = md_escape(cell(r, c));
      const std::string pad(w[c] - display_width(v), ' ');
      s += " " + (right[c] ? pad + v : v + pad) + " |";
    }
    return s + "\n";
  };
  std::string out = line(header) + "|";
  for (size_t c = 0; c < n; ++c)
    out += right[c] ? std::string(w[c] + 1, '-') + ":|" : std::string(w[c] + 2, '-') + "|";
  out += "\n";
  for (const auto& r : rows) out += line(r);
  return out;
}

std::string Table::to_csv() const {
  const size_t n = columns();
  auto quote = [](const std::string& v) {
    if (v.find_first_of(",\"\n\r") == std::string::npos) return v;
    std::string q = "\"";
    for (char c : v) q += (c == '"') ? std::string("\"\"") : std::string(1, c);
    return q + "\"";
  };
  std::string out;
  auto line = [&](const std::vector<std::string>& r) {
    for (size_t c = 0; c < n; ++c) out += (c ? "," : "") + quote(cell(r, c));
    out += "\n";
  };
  line(header);
  for (const auto& r : rows) line(r);
  return out;
}

std::string Table::to_html() const {
  const size_t n = columns();
  const std::vector<bool> right = alignment(*this);
  std::string out = "<table>\n";
  if (!header.empty()) {
    out += "<thead><tr>";
    for (size_t c = 0; c < n; ++c) out += "<th>" + html_escape(cell(header, c)) + "</th>";
    out += "</tr></thead>\n";
  }
  out += "<tbody>\n";
  for (const auto& r : rows) {
    out += "<tr>";
    for (size_t c = 0; c < n; ++c)
      out += std::string(right[c] ? "<td class=\"num\">" : "<td>") + html_escape(cell(r, c)) + "</td>";
    out += "</tr>\n";
  }
  return out + "</tbody>\n</table>\n";
}

Table parse_markdown_table(const std::string& text) {
  std::istringstream in(text);
  std::string line;
  std::vector<std::string> lines;
  while (std::getline(in, line))
    if (!trim(line).empty()) lines.push_back(line);
  if (lines.size() < 2)
    throw Error("markdown table: expected a header line and a separator line, got " +
                std::to_string(lines.size()) + " line(s)");
  Table t;
  t.header = split_pipe_row(lines[0]);
  const std::vector<std::string> sep = split_pipe_row(lines[1]);
  if (sep.size() != t.header.size())
    throw Error("markdown table: line 2: separator has " + std::to_string(sep.size()) +
                " columns, header has " + std::to_string(t.header.size()));
  t.align_right.resize(sep.size());
  for (size_t c = 0; c < sep.size(); ++c) {
    const std::string& s = sep[c];
    if (s.empty() || s.find_first_not_of("-:") != std::string::npos || s.find('-') == std::string::npos)
      throw Error("markdown table: line 2: '" + s + "' is not a separator cell (---, :--, --:)");
    t.align_right[c] = s.back() == ':' && s.front() != ':';
  }
  for (size_t i = 2; i < lines.size(); ++i) {
    std::vector<std::string> r = split_pipe_row(lines[i]);
    if (r.size() > t.header.size())
      throw Error("markdown table: line " + std::to_string(i + 1) + ": " + std::to_string(r.size()) +
                  " cells, header has " + std::to_string(t.header.size()));
    r.resize(t.header.size());
    t.rows.push_back(std::move(r));
  }
  return t;
}

std::string html_escape(const std::string& s) {
  std::string o;
  o.reserve(s.size());
  for (char c : s) {
    switch (c) {
      case '&': o += "&amp;"; break;
      case '<': o += "&lt;"; break;
      case '>': o += "&gt;"; break;
      case '"': o += "&quot;"; break;
      case '\'': o += "&#39;"; break;
      default: o += c;
    }
  }
  return o;
}

}  // namespace episodic::viz
