#pragma once
// Judging a material map against the truth (what every point truly is),
// for `matscan evaluate` and the benchmark. The truth never reaches the
// pipeline: it is only compared with its answer here.

#include <map>
#include <set>
#include <string>
#include <vector>

#include "analysis.pb.h"

namespace matscan::analysis {

struct MapEvaluation {
  // Points with a truth; of them, correct: the answer is the true material,
  // or the true material is not in the training set and the answer unknown.
  size_t points = 0, correct = 0;
  double accuracy() const { return points ? static_cast<double>(correct) / points : 0; }
  // confusion[true name][answered name] = points ("unknown" for id 0).
  std::map<std::string, std::map<std::string, size_t>> confusion;
  struct Score {
    double precision = 0, recall = 0;
    size_t answered = 0, truth = 0;
  };
  std::map<std::string, Score> per_material;  // the materials answered or true
  // Regions whose points span two true materials, the smaller share above
  // `over_merge_share` (the second-largest true material's share).
  struct OverMerged {
    uint32_t region = 0;
    size_t points = 0;  // with a truth
    std::string first, second;
    double second_share = 0;
  };
  std::vector<OverMerged> over_merged;
  // True materials that are not in the training set, and whether every
  // point of theirs was answered unknown.
  std::set<std::string> outside_training;
  bool outside_all_unknown = true;
};

// `truth[i]` is point i's true material name ("" = no truth); the training
// set's names are the map's materials. Throws std::invalid_argument when
// truth is not one per point.
MapEvaluation EvaluateMap(const MaterialMap& map, const std::vector<std::string>& truth,
                          double over_merge_share = 0.05);

// The adjusted Rand index (Hubert and Arabie) of two labellings of the same
// items, over the items whose truth is not empty: 1 = the same partition,
// about 0 = no better than chance. Each distinct label is a group.
double AdjustedRandIndex(const std::vector<uint32_t>& labels, const std::vector<std::string>& truth);

}  // namespace matscan::analysis
