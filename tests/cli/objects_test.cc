// matscan objects, batch list, show and export --json as an operator runs
// them: the real binary against a coordinator's database of known content
// (built with storage::JobStore as the coordinator would store it, times
// then fixed so the output can be compared exactly), and the query plans of
// the objects filters.

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <stdlib.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "storage/job_store.h"
#include "storage/results.h"
#include "tests/cli/run.h"

namespace matscan {
namespace {

using Output = testing::Run;
using testing::Lines;
using testing::Slurp;

std::string Sha(char c) { return std::string(64, c); }

storage::RegionRow Region(int id, int64_t points, const std::string& material, const std::string& status,
                          double confidence, double distance, const std::string& nearest, double fit_ms) {
  storage::RegionRow r;
  r.region = id;
  r.points = points;
  r.observations = status == "unknown" && nearest.empty() ? 0 : points * 15;
  r.fitted = r.observations > 0;
  r.material = material;
  r.status = status;
  r.confidence = confidence;
  r.distance = distance;
  r.nearest = nearest;
  r.fit_ms = fit_ms;
  return r;
}

class Objects : public ::testing::Test {
 public:
  Output Matscan(std::vector<std::string> args) { return testing::MatscanArgv(args, dir_); }
  Output List(std::vector<std::string> flags) {
    flags.insert(flags.begin(), {"objects", "--data", data_});
    return Matscan(flags);
  }

 protected:
  void SetUp() override {
    char name[] = "/tmp/matscan_objects_test_XXXXXX";
    ASSERT_NE(::mkdtemp(name), nullptr);
    dir_ = name;
    data_ = dir_ + "/data";
    std::filesystem::create_directories(data_);
    db_ = data_ + "/matscan.db";
    {
      auto store = storage::OpenJobStore(db_);
      for (char c : std::string("abcde12345")) store->RecordBlob(Sha(c), 10);
      const auto add = [&](const std::string& batch, const std::string& object, char manifest) {
        storage::NewCapture capture;
        capture.batch = batch;
        capture.object = object;
        capture.manifest_sha256 = Sha(manifest);
        return store->AddCapture(capture).object_id;
      };
      // Runs each kind's tasks to DONE (the object is DONE after the last).
      const auto run = [&](int64_t object, const std::vector<std::string>& kinds) {
        for (const std::string& kind : kinds) store->AddTask(object, kind, "in", 0);
        for (size_t i = 0; i < kinds.size(); ++i) {
          auto t = store->ClaimTask("w1/1", 1000, 60000, {kinds[i]});
          ASSERT_TRUE(t);
          ASSERT_TRUE(store->CompleteTask(t->id, t->attempt, "out", 2000));
        }
      };
      const auto store_map = [&](int64_t object, int64_t points, std::vector<storage::RegionRow> regions) {
        storage::ObjectResult r;
        r.points = points;
        r.segments_before_hac = 120;
        r.segments_after_hac = static_cast<int>(regions.size());
        r.method = "image-segments";
        r.dataset_sha256 = Sha('1');
        r.map_sha256 = Sha('2');
        r.ply_sha256 = Sha('3');
        r.point_regions.assign(4 * points, '\1');
        r.pictures = {Sha('4'), Sha('5')};
        r.regions = std::move(regions);
        store->StoreObjectResult(object, r);
      };
      shoe_ = add("evening", "shoe", 'a');
      run(shoe_, {"geometry", "segment-view", "segment-view", "material-map"});
      store_map(shoe_, 1000,
                {Region(1, 600, "leather", "known", 0.91, 0.052, "leather", 12.5),
                 Region(2, 300, "wool", "known", 0.64, 0.081, "wool", 8.25),
                 Region(3, 60, "unknown", "unknown", 0.2, 0.31, "cotton", 3.0),
                 Region(4, 40, "unknown", "unknown", 0, 0, "", 0)});
      const int64_t mug = add("evening", "mug", 'b');
      run(mug, {"material-map"});
      store_map(mug, 1000, {Region(1, 800, "ceramic", "known", 0.77, 0.052, "ceramic", 20),
                            Region(2, 200, "leather", "ambiguous", 0.4, 0.09, "leather", 4)});
      const int64_t bag = add("evening", "bag", 'c');
      store->AddTask(bag, "geometry", "in", 0);
      auto t = store->ClaimTask("w1/1", 1000, 60000, {});
      ASSERT_TRUE(t);
      ASSERT_EQ(store->FailTask(t->id, t->attempt, "not a capture", false, 1000, {}), storage::AfterFailure::kDead);
      const int64_t toy = add("morning", "toy", 'd');
      store->AddTask(toy, "geometry", "in", 0);
      const int64_t shoe2 = add("morning", "shoe", 'e');
      run(shoe2, {"material-map"});
      store_map(shoe2, 500, {Region(1, 500, "leather", "known", 0.88, 0.04, "leather", 9)});
    }
    // Times as the coordinator would have written them, fixed.
    Exec("UPDATE batches SET created_at = '2026-12-18T20:0' || id || ':00.000Z';"
         "UPDATE objects SET created_at = '2026-12-18T20:30:00.000Z', "
         "updated_at = '2026-12-18T21:0' || id || ':00.000Z';"
         "UPDATE tasks SET started_ms = 0, finished_ms = 3000 WHERE kind = 'geometry';"
         "UPDATE tasks SET started_ms = 3000, finished_ms = 3500 + 300 * (id % 2) WHERE kind = 'segment-view';"
         "UPDATE tasks SET started_ms = 4000, finished_ms = 4250 WHERE kind = 'material-map';");
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  void Exec(const std::string& sql) {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(db_.c_str(), &db), SQLITE_OK);
    char* error = nullptr;
    const int rc = sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &error);
    const std::string message = error ? error : "";
    sqlite3_free(error);
    sqlite3_close(db);
    ASSERT_EQ(rc, SQLITE_OK) << message;
  }

