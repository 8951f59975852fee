// The CLI's one table printer: aligned text, JSON, CSV, colour.

#include "ops/cli/table.h"

#include <fcntl.h>
#include <gtest/gtest.h>
#include <stdlib.h>
#include <unistd.h>

#include <cstdio>
#include <stdexcept>
#include <string>
#include <vector>

namespace matscan::cli {
namespace {

Table Workers() {
  Table t({{"worker"}, {"slots"}, {"state"}});
  t.AddRow({Cell::Text("w1"), Cell::Number(int64_t{2}), Cell::Text("CONNECTED", Style::kGreen)});
  t.AddRow({Cell::Text("worker-10"), Cell::Number(int64_t{16}), Cell::Text("GONE", Style::kDim)});
  return t;
}

std::vector<std::string> SplitLines(const std::string& s) {
  std::vector<std::string> out;
  size_t start = 0;
  for (size_t nl; (nl = s.find('\n', start)) != std::string::npos; start = nl + 1) {
    out.push_back(s.substr(start, nl - start));
  }
  EXPECT_EQ(start, s.size()) << "the text does not end with a newline";
  return out;
}

std::string StripEscapes(const std::string& s) {
  std::string out;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '\x1b') {
      i = s.find('m', i);
      continue;
    }
    out += s[i];
  }
  return out;
}

TEST(Table, TextAlignsTextLeftAndNumbersRight) {
  EXPECT_EQ(Workers().Text(),
            "worker     slots  state\n"
            "w1             2  CONNECTED\n"
            "worker-10     16  GONE\n");
}

TEST(Table, ExplicitAlignmentAndNullsInNumericColumns) {
  Table t({{"name", Align::kRight}, {"n"}, {"code", Align::kLeft}});
  t.AddRow({Cell::Text("a"), Cell::Null(), Cell::Number(int64_t{7})});
  t.AddRow({Cell::Text("bbb"), Cell::Number(int64_t{100}), Cell::Number(int64_t{12345})});
  // n stays right-aligned (its only non-null cell is a number); the null is empty.
  EXPECT_EQ(t.Text(),
            "name    n  code\n"
            "   a       7\n"
            " bbb  100  12345\n");
}

TEST(Table, NonAsciiCountsCodePoints) {
  EXPECT_EQ(CodePoints("ünïcødé"), 7u);
  EXPECT_EQ(CodePoints("日本"), 2u);
  Table t({{"material"}, {"n"}});
  t.AddRow({Cell::Text("velours côtelé"), Cell::Number(int64_t{1})});
  t.AddRow({Cell::Text("wool"), Cell::Number(int64_t{22})});
  const std::vector<std::string> lines = SplitLines(t.Text());
  ASSERT_EQ(lines.size(), 3u);
  // Every line is as long in code points: the number column lines up.
  EXPECT_EQ(CodePoints(lines[1]), CodePoints(lines[2]));
  EXPECT_EQ(lines[1], "velours côtelé   1");
  EXPECT_EQ(lines[2], "wool            22");
}

TEST(Table, ControlCharactersStayOnOneLine) {
  Table t({{"error"}});
  t.AddRow({Cell::Text("line one\nline\ttwo\x01")});
  EXPECT_EQ(t.Text(), "error\nline one\\nline\\ttwo\\x01\n");
}

TEST(Table, EmptyTableIsItsHeader) {
  Table t({{"a"}, {"bb"}});
  EXPECT_EQ(t.Text(), "a  bb\n");
  EXPECT_EQ(t.Json(), "[]\n");
  EXPECT_EQ(t.Csv(), "a,bb\r\n");
}

TEST(Table, NoColumnsPrintNothingAsText) {
  Table t({});
  t.AddRow({});
  EXPECT_EQ(t.Text(), "");
  EXPECT_EQ(t.Json(), "[\n  {}\n]\n");
}

TEST(Table, RowsMustMatchTheColumns) {
  Table t({{"a"}, {"b"}});
  EXPECT_THROW(t.AddRow({Cell::Text("x")}), std::invalid_argument);
}

