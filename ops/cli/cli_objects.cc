// matscan objects | batch list: the catalogue of scanned objects and batches,
// read from the coordinator's database with a read-only connection
// (storage/results.h): they work while the coordinator runs (WAL: never
// blocking it) and while it is down. `batch submit` is matscan submit's code.

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>

#include "ops/cli/cli.h"
#include "ops/cli/storage_call.h"
#include "ops/cli/table.h"
#include "storage/results.h"

namespace matscan::cli {

namespace {

const char kObjectsHelp[] =
    "usage: matscan objects [--data DIR | --db FILE] [--batch B] [--status S]\n"
    "                       [--material M [--min-share X]] [--limit N] [--json | --csv | --names]\n\n"
    "Lists the scanned objects, by id: id, name, batch, state, and once its material\n"
    "map is stored, its points, regions, the material of most of its points with\n"
    "that share, and when it was done. Filters narrow the list, each one read from\n"
    "an index (storage/SCHEMA.md): the batch B, the state S (ACTIVE, DONE, FAILED,\n"
    "CANCELLED), objects with a region answered material M (`unknown` too), and with\n"
    "--min-share only those where M holds at least the share X (0..1) of the\n"
    "object's points; with --material the table has M's share too. Reads the\n"
    "coordinator's database directly (read-only; the coordinator may be running).\n\n"
    "  --data DIR      the coordinator's data directory: DIR/matscan.db\n"
    "  --db FILE       the database [$MATSCAN_DB or ./matscan.db]\n"
    "  --batch B       objects of batch B\n"
    "  --status S      objects in state S (ACTIVE, DONE, FAILED, CANCELLED; any case)\n"
    "  --material M    objects with a region of material M\n"
    "  --min-share X   with --material: M's share of the object's points >= X (0..1)\n"
    "  --limit N       the first N objects by id; 0 = all [100 for the table, all for\n"
    "                  --json and --csv]; the table says when more match\n"
    "  --json          JSON (an array of objects)\n"
    "  --csv           CSV\n"
    "  --names         every object's id and name, one a line (shell completion);\n"
    "                  --prefix P: only those that begin with P; --limit N: N of each\n\n"
    "examples:\n"
    "  matscan objects --data /srv/matscan --batch evening --status FAILED\n"
    "  matscan objects --data /srv/matscan --material leather --min-share 0.2 --json\n"
    "  matscan objects --data /srv/matscan --status done --csv > done.csv\n\n"
    "exit status: 0 listed, 1 no such database or batch, 2 bad usage (a bad --status,\n"
    "--min-share outside 0..1 or without --material)\n";

const char kBatchHelp[] =
    "usage: matscan batch <submit|list> [flags]\n\n"
    "An evening's batches:\n\n"
    "  matscan batch submit --coordinator EP --batch NAME [submit flags] DIR...\n"
    "      uploads capture directories as the batch NAME (matscan batch submit --help)\n"
    "  matscan batch list [--data DIR | --db FILE] [--json | --csv]\n"
    "      every batch: its objects, how many are ACTIVE, DONE, FAILED, CANCELLED,\n"
    "      when it was created and when its last object ended (empty while one is\n"
    "      ACTIVE); read-only, the coordinator may be running or down\n\n"
    "examples:\n"
    "  matscan batch submit --coordinator tcp://127.0.0.1:5600 --batch evening scans/*\n"
    "  matscan batch list --data /srv/matscan\n\n"
    "exit status: 0 done, 1 a failed upload or no such database, 2 bad usage\n";

const char kBatchListHelp[] =
    "usage: matscan batch list [--data DIR | --db FILE] [--json | --csv]\n\n"
    "Every batch, by id: its objects, how many are ACTIVE, DONE, FAILED and\n"
    "CANCELLED, when it was created and when its last object ended (empty while\n"
    "one is ACTIVE). Reads the database directly (read-only).\n\n"
    "  --data DIR  the coordinator's data directory: DIR/matscan.db\n"
    "  --db FILE   the database [$MATSCAN_DB or ./matscan.db]\n"
    "  --json      JSON (an array of objects)\n"
    "  --csv       CSV\n\n"
    "examples:\n"
    "  matscan batch list --data /srv/matscan\n"
    "  matscan batch list --data /srv/matscan --json\n\n"
    "exit status: 0 listed, 1 no such database, 2 bad usage\n";

// A share as the table shows it: 4 decimals, as the material_shares view.
Cell Share(double share) { return Cell::Number(std::round(share * 1e4) / 1e4); }

Cell TextOrNull(const std::string& s) { return s.empty() ? Cell::Null() : Cell::Text(s); }

Style StateStyle(const std::string& state) {
  if (state == "DONE") return Style::kGreen;
  if (state == "FAILED") return Style::kRed;
  if (state == "ACTIVE") return Style::kYellow;
  return Style::kDim;
}

int BatchList(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kBatchListHelp)) return 0;
  Args args(argv);
  const std::string path = ReadDatabasePath(args);
  const Format format = OutputFormatFlags(args);
  args.Finish();
  const std::vector<storage::BatchSummary> batches =
      StorageCall([&] { return storage::ResultsReader(path).Batches(); });
  if (batches.empty() && format == Format::kText) {
    std::printf("no batches in %s\n", path.c_str());
    return 0;
  }
  Table table({{"id"}, {"batch"}, {"objects"}, {"active"}, {"done"}, {"failed"}, {"cancelled"}, {"created_at"},
               {"done_at"}});
  for (const storage::BatchSummary& b : batches) {
    table.AddRow({Cell::Number(b.id), Cell::Text(b.name), Cell::Number(b.objects),
                  Cell::Number(b.active, b.active ? Style::kYellow : Style::kPlain),
                  Cell::Number(b.done, b.done ? Style::kGreen : Style::kPlain),
                  Cell::Number(b.failed, b.failed ? Style::kRed : Style::kPlain), Cell::Number(b.cancelled),
                  Cell::Text(b.created_at), TextOrNull(b.done_at)});
  }
  PrintTable(table, format);
  return 0;
}

}  // namespace