  std::string dir_, data_, db_;
  int64_t shoe_ = 0;
};

TEST_F(Objects, TableOfEveryObject) {
  const Output r = List({});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.err, "");
  EXPECT_EQ(r.out,
            "id  object  batch    state   points  regions  main_material  main_share  done_at\n"
            " 1  shoe    evening  DONE      1000        4  leather               0.6  2026-12-18T21:01:00.000Z\n"
            " 2  mug     evening  DONE      1000        2  ceramic               0.8  2026-12-18T21:02:00.000Z\n"
            " 3  bag     evening  FAILED\n"
            " 4  toy     morning  ACTIVE\n"
            " 5  shoe    morning  DONE       500        1  leather               1.0  2026-12-18T21:05:00.000Z\n");
}

// The table stops at --limit and says so; --limit 0 and --json list all.
TEST_F(Objects, LimitShowsTheFirstAndSaysMoreMatch) {
  Output r = List({"--limit", "2"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out,
            "id  object  batch    state  points  regions  main_material  main_share  done_at\n"
            " 1  shoe    evening  DONE     1000        4  leather               0.6  2026-12-18T21:01:00.000Z\n"
            " 2  mug     evening  DONE     1000        2  ceramic               0.8  2026-12-18T21:02:00.000Z\n"
            "(more objects match: the first 2 are shown; --limit 0 lists them all)\n");
  r = List({"--limit", "5"});
  EXPECT_EQ(r.out.find("more objects match"), std::string::npos) << "exactly 5 match: no more";
  EXPECT_EQ(Lines(r.out), 6);
  r = List({"--limit", "0"});
  EXPECT_EQ(Lines(r.out), 6);
  r = List({"--json", "--limit", "1"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("\"id\": 1"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("\"id\": 2"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("more objects"), std::string::npos) << "JSON stays JSON";
  r = List({"--limit", "-1"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--limit must be in 0..1000000000"), std::string::npos) << r.err;
}

TEST_F(Objects, EachFilterTableAndJson) {
  const auto ids = [](const Output& r) {
    std::string s;
    for (size_t at = r.out.find("{\"id\": "); at != std::string::npos; at = r.out.find("{\"id\": ", at + 1)) {
      s += r.out.substr(at + 7, r.out.find(',', at) - at - 7) + " ";
    }
    return s;
  };
  struct Case {
    std::vector<std::string> flags;
    std::string ids;
  };
  for (const Case& c : std::vector<Case>{
           {{"--batch", "evening"}, "1 2 3 "},
           {{"--batch", "morning"}, "4 5 "},
           {{"--status", "done"}, "1 2 5 "},
           {{"--status", "FAILED"}, "3 "},
           {{"--status", "Active"}, "4 "},
           {{"--status", "CANCELLED"}, ""},
           {{"--batch", "evening", "--status", "DONE"}, "1 2 "},
           {{"--material", "leather"}, "1 2 5 "},
           {{"--material", "leather", "--min-share", "0.5"}, "1 5 "},
           {{"--material", "leather", "--min-share", "0.2"}, "1 2 5 "},  // 200 of 1000 points: exactly 0.2
           {{"--material", "leather", "--min-share", "0.21"}, "1 5 "},
           {{"--material", "leather", "--min-share", "1"}, "5 "},
           {{"--material", "leather", "--batch", "morning"}, "5 "},
           {{"--material", "unknown"}, "1 "},
           {{"--material", "velvet"}, ""},
       }) {
    std::vector<std::string> flags = c.flags;
    flags.push_back("--json");
    SCOPED_TRACE(::testing::PrintToString(flags));
    const Output r = List(flags);
    EXPECT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(ids(r), c.ids) << r.out;
  }

  Output r = List({"--material", "leather", "--min-share", "0.5", "--json"});
  EXPECT_EQ(r.out,
            "[\n"
            "  {\"id\": 1, \"object\": \"shoe\", \"batch\": \"evening\", \"state\": \"DONE\", \"points\": 1000, "
            "\"regions\": 4, \"main_material\": \"leather\", \"main_share\": 0.6, \"material_share\": 0.6, "
            "\"done_at\": \"2026-12-18T21:01:00.000Z\"},\n"
            "  {\"id\": 5, \"object\": \"shoe\", \"batch\": \"morning\", \"state\": \"DONE\", \"points\": 500, "
            "\"regions\": 1, \"main_material\": \"leather\", \"main_share\": 1.0, \"material_share\": 1.0, "
            "\"done_at\": \"2026-12-18T21:05:00.000Z\"}\n"
            "]\n");
  r = List({"--material", "leather"});
  EXPECT_EQ(r.out,
            "id  object  batch    state  points  regions  main_material  main_share  material_share  done_at\n"
            " 1  shoe    evening  DONE     1000        4  leather               0.6             0.6  "
            "2026-12-18T21:01:00.000Z\n"
            " 2  mug     evening  DONE     1000        2  ceramic               0.8             0.2  "
            "2026-12-18T21:02:00.000Z\n"
            " 5  shoe    morning  DONE      500        1  leather               1.0             1.0  "
            "2026-12-18T21:05:00.000Z\n");
  r = List({"--batch", "evening", "--json"});
  EXPECT_EQ(r.out,
            "[\n"
            "  {\"id\": 1, \"object\": \"shoe\", \"batch\": \"evening\", \"state\": \"DONE\", \"points\": 1000, "
            "\"regions\": 4, \"main_material\": \"leather\", \"main_share\": 0.6, "
            "\"done_at\": \"2026-12-18T21:01:00.000Z\"},\n"
            "  {\"id\": 2, \"object\": \"mug\", \"batch\": \"evening\", \"state\": \"DONE\", \"points\": 1000, "
            "\"regions\": 2, \"main_material\": \"ceramic\", \"main_share\": 0.8, "
            "\"done_at\": \"2026-12-18T21:02:00.000Z\"},\n"
            "  {\"id\": 3, \"object\": \"bag\", \"batch\": \"evening\", \"state\": \"FAILED\", \"points\": null, "
            "\"regions\": null, \"main_material\": null, \"main_share\": null, \"done_at\": null}\n"
            "]\n");
  r = List({"--status", "failed", "--csv"});
  EXPECT_EQ(r.out,
            "id,object,batch,state,points,regions,main_material,main_share,done_at\r\n"
            "3,bag,evening,FAILED,,,,,\r\n");
  r = List({"--status", "cancelled"});
  EXPECT_EQ(r.out, "no objects in " + db_ + " match\n");
  r = List({"--names"});
  EXPECT_EQ(r.out, "1\n2\n3\n4\n5\nbag\nmug\nshoe\ntoy\n");
}

TEST_F(Objects, BadValuesAreOneLineAndExit2) {
  struct Case {
    std::vector<std::string> flags;
    int code;
    std::string error;
  };
  for (const Case& c : std::vector<Case>{
           {{"--status", "RUNNING"}, 2, "--status: state 'RUNNING' is not one of ACTIVE, DONE, FAILED, CANCELLED"},
           {{"--material", "leather", "--min-share", "1.5"}, 2, "--min-share must be a share in 0..1"},
           {{"--material", "leather", "--min-share", "-0.1"}, 2, "--min-share must be a share in 0..1"},
           {{"--material", "leather", "--min-share", "half"}, 2, "--min-share"},
           {{"--min-share", "0.3"}, 2, "--min-share needs --material"},
           {{"--min-share", "0"}, 2, "--min-share needs --material"},
           {{"--material", ""}, 2, "--material: the value is empty"},
           {{"--batch", ""}, 2, "--batch: the value is empty"},
           {{"--status", ""}, 2, "--status: the value is empty"},
           {{"--json", "--csv"}, 2, "--json"},
           {{"--names", "--json"}, 2, "--names and --json/--csv are exclusive"},
           {{"--colour"}, 2, "--colour"},
           {{"--batch", "nosuch"}, 1, db_ + ": no batch 'nosuch'"},
       }) {
    SCOPED_TRACE(::testing::PrintToString(c.flags));
    const Output r = List(c.flags);
    EXPECT_EQ(r.code, c.code) << r.out << r.err;
    EXPECT_EQ(r.out, "");
    EXPECT_EQ(r.err.rfind("matscan objects: ", 0), 0u) << r.err;
    EXPECT_NE(r.err.find(c.error), std::string::npos) << r.err;
    EXPECT_EQ(Lines(r.err), 1) << r.err;
  }
  const Output r = Matscan({"objects", "--data", dir_ + "/nowhere"});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find(dir_ + "/nowhere/matscan.db: no such database"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir_ + "/nowhere"));
}

// Each filter reads its index, never every object (the goal: 100 ms on
// 100,000 objects). A plan step "SCAN o" would read the whole table.
TEST_F(Objects, FiltersUseTheirIndex) {
  storage::ResultsReader reader(db_);
  struct Case {
    storage::ObjectFilter filter;
    std::vector<std::string> steps;  // each must be in the plan
  };
  const auto filter = [](std::string batch, std::string state, std::string material, double share) {
    storage::ObjectFilter f;
    f.batch = batch;
    f.state = state;
    f.material = material;
    f.min_share = share;
    return f;
  };
  const std::string by_material = "SEARCH regions USING COVERING INDEX regions_by_material (material=?)\n";
  const std::string by_batch = "SEARCH o USING INDEX objects_by_batch (batch_id=?)\n";
  const std::string object_by_id = "SEARCH o USING INTEGER PRIMARY KEY (rowid=?)\n";
  const std::string share_of_object = "SEARCH regions USING COVERING INDEX regions_by_material (material=? AND object_id=?)\n";
  for (const Case& c : std::vector<Case>{
           {filter("evening", "", "", 0), {by_batch}},
           {filter("", "DONE", "", 0), {"SEARCH o USING INDEX objects_by_state (state=?)\n"}},
           {filter("evening", "DONE", "", 0), {by_batch}},
           {filter("", "", "leather", 0), {by_material, object_by_id}},
           {filter("", "", "leather", 0.5), {by_material, object_by_id}},
           {filter("", "DONE", "leather", 0.5), {by_material, object_by_id}},
           {filter("evening", "", "leather", 0), {by_batch, share_of_object}},
           {filter("evening", "DONE", "leather", 0.5), {by_batch, share_of_object}},
       }) {
    std::string plan;
    for (const std::string& step : reader.ExplainObjects(c.filter)) plan += step + "\n";
    SCOPED_TRACE(plan);
    for (const std::string& step : c.steps) EXPECT_NE(plan.find(step), std::string::npos) << step;
    if (!c.filter.batch.empty() || !c.filter.material.empty()) {
      EXPECT_EQ(plan.find("objects_by_state"), std::string::npos) << "the more selective filter drives";
    }
    EXPECT_EQ(plan.find("USING PRIMARY KEY (object_id=?)"), std::string::npos) << "every region of an object";
    EXPECT_EQ(plan.find("SCAN o\n"), std::string::npos);
    EXPECT_EQ(plan.find("SCAN objects"), std::string::npos);
    EXPECT_EQ(plan.find("SCAN regions"), std::string::npos);
    EXPECT_EQ(plan.find("SCAN res"), std::string::npos);
    EXPECT_EQ(plan.find("AUTOMATIC"), std::string::npos) << "an index built by a scan";
  }
  // Without a filter every object is listed: a scan is the plan.
  std::string all;
  for (const std::string& step : reader.ExplainObjects({})) all += step + "\n";
  EXPECT_NE(all.find("SCAN o"), std::string::npos) << all;
}

TEST_F(Objects, BatchList) {
  Output r = Matscan({"batch", "list", "--data", data_});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out,
            "id  batch    objects  active  done  failed  cancelled  created_at                "
            "done_at\n"
            " 1  evening        3       0     2       1          0  2026-12-18T20:01:00.000Z  "
            "2026-12-18T21:03:00.000Z\n"
            " 2  morning        2       1     1       0          0  2026-12-18T20:02:00.000Z\n");
  r = Matscan({"batch", "list", "--data", data_, "--json"});
  EXPECT_EQ(r.out,
            "[\n"
            "  {\"id\": 1, \"batch\": \"evening\", \"objects\": 3, \"active\": 0, \"done\": 2, \"failed\": 1, "
            "\"cancelled\": 0, \"created_at\": \"2026-12-18T20:01:00.000Z\", \"done_at\": "
            "\"2026-12-18T21:03:00.000Z\"},\n"
            "  {\"id\": 2, \"batch\": \"morning\", \"objects\": 2, \"active\": 1, \"done\": 1, \"failed\": 0, "
            "\"cancelled\": 0, \"created_at\": \"2026-12-18T20:02:00.000Z\", \"done_at\": null}\n"
            "]\n");
  r = Matscan({"batch", "list", "--db", db_, "--bogus"});
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(Lines(r.err), 1) << r.err;
  r = Matscan({"batch", "lists"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("unknown subcommand 'lists'"), std::string::npos) << r.err;
  r = Matscan({"batch", "submit", "--coordinator", "tcp://127.0.0.1:1", dir_});
  EXPECT_EQ(r.code, 2) << "no --batch";
  EXPECT_NE(r.err.find("--batch is required"), std::string::npos) << r.err;
}

TEST_F(Objects, ShowAndExportJsonOfAStoredObject) {
  const std::string blobs = data_ + "/blobs/";
  Output r = Matscan({"show", "1", "--data", data_});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out,
            "object 1 shoe (batch evening): DONE\n"
            "1000 points, 4 regions (image-segments: 120 segments, 4 after HAC)\n"
            "\n"
            "region   points  material       status    confidence distance   fit ms\n"
            "     1      600  leather        known           0.91    0.052     12.5\n"
            "     2      300  wool           known           0.64    0.081      8.2\n"
            "     3       60  (cotton)       unknown         0.20    0.310      3.0\n"
            "     4       40  -              unknown         0.00    0.000      0.0\n"
            "\n"
            "materials of shoe:\n"
            "  leather         60.0%  ############         (600 points)\n"
            "  wool            30.0%  ######               (300 points)\n"
            "  unknown         10.0%  ##                   (100 points)\n"
            "\n"
            "stages: geometry 1 x 3.00 s (wall 3.00 s); segment-view 2 x 0.65 s (wall 0.80 s); material-map 1 x "
            "0.25 s (wall 0.25 s);\n"
            "files: map " + blobs + "22/" + Sha('2') + "\n"
            "       ply " + blobs + "33/" + Sha('3') + "\n"
            "       pictures 2 in " + data_ + "/blobs (matscan export 1 --data " + data_ + " --out DIR)\n");
  r = Matscan({"show", "shoe", "--data", data_, "--min-points", "100"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out.substr(0, r.out.find('\n')), "object 5 shoe (batch morning): DONE") << "the newest of the name";
  r = Matscan({"show", "1", "--data", data_, "--min-points", "100"});
  EXPECT_NE(r.out.find("     2      300  wool           known           0.64    0.081      8.2\n"
                       "            100  (2 more regions of fewer than 100 points)\n"),
            std::string::npos)
      << r.out;

  const std::string json =
      "{\"id\": 1, \"object\": \"shoe\", \"batch\": \"evening\", \"state\": \"DONE\", \"training_scan\": \"\", "
      "\"points\": 1000, \"method\": \"image-segments\", \"segments_before_hac\": 120, \"segments_after_hac\": 4,\n"
      " \"regions\": [{\"id\": 1, \"points\": 600, \"observations\": 9000, \"fitted\": true, \"material\": "
      "\"leather\", \"nearest\": \"leather\", \"status\": \"known\", \"confidence\": 0.910, \"distance\": 0.0520, "
      "\"fit_ms\": 12.5}, {\"id\": 2, \"points\": 300, \"observations\": 4500, \"fitted\": true, \"material\": "
      "\"wool\", \"nearest\": \"wool\", \"status\": \"known\", \"confidence\": 0.640, \"distance\": 0.0810, "
      "\"fit_ms\": 8.2}, {\"id\": 3, \"points\": 60, \"observations\": 900, \"fitted\": true, \"material\": "
      "\"unknown\", \"nearest\": \"cotton\", \"status\": \"unknown\", \"confidence\": 0.200, \"distance\": 0.3100, "
      "\"fit_ms\": 3.0}, {\"id\": 4, \"points\": 40, \"observations\": 0, \"fitted\": false, \"material\": "
      "\"unknown\", \"nearest\": \"\", \"status\": \"unknown\", \"confidence\": 0.000, \"distance\": 0.0000, "
      "\"fit_ms\": 0.0}],\n"
      " \"shares\": {\"leather\": 0.6000, \"unknown\": 0.1000, \"wool\": 0.3000},\n"
      " \"stages\": [{\"kind\": \"geometry\", \"tasks\": 1, \"task_seconds\": 3.000, \"wall_seconds\": 3.000}, "
      "{\"kind\": \"segment-view\", \"tasks\": 2, \"task_seconds\": 1.300, \"wall_seconds\": 0.800}, "
      "{\"kind\": \"material-map\", \"tasks\": 1, \"task_seconds\": 0.250, \"wall_seconds\": 0.250}],\n"
      " \"files\": {\"map\": \"" + blobs + "22/" + Sha('2') + "\", \"ply\": \"" + blobs + "33/" + Sha('3') +
      "\", \"dataset\": \"" + blobs + "11/" + Sha('1') + "\", \"pictures\": [\"" + blobs + "44/" + Sha('4') +
      "\", \"" + blobs + "55/" + Sha('5') + "\"]}}\n";
  r = Matscan({"show", "1", "--data", data_, "--json"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out, json);
  r = Matscan({"export", "shoe", "--data", data_, "--json", dir_ + "/shoe.json"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out, "object 5 (shoe): wrote " + dir_ + "/shoe.json\n") << "the newest shoe";
  r = Matscan({"export", "1", "--data", data_, "--json", dir_ + "/shoe.json"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(Slurp(dir_ + "/shoe.json"), json);

  r = Matscan({"show", "3", "--data", data_});
  EXPECT_EQ(r.out, "object 3 bag (batch evening): FAILED\nno material map yet\n");
  r = Matscan({"export", "3", "--data", data_, "--json", dir_ + "/bag.json"});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("object 3 (bag) has no material map (state FAILED)"), std::string::npos) << r.err;
  r = Matscan({"show", "42", "--data", data_});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("no object '42'"), std::string::npos) << r.err;
}

// ops/completion/matscan.bash sourced in a real bash: COMPREPLY for a command
// line of words, the last one being completed.
std::string Complete(const std::string& dir, const std::vector<std::string>& words) {
  std::string line = "COMP_WORDS=(";
  for (const std::string& w : words) line += "'" + w + "' ";
  line += "); COMP_CWORD=" + std::to_string(words.size() - 1) +
          "; _matscan; for w in \"${COMPREPLY[@]}\"; do echo \"$w\"; done";
  const std::string script = dir + "/complete.sh";
  {
    std::ofstream f(script);
    // In `dir`: file names are completed from the working directory.
    f << "cd '" << dir << "' && source '" << MATSCAN_COMPLETION << "' || exit 9\n" << line << "\n";
  }
  const Output r = testing::MatscanArgvOf({"/bin/bash", script}, dir);
  EXPECT_EQ(r.code, 0) << r.err;
  return r.out;
}

TEST_F(Objects, BashCompletionOfCommandsFlagsAndObjects) {
  const std::string m = MATSCAN_CLI;
  EXPECT_EQ(Complete(dir_, {m, "obj"}), "objects\n");
  EXPECT_EQ(Complete(dir_, {m, "ba"}), "batch\n");
  EXPECT_EQ(Complete(dir_, {m, "batch", ""}), "submit\nlist\n");
  EXPECT_EQ(Complete(dir_, {m, "objects", "--mat"}), "--material\n");
  EXPECT_EQ(Complete(dir_, {m, "retry", "--de"}), "--dead\n");
  EXPECT_EQ(Complete(dir_, {m, "batch", "list", "--"}), "--csv\n--data\n--db\n--json\n");
  EXPECT_EQ(Complete(dir_, {m, "show", "--data", data_, "s"}), "shoe\n");
  EXPECT_EQ(Complete(dir_, {m, "export", "--data", data_, "--json", "x.json", ""}), "1\n2\n3\n4\n5\nbag\nmug\nshoe\ntoy\n");
  EXPECT_EQ(Complete(dir_, {m, "show", "--data", data_, "--min-points", "1"}), "") << "a flag's value is no object";
  EXPECT_EQ(Complete(dir_, {m, "show", "t"}), "") << "no --data: no objects";
}

// Object names are data: one with shell syntax in it is offered quoted and
// never run.
TEST_F(Objects, CompletionNeverRunsWhatAnObjectNameHolds) {
  const std::string marker = dir_ + "/ran";
  {
    auto store = storage::OpenJobStore(db_);
    store->AddObject("evening", "x$(touch " + marker + ")y", 0);
    store->AddObject("evening", "two words", 0);
  }
  const std::string m = MATSCAN_CLI;
  const std::string offered = Complete(dir_, {m, "show", "--data", data_, "x"});
  EXPECT_FALSE(std::filesystem::exists(marker)) << "completion ran a command from an object's name";
  EXPECT_EQ(offered, "x\\$\\(touch\\ " + marker + "\\)y\n") << offered;
  EXPECT_EQ(Complete(dir_, {m, "show", "--data", data_, "tw"}), "two\\ words\n");
}

// watch --json: one JSON object a line; a batch that has ended: one line, exit 0.
TEST_F(Objects, WatchJsonOfAnEndedBatchIsOneLine) {
  const Output r = Matscan({"watch", "--data", data_, "--batch", "evening", "--json"});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(Lines(r.out), 1) << r.out;
  EXPECT_EQ(r.out.rfind("{", 0), 0u) << r.out;
  EXPECT_EQ(r.out.substr(r.out.size() - 2), "}\n") << r.out;
  EXPECT_NE(r.out.find("\"evening\""), std::string::npos) << r.out;
}

TEST_F(Objects, NamesByPrefixForCompletion) {
  EXPECT_EQ(List({"--names"}).out, "1\n2\n3\n4\n5\nbag\nmug\nshoe\ntoy\n");
  EXPECT_EQ(List({"--names", "--prefix", "s"}).out, "shoe\n");
  EXPECT_EQ(List({"--names", "--prefix", "%"}).out, "") << "the prefix is plain text, no LIKE wildcard";
  EXPECT_EQ(List({"--names", "--prefix", "", "--limit", "2"}).out, "1\n2\nbag\nmug\n");
  const Output r = List({"--prefix", "s"});
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--prefix goes with --names"), std::string::npos) << r.err;
}

TEST_F(Objects, HelpHasExamplesAndExitCodes) {
  for (const std::vector<std::string>& command : std::vector<std::vector<std::string>>{
           {"objects"}, {"batch"}, {"batch", "list"}, {"batch", "submit"}, {"retry"}, {"cancel"}}) {
    std::vector<std::string> args = command;
    args.push_back("--help");
    SCOPED_TRACE(::testing::PrintToString(args));
    const Output r = Matscan(args);
    EXPECT_EQ(r.code, 0);
    EXPECT_EQ(r.out.rfind("usage: matscan " + command[0], 0), 0u) << r.out;
    EXPECT_NE(r.out.find("examples:\n  matscan " + command[0]), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("exit status: 0 "), std::string::npos) << r.out;
    EXPECT_NE(r.out.find(" 2 bad usage"), std::string::npos) << r.out;
  }
}

}  // namespace
}  // namespace matscan
