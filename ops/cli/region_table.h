#pragma once
// How the CLI prints an object's material map: one line per region and the
// object's material shares. `matscan analyze` (a map it just made) and
// `matscan show` (a map the job system stored) print the same table.

#include <cstdio>
#include <string>
#include <vector>

#include "storage/job_store.h"

namespace matscan::cli {

// region, points, material (the nearest in parentheses when unknown),
// status, confidence, distance, fit ms.
void PrintRegionTable(const std::vector<storage::RegionRow>& regions, FILE* out = stdout);

// Each material's share of `points` (the regions' points by material),
// largest first, with a bar.
void PrintMaterialShares(const std::string& object, const std::vector<storage::RegionRow>& regions, FILE* out = stdout);

// The same as JSON: [{"id", "points", ...}] and {"material": share}.
std::string RegionsJson(const std::vector<storage::RegionRow>& regions);
std::string SharesJson(const std::vector<storage::RegionRow>& regions);

}  // namespace matscan::cli
