#include "ops/cli/table.h"

#include <unistd.h>

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <stdexcept>

#include "ops/cli/cli.h"

namespace matscan::cli {
namespace {

// One line per row: control characters become visible escapes.
std::string Visible(const std::string& s) {
  std::string out;
  for (const char c : s) {
    const auto u = static_cast<unsigned char>(c);
    if (c == '\n') {
      out += "\\n";
    } else if (c == '\r') {
      out += "\\r";
    } else if (c == '\t') {
      out += "\\t";
    } else if (u < 0x20 || u == 0x7f) {
      char buffer[8];
      std::snprintf(buffer, sizeof buffer, "\\x%02x", u);
      out += buffer;
    } else {
      out += c;
    }
  }
  return out;
}

std::string CsvField(const std::string& s) {
  const bool quote = s.find_first_of(",\"\r\n") != std::string::npos ||
                     (!s.empty() && (s.front() == ' ' || s.back() == ' '));
  if (!quote) return s;
  std::string out = "\"";
  for (const char c : s) {
    if (c == '"') out += '"';
    out += c;
  }
  return out + "\"";
}

std::string JsonValue(const Cell& cell) {
  switch (cell.type) {
    case Cell::Type::kNumber:
      return cell.text;
    case Cell::Type::kNull:
      return "null";
    case Cell::Type::kText:
      break;
  }
  return JsonString(cell.text);
}

}  // namespace

Cell Cell::Text(std::string s, Style style) { return {std::move(s), Type::kText, style}; }

Cell Cell::Number(int64_t v, Style style) { return {std::to_string(v), Type::kNumber, style}; }

Cell Cell::Number(double v, Style style) {
  if (std::isnan(v)) return Text("nan", style);
  if (std::isinf(v)) return Text(v > 0 ? "inf" : "-inf", style);
  char buffer[32];
  const auto end = std::to_chars(buffer, buffer + sizeof buffer, v).ptr;
  std::string text(buffer, end);
  // "3" would read back in JSON as an integer; keep it visibly real.
  if (text.find_first_of(".e") == std::string::npos) text += ".0";
  return {text, Type::kNumber, style};
}

Cell Cell::Null() { return {"", Type::kNull, Style::kPlain}; }

Table::Table(std::vector<Column> columns) : columns_(std::move(columns)) {}

void Table::AddRow(std::vector<Cell> row) {
  if (row.size() != columns_.size()) {
    throw std::invalid_argument("table row of " + std::to_string(row.size()) + " cells for " +
                                std::to_string(columns_.size()) + " columns");
  }
  rows_.push_back(std::move(row));
}

bool Table::RightAligned(size_t column) const {
  if (columns_[column].align != Align::kAuto) return columns_[column].align == Align::kRight;
  bool any = false;
  for (const std::vector<Cell>& row : rows_) {
    if (row[column].type == Cell::Type::kNull) continue;
    if (row[column].type != Cell::Type::kNumber) return false;
    any = true;
  }
  return any;
}

std::string Table::Text(bool colour) const {
  const size_t n = columns_.size();
  if (n == 0) return "";
  std::vector<std::vector<std::string>> lines;  // the header, then the rows, made visible
  lines.emplace_back();
  for (const Column& c : columns_) lines.back().push_back(Visible(c.name));
  for (const std::vector<Cell>& row : rows_) {
    lines.emplace_back();
    for (const Cell& cell : row) lines.back().push_back(Visible(cell.text));
  }
  std::vector<size_t> width(n, 0);
  std::vector<bool> right(n);
  for (size_t c = 0; c < n; ++c) {
    right[c] = RightAligned(c);
    for (const auto& line : lines) width[c] = std::max(width[c], CodePoints(line[c]));
  }
  std::string out;
  for (size_t r = 0; r < lines.size(); ++r) {
    std::string line;
    for (size_t c = 0; c < n; ++c) {
      const std::string& text = lines[r][c];
      const std::string pad(width[c] - CodePoints(text), ' ');
      const Style style = r == 0 ? Style::kBold : rows_[r - 1][c].style;
      const std::string shown = colour ? Styled(text, style) : text;
      if (c > 0) line += "  ";
      line += right[c] ? pad + shown : shown + pad;
    }
    while (!line.empty() && line.back() == ' ') line.pop_back();
    out += line + "\n";
  }
  return out;
}

std::string Table::Json() const {
  if (rows_.empty()) return "[]\n";
  std::string out = "[\n";
  for (size_t r = 0; r < rows_.size(); ++r) {
    out += "  {";
    for (size_t c = 0; c < columns_.size(); ++c) {
      if (c > 0) out += ", ";
      out += JsonString(columns_[c].name) + ": " + JsonValue(rows_[r][c]);
    }
    out += r + 1 < rows_.size() ? "},\n" : "}\n";
  }
  return out + "]\n";
}

std::string Table::Csv() const {
  std::string out;
  const auto record = [&out](const std::vector<std::string>& fields) {
    for (size_t c = 0; c < fields.size(); ++c) {
      if (c > 0) out += ',';
      out += CsvField(fields[c]);
    }
    out += "\r\n";
  };
  std::vector<std::string> fields;
  for (const Column& c : columns_) fields.push_back(c.name);
  record(fields);
  for (const std::vector<Cell>& row : rows_) {
    fields.clear();
    for (const Cell& cell : row) fields.push_back(cell.text);
    record(fields);
  }
  return out;
}

Format OutputFormatFlags(Args& args) {
  const bool json = args.Flag("--json");
  const bool csv = args.Flag("--csv");
  if (json && csv) throw UsageError("--json and --csv are exclusive");
  return json ? Format::kJson : csv ? Format::kCsv : Format::kText;
}

void PrintTable(const Table& table, Format format, FILE* out) {
  const std::string text = format == Format::kJson  ? table.Json()
                           : format == Format::kCsv ? table.Csv()
                                                    : table.Text(ColourEnabled(out));
  std::fwrite(text.data(), 1, text.size(), out);
}

bool ColourEnabled(FILE* out) {
  const char* no_colour = std::getenv("NO_COLOR");
  if (no_colour && *no_colour) return false;
  return ::isatty(::fileno(out)) == 1;
}

std::string Styled(const std::string& s, Style style) {
  // SGR codes, in the order of Style.
  static const char* const kCodes[] = {"", "1", "2", "32", "33", "31"};
  if (style == Style::kPlain) return s;
  std::string out = "\x1b[";
  out += kCodes[static_cast<int>(style)];
  out += 'm';
  out += s;
  out += "\x1b[0m";
  return out;
}

size_t CodePoints(const std::string& s) {
  size_t n = 0;
  for (const char c : s) n += (static_cast<unsigned char>(c) & 0xc0) != 0x80;
  return n;
}

}  // namespace matscan::cli
