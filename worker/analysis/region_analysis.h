#pragma once
// Stages 4 and 5 of the object analysis (thesis ch. 9): every region's
// observations fitted to the reflectance model (worker/reflectance/fit.h),
// the signature classified against the training set
// (worker/reflectance/classify.h), and the material map of the object.
// AnalyzeRegion is one region's task: its input (RegionObservations) and
// output (MapRegion) travel.

#include <string>
#include <vector>

#include "analysis.pb.h"
#include "dataset.pb.h"
#include "observations.pb.h"
#include "signature.pb.h"
#include "worker/reflectance/classify.h"
#include "worker/reflectance/fit.h"

namespace matscan::analysis {

struct RegionAnalysisOptions {
  // The size rule (thesis 9.2.1): a region of fewer points is `unknown` and
  // not fitted. 100 points at the default 1 mm voxels is a square
  // centimetre, some 2,000 observations over 8 views and 6 lights; fewer is
  // mostly the seams between parts, where a fit would mix two materials.
  int min_region_points = 100;
  // A region with more observations is fitted on this many, taken evenly
  // when they are gathered (ObservationsOfPlan, geometry::ObservationsOfRegions)
  // (every k-th: the observations are ordered by view, point and light, so
  // every view and part of the region keeps its share); 0 = all. The fit's
  // cost is linear in them and 50,000 observations pin the thirteen
  // parameters down as well as 300,000 do.
  int max_fit_observations = 50000;
  FitOptions fit;
  ClassifyOptions classify;
  // Regions fitted at once (0 = one per core); each fit is single-threaded.
  int threads = 0;
  std::string Check() const;
};

// One region: below the size rule `unknown` without a fit; else fit and
// classify all of `observations` (gathered already capped at
// max_fit_observations). `materials` maps a material name to its map id (0 = unknown).
// The returned MapRegion has id 0 (the map numbers it).
MapRegion AnalyzeRegion(const RegionObservations& observations, uint32_t points, const TrainingIndex& index,
                        const std::vector<MapMaterial>& materials, const RegionAnalysisOptions& options);

// A training scan's sample (the swatch or ball is the capture's largest
// region): the region's observations fitted, kept with the summary of the
// directions they saw (SummariseObservations). `region` gets the fitted
// region (signature, fit report, fit ms; id 0). Throws std::invalid_argument
// naming what is wrong: a region below the size rule (the capture does not
// show a sample), invalid observations, a failed fit. The one place a
// training scan is fitted: the job system's fit-region task and `matscan
// analyze --train` both come through here.
TrainingSample FitTrainingSample(const RegionObservations& observations, uint32_t points,
                                 const RegionAnalysisOptions& options, MapRegion* region);

// A region below the size rule: `unknown`, not fitted, no observations.
MapRegion UnfittedRegion(uint32_t points, const RegionAnalysisOptions& options);

// The map's material table: 0 "unknown", then the training set's materials
// in its order, 1..M.
std::vector<MapMaterial> MaterialTable(const TrainingSet& training);

// The regions of a segmentation: the segments numbered by decreasing point
// count (ties: lowest point first). `point_region[i]` is point i's region,
// 0-based; `points[r]` region r's size. Throws std::invalid_argument when
// `segments` does not fit the Dataset.
struct RegionPlan {
  std::vector<uint32_t> point_region;
  std::vector<uint32_t> points;
};
RegionPlan PlanRegions(const Dataset& dataset, const PointSegmentation& segments);

// The observations of every region the size rule lets be fitted (the others
// empty), each capped at options.max_fit_observations; `totals` gets every
// region's count before the cap. One pass over the Dataset.
std::vector<RegionObservations> ObservationsOfPlan(const Dataset& dataset, const RegionPlan& plan,
                                                   const RegionAnalysisOptions& options,
                                                   std::vector<uint64_t>* totals);

// The map from the plan and one analysed region per planned region (in plan
// order; numbered 1..R here). Throws std::invalid_argument when they do not
// fit each other or the Dataset.
MaterialMap AssembleMaterialMap(const Dataset& dataset, const RegionPlan& plan, std::vector<MapRegion> regions,
                                const std::vector<MapMaterial>& materials, const std::string& method,
                                const RegionAnalysisOptions& options);

// The whole map in one process: PlanRegions, ObservationsOfPlan, every
// region analysed (in parallel), AssembleMaterialMap. The job system runs the
// same steps as tasks. Throws std::invalid_argument when `segments` does not fit
// the Dataset or the options fail Check(); std::invalid_argument from
// TrainingIndex when the training set is invalid.
MaterialMap BuildMaterialMap(const Dataset& dataset, const PointSegmentation& segments, const TrainingSet& training,
                             const RegionAnalysisOptions& options);

}  // namespace matscan::analysis
