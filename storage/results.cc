#include "storage/results.h"

#include <algorithm>
#include <cctype>

#include "storage/sqlite_db.h"

namespace matscan::storage {

using internal::Statement;

struct ResultsReader::Impl {
  sqlite3* db = nullptr;
  std::string path;
  ~Impl() { sqlite3_close(db); }
};

RegionRow RegionRowOf(const MapRegion& r) {
  RegionRow row;
  row.region = static_cast<int>(r.id());
  row.points = r.points();
  row.observations = static_cast<int64_t>(r.observations());
  row.fitted = r.fitted();
  const Classification& c = r.classification();
  row.status = c.status().empty() ? "unknown" : c.status();
  row.material = row.status == "unknown" ? "unknown" : c.material();
  row.confidence = c.confidence();
  row.distance = c.distance();
  row.nearest = c.material();
  if (r.has_signature()) row.signature = r.signature().SerializeAsString();
  if (r.has_fit_report()) row.fit_report = r.fit_report().SerializeAsString();
  row.fit_ms = r.fit_ms();
  return row;
}

ResultsReader::ResultsReader(const std::string& path) : impl_(std::make_unique<Impl>()) {
  impl_->path = path;
  impl_->db = internal::OpenReadOnlyFile(path);
  int version = 0;
  try {
    Statement s(impl_->db, "PRAGMA user_version");
    if (s.Step()) version = static_cast<int>(s.Int(0));
  } catch (const StorageError&) {
    throw StorageError(path + ": not a matscan database");
  }
  if (version < 4) {
    throw StorageError(path + ": schema version " + std::to_string(version) +
                       " has no results (not a coordinator's database, or one from before version 4)");
  }
}

ResultsReader::~ResultsReader() = default;

std::optional<StoredObject> ResultsReader::FindObject(const std::string& key) {
  const bool by_id = !key.empty() && key.size() <= 18 &&
                     std::all_of(key.begin(), key.end(), [](unsigned char c) { return std::isdigit(c); });
  Statement s(impl_->db, std::string(
                             "SELECT o.id, o.name, b.name, o.state, o.priority, coalesce(o.train_material, ''), "
                             "o.created_at, o.updated_at, r.object_id IS NOT NULL, coalesce(r.points, 0), "
                             "coalesce(r.regions, 0), coalesce(r.segments_before_hac, 0), "
                             "coalesce(r.segments_after_hac, 0), coalesce(r.method, ''), "
                             "coalesce(r.dataset_sha256, ''), coalesce(r.map_sha256, ''), coalesce(r.ply_sha256, '') "
                             "FROM objects o JOIN batches b ON b.id = o.batch_id "
                             "LEFT JOIN object_results r ON r.object_id = o.id WHERE ") +
                             (by_id ? "o.id = ?1" : "o.name = ?1 ORDER BY o.id DESC LIMIT 1"));
  if (by_id) {
    s.Bind(1, static_cast<int64_t>(std::stoll(key)));
  } else {
    s.Bind(1, key);
  }
  if (!s.Step()) return std::nullopt;
  StoredObject o;
  o.id = s.Int(0);
  o.name = s.Text(1);
  o.batch = s.Text(2);
  o.state = s.Text(3);
  o.priority = static_cast<int>(s.Int(4));
  o.train_material = s.Text(5);
  o.created_at = s.Text(6);
  o.updated_at = s.Text(7);
  o.has_result = s.Int(8) != 0;
  o.points = s.Int(9);
  o.regions = static_cast<int>(s.Int(10));
  o.segments_before_hac = static_cast<int>(s.Int(11));
  o.segments_after_hac = static_cast<int>(s.Int(12));
  o.method = s.Text(13);
  o.dataset_sha256 = s.Text(14);
  o.map_sha256 = s.Text(15);
  o.ply_sha256 = s.Text(16);
  Statement p(impl_->db, "SELECT sha256 FROM object_pictures WHERE object_id = ?1 ORDER BY view");
  p.Bind(1, o.id);
  while (p.Step()) o.pictures.push_back(p.Text(0));
  return o;
}

std::vector<RegionRow> ResultsReader::Regions(int64_t object_id) {
  Statement s(impl_->db,
              "SELECT region, points, observations, fitted, material, status, confidence, distance, nearest, "
              "coalesce(signature, x''), coalesce(fit_report, x''), fit_ms FROM regions WHERE object_id = ?1 "
              "ORDER BY region");
  s.Bind(1, object_id);
  std::vector<RegionRow> out;
  while (s.Step()) {
    RegionRow r;
    r.region = static_cast<int>(s.Int(0));
    r.points = s.Int(1);
    r.observations = s.Int(2);
    r.fitted = s.Int(3) != 0;
    r.material = s.Text(4);
    r.status = s.Text(5);
    r.confidence = s.Real(6);
    r.distance = s.Real(7);
    r.nearest = s.Text(8);
    r.signature = s.Blob(9);
    r.fit_report = s.Blob(10);
    r.fit_ms = s.Real(11);
    out.push_back(std::move(r));
  }
  return out;
}

std::vector<ResultsReader::StageTiming> ResultsReader::StageTimings(int64_t object_id) {
  Statement s(impl_->db,
              "SELECT kind, tasks, task_seconds, wall_seconds FROM stage_timings WHERE object_id = ?1 "
              "ORDER BY CASE kind WHEN 'geometry' THEN 1 WHEN 'segment-view' THEN 2 WHEN 'segment-cloud' THEN 3 "
              "WHEN 'fit-region' THEN 4 WHEN 'material-map' THEN 5 ELSE 6 END, kind");
  s.Bind(1, object_id);
  std::vector<StageTiming> out;
  while (s.Step()) out.push_back({s.Text(0), static_cast<int>(s.Int(1)), s.Real(2), s.Real(3)});
  return out;
}

void ObjectFilter::Check() const {
  if (!state.empty() && state != "ACTIVE" && state != "DONE" && state != "FAILED" && state != "CANCELLED") {
    throw StorageError("state '" + state + "' is not one of ACTIVE, DONE, FAILED, CANCELLED");
  }
  if (!(min_share >= 0 && min_share <= 1)) throw StorageError("min_share must be in 0..1");
  if (min_share > 0 && material.empty()) throw StorageError("min_share needs a material");
}

namespace {

// The statement of ResultsReader::Objects: only the filters that are set
// appear, so the planner picks the index of the one given (a constraint
// like `?1 = '' OR state = ?1` would make it scan). Parameters: ?1 material,
// ?2 batch id, ?3 state, ?4 min share.
//
// The loop that drives it: a batch's objects (objects_by_batch) when a batch
// is given, a material's regions (regions_by_material, CROSS JOIN keeps them
// outside) when a material is given without a batch, else a state's objects
// (objects_by_state). A material's share is read from regions_by_material
// either way: summed per object in the driving loop, or looked up per object
// of the batch (material = ? AND object_id = ?). No plan builds an automatic
// index or scans a table unless no filter is given
// (tests/cli/objects_test.cc, FiltersUseTheirIndex).
std::string ObjectsSql(const ObjectFilter& f) {
  const bool by_material = !f.material.empty() && f.batch.empty();
  const std::string share_points =
      f.material.empty() ? "0"
      : by_material      ? "m.points"
                         : "(SELECT sum(points) FROM regions INDEXED BY regions_by_material "
                           "WHERE material = ?1 AND object_id = o.id)";
  std::string sql =
      "SELECT o.id, o.name, b.name, o.state, res.object_id IS NOT NULL, coalesce(res.points, 0), "
      "coalesce(res.regions, 0), CASE WHEN o.state = 'DONE' THEN o.updated_at ELSE '' END, " +
      share_points + " FROM ";
  if (by_material) {
    sql +=
        "(SELECT object_id, sum(points) AS points FROM regions WHERE material = ?1 GROUP BY object_id) m "
        "CROSS JOIN objects o ON o.id = m.object_id ";
  } else {
    sql += "objects o ";
  }
  sql += "JOIN batches b ON b.id = o.batch_id LEFT JOIN object_results res ON res.object_id = o.id WHERE 1";
  if (!f.batch.empty()) sql += " AND o.batch_id = ?2";
  // `+` keeps objects_by_state out when another filter drives the loop.
  if (!f.state.empty()) sql += f.batch.empty() && f.material.empty() ? " AND o.state = ?3" : " AND +o.state = ?3";
  if (!f.material.empty() && !by_material) sql += " AND " + share_points + " IS NOT NULL";
  // A rounding's slack: 7 of 100 points is a share of 0.07, though 0.07 * 100 is 7.000000000000001.
  if (!f.material.empty() && f.min_share > 0) sql += " AND " + share_points + " >= ?4 * res.points - 1e-9";
  return sql + " ORDER BY o.id" + (f.limit > 0 ? " LIMIT ?5" : "");
}

}  // namespace

std::vector<ObjectSummary> ResultsReader::Objects(const ObjectFilter& f) {
  f.Check();
  int64_t batch_id = 0;
  if (!f.batch.empty()) {
    const std::optional<int64_t> id = internal::BatchIdOf(impl_->db, f.batch);
    if (!id) throw StorageError(impl_->path + ": no batch '" + f.batch + "'");
    batch_id = *id;
  }
  Statement s(impl_->db, ObjectsSql(f));
  if (!f.material.empty()) s.Bind(1, f.material);
  if (!f.batch.empty()) s.Bind(2, batch_id);
  if (!f.state.empty()) s.Bind(3, f.state);
  if (!f.material.empty() && f.min_share > 0) s.Bind(4, f.min_share);
  if (f.limit > 0) s.Bind(5, f.limit);
  // The main material: the object's regions by primary key (object_id, region).
  Statement main(impl_->db,
                 "SELECT material, sum(points) FROM regions WHERE object_id = ?1 GROUP BY material "
                 "ORDER BY 2 DESC, material LIMIT 1");
  std::vector<ObjectSummary> out;
  while (s.Step()) {
    ObjectSummary o;
    o.id = s.Int(0);
    o.name = s.Text(1);
    o.batch = s.Text(2);
    o.state = s.Text(3);
    o.has_result = s.Int(4) != 0;
    o.points = s.Int(5);
    o.regions = static_cast<int>(s.Int(6));
    o.done_at = s.Text(7);
    if (o.has_result && o.points > 0) {
      o.material_share = static_cast<double>(s.Int(8)) / static_cast<double>(o.points);
      main.Reset();
      main.Bind(1, o.id);
      if (main.Step()) {
        o.main_material = main.Text(0);
        o.main_share = static_cast<double>(main.Int(1)) / static_cast<double>(o.points);
      }
    }
    out.push_back(std::move(o));
  }
  return out;
}

std::vector<std::string> ResultsReader::ExplainObjects(const ObjectFilter& f) {
  f.Check();
  Statement s(impl_->db, "EXPLAIN QUERY PLAN " + ObjectsSql(f));
  std::vector<std::string> out;
  while (s.Step()) out.push_back(s.Text(3));
  return out;
}

std::vector<BatchSummary> ResultsReader::Batches() {
  Statement s(impl_->db,
              "SELECT b.id, b.name, b.created_at, count(o.id), coalesce(sum(o.state = 'ACTIVE'), 0), "
              "coalesce(sum(o.state = 'DONE'), 0), coalesce(sum(o.state = 'FAILED'), 0), "
              "coalesce(sum(o.state = 'CANCELLED'), 0), coalesce(max(o.updated_at), '') "
              "FROM batches b LEFT JOIN objects o ON o.batch_id = b.id GROUP BY b.id ORDER BY b.id");
  std::vector<BatchSummary> out;
  while (s.Step()) {
    BatchSummary b;
    b.id = s.Int(0);
    b.name = s.Text(1);
    b.created_at = s.Text(2);
    b.objects = s.Int(3);
    b.active = s.Int(4);
    b.done = s.Int(5);
    b.failed = s.Int(6);
    b.cancelled = s.Int(7);
    if (b.objects > 0 && b.active == 0) b.done_at = s.Text(8);
    out.push_back(std::move(b));
  }
  return out;
}

std::vector<std::string> ResultsReader::ObjectKeys(const std::string& prefix, int64_t limit) {
  std::vector<std::string> out;
  const std::string bound = limit > 0 ? " LIMIT ?2" : "";
  for (const std::string& sql : {std::string("SELECT id FROM objects WHERE substr(CAST(id AS TEXT), 1, length(?1)) = ?1 "
                                             "ORDER BY id"),
                                 std::string("SELECT DISTINCT name FROM objects WHERE substr(name, 1, length(?1)) = ?1 "
                                             "ORDER BY name")}) {
    Statement s(impl_->db, sql + bound);
    s.Bind(1, prefix);
    if (limit > 0) s.Bind(2, limit);
    while (s.Step()) out.push_back(s.Text(0));
  }
  return out;
}

}  // namespace matscan::storage
