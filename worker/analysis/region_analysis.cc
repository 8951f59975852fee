#include "worker/analysis/region_analysis.h"

#include <algorithm>
#include <chrono>
#include <numeric>
#include <stdexcept>

#include "worker/geometry/dataset_views.h"
#include "worker/geometry/parallel.h"

namespace matscan::analysis {

std::string RegionAnalysisOptions::Check() const {
  if (min_region_points < 1) return "min_region_points must be >= 1";
  if (threads < 0) return "threads must be >= 0";
  if (max_fit_observations < 0) return "max_fit_observations must be >= 0";
  if (std::string e = fit.Check(); !e.empty()) return "fit: " + e;
  if (std::string e = classify.Check(); !e.empty()) return "classify: " + e;
  return "";
}

std::vector<MapMaterial> MaterialTable(const TrainingSet& training) {
  std::vector<MapMaterial> out(1);
  out[0].set_id(0);
  out[0].set_name("unknown");
  for (const Material& m : training.materials()) {
    MapMaterial& e = out.emplace_back();
    e.set_id(static_cast<uint32_t>(out.size() - 1));
    e.set_name(m.name());
    e.set_family(m.family());
  }
  return out;
}

MapRegion AnalyzeRegion(const RegionObservations& observations, uint32_t points, const TrainingIndex& index,
                        const std::vector<MapMaterial>& materials, const RegionAnalysisOptions& options) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("region analysis options: " + e);
  MapRegion r;
  r.set_points(points);
  r.set_observations(static_cast<uint64_t>(observations.observations_size()));
  if (points < static_cast<uint32_t>(options.min_region_points)) {
    Classification* c = r.mutable_classification();
    c->set_status("unknown");
    c->set_reason("region of " + std::to_string(points) + " points, below the size rule (" +
                  std::to_string(options.min_region_points) + " points): not fitted");
    c->set_confidence(1);
    return r;
  }
  const auto t0 = std::chrono::steady_clock::now();
  const int total = observations.observations_size();
  RegionObservations subsample;
  const bool capped = options.max_fit_observations > 0 && total > options.max_fit_observations;
  if (capped) {
    subsample.mutable_observations()->Reserve(options.max_fit_observations);
    for (int i = 0; i < options.max_fit_observations; ++i) {
      *subsample.add_observations() =
          observations.observations(static_cast<int>(static_cast<int64_t>(i) * total / options.max_fit_observations));
    }
  }
  const RegionObservations& used = capped ? subsample : observations;
  const FitResult fit = FitRegion(used, options.fit);
  r.set_fit_ms(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  r.set_fitted(true);
  if (fit.ok()) *r.mutable_signature() = fit.signature;
  *r.mutable_fit_report() = fit.report;
  *r.mutable_classification() = ClassifyFitted(index, used, fit, points, options.classify);
  const Classification& c = r.classification();
  if (c.status() != "unknown") {
    for (const MapMaterial& m : materials) {
      if (m.id() != 0 && m.name() == c.material()) r.set_material_id(m.id());
    }
  }
  return r;
}

MaterialMap BuildMaterialMap(const Dataset& d, const PointSegmentation& segments, const TrainingSet& training,
                             const RegionAnalysisOptions& options) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("region analysis options: " + e);
  const uint32_t n = static_cast<uint32_t>(d.points_size() / 3);
  if (segments.point_segment_size() != static_cast<int>(n)) {
    throw std::invalid_argument("point segmentation: point_segment is not parallel to the points");
  }
  const uint32_t k = segments.num_segments();
  std::vector<uint32_t> size(k, 0), lowest(k, n);
  for (uint32_t i = 0; i < n; ++i) {
    const uint32_t s = segments.point_segment(static_cast<int>(i));
    if (s >= k) throw std::invalid_argument("point segmentation: a point_segment is beyond num_segments");
    ++size[s];
    lowest[s] = std::min(lowest[s], i);
  }
  std::vector<uint32_t> order(k);
  std::iota(order.begin(), order.end(), 0u);
  std::sort(order.begin(), order.end(),
            [&](uint32_t a, uint32_t b) { return size[a] != size[b] ? size[a] > size[b] : lowest[a] < lowest[b]; });
  std::vector<uint32_t> region_of_segment(k);
  for (uint32_t r = 0; r < k; ++r) region_of_segment[order[r]] = r;
  std::vector<uint32_t> region(n);
  for (uint32_t i = 0; i < n; ++i) region[i] = region_of_segment[segments.point_segment(static_cast<int>(i))];
  // Only the regions that will be fitted need their observations.
  std::vector<uint32_t> fitted_region(n);
  for (uint32_t i = 0; i < n; ++i) {
    fitted_region[i] = size[order[region[i]]] >= static_cast<uint32_t>(options.min_region_points) ? region[i] : k;
  }
  std::vector<uint64_t> totals;
  std::vector<RegionObservations> observations = geometry::ObservationsOfRegions(
      d, fitted_region, k, static_cast<size_t>(options.max_fit_observations), &totals);

  const TrainingIndex index(training);
  const std::vector<MapMaterial> materials = MaterialTable(training);
  std::vector<MapRegion> regions(k);
  // Largest first: the long fits start early and the small ones fill in.
  geometry::ParallelFor(
      k,
      [&](size_t r) {
        regions[r] = AnalyzeRegion(observations[r], size[order[r]], index, materials, options);
        regions[r].set_id(static_cast<uint32_t>(r + 1));
        regions[r].set_observations(totals[r]);  // before the fit's cap
        RegionObservations().Swap(&observations[r]);  // free as we go
      },
      options.threads);

  MaterialMap map;
  map.set_object(d.object());
  map.set_method(segments.method());
  map.set_min_region_points(static_cast<uint32_t>(options.min_region_points));
  map.set_model(options.fit.model);
  map.mutable_point_region()->Reserve(static_cast<int>(n));
  for (uint32_t i = 0; i < n; ++i) map.add_point_region(region[i] + 1);
  for (MapRegion& r : regions) *map.add_regions() = std::move(r);
  for (const MapMaterial& m : materials) *map.add_materials() = m;
  return map;
}

}  // namespace matscan::analysis