int RunObjects(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kObjectsHelp)) return 0;
  Args args(argv);
  const std::string path = ReadDatabasePath(args);
  storage::ObjectFilter filter;
  filter.batch = args.Optional("--batch");
  filter.state = args.Optional("--status");
  filter.material = args.Optional("--material");
  const bool has_min_share = args.Has("--min-share");
  filter.min_share = args.Double("--min-share", 0);
  const bool names = args.Flag("--names");
  const std::string prefix = args.Value("--prefix", "");
  const bool limit_given = args.Has("--limit");
  const Format format = OutputFormatFlags(args);
  const long long limit = args.Int("--limit", format == Format::kText ? 100 : 0);
  args.Finish();
  if (limit < 0 || limit > 1000000000) throw UsageError("--limit must be in 0..1000000000 (0 = all)");
  // One more than shown: whether more match, without counting them all.
  filter.limit = limit > 0 ? limit + 1 : 0;
  std::transform(filter.state.begin(), filter.state.end(), filter.state.begin(),
                 [](unsigned char c) { return static_cast<char>(std::toupper(c)); });
  if (has_min_share && filter.material.empty()) throw UsageError("--min-share needs --material");
  try {
    filter.Check();
  } catch (const storage::StorageError& e) {
    const std::string what = e.what();
    if (what.rfind("state", 0) == 0) throw UsageError("--status: " + what);
    throw UsageError("--min-share must be a share in 0..1");
  }
  if (!names && !prefix.empty()) throw UsageError("--prefix goes with --names");
  if (names) {
    if (format != Format::kText) throw UsageError("--names and --json/--csv are exclusive");
    for (const std::string& key :
         StorageCall([&] { return storage::ResultsReader(path).ObjectKeys(prefix, limit_given ? limit : 0); })) {
      std::printf("%s\n", key.c_str());
    }
    return 0;
  }
  std::vector<storage::ObjectSummary> objects =
      StorageCall([&] { return storage::ResultsReader(path).Objects(filter); });
  const bool more = limit > 0 && objects.size() > static_cast<size_t>(limit);
  if (more) objects.pop_back();
  if (objects.empty() && format == Format::kText) {
    std::printf("no objects in %s match\n", path.c_str());
    return 0;
  }
  std::vector<Column> columns = {{"id"}, {"object"}, {"batch"}, {"state"}, {"points"}, {"regions"},
                                 {"main_material"}, {"main_share"}};
  if (!filter.material.empty()) columns.push_back({"material_share"});
  columns.push_back({"done_at"});
  Table table(std::move(columns));
  for (const storage::ObjectSummary& o : objects) {
    std::vector<Cell> row = {Cell::Number(o.id), Cell::Text(o.name), Cell::Text(o.batch),
                             Cell::Text(o.state, StateStyle(o.state))};
    if (o.has_result) {
      row.insert(row.end(), {Cell::Number(o.points), Cell::Number(static_cast<int64_t>(o.regions)),
                             TextOrNull(o.main_material), o.main_material.empty() ? Cell::Null() : Share(o.main_share)});
    } else {
      row.insert(row.end(), {Cell::Null(), Cell::Null(), Cell::Null(), Cell::Null()});
    }
    if (!filter.material.empty()) row.push_back(Share(o.material_share));
    row.push_back(TextOrNull(o.done_at));
    table.AddRow(std::move(row));
  }
  PrintTable(table, format);
  if (more && format == Format::kText) {
    std::printf("(more objects match: the first %lld are shown; --limit 0 lists them all)\n", limit);
  }
  return 0;
}

int RunBatch(const std::vector<std::string>& argv) {
  if (argv.empty()) throw UsageError("give a subcommand: submit or list");
  if (argv[0] == "--help" || argv[0] == "-h") {
    std::fputs(kBatchHelp, stdout);
    return 0;
  }
  const std::vector<std::string> rest(argv.begin() + 1, argv.end());
  if (argv[0] == "submit") return RunBatchSubmit(rest);
  if (argv[0] == "list") return BatchList(rest);
  throw UsageError("unknown subcommand '" + argv[0] + "' (submit or list)");
}

}  // namespace matscan::cli
