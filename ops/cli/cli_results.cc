// matscan show / matscan export: an object's results as the job system
// stored them (storage/SCHEMA.md, object_results and regions), read from the
// coordinator's data directory with a read-only connection: they work while
// the coordinator runs (WAL: never blocking it) and while it is down.

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "ops/cli/cli.h"
#include "ops/cli/region_table.h"
#include "proto/message_io.h"
#include "storage/blob_store.h"
#include "storage/results.h"

namespace matscan::cli {
namespace {

namespace fs = std::filesystem;

const char kShowHelp[] =
    "usage: matscan show OBJECT --data DIR [--min-points N] [--json]\n\n"
    "An object's material map as the job system stored it: its state, one line per\n"
    "region (points, material, status, confidence, distance, fit time), the share of\n"
    "each material with a bar, the time of each stage and where its files are.\n"
    "OBJECT is an object id or name (the newest object of that name). Reads the\n"
    "coordinator's database directly (read-only; the coordinator may be running).\n\n"
    "  --data DIR   the coordinator's data directory (matscan-coordinator --data) (required)\n"
    "  --min-points N  list regions of at least N points; the rest are summed in one line [1]\n"
    "  --json       print it as JSON (every region)\n\n"
    "examples:\n"
    "  matscan show 12 --data /srv/matscan --min-points 100\n"
    "  matscan show shoe-0042 --data /srv/matscan --json\n\n"
    "exit status: 0 shown, 1 no such object or database, 2 bad usage\n";

const char kExportHelp[] =
    "usage: matscan export OBJECT --data DIR (--out DIR | --ply F | --pictures DIR | --json F)...\n\n"
    "Writes an object's stored results as files: --out DIR the files `matscan analyze`\n"
    "writes (dataset.pb, material_map.pb, materials.ply, view_K.png), so `matscan\n"
    "evaluate` and any PLY viewer read them; --ply the coloured cloud alone (x y z nx\n"
    "ny nz red green blue region material); --pictures the per-view pictures; --json\n"
    "the regions and shares. OBJECT is an id or a name (the newest of that name).\n\n"
    "  --data DIR   the coordinator's data directory (required)\n\n"
    "examples:\n"
    "  matscan export 12 --data /srv/matscan --out shoe-0042\n"
    "  matscan export shoe-0042 --data /srv/matscan --ply shoe.ply --pictures shoe-pictures\n\n"
    "exit status: 0 written, 1 no such object, no results yet, or unwritable output, 2 bad usage\n";

struct Loaded {
  storage::StoredObject object;
  std::vector<storage::RegionRow> regions;
  std::vector<storage::ResultsReader::StageTiming> timings;
};

Loaded Load(const std::string& data, const std::string& key) {
  try {
    storage::ResultsReader reader(data + "/matscan.db");
    std::optional<storage::StoredObject> object = reader.FindObject(key);
    if (!object) throw Failure(data + "/matscan.db: no object '" + key + "'");
    Loaded l{*object, reader.Regions(object->id), reader.StageTimings(object->id)};
    return l;
  } catch (const storage::StorageError& e) {
    throw Failure(e.what());
  }
}

std::string Json(const std::string& data, const Loaded& l) {
  const storage::StoredObject& o = l.object;
  std::string s = "{\"id\": " + std::to_string(o.id) + ", \"object\": " + JsonString(o.name) +
                  ", \"batch\": " + JsonString(o.batch) + ", \"state\": " + JsonString(o.state) +
                  ", \"training_scan\": " + JsonString(o.train_material) + ", \"points\": " +
                  std::to_string(o.points) + ", \"method\": " + JsonString(o.method) +
                  ", \"segments_before_hac\": " + std::to_string(o.segments_before_hac) +
                  ", \"segments_after_hac\": " + std::to_string(o.segments_after_hac) +
                  ",\n \"regions\": " + RegionsJson(l.regions) + ",\n \"shares\": " + SharesJson(l.regions) +
                  ",\n \"stages\": [";
  char buf[160];
  for (size_t i = 0; i < l.timings.size(); ++i) {
    std::snprintf(buf, sizeof buf, "%s{\"kind\": %s, \"tasks\": %d, \"task_seconds\": %.3f, \"wall_seconds\": %.3f}",
                  i ? ", " : "", JsonString(l.timings[i].kind).c_str(), l.timings[i].tasks, l.timings[i].task_seconds,
                  l.timings[i].wall_seconds);
    s += buf;
  }
  s += "],\n \"files\": {";
  if (o.has_result) {
    s += "\"map\": " + JsonString(storage::BlobStore::PathIn(data, o.map_sha256)) +
         ", \"ply\": " + JsonString(storage::BlobStore::PathIn(data, o.ply_sha256)) +
         ", \"dataset\": " + JsonString(storage::BlobStore::PathIn(data, o.dataset_sha256)) + ", \"pictures\": [";
    for (size_t v = 0; v < o.pictures.size(); ++v) {
      s += (v ? ", " : "") + JsonString(storage::BlobStore::PathIn(data, o.pictures[v]));
    }
    s += "]";
  }
  return s + "}}\n";
}

void CopyBlob(const std::string& data, const std::string& sha, const std::string& to) {
  std::error_code ec;
  fs::copy_file(storage::BlobStore::PathIn(data, sha), to, fs::copy_options::overwrite_existing, ec);
  if (ec) throw Failure(to + ": cannot write (" + ec.message() + ")");
}

void MakeDirs(const std::string& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw Failure(dir + ": cannot create (" + ec.message() + ")");
}

}  // namespace

int RunShow(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kShowHelp)) return 0;
  Args args(argv);
  const std::string data = args.Require("--data");
  const bool json = args.Flag("--json");
  const long long min_points = args.Int("--min-points", 1);
  const std::vector<std::string> keys = args.Positionals();
  args.Finish();
  if (keys.size() != 1) throw UsageError("give one OBJECT (an id or a name)");
  if (min_points < 1) throw UsageError("--min-points must be >= 1");
  const Loaded l = Load(data, keys[0]);
  const storage::StoredObject& o = l.object;
  if (json) {
    std::fputs(Json(data, l).c_str(), stdout);
    return 0;
  }
  std::printf("object %lld %s (batch %s): %s%s\n", static_cast<long long>(o.id), o.name.c_str(), o.batch.c_str(),
              o.state.c_str(), o.train_material.empty() ? "" : (", a training scan of " + o.train_material).c_str());
  if (o.has_result) {
    std::printf("%lld points, %d regions (%s: %d segments, %d after HAC)\n\n", static_cast<long long>(o.points),
                o.regions, o.method.c_str(), o.segments_before_hac, o.segments_after_hac);
    std::vector<storage::RegionRow> listed;
    int64_t hidden = 0, hidden_points = 0;
    for (const storage::RegionRow& r : l.regions) {
      if (r.points >= min_points) {
        listed.push_back(r);
      } else {
        ++hidden;
        hidden_points += r.points;
      }
    }
    PrintRegionTable(listed);
    if (hidden > 0) {
      std::printf("%6s %8lld  (%lld more regions of fewer than %lld points)\n", "", static_cast<long long>(hidden_points),
                  static_cast<long long>(hidden), min_points);
    }
    std::printf("\n");
    PrintMaterialShares(o.name, l.regions);
  } else if (o.train_material.empty()) {
    std::printf("no material map yet\n");
  }
  if (!l.timings.empty()) {
    std::printf("\nstages:");
    for (const auto& t : l.timings) {
      std::printf(" %s %d x %.2f s (wall %.2f s);", t.kind.c_str(), t.tasks, t.tasks ? t.task_seconds / t.tasks : 0.0,
                  t.wall_seconds);
    }
    std::printf("\n");
  }
  if (o.has_result) {
    std::printf("files: map %s\n       ply %s\n       pictures %zu in %s/blobs (matscan export %lld --data %s --out DIR)\n",
                storage::BlobStore::PathIn(data, o.map_sha256).c_str(),
                storage::BlobStore::PathIn(data, o.ply_sha256).c_str(), o.pictures.size(), data.c_str(),
                static_cast<long long>(o.id), data.c_str());
  }
  return 0;
}

