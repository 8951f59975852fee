#pragma once
// The one place the operator CLI formats tables: columns (a name, an
// alignment) and rows of cells, printed as an aligned text table, as JSON (an
// array of objects, one per row, keys in column order) or as CSV (RFC 4180).
//
// Every cell carries its type: a number is unquoted in JSON, a null is JSON
// null and an empty field in text and CSV. Text widths count UTF-8 code
// points (not display columns: wide CJK characters and combining marks are
// not measured, but a multi-byte character counts once). In the text form
// control characters are shown escaped (\n, \t, \xNN) so a row stays on one
// line; JSON escapes them with JsonString, CSV quotes them.
//
// Colour (text form only) when stdout is a terminal and NO_COLOR is unset or
// empty (https://no-color.org); widths are measured without it.

#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "ops/cli/args.h"

namespace matscan::cli {

enum class Align {
  kAuto,  // right when every non-null cell of the column is a number, else left
  kLeft,
  kRight,
};

// A cell's look in colour; table.cc's SGR codes follow this order.
enum class Style { kPlain, kBold, kDim, kGreen, kYellow, kRed };

struct Column {
  std::string name;  // the header, and the key in JSON
  Align align = Align::kAuto;
};

struct Cell {
  enum class Type { kText, kNumber, kNull };
  std::string text;  // as printed (a number already formatted)
  Type type = Type::kText;
  Style style = Style::kPlain;

  static Cell Text(std::string s, Style style = Style::kPlain);
  static Cell Number(int64_t v, Style style = Style::kPlain);
  // Shortest text that reads back as the same double; inf and nan become
  // text cells ("inf", "-inf", "nan") since JSON has no such numbers.
  static Cell Number(double v, Style style = Style::kPlain);
  static Cell Null();
};

class Table {
 public:
  explicit Table(std::vector<Column> columns);

  // Throws std::invalid_argument when the row's size is not the column count.
  void AddRow(std::vector<Cell> row);

  const std::vector<Column>& columns() const { return columns_; }
  const std::vector<std::vector<Cell>>& rows() const { return rows_; }

  // A header line and one line per row, columns two spaces apart, no
  // trailing spaces. `colour`: a bold header and each cell's style.
  std::string Text(bool colour = false) const;
  // "[\n  {...},\n  {...}\n]\n", one object per line; "[]\n" when empty.
  std::string Json() const;
  // A header record and one record per row, CRLF line ends (RFC 4180); a
  // field is quoted when it holds a comma, a quote, CR or LF (quotes doubled)
  // or leading/trailing spaces.
  std::string Csv() const;

 private:
  bool RightAligned(size_t column) const;

  std::vector<Column> columns_;
  std::vector<std::vector<Cell>> rows_;
};

enum class Format { kText, kJson, kCsv };

// --json or --csv (both: UsageError), else text. Consumes the flags.
Format OutputFormatFlags(Args& args);

// Writes the table to `out` in `format`; colour as ColourEnabled(out).
void PrintTable(const Table& table, Format format, FILE* out = stdout);

// True when `out` is a terminal and NO_COLOR is unset or empty.
bool ColourEnabled(FILE* out);

// `s` wrapped in the style's ANSI escape (nothing for kPlain).
std::string Styled(const std::string& s, Style style);

// The number of UTF-8 code points of `s` (bytes that do not continue one).
size_t CodePoints(const std::string& s);

}  // namespace matscan::cli
