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

MapRegion UnfittedRegion(uint32_t points, const RegionAnalysisOptions& options) {
  MapRegion r;
  r.set_points(points);
  Classification* c = r.mutable_classification();
  c->set_status("unknown");
  c->set_reason("region of " + std::to_string(points) + " points, below the size rule (" +
                std::to_string(options.min_region_points) + " points): not fitted");
  c->set_confidence(1);
  return r;
}

TrainingSample FitTrainingSample(const RegionObservations& observations, uint32_t points,
                                 const RegionAnalysisOptions& options, MapRegion* region) {
  if (points < static_cast<uint32_t>(options.min_region_points)) {
    throw std::invalid_argument("training scan: the largest region has " + std::to_string(points) +
                                " points, below the size rule (" + std::to_string(options.min_region_points) +
                                "): the capture does not show a sample");
  }
  if (observations.observations_size() == 0) {
    throw std::invalid_argument("training scan: the largest region (" + std::to_string(points) +
                                " points) has no observations: no light saw it");
  }
  const auto t0 = std::chrono::steady_clock::now();
  const FitResult fit = FitRegion(observations, options.fit);
  if (!fit.ok()) throw std::invalid_argument("training scan: the fit of the sample failed: " + fit.report.message());
  TrainingSample sample;
  sample.set_model(options.fit.model);
  *sample.mutable_signature() = fit.signature;
  sample.set_observations(fit.report.observations_used());
  sample.set_rmse(fit.report.rmse());
  *sample.mutable_observed() =
      SummariseObservations(observations, fit.signature, options.fit.model, ObservationMatchOptions{});
  *region = MapRegion();
  region->set_points(points);
  region->set_fitted(true);
  *region->mutable_signature() = fit.signature;
  *region->mutable_fit_report() = fit.report;
  region->set_fit_ms(1000 * std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  return sample;
}

MapRegion AnalyzeRegion(const RegionObservations& observations, uint32_t points, const TrainingIndex& index,
                        const std::vector<MapMaterial>& materials, const RegionAnalysisOptions& options) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("region analysis options: " + e);
  if (points < static_cast<uint32_t>(options.min_region_points)) return UnfittedRegion(points, options);
  MapRegion r;
  r.set_points(points);
  r.set_observations(static_cast<uint64_t>(observations.observations_size()));
  const auto t0 = std::chrono::steady_clock::now();
  const RegionObservations& used = observations;  // capped where they were gathered (ObservationsOfPlan)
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

RegionPlan PlanRegions(const Dataset& d, const PointSegmentation& segments) {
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
  RegionPlan plan;
  plan.point_region.resize(n);
  for (uint32_t i = 0; i < n; ++i) plan.point_region[i] = region_of_segment[segments.point_segment(static_cast<int>(i))];
  plan.points.resize(k);
  for (uint32_t r = 0; r < k; ++r) plan.points[r] = size[order[r]];
  return plan;
}

std::vector<RegionObservations> ObservationsOfPlan(const Dataset& d, const RegionPlan& plan,
                                                   const RegionAnalysisOptions& options,
                                                   std::vector<uint64_t>* totals) {
  const uint32_t k = static_cast<uint32_t>(plan.points.size());
  std::vector<uint32_t> fitted_region(plan.point_region.size());
  for (size_t i = 0; i < fitted_region.size(); ++i) {
    const uint32_t r = plan.point_region[i];
    fitted_region[i] = plan.points[r] >= static_cast<uint32_t>(options.min_region_points) ? r : k;
  }
  return geometry::ObservationsOfRegions(d, fitted_region, k, static_cast<size_t>(options.max_fit_observations),
                                         totals);
}

MaterialMap AssembleMaterialMap(const Dataset& d, const RegionPlan& plan, std::vector<MapRegion> regions,
                                const std::vector<MapMaterial>& materials, const std::string& method,
                                const RegionAnalysisOptions& options) {
  if (regions.size() != plan.points.size()) {
    throw std::invalid_argument("material map: " + std::to_string(regions.size()) + " regions analysed, " +
                                std::to_string(plan.points.size()) + " planned");
  }
  if (plan.point_region.size() * 3 != static_cast<size_t>(d.points_size())) {
    throw std::invalid_argument("material map: the region plan is not parallel to the Dataset's points");
  }
  MaterialMap map;
  map.set_object(d.object());
  map.set_method(method);
  map.set_min_region_points(static_cast<uint32_t>(options.min_region_points));
  map.set_model(options.fit.model);
  map.mutable_point_region()->Reserve(static_cast<int>(plan.point_region.size()));
  for (uint32_t r : plan.point_region) map.add_point_region(r + 1);
  for (size_t r = 0; r < regions.size(); ++r) {
    if (regions[r].points() != plan.points[r]) {
      throw std::invalid_argument("material map: region " + std::to_string(r + 1) + " has " +
                                  std::to_string(regions[r].points()) + " points, the plan " +
                                  std::to_string(plan.points[r]));
    }
    regions[r].set_id(static_cast<uint32_t>(r + 1));
    *map.add_regions() = std::move(regions[r]);
  }
  for (const MapMaterial& m : materials) *map.add_materials() = m;
  return map;
}

MaterialMap BuildMaterialMap(const Dataset& d, const PointSegmentation& segments, const TrainingSet& training,
                             const RegionAnalysisOptions& options) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("region analysis options: " + e);
  const RegionPlan plan = PlanRegions(d, segments);
  const size_t k = plan.points.size();
  // Only the regions that will be fitted need their observations.
  std::vector<uint64_t> totals;
  std::vector<RegionObservations> observations = ObservationsOfPlan(d, plan, options, &totals);
  const TrainingIndex index(training);
  const std::vector<MapMaterial> materials = MaterialTable(training);
  std::vector<MapRegion> regions(k);
  // Largest first: the long fits start early and the small ones fill in.
  geometry::ParallelFor(
      k,
      [&](size_t r) {
        regions[r] = AnalyzeRegion(observations[r], plan.points[r], index, materials, options);
        regions[r].set_observations(totals[r]);  // before the fit's cap
        RegionObservations().Swap(&observations[r]);  // free as we go
      },
      options.threads);
  return AssembleMaterialMap(d, plan, std::move(regions), materials, segments.method(), options);
}

}  // namespace matscan::analysis
