// matscan query | workers: read the database directly, read-only
// (storage/query.h), whether or not the coordinator is running.

#include <cstdio>
#include <iostream>
#include <iterator>

#include "ops/cli/cli.h"
#include "ops/cli/storage_call.h"
#include "ops/cli/table.h"
#include "storage/query.h"

namespace matscan::cli {
namespace {

const char kQueryHelp[] =
    "usage: matscan query \"SQL\" [--db FILE | --data DIR] [--json | --csv]\n\n"
    "Runs one SQL statement against the database, read-only by construction: the\n"
    "file is opened read-only (never created), and anything but a read is refused\n"
    "before it runs — INSERT, UPDATE, DELETE, CREATE, DROP, ATTACH, VACUUM,\n"
    "`PRAGMA x = y`, a second statement after a ';' (storage/SCHEMA.md, \"Querying\").\n"
    "A reader never blocks the coordinator. The answer is an aligned table (NULL\n"
    "empty, BLOBs as <blob N bytes>), or JSON (an array of objects; numbers stay\n"
    "numbers, NULL is null) or CSV (RFC 4180). \"-\" reads the SQL from stdin.\n\n"
    "  --db FILE   the database [$MATSCAN_DB or ./matscan.db]\n"
    "  --data DIR  a coordinator's data directory: DIR/matscan.db\n"
    "  --json      JSON\n"
    "  --csv       CSV\n\n"
    "examples:\n"
    "  matscan query \"SELECT state, count(*) AS tasks FROM tasks GROUP BY state\" --data "
    "/var/lib/matscan\n"
    "  matscan query \"SELECT id, kind, attempt, last_error FROM tasks WHERE state = 'DEAD'\" "
    "--json\n"
    "  matscan query \"SELECT * FROM training_set ORDER BY name\" --db scans.db --csv\n"
    "  matscan query \"PRAGMA table_info(tasks)\"\n\n"
    "exit status: 0 answered, 1 refused, SQL error or no such database, 2 bad usage\n";

const char kWorkersHelp[] =
    "usage: matscan workers [--data DIR | --db FILE] [--json | --csv]\n\n"
    "Lists the workers the coordinator has seen, from its database (read-only, so it\n"
    "works while the coordinator is down): id, host, slots, state and when it was\n"
    "last seen (its READY, or when it went), CONNECTED first, then the most recently\n"
    "seen. The state is what the coordinator last recorded: after a coordinator\n"
    "crash its workers still read CONNECTED until it runs again.\n\n"
    "  --data DIR  a coordinator's data directory: DIR/matscan.db\n"
    "  --db FILE   the database [$MATSCAN_DB or ./matscan.db]\n"
    "  --json      JSON (an array of objects)\n"
    "  --csv       CSV\n\n"
    "examples:\n"
    "  matscan workers --data /var/lib/matscan\n"
    "  matscan workers --db /var/lib/matscan/matscan.db --json\n\n"
    "exit status: 0 listed, 1 no such database or no workers table, 2 bad usage\n";

Cell ValueCell(const storage::QueryValue& v) {
  if (const auto* i = std::get_if<int64_t>(&v)) return Cell::Number(*i);
  if (const auto* d = std::get_if<double>(&v)) return Cell::Number(*d);
  if (const auto* s = std::get_if<std::string>(&v)) return Cell::Text(*s);
  if (const auto* b = std::get_if<storage::BlobValue>(&v)) {
    return Cell::Text("<blob " + std::to_string(b->bytes) + " bytes>", Style::kDim);
  }
  return Cell::Null();
}

}  // namespace

int RunQuery(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kQueryHelp)) return 0;
  Args args(argv);
  const std::string path = ReadDatabasePath(args);
  const Format format = OutputFormatFlags(args);
  const std::vector<std::string> words = args.Positionals();
  args.Finish();
  if (words.empty()) throw UsageError("the SQL statement is required");
  if (words.size() > 1) {
    throw UsageError("one SQL statement, quoted as one argument (got " +
                     std::to_string(words.size()) + " words)");
  }
  std::string sql = words[0];
  if (sql == "-") sql.assign(std::istreambuf_iterator<char>(std::cin), {});
  if (sql.find_first_not_of(" \t\r\n") == std::string::npos) throw UsageError("the SQL is empty");

  const storage::QueryResult result = StorageCall([&] { return storage::RunReadOnlyQuery(path, sql); });
  std::vector<Column> columns;
  for (const storage::QueryColumn& c : result.columns) columns.push_back({c.name});
  Table table(std::move(columns));
  for (const std::vector<storage::QueryValue>& row : result.rows) {
    std::vector<Cell> cells;
    for (const storage::QueryValue& v : row) cells.push_back(ValueCell(v));
    table.AddRow(std::move(cells));
  }
  PrintTable(table, format);
  return 0;
}

int RunWorkers(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kWorkersHelp)) return 0;
  Args args(argv);
  const std::string path = ReadDatabasePath(args);
  const Format format = OutputFormatFlags(args);
  args.Finish();
  const std::vector<storage::WorkerRecord> workers =
      StorageCall([&] { return storage::ReadWorkers(path); });
  if (workers.empty() && format == Format::kText) {
    std::printf("no workers recorded in %s\n", path.c_str());
    return 0;
  }
  Table table({{"worker_id"}, {"host"}, {"slots"}, {"state"}, {"last_seen"}});
  for (const storage::WorkerRecord& w : workers) {
    const Style state = w.state == "CONNECTED" ? Style::kGreen : Style::kDim;
    table.AddRow({Cell::Text(w.worker_id), Cell::Text(w.host), Cell::Number(w.slots),
                  Cell::Text(w.state, state), Cell::Text(w.last_seen)});
  }
  PrintTable(table, format);
  return 0;
}

}  // namespace matscan::cli
