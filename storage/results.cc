#include "storage/results.h"

#include <sys/stat.h>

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
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) throw StorageError(path + ": no such database");
  if (sqlite3_open_v2(path.c_str(), &impl_->db, SQLITE_OPEN_READONLY | SQLITE_OPEN_NOMUTEX, nullptr) != SQLITE_OK) {
    throw StorageError(path + ": cannot open database (" + (impl_->db ? sqlite3_errmsg(impl_->db) : "out of memory") +
                       ")");
  }
  sqlite3_busy_timeout(impl_->db, 5000);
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
  const bool by_id = !key.empty() && std::all_of(key.begin(), key.end(), [](unsigned char c) { return std::isdigit(c); });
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

}  // namespace matscan::storage
