#include "ops/cli/region_table.h"

#include <algorithm>
#include <map>

#include "ops/cli/cli.h"

namespace matscan::cli {
namespace {

// Points per answer material, in name order.
std::map<std::string, int64_t> PointsByMaterial(const std::vector<storage::RegionRow>& regions, int64_t* total) {
  std::map<std::string, int64_t> by;
  *total = 0;
  for (const storage::RegionRow& r : regions) {
    by[r.material] += r.points;
    *total += r.points;
  }
  return by;
}

}  // namespace

void PrintRegionTable(const std::vector<storage::RegionRow>& regions, FILE* out) {
  std::fprintf(out, "%6s %8s  %-14s %-9s %10s %8s %8s\n", "region", "points", "material", "status", "confidence",
               "distance", "fit ms");
  for (const storage::RegionRow& r : regions) {
    const std::string material =
        r.status == "unknown" ? (r.nearest.empty() ? "-" : "(" + r.nearest + ")") : r.material;
    std::fprintf(out, "%6d %8lld  %-14s %-9s %10.2f %8.3f %8.1f\n", r.region, static_cast<long long>(r.points),
                 material.c_str(), r.status.c_str(), r.confidence, r.distance, r.fit_ms);
  }
}

void PrintMaterialShares(const std::string& object, const std::vector<storage::RegionRow>& regions, FILE* out) {
  int64_t total = 0;
  const auto by = PointsByMaterial(regions, &total);
  std::vector<std::pair<int64_t, std::string>> order;
  for (const auto& [material, points] : by) order.emplace_back(points, material);
  std::sort(order.begin(), order.end(), [](const auto& a, const auto& b) {
    return a.first != b.first ? a.first > b.first : a.second < b.second;
  });
  std::fprintf(out, "materials of %s:\n", object.c_str());
  for (const auto& [points, material] : order) {
    const double share = total > 0 ? static_cast<double>(points) / total : 0;
    std::fprintf(out, "  %-14s %5.1f%%  %-20s (%lld points)\n", material.c_str(), 100 * share,
                 std::string(static_cast<size_t>(share * 20 + 0.5), '#').c_str(), static_cast<long long>(points));
  }
}

std::string RegionsJson(const std::vector<storage::RegionRow>& regions) {
  std::string s = "[";
  char buf[512];
  for (size_t i = 0; i < regions.size(); ++i) {
    const storage::RegionRow& r = regions[i];
    std::snprintf(buf, sizeof buf,
                  "%s{\"id\": %d, \"points\": %lld, \"observations\": %lld, \"fitted\": %s, \"material\": ",
                  i ? ", " : "", r.region, static_cast<long long>(r.points), static_cast<long long>(r.observations),
                  r.fitted ? "true" : "false");
    s += buf;
    s += JsonString(r.material) + ", \"nearest\": " + JsonString(r.nearest) + ", \"status\": " + JsonString(r.status);
    std::snprintf(buf, sizeof buf, ", \"confidence\": %.3f, \"distance\": %.4f, \"fit_ms\": %.1f}", r.confidence,
                  r.distance, r.fit_ms);
    s += buf;
  }
  return s + "]";
}

std::string SharesJson(const std::vector<storage::RegionRow>& regions) {
  int64_t total = 0;
  const auto by = PointsByMaterial(regions, &total);
  std::string s = "{";
  char buf[64];
  bool first = true;
  for (const auto& [material, points] : by) {
    std::snprintf(buf, sizeof buf, ": %.4f", total > 0 ? static_cast<double>(points) / total : 0.0);
    s += (first ? "" : ", ") + JsonString(material) + buf;
    first = false;
  }
  return s + "}";
}

}  // namespace matscan::cli
