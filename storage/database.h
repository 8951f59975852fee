#pragma once
// matscan's data layer: one SQLite database (WAL, foreign keys on, a
// versioned schema migrated on open; see storage/SCHEMA.md). This header is
// the whole interface; the SQLite code lives in database.cc.
//
// Every failure throws StorageError whose what() is one line with SQLite's
// message and the statement that failed. Writes that belong together run in
// one transaction: a failure leaves the database as it was.

#include <cstdint>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "signature.pb.h"

namespace matscan::storage {

class StorageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// SQLITE_FULL: the file reached its size limit (PRAGMA max_page_count) or the
// disk is full. The statement that failed changed nothing; the transaction
// around it is normally still open (SQLite may roll it back whole: check
// before going on).
class StorageFull : public StorageError {
 public:
  using StorageError::StorageError;
};

struct MaterialInfo {
  int64_t id = 0;
  std::string name;
  std::string family;
  std::string source;
  int64_t num_samples = 0;
  std::string created_at;  // UTC, ISO 8601
};

// What to do when an imported material already exists.
enum class ImportMode {
  kFailOnConflict,  // nothing is imported if any name exists
  kReplace,         // the existing material and its samples are replaced
  kAddSamples,      // the samples are added to the existing material
};

class Database {
 public:
  virtual ~Database() = default;

  // The schema version this database is at (after migration: the latest).
  virtual int SchemaVersion() = 0;

  // --- Training set -------------------------------------------------------
  // Adds a material with no samples. Throws if the name exists or is empty.
  virtual int64_t AddMaterial(const std::string& name, const std::string& family,
                              const std::string& source) = 0;
  // Adds one sample (its signature stored as given: callers pass canonical ones).
  virtual int64_t AddSample(const std::string& material, const TrainingSample& sample) = 0;
  virtual std::optional<MaterialInfo> FindMaterial(const std::string& name) = 0;
  virtual std::vector<MaterialInfo> ListMaterials() = 0;
  // Removes the material and its samples; false when there was no such material.
  virtual bool RemoveMaterial(const std::string& name) = 0;
  // The whole training set (materials by name, samples in insertion order).
  virtual TrainingSet LoadTrainingSet() = 0;
  // Imports every material of `set` in one transaction.
  virtual void ImportTrainingSet(const TrainingSet& set, ImportMode mode) = 0;
};

// Opens (creating if needed) the database at `path`; ":memory:" gives a
// private in-memory database. Migrates the schema to the latest version.
// Throws StorageError when the file is not a database, is from a newer
// matscan, or cannot be opened.
std::unique_ptr<Database> OpenDatabase(const std::string& path);

// The latest schema version this build knows.
int LatestSchemaVersion();

}  // namespace matscan::storage
