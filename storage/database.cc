#include "storage/database.h"

#include "storage/sqlite_db.h"

#include <functional>
#include <set>
#include <utility>

namespace matscan::storage {
namespace {

using internal::Statement;

std::string ModelName(ReflectanceModel m) { return m == BLEND ? "blend" : "radiometric"; }

class SqliteDatabase final : public Database {
 public:
  explicit SqliteDatabase(const std::string& path)
      : owned_(std::make_unique<internal::Connection>(path)), conn_(*owned_), path_(path), db_(conn_.get()) {}
  // Over a connection another store owns (the job store's): one connection,
  // so the training set's writes join its transactions.
  explicit SqliteDatabase(internal::Connection& conn) : conn_(conn), path_(conn.path()), db_(conn.get()) {}

  int SchemaVersion() override { return conn_.SchemaVersion(); }

  int64_t AddMaterial(const std::string& name, const std::string& family,
                      const std::string& source) override {
    int64_t id = 0;
    InTransaction([&] { id = InsertMaterial(name, family, source); });
    return id;
  }

  int64_t AddSample(const std::string& material, const TrainingSample& sample) override {
    int64_t id = 0;
    InTransaction([&] {
      const std::optional<MaterialInfo> m = FindMaterial(material);
      if (!m) throw StorageError("no material named '" + material + "'");
      id = InsertSample(m->id, sample);
    });
    return id;
  }

  std::optional<MaterialInfo> FindMaterial(const std::string& name) override {
    Statement s(db_, std::string(kMaterialSelect) + " WHERE m.name = ?1 GROUP BY m.id");
    s.Bind(1, name);
    if (!s.Step()) return std::nullopt;
    return ReadMaterial(s);
  }

  std::vector<MaterialInfo> ListMaterials() override {
    Statement s(db_, std::string(kMaterialSelect) + " GROUP BY m.id ORDER BY m.name");
    std::vector<MaterialInfo> out;
    while (s.Step()) out.push_back(ReadMaterial(s));
    return out;
  }

  bool RemoveMaterial(const std::string& name) override {
    bool removed = false;
    InTransaction([&] {
      Statement s(db_, "DELETE FROM materials WHERE name = ?1");
      s.Bind(1, name).Run();
      removed = sqlite3_changes(db_) > 0;
    });
    return removed;
  }

  TrainingSet LoadTrainingSet() override {
    TrainingSet set;
    Statement m(db_, "SELECT id, name, family, source FROM materials ORDER BY name");
    Statement s(db_,
                "SELECT model, signature, source, observations, rmse, observed FROM material_samples "
                "WHERE material_id = ?1 ORDER BY id");
    while (m.Step()) {
      Material* material = set.add_materials();
      material->set_name(m.Text(1));
      material->set_family(m.Text(2));
      material->set_source(m.Text(3));
      s.Reset();
      s.Bind(1, m.Int(0));
      while (s.Step()) {
        TrainingSample* sample = material->add_samples();
        sample->set_model(s.Text(0) == "blend" ? BLEND : RADIOMETRIC);
        if (!sample->mutable_signature()->ParseFromString(s.Blob(1))) {
          throw StorageError(path_ + ": material '" + material->name() +
                             "' has a corrupt signature blob");
        }
        sample->set_source(s.Text(2));
        sample->set_observations(static_cast<uint64_t>(s.Int(3)));
        sample->set_rmse(s.Real(4));
        const std::string observed = s.Blob(5);
        if (!observed.empty() && !sample->mutable_observed()->ParseFromString(observed)) {
          throw StorageError(path_ + ": material '" + material->name() +
                             "' has a corrupt observation summary blob");
        }
      }
    }
    return set;
  }

  void ImportTrainingSet(const TrainingSet& set, ImportMode mode) override {
    InTransaction([&] {
      std::set<std::string> seen;
      for (const Material& material : set.materials()) {
        if (!seen.insert(material.name()).second) {
          throw StorageError("material '" + material.name() + "' appears twice in the import");
        }
        std::optional<MaterialInfo> existing = FindMaterial(material.name());
        int64_t id;
        if (existing && mode == ImportMode::kFailOnConflict) {
          throw StorageError("material '" + material.name() +
                             "' already exists (use replace or add-samples)");
        }
        if (existing && mode == ImportMode::kReplace) {
          Statement d(db_, "DELETE FROM materials WHERE id = ?1");
          d.Bind(1, existing->id).Run();
          existing.reset();
        }
        id = existing ? existing->id : InsertMaterial(material.name(), material.family(), material.source());
        for (const TrainingSample& sample : material.samples()) InsertSample(id, sample);
      }
    });
  }

 private:
  static constexpr const char* kMaterialSelect =
      "SELECT m.id, m.name, m.family, m.source, count(s.id), m.created_at "
      "FROM materials m LEFT JOIN material_samples s ON s.material_id = m.id";

  MaterialInfo ReadMaterial(const Statement& s) {
    MaterialInfo info;
    info.id = s.Int(0);
    info.name = s.Text(1);
    info.family = s.Text(2);
    info.source = s.Text(3);
    info.num_samples = s.Int(4);
    info.created_at = s.Text(5);
    return info;
  }

  int64_t InsertMaterial(const std::string& name, const std::string& family, const std::string& source) {
    if (name.empty()) throw StorageError("a material needs a name");
    Statement check(db_, "SELECT 1 FROM materials WHERE name = ?1");
    check.Bind(1, name);
    if (check.Step()) throw StorageError("material '" + name + "' already exists");
    Statement s(db_, "INSERT INTO materials (name, family, source) VALUES (?1, ?2, ?3)");
    s.Bind(1, name).Bind(2, family).Bind(3, source).Run();
    return sqlite3_last_insert_rowid(db_);
  }

  int64_t InsertSample(int64_t material_id, const TrainingSample& sample) {
    std::string blob;
    if (!sample.signature().SerializeToString(&blob)) throw StorageError("cannot serialise a signature");
    std::string observed;
    if (sample.has_observed() && !sample.observed().SerializeToString(&observed)) {
      throw StorageError("cannot serialise an observation summary");
    }
    Statement s(db_,
                "INSERT INTO material_samples (material_id, model, signature, source, observations, rmse, observed) "
                "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)");
    s.Bind(1, material_id)
        .Bind(2, ModelName(sample.model()))
        .BindBlob(3, blob)
        .Bind(4, sample.source())
        .Bind(5, static_cast<int64_t>(sample.observations()))
        .Bind(6, sample.rmse());
    if (observed.empty()) {
      s.BindNull(7);
    } else {
      s.BindBlob(7, observed);
    }
    s.Run();
    return sqlite3_last_insert_rowid(db_);
  }

  void InTransaction(const std::function<void()>& body) { conn_.InTransaction(body); }

  std::unique_ptr<internal::Connection> owned_;
  internal::Connection& conn_;
  std::string path_;
  sqlite3* db_;
};

}  // namespace

namespace internal {
std::unique_ptr<Database> DatabaseOn(Connection& connection) {
  return std::make_unique<SqliteDatabase>(connection);
}
}  // namespace internal

std::unique_ptr<Database> OpenDatabase(const std::string& path) {
  return std::make_unique<SqliteDatabase>(path);
}

int LatestSchemaVersion() { return internal::LatestVersion(); }

}  // namespace matscan::storage