int RunExport(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kExportHelp)) return 0;
  Args args(argv);
  const std::string data = args.Require("--data");
  const std::optional<std::string> out = args.Value("--out");
  const std::optional<std::string> ply = args.Value("--ply");
  const std::optional<std::string> pictures = args.Value("--pictures");
  const std::optional<std::string> json = args.Value("--json");
  const std::vector<std::string> keys = args.Positionals();
  args.Finish();
  if (keys.size() != 1) throw UsageError("give one OBJECT (an id or a name)");
  if (!out && !ply && !pictures && !json) throw UsageError("give --out, --ply, --pictures or --json");
  const Loaded l = Load(data, keys[0]);
  const storage::StoredObject& o = l.object;
  if (!o.has_result) {
    throw Failure("object " + std::to_string(o.id) + " (" + o.name + ") has no material map (state " + o.state +
                  (o.train_material.empty() ? "" : ", a training scan") + ")");
  }
  if (out) {
    MakeDirs(*out);
    CopyBlob(data, o.dataset_sha256, *out + "/dataset.pb");
    CopyBlob(data, o.map_sha256, *out + "/material_map.pb");
    CopyBlob(data, o.ply_sha256, *out + "/materials.ply");
    for (size_t v = 0; v < o.pictures.size(); ++v) {
      CopyBlob(data, o.pictures[v], *out + "/view_" + std::to_string(v) + ".png");
    }
  }
  if (ply) CopyBlob(data, o.ply_sha256, *ply);
  if (pictures) {
    MakeDirs(*pictures);
    for (size_t v = 0; v < o.pictures.size(); ++v) {
      CopyBlob(data, o.pictures[v], *pictures + "/view_" + std::to_string(v) + ".png");
    }
  }
  if (json) {
    std::ofstream f(*json, std::ios::binary | std::ios::trunc);
    f << Json(data, l);
    if (!f.flush()) throw Failure(*json + ": cannot write");
  }
  std::printf("object %lld (%s): wrote%s%s%s%s\n", static_cast<long long>(o.id), o.name.c_str(),
              out ? (" " + *out + "/").c_str() : "", ply ? (" " + *ply).c_str() : "",
              pictures ? (" " + *pictures + "/").c_str() : "", json ? (" " + *json).c_str() : "");
  return 0;
}

}  // namespace matscan::cli
