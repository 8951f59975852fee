#pragma once
// What the fault tests share: their bounds from the environment, and the
// check that an acknowledged capture came through the faults stored once
// and whole.

#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "proto/message_io.h"
#include "storage/blob_store.h"
#include "storage/checksum.h"
#include "tests/coordinator/database_query.h"

namespace matscan::testing {

// The integer in environment variable `name`, `fallback` when unset or empty.
inline int EnvInt(const char* name, int fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::atoi(v) : fallback;
}

// Object `object` of the coordinator's database `db` (data directory
// `data`) after the faults: its capture stored once (more is a duplicate),
// with `frames` files whose blobs are there and hash to their names (else
// lost).
struct CaptureCheck {
  int64_t lost = 0, duplicates = 0;
};
inline CaptureCheck CheckCaptureStoredOnce(const std::string& db, const std::string& data, const std::string& object,
                                           size_t frames) {
  CaptureCheck c;
  const int64_t stored = QueryInt(
      db, "SELECT count(*) FROM objects o JOIN captures c ON c.object_id = o.id WHERE o.name = '" + object + "'");
  if (stored == 0) ++c.lost;
  if (stored > 1) c.duplicates += stored - 1;
  const auto files = QueryRows(db,
                               "SELECT f.sha256 FROM capture_files f JOIN captures c ON c.id = f.capture_id "
                               "JOIN objects o ON o.id = c.object_id WHERE o.name = '" +
                                   object + "'");
  if (stored > 0 && files.size() != frames) ++c.lost;
  for (const auto& row : files) {
    const std::string path = storage::BlobStore::PathIn(data, row[0]);
    if (!std::filesystem::exists(path) || Sha256Hex(ReadFileToString(path)) != row[0]) ++c.lost;
  }
  return c;
}

}  // namespace matscan::testing
