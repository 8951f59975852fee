#include "storage/database.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

#include "worker/training/training_set.h"

namespace matscan::storage {
namespace {

TrainingSample Sample(double red, const std::string& source = "test") {
  TrainingSample s;
  s.set_model(RADIOMETRIC);
  s.set_source(source);
  s.set_observations(123);
  s.set_rmse(0.01);
  s.mutable_signature()->mutable_diffuse_color()->set_r(red);
  s.mutable_signature()->mutable_diffuse()->set_cd(1);
  return s;
}

class TempFile {
 public:
  TempFile() {
    char name[] = "/tmp/matscan_db_test_XXXXXX";
    const int fd = mkstemp(name);
    close(fd);
    path_ = name;
    std::remove(path_.c_str());
  }
  ~TempFile() {
    for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path_ + suffix).c_str());
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

TEST(Database, OpensInMemoryAtTheLatestSchema) {
  const auto db = OpenDatabase(":memory:");
  EXPECT_EQ(db->SchemaVersion(), LatestSchemaVersion());
  EXPECT_TRUE(db->ListMaterials().empty());
  EXPECT_EQ(db->LoadTrainingSet().materials_size(), 0);
}

TEST(Database, MaterialsAndSamplesRoundTrip) {
  const auto db = OpenDatabase(":memory:");
  db->AddMaterial("wool", "fabric", "a felt fit");
  db->AddSample("wool", Sample(0.2, "swatch 1"));
  db->AddSample("wool", Sample(0.25, "swatch 2"));
  const auto info = db->FindMaterial("wool");
  ASSERT_TRUE(info.has_value());
  EXPECT_EQ(info->family, "fabric");
  EXPECT_EQ(info->num_samples, 2);
  EXPECT_FALSE(info->created_at.empty());
  const TrainingSet set = db->LoadTrainingSet();
  ASSERT_EQ(set.materials_size(), 1);
  ASSERT_EQ(set.materials(0).samples_size(), 2);
  EXPECT_EQ(set.materials(0).samples(1).source(), "swatch 2");
  EXPECT_DOUBLE_EQ(set.materials(0).samples(1).signature().diffuse_color().r(), 0.25);
  EXPECT_EQ(set.materials(0).samples(0).observations(), 123u);
  EXPECT_FALSE(db->FindMaterial("velvet").has_value());
}

TEST(Database, ErrorsNameTheProblemAndChangeNothing) {
  const auto db = OpenDatabase(":memory:");
  db->AddMaterial("wool", "fabric", "");
  try {
    db->AddMaterial("wool", "fabric", "");
    FAIL();
  } catch (const StorageError& e) {
    EXPECT_NE(std::string(e.what()).find("already exists"), std::string::npos);
  }
  EXPECT_THROW(db->AddMaterial("", "fabric", ""), StorageError);
  EXPECT_THROW(db->AddSample("velvet", Sample(0.1)), StorageError);
  EXPECT_EQ(db->ListMaterials().size(), 1u);
  EXPECT_FALSE(db->RemoveMaterial("velvet"));
}

TEST(Database, RemovingAMaterialRemovesItsSamples) {
  const auto db = OpenDatabase(":memory:");
  db->AddMaterial("wool", "fabric", "");
  db->AddSample("wool", Sample(0.2));
  EXPECT_TRUE(db->RemoveMaterial("wool"));
  db->AddMaterial("wool", "fabric", "");
  EXPECT_EQ(db->FindMaterial("wool")->num_samples, 0);  // foreign keys cascade
}

TEST(Database, ImportIsAllOrNothing) {
  const auto db = OpenDatabase(":memory:");
  db->ImportTrainingSet(DefaultTrainingSet(), ImportMode::kFailOnConflict);
  EXPECT_EQ(db->ListMaterials().size(), 13u);
  // A conflicting import imports nothing, not even its new materials.
  TrainingSet more;
  Material* fresh = more.add_materials();
  fresh->set_name("rubber");
  *fresh->add_samples() = Sample(0.05);
  Material* clash = more.add_materials();
  clash->set_name("wool");
  *clash->add_samples() = Sample(0.3);
  EXPECT_THROW(db->ImportTrainingSet(more, ImportMode::kFailOnConflict), StorageError);
  EXPECT_FALSE(db->FindMaterial("rubber").has_value());
  EXPECT_EQ(db->FindMaterial("wool")->num_samples, 1);
  // Add: samples join the existing material.
  db->ImportTrainingSet(more, ImportMode::kAddSamples);
  EXPECT_EQ(db->FindMaterial("wool")->num_samples, 2);
  EXPECT_TRUE(db->FindMaterial("rubber").has_value());
  // Replace: the material is as imported.
  db->ImportTrainingSet(more, ImportMode::kReplace);
  EXPECT_EQ(db->FindMaterial("wool")->num_samples, 1);
  EXPECT_EQ(db->FindMaterial("wool")->family, "");
  // A set naming a material twice is refused.
  TrainingSet twice;
  twice.add_materials()->set_name("x");
  twice.add_materials()->set_name("x");
  EXPECT_THROW(db->ImportTrainingSet(twice, ImportMode::kAddSamples), StorageError);
  EXPECT_FALSE(db->FindMaterial("x").has_value());
}

TEST(Database, PersistsAcrossOpensInWalMode) {
  TempFile file;
  {
    const auto db = OpenDatabase(file.path());
    db->ImportTrainingSet(DefaultTrainingSet(), ImportMode::kFailOnConflict);
  }
  const auto db = OpenDatabase(file.path());
  EXPECT_EQ(db->ListMaterials().size(), 13u);
  EXPECT_EQ(db->SchemaVersion(), LatestSchemaVersion());
  std::ifstream wal(file.path() + "-wal");
  EXPECT_TRUE(wal.good());  // journal_mode = WAL took effect
}

// A scanned sample keeps the summary of what its capture saw; a sample
// without one reads back without one.
TEST(Database, ObservationSummariesRoundTrip) {
  const auto db = OpenDatabase(":memory:");
  db->AddMaterial("oak", "tile", "");
  TrainingSample scanned = Sample(0.3, "swatch scan");
  scanned.mutable_observed()->set_layout(1);
  scanned.mutable_observed()->set_observations(4000);
  ObservationBinSummary* bin = scanned.mutable_observed()->add_bins();
  bin->set_bin(17);
  bin->set_count(40);
  bin->mutable_ratio()->set_r(1.5);
  db->AddSample("oak", scanned);
  db->AddSample("oak", Sample(0.31, "publication"));
  const TrainingSet set = db->LoadTrainingSet();
  ASSERT_EQ(set.materials(0).samples_size(), 2);
  EXPECT_EQ(set.materials(0).samples(0).observed().SerializeAsString(), scanned.observed().SerializeAsString());
  EXPECT_FALSE(set.materials(0).samples(1).has_observed());
}

// A database made by a matscan of schema 1 (before summaries) is migrated on
// open and keeps its samples.
TEST(Database, MigratesASchemaOneDatabase) {
  TempFile file;
  const std::string create =
      "sqlite3 '" + file.path() +
      "' \"CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, description TEXT NOT NULL, applied_at TEXT "
      "NOT NULL DEFAULT 'then'); INSERT INTO schema_migrations (version, description) VALUES (1, 'v1'); "
      "CREATE TABLE materials (id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE, family TEXT NOT NULL DEFAULT '', "
      "source TEXT NOT NULL DEFAULT '', created_at TEXT NOT NULL DEFAULT 'then'); "
      "CREATE TABLE material_samples (id INTEGER PRIMARY KEY, material_id INTEGER NOT NULL REFERENCES materials(id) "
      "ON DELETE CASCADE, model TEXT NOT NULL, signature BLOB NOT NULL, source TEXT NOT NULL DEFAULT '', "
      "observations INTEGER NOT NULL DEFAULT 0, rmse REAL NOT NULL DEFAULT 0, created_at TEXT NOT NULL DEFAULT "
      "'then'); INSERT INTO materials (name) VALUES ('wool'); INSERT INTO material_samples (material_id, model, "
      "signature) VALUES (1, 'radiometric', x''); PRAGMA user_version = 1;\"";
  ASSERT_EQ(std::system(create.c_str()), 0);
  const auto db = OpenDatabase(file.path());
  EXPECT_EQ(db->SchemaVersion(), LatestSchemaVersion());
  const TrainingSet set = db->LoadTrainingSet();
  ASSERT_EQ(set.materials_size(), 1);
  ASSERT_EQ(set.materials(0).samples_size(), 1);
  EXPECT_FALSE(set.materials(0).samples(0).has_observed());
}

TEST(Database, RefusesAFileThatIsNotADatabase) {
  TempFile file;
  std::ofstream(file.path()) << "this is not a database, it is a text file that is long enough\n"
                                "to fill a header page of SQLite with garbage.....................\n";
  try {
    OpenDatabase(file.path());
    FAIL();
  } catch (const StorageError& e) {
    EXPECT_NE(std::string(e.what()).find(file.path()), std::string::npos) << e.what();
  }
}

TEST(Database, RefusesANewerSchema) {
  TempFile file;
  { OpenDatabase(file.path()); }
  // A future matscan migrated it further: bump user_version with the sqlite3
  // shell (ops/setup installs it).
  const std::string cmd = "sqlite3 '" + file.path() + "' 'PRAGMA user_version = 99'";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  try {
    OpenDatabase(file.path());
    FAIL();
  } catch (const StorageError& e) {
    EXPECT_NE(std::string(e.what()).find("newer"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace matscan::storage