TEST(Table, JsonKeepsNumbersNullsAndEscapesText) {
  Table t({{"name"}, {"n"}, {"r"}, {"missing"}});
  t.AddRow(
      {Cell::Text("say \"hi\"\\\n"), Cell::Number(int64_t{-3}), Cell::Number(0.1), Cell::Null()});
  t.AddRow({Cell::Text("ünï"), Cell::Number(int64_t{9007199254740993}), Cell::Number(3.0),
            Cell::Text("")});
  EXPECT_EQ(
      t.Json(),
      "[\n"
      "  {\"name\": \"say \\\"hi\\\"\\\\\\u000a\", \"n\": -3, \"r\": 0.1, \"missing\": null},\n"
      "  {\"name\": \"ünï\", \"n\": 9007199254740993, \"r\": 3.0, \"missing\": \"\"}\n"
      "]\n");
}

TEST(Table, NumbersReadBackAndNonFiniteAreText) {
  EXPECT_EQ(Cell::Number(0.1).text, "0.1");
  EXPECT_EQ(Cell::Number(1e300).text, "1e+300");
  EXPECT_EQ(Cell::Number(-2.0).text, "-2.0");
  EXPECT_EQ(Cell::Number(1.0 / 3).text, "0.3333333333333333");
  EXPECT_EQ(Cell::Number(1e308 * 10).type, Cell::Type::kText);
  EXPECT_EQ(Cell::Number(1e308 * 10).text, "inf");
  Table t({{"x"}});
  t.AddRow({Cell::Number(-1e308 * 10)});
  EXPECT_EQ(t.Json(), "[\n  {\"x\": \"-inf\"}\n]\n");
}

TEST(Table, CsvQuotesPerRfc4180) {
  Table t({{"plain"}, {"needs, quote"}, {"n"}});
  t.AddRow({Cell::Text("abc"), Cell::Text("say \"hi\""), Cell::Number(int64_t{1})});
  t.AddRow({Cell::Text("two\nlines"), Cell::Text(" padded "), Cell::Null()});
  t.AddRow({Cell::Text("cr\r"), Cell::Text("ünï"), Cell::Number(0.5)});
  EXPECT_EQ(t.Csv(),
            "plain,\"needs, quote\",n\r\n"
            "abc,\"say \"\"hi\"\"\",1\r\n"
            "\"two\nlines\",\" padded \",\r\n"
            "\"cr\r\",ünï,0.5\r\n");
}

TEST(Table, ColourWrapsCellsWithoutChangingWidths) {
  const Table t = Workers();
  const std::string coloured = t.Text(true);
  EXPECT_NE(coloured, t.Text(false));
  EXPECT_NE(coloured.find("\x1b[32mCONNECTED\x1b[0m"), std::string::npos) << coloured;
  EXPECT_NE(coloured.find("\x1b[1mworker\x1b[0m"), std::string::npos) << coloured;
  EXPECT_EQ(StripEscapes(coloured), t.Text(false));
  EXPECT_EQ(Styled("x", Style::kPlain), "x");
}

TEST(Table, ColourOnlyOnATerminalWithoutNoColor) {
  ::unsetenv("NO_COLOR");
  FILE* file = std::tmpfile();
  ASSERT_NE(file, nullptr);
  EXPECT_FALSE(ColourEnabled(file));  // not a terminal
  std::fclose(file);

  const int master = ::posix_openpt(O_RDWR | O_NOCTTY);
  if (master < 0) GTEST_SKIP() << "no pseudo-terminal here";
  ASSERT_EQ(::grantpt(master), 0);
  ASSERT_EQ(::unlockpt(master), 0);
  FILE* tty = std::fopen(::ptsname(master), "w");
  ASSERT_NE(tty, nullptr);
  EXPECT_TRUE(ColourEnabled(tty));
  ::setenv("NO_COLOR", "", 1);  // empty: as if unset (no-color.org)
  EXPECT_TRUE(ColourEnabled(tty));
  ::setenv("NO_COLOR", "1", 1);
  EXPECT_FALSE(ColourEnabled(tty));
  ::unsetenv("NO_COLOR");
  std::fclose(tty);
  ::close(master);
}

TEST(Table, FormatFlags) {
  Args json({"--json"});
  EXPECT_EQ(OutputFormatFlags(json), Format::kJson);
  Args csv({"--csv"});
  EXPECT_EQ(OutputFormatFlags(csv), Format::kCsv);
  Args none({});
  EXPECT_EQ(OutputFormatFlags(none), Format::kText);
  Args both({"--json", "--csv"});
  EXPECT_THROW(OutputFormatFlags(both), UsageError);
}

}  // namespace
}  // namespace matscan::cli
